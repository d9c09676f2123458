"""The one parameter schema: every configuration key, with its type, default, range, unit, meaning and the
section of docs/physics.md it implements.

solver.params.Params takes its fields, defaults and checks from the `physics` entries marked live; app.config
builds its validation, `--show-config` comments and docs/configuration.md from the whole table. A key is
declared here once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

METHODS = ("sph", "xsph", "present")
INTEGRATORS = ("verlet", "symplectic")  # physics.md 3.7
PRESSURE_SOLVERS = ("wcsph", "dfsph")  # physics.md 3.2 (the equation of state), 3.10 (divergence-free SPH)
WALL_MODELS = ("dbc", "adami", "summation")  # physics.md 3.6
BEDS = ("no_slip", "log_law")  # an open channel's bed (physics.md 3.6, 5.3; solver/wall_function.py)
CASES = ("dambreak", "tank_at_rest", "open_channel")
ARCHS = ("cpu", "cuda", "vulkan", "metal", "auto")
SECTIONS = ("scene", "physics", "time", "render", "run")


@dataclass(frozen=True)
class Key:
    """One configuration key.

    kind: float, int, str or bool; allowed: what an error message says is accepted; check: value -> bool;
    nullable: null is accepted (it means what `doc` says); cases: the scene cases that have the key (None:
    every case); live: a solver.Params field, which may change between two steps."""

    section: str
    name: str
    kind: type
    default: object
    allowed: str
    check: object = None
    unit: str = ""
    doc: str = ""
    ref: str = ""
    nullable: bool = False
    cases: tuple | None = None
    live: bool = False

    @property
    def path(self) -> str:
        return f"{self.section}.{self.name}"


def _pos(v):
    return v > 0


def _nonneg(v):
    return v >= 0


def _unit(v):
    return 0 <= v <= 1


def _choice(*opts):
    return lambda v: v in opts


DB, TANK, CHANNEL = ("dambreak",), ("tank_at_rest",), ("open_channel",)
KEYS = (
    # ------------------------------------------------------------ scene
    Key("scene", "case", str, "dambreak", f"one of {', '.join(CASES)}", _choice(*CASES), "",
        "the benchmark: the collapsing column, water at rest, or periodic open-channel flow", "5"),
    Key("scene", "dim", int, 2, "2 or 3", _choice(2, 3), "", "spatial dimensions"),
    Key("scene", "dx", float, 0.004, "a particle spacing > 0 in metres", _pos, "m", "particle spacing", "3"),
    Key("scene", "h_factor", float, 1.3, "h / dx from 1.0 to 2.5", lambda v: 1.0 <= v <= 2.5, "",
        "smoothing length h over dx", "3.1"),
    Key("scene", "width_particles", int, 4, "an integer >= 1", lambda v: v >= 1, "",
        "particles across the tank (3D dam break and tank only)", "5.2"),
    Key("scene", "walls", str, "summation", f"one of {', '.join(WALL_MODELS)}", _choice(*WALL_MODELS), "",
        "the wall model: walls of summation density (summation), dynamic boundary particles (dbc), or the Adami extrapolation (adami)", "3.6"),
    Key("scene", "column_width", float, 0.146, "a width > 0 in metres", _pos, "m", "the column's width a", "5.2",
        cases=DB),
    Key("scene", "column_height", float, 0.292, "a height > 0 in metres", _pos, "m", "the column's height 2a",
        "5.2", cases=DB),
    Key("scene", "tank_length", float, 0.584, "a length > 0 in metres", _pos, "m", "the tank's length 4a", "5.2",
        cases=DB + TANK),
    Key("scene", "tank_height", float, 1.46, "a height > 0 in metres", _pos, "m",
        "the walls' height (10a: spray from the far-wall run-up overtops 4a and 8a walls)", "5.2", cases=DB),
    Key("scene", "across", str, "walls", "'walls' or 'periodic'", _choice("walls", "periodic"), "",
        "3D dam break: free-slip side walls (smooth planes) or a periodic width", "3.6, 5.2", cases=DB),
    Key("scene", "depth", float, 0.292, "a depth > 0 in metres", _pos, "m", "the water depth H", "5.1",
        cases=TANK),
    Key("scene", "settle_time", float, 0.0, "a settling time >= 0 in seconds", _nonneg, "s",
        "sph at 100 x viscosity for this long, then v = 0, before t = 0 (0: start from the lattice)", "5.1",
        cases=TANK),
    Key("scene", "depth", float, 0.229, "a depth H > 0 in metres", _pos, "m", "the flow depth H", "5.3",
        cases=CHANNEL),
    Key("scene", "bulk_velocity", float, 0.524, "a target bulk velocity U > 0 in m/s", _pos, "m/s",
        "the target bulk velocity U (the slope comes from the friction law)", "5.3", cases=CHANNEL),
    Key("scene", "length_over_depth", float, 4.2, "the periodic length / H, > 0", _pos, "",
        "the periodic length over H (at least 3 x 2h)", "5.3", cases=CHANNEL),
    Key("scene", "width_over_depth", float, 2.0, "the periodic width / H, > 0", _pos, "",
        "the periodic width over H (3D; at least 3 x 2h)", "5.3", cases=CHANNEL),
    Key("scene", "headroom", float, 2.0, "the box height above the surface / H, > 0", _pos, "",
        "the domain's height above the free surface over H", "5.3", cases=CHANNEL),
    Key("scene", "fluctuation", float, 0.1, "the fluctuations' standard deviation / u*, >= 0", _nonneg, "",
        "initial random velocity fluctuations over u*", "5.3", cases=CHANNEL),
    Key("scene", "seed", int, 0, "an integer seed >= 0", _nonneg, "", "seed of the initial fluctuations", "5.3",
        cases=CHANNEL),
    Key("scene", "bed", str, "no_slip", f"one of {', '.join(BEDS)}", _choice(*BEDS), "",
        "the bed: no-slip wall particles (no_slip), or free-slip wall particles for the viscous terms with the "
        "log-law wall stress tau_w = rho0 u*^2 on the fluid layers next to it (log_law; docs/channel.md)",
        "3.6, 5.3", cases=CHANNEL),
    Key("scene", "bed_roughness", float, 0.0, "a roughness k_s >= 0 in metres", _nonneg, "m",
        "the log-law bed's equivalent sand roughness k_s: 0 for the smooth-wall law u+ = ln(y+)/0.41 + 5.0, "
        "> 0 for the rough-wall law u+ = ln(y/k_s)/0.41 + 8.5", "5.3", cases=CHANNEL),
    # ------------------------------------------------------------ physics
    Key("physics", "method", str, "present", f"one of {', '.join(METHODS)}", _choice(*METHODS), "",
        "sph (Monaghan 1994 WCSPH), xsph, or the paper's present method", "2", live=True),
    Key("physics", "cs", float, 0.1, "a Smagorinsky constant from 0 to 1", _unit, "",
        "Smagorinsky constant C_S of the sub-particle stress (present only)", "3.5", live=True),
    Key("physics", "visc_mult", float, None, "a multiplier > 0 of water's viscosity, or null", _pos, "",
        "laminar viscosity multiplier m, mu = rho nu m; null: the method's default (sph, xsph: 100; present: 1)",
        "2", nullable=True, live=True),
    Key("physics", "delta", str, "h", "'h' or 'dx'", _choice("h", "dx"), "",
        "the Smagorinsky filter width Delta", "3.5", live=True),
    Key("physics", "xsph_eps", float, 0.5, "a number from 0 to 1", _unit, "", "XSPH epsilon (xsph only)", "2",
        live=True),
    Key("physics", "div_v_term", bool, True, "true or false", None, "",
        "the present method's -v (div v) term of eq. 13 as printed (false: the consistent form)", "3.4.1",
        live=True),
    Key("physics", "delta_sph", float, None, "a delta-SPH coefficient from 0 to 1, or null", _unit, "",
        "delta-SPH density diffusion; null: the method's default (present 0.1, sph and xsph 0); "
        "0: the paper's verbatim equations", "4.2", nullable=True, live=True),
    Key("physics", "kernel_correction", bool, False, "true or false", None, "",
        "the pressure force with the corrected kernel gradient L_a grad W (Bonet & Lok 1999; continuity keeps "
        "grad W): a settled particle lattice under pressure then resists no shear (the open channel)",
        "4.5", live=True),
    Key("physics", "integrator", str, "verlet", f"one of {', '.join(INTEGRATORS)}", _choice(*INTEGRATORS), "",
        "verlet (one pair pass a step) or symplectic (two)", "3.7", live=True),
    Key("physics", "pressure", str, "wcsph", f"one of {', '.join(PRESSURE_SOLVERS)}", _choice(*PRESSURE_SOLVERS), "",
        "wcsph (the paper's weakly compressible scheme: the equation of state) or dfsph (divergence-free SPH, "
        "Bender & Koschier 2017: the pressure that keeps the density at rho0, solved each step)", "3.10",
        live=True),
    Key("physics", "dfsph_density_error", float, 0.01, "a percentage > 0 and <= 10", lambda v: 0 < v <= 10, "%",
        "dfsph: the density solve's tolerance, the mean compression left (SPlisHSPlasH's default)", "3.10",
        live=True),
    Key("physics", "dfsph_divergence_error", float, 0.1, "a percentage > 0 and <= 10", lambda v: 0 < v <= 10,
        "%", "dfsph: the divergence solve's tolerance, the mean density change of one step (SPlisHSPlasH's)",
        "3.10", live=True),
    Key("physics", "dfsph_max_iterations", int, 100, "an integer from 1 to 10000", lambda v: 1 <= v <= 10000, "",
        "dfsph: the iteration cap of each solve", "3.10", live=True),
    Key("physics", "dfsph_cfl", float, 0.4, "a number in (0, 1]", lambda v: 0 < v <= 1, "",
        "dfsph: the time-step factor of the velocity, dt = dfsph_cfl h / max |v|", "3.10", live=True),
    Key("physics", "cfl", float, 0.25, "a number in (0, 1]", lambda v: 0 < v <= 1, "",
        "the acoustic time-step factor", "3.7", live=True),
    Key("physics", "dt_fixed", float, None, "a time step > 0 in s, or null", _pos, "s",
        "a fixed time step instead of the adaptive one (benchmarks); null: adaptive", "3.7", nullable=True,
        live=True),
    Key("physics", "c0", float, None, "a speed of sound > 0 in m/s, or null", _pos, "m/s",
        "the artificial speed of sound; null: 10 max(U_max, sqrt(g H))", "3.2", nullable=True),
    Key("physics", "g", float, 9.81, "gravity >= 0 in m/s^2", _nonneg, "m/s^2", "gravity", "5"),
    Key("physics", "rho0", float, 1000.0, "a density > 0 in kg/m^3", _pos, "kg/m^3", "the rest density", "2"),
    Key("physics", "nu", float, 1.0e-6, "a kinematic viscosity >= 0 in m^2/s", _nonneg, "m^2/s",
        "the fluid's kinematic viscosity (water: 1e-6)", "2"),
    # ------------------------------------------------------------ time
    Key("time", "t_end", float, 1.0, "an end time > 0 in s", _pos, "s", "the simulated time"),
    Key("time", "frame_interval", float, 0.02, "an interval > 0 in s", _pos, "s",
        "simulated time between frames (0.02: the paper's instants 0.1, 0.2 ... are frames 5, 10 ...)"),
    Key("time", "snapshot_interval", float, 0.1, "an interval > 0 in s", _pos, "s",
        "simulated time between snapshots (a resume starts from the last)"),
    Key("time", "probe_interval", float, 1e-3, "an interval > 0 in s", _pos, "s",
        "simulated time between probe samples (probes.csv): the probes are read after the first step that reaches "
        "each multiple of it"),
    # ------------------------------------------------------------ render
    Key("render", "width", int, 1280, "an image width from 64 to 8192 px", lambda v: 64 <= v <= 8192, "px",
        "frame width"),
    Key("render", "height", int, 720, "an image height from 64 to 8192 px", lambda v: 64 <= v <= 8192, "px",
        "frame height"),
    Key("render", "vmax", float, 3.0, "the top of the colour scale > 0 in m/s", _pos, "m/s",
        "the colour scale's top for |v|"),
    Key("render", "radius_factor", float, 0.6, "the disc radius / dx, from 0.2 to 2", lambda v: 0.2 <= v <= 2, "",
        "the particles' disc radius over dx"),
    # ------------------------------------------------------------ run
    Key("run", "arch", str, "cpu", f"one of {', '.join(ARCHS)}", _choice(*ARCHS), "",
        "the Taichi backend; auto: CUDA or Metal where present, else the CPU"),
    Key("run", "precision", str, "f32", "'f32' or 'f64'", _choice("f32", "f64"), "", "floating-point precision"),
    Key("run", "threads", int, None, "a CPU thread count >= 1, or null", lambda v: v >= 1, "",
        "CPU threads; null: all cores", nullable=True),
    Key("run", "max_lost_fraction", float, 1e-3, "a fraction from 0 to 1", _unit, "",
        "the share of the fluid that may leave the domain before the run counts as diverged"),
)


def keys(section: str, case: str | None = None) -> dict:
    """The keys of a section (for scene: those of `case`), by name."""
    return {k.name: k for k in KEYS if k.section == section and (case is None or k.cases is None
                                                                    or case in k.cases)}


def live_keys() -> dict:
    """The physics keys that are solver.Params fields."""
    return {k.name: k for k in KEYS if k.live}


def check(key: Key, v, path: str | None = None):
    """v converted to the key's type, or ConfigError naming the key, the value and what is allowed."""
    from .errors import ConfigError
    name = path or key.path
    allowed = key.allowed + (" (null for the default)" if key.nullable and "null" not in key.allowed else "")
    if v is None:
        if key.nullable:
            return None
        raise ConfigError(name, v, allowed)
    if key.kind is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(name, v, allowed)
        v = float(v)
    elif key.kind is int:
        if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
            raise ConfigError(name, v, allowed)
        v = int(v)
    elif not isinstance(v, key.kind):
        raise ConfigError(name, v, allowed)
    if key.check is not None and not key.check(v):
        raise ConfigError(name, v, allowed)
    return v
