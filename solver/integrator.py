"""Time step rule and divergence limits (physics.md 3.7).

The two-pass scheme, symplectic ("semi-implicit") Euler, ordered so that the density
sees the new velocity (the ordering with both from step n is unstable):

    v^{n+1}   = v^n + dt a(r^n, rho^n, v^n)
    rho^{n+1} = rho^n + dt D(r^n, v^{n+1})
    r^{n+1}   = r^n + dt (v^{n+1} + XSPH correction)

The kernels that carry it out are ParticlePasses._forces and ParticlePasses._update.

The one-pass scheme of physics.md 3.7 (DualSPHysics' Verlet, Crespo et al. 2015), the default:
_forces also delivers D^n (with v^n), grad v and the XSPH correction, and a
per-particle kernel advances

    v^{n+1}   = v^{n-1} + span a^n          rho^{n+1} = rho^{n-1} + span D^n,   span = dt_{n-1} + dt_n
    r^{n+1}   = r^n + dt (v^n + XSPH) + dt^2 a^n / 2

(span is 2 dt while the step does not change; a step shortened to land on an output time keeps its chain
consistent) with an Euler step every VERLET_EULER_EVERY steps (and at the first step, or after a switch) to
keep the two interleaved solutions together. The Euler step is symplectic Euler in v and rho, the density from
the new velocity (the update pass, as the symplectic scheme's), the positions as the leapfrog steps move them:

    v^{n+1} = v^n + dt a^n,   rho^{n+1} = rho^n + dt D(r^n, v^{n+1}),   r^{n+1} = r^n + dt (v^n + XSPH) + dt^2 a^n / 2

DualSPHysics' forward Euler there, rho^{n+1} = rho^n + dt D(r^n, v^n), multiplies the energy of each acoustic
mode by 1 + (omega dt)^2 at every Euler step (physics.md 3.7).

The delta-SPH diffusion D_diff (physics.md 4.2) is not leapfrogged: the
leapfrog of a diffusion term is unconditionally unstable (a periodic box at
rest with 1e-3 density noise and delta = 0.1 diverges within about 750 steps).
It enters lagged, evaluated one step back as in leapfrog weather models:

    rho^{n+1} = rho^{n-1} + 2 dt_{n-1} D_diff^{n-1} + 2 dt D_kin^n

which is forward Euler with step 2 dt on each interleaved chain (stable for
2 dt lambda <= 2). The solver stores rho^n + 2 dt D_diff^n as the next step's rho^{n-1}.
"""
from __future__ import annotations

import math

from .params import CFL_FORCE, CFL_VISCOUS

RHO_ERROR_LIMIT = 0.5  # |rho/rho0 - 1| beyond this is a divergence (issue 2)
VERLET_EULER_EVERY = 40  # Crespo et al. (2015), DualSPHysics' default
DT_COLLAPSE = 1e-3  # dt below this fraction of its initial value is a divergence


def adaptive_dt(h: float, c0: float, v_max: float, a_max: float, nu_max: float, cfl: float) -> float:
    """dt = min(cfl h/(c0 + v_max), 0.25 sqrt(h/a_max), 0.125 h^2/nu_eff,max)   (physics.md 3.7)"""
    return _force_and_viscous_limits(cfl * h / (c0 + v_max), h, a_max, nu_max)


def divergence_free_dt(h: float, dfsph_cfl: float, v_max: float, a_max: float, nu_max: float, dt_last: float,
                       dt_longest: float) -> float:
    """dt = min(dfsph_cfl h / (v_max + dt_last a_max), 0.25 sqrt(h/a_max), 0.125 h^2/nu_max, dt_longest), DFSPH's
    velocity CFL (physics.md 3.10): no sound speed."""
    dt = dt_longest
    v_est = v_max + dt_last * a_max
    if v_est > 0.0:
        dt = min(dt, dfsph_cfl * h / v_est)
    return _force_and_viscous_limits(dt, h, a_max, nu_max)


def _force_and_viscous_limits(dt: float, h: float, a_max: float, nu_max: float) -> float:
    """min(dt, 0.25 sqrt(h/a_max), 0.125 h^2/nu_max): the force and viscous limits both schemes share (3.7)."""
    if a_max > 0.0:
        dt = min(dt, CFL_FORCE * math.sqrt(h / a_max))
    if nu_max > 0.0:
        dt = min(dt, CFL_VISCOUS * h * h / nu_max)
    return dt
