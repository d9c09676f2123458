"""Model parameters of a running simulation (physics.md section 2).

Everything here may change between two steps (the GUI does it live); none of it recompiles a kernel. The
fields, their defaults and their checks are the live `physics` keys of solver/schema.py.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from . import schema
from .schema import INTEGRATORS, METHODS  # noqa: F401  (re-exported)

# physics.md section 2: default viscosity multiplier per method
# (Monaghan 1994 WCSPH and XSPH need 100 x water in the paper; present runs with water's).
DEFAULT_VISC_MULT = {"sph": 100.0, "xsph": 100.0, "present": 1.0}
# delta-SPH density diffusion per method (physics.md 4.2): present runs at water's viscosity, where nothing else
# damps the density noise that wrecks it after the far-wall impact; the paper's verbatim equations are 0
DEFAULT_DELTA_SPH = {"sph": 0.0, "xsph": 0.0, "present": 0.1}
# physics.md 3.7 time-step factors of the force and the viscous diffusion (the acoustic one is Params.cfl)
CFL_FORCE = 0.25
CFL_VISCOUS = 0.125
_LIVE = schema.live_keys()


@dataclass
class Params:
    """Model parameters (solver/schema.py has each one's range, unit and meaning).

    method:      'sph' | 'xsph' | 'present' (physics.md 2)
    cs:          Smagorinsky constant C_S (used by 'present', 3.5)
    visc_mult:   laminar viscosity multiplier m (mu = rho nu m); None -> the method's default (DEFAULT_VISC_MULT)
    delta:       Smagorinsky filter width: 'h' or 'dx' (3.5)
    xsph_eps:    XSPH epsilon (used by 'xsph', 2)
    div_v_term:  the present method's -v (div v) term of eq. 13 (3.4.1)
    delta_sph:   delta-SPH density diffusion coefficient (4.2; 0 = off); None -> the method's default
                 (DEFAULT_DELTA_SPH)
    kernel_correction: the pressure force with the corrected kernel gradient (4.5; Bonet & Lok 1999;
                 continuity keeps grad W), for flows whose particle lattice would otherwise carry shear
    integrator:  'verlet' (DualSPHysics' one-pass Verlet of 3.7, an Euler step every VERLET_EULER_EVERY steps)
                 or 'symplectic' (3.7: two pair passes a step, the density from the new velocity)
    pressure:    'wcsph' (the equation of state, 3.2) or 'dfsph' (divergence-free SPH, 3.10)
    dfsph_density_error, dfsph_divergence_error, dfsph_max_iterations, dfsph_cfl: the DFSPH solves' tolerances
                 [%], their iteration cap and the velocity time-step factor (3.10)
    cfl:         factor on the acoustic time-step limit (3.7)
    dt_fixed:    a fixed time step in s instead of the adaptive one (None = adaptive)
    """

    method: str = _LIVE["method"].default
    cs: float = _LIVE["cs"].default
    visc_mult: float | None = _LIVE["visc_mult"].default
    delta: str = _LIVE["delta"].default
    xsph_eps: float = _LIVE["xsph_eps"].default
    div_v_term: bool = _LIVE["div_v_term"].default
    delta_sph: float | None = _LIVE["delta_sph"].default
    kernel_correction: bool = _LIVE["kernel_correction"].default
    integrator: str = _LIVE["integrator"].default
    pressure: str = _LIVE["pressure"].default
    dfsph_density_error: float = _LIVE["dfsph_density_error"].default
    dfsph_divergence_error: float = _LIVE["dfsph_divergence_error"].default
    dfsph_max_iterations: int = _LIVE["dfsph_max_iterations"].default
    dfsph_cfl: float = _LIVE["dfsph_cfl"].default
    cfl: float = _LIVE["cfl"].default
    dt_fixed: float | None = _LIVE["dt_fixed"].default

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Each field against its schema key (ConfigError naming the field, the value and what is allowed)."""
        for f in fields(self):
            setattr(self, f.name, schema.check(_LIVE[f.name], getattr(self, f.name), f.name))

    @property
    def effective_visc_mult(self) -> float:
        return DEFAULT_VISC_MULT[self.method] if self.visc_mult is None else float(self.visc_mult)

    @property
    def effective_delta_sph(self) -> float:
        return DEFAULT_DELTA_SPH[self.method] if self.delta_sph is None else float(self.delta_sph)

    def diffusion_label(self) -> str:
        """The density diffusion in use, for labels: 'delta-SPH 0.1' or 'no density diffusion'; under DFSPH, which
        has none and whose -v div v term is zero (physics.md 3.10), 'DFSPH, div v = 0'."""
        if self.pressure == "dfsph":
            return "DFSPH, div v = 0"
        d = self.effective_delta_sph
        return f"delta-SPH {d:g}" if d > 0 else "no density diffusion"

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}
