"""Time step rule and divergence limits (physics.md 3.7).

The scheme, symplectic ("semi-implicit") Euler, ordered so that the density
sees the new velocity (the ordering with both from step n is unstable):

    v^{n+1}   = v^n + dt a(r^n, rho^n, v^n)
    rho^{n+1} = rho^n + dt D(r^n, v^{n+1})
    r^{n+1}   = r^n + dt (v^{n+1} + XSPH correction)

The kernels that carry it out are Simulation._forces and Simulation._update.
"""
from __future__ import annotations

import math

from .params import CFL_FORCE, CFL_VISCOUS

RHO_ERROR_LIMIT = 0.5  # |rho/rho0 - 1| beyond this is a divergence (issue 2)
DT_COLLAPSE = 1e-3  # dt below this fraction of its initial value is a divergence


def adaptive_dt(h: float, c0: float, v_max: float, a_max: float, nu_max: float, cfl: float) -> float:
    """dt = min(cfl h/(c0 + v_max), 0.25 sqrt(h/a_max), 0.125 h^2/nu_eff,max)   (physics.md 3.7)"""
    dt = cfl * h / (c0 + v_max)
    if a_max > 0.0:
        dt = min(dt, CFL_FORCE * math.sqrt(h / a_max))
    if nu_max > 0.0:
        dt = min(dt, CFL_VISCOUS * h * h / nu_max)
    return dt
