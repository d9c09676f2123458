"""Resource guards: what a configuration would cost, estimated before anything is allocated.

check_config(cfg) (config.validate runs it): particles with the walls, output counts, steps of a fixed dt,
numbers the float precision holds. check_resources(cfg) (the run driver, before Taichi starts): threads and
the memory estimate against the memory available. Each refusal is a ConfigError naming the key, the value,
the estimate and the limit.
"""
from __future__ import annotations

import os

from solver.errors import ConfigError
from solver.scene import wall_layers

from . import schedule

MAX_PARTICLES = 20_000_000  # fluid and walls
MAX_STEPS = 1e9  # of a fixed time step to t_end
MEMORY_FRACTION = 0.8  # of the memory available now
# bytes per particle of a Simulation (fields, grid tables, next-step buffers) plus the scene's and a
# snapshot's numpy copies, in 2D and 3D at f32 (f64: REAL_BYTES_F64 times)
BYTES_PER_PARTICLE = {2: 600, 3: 1000}
REAL_BYTES_F64 = 1.7
BYTES_PER_BOX_POINT = 3 * 8  # the scene builder's full lattice of the tank's box, per axis (float64, 3 copies)
RUNTIME_BYTES = 400e6  # Taichi, the compiled kernels, numpy, matplotlib
# the smallest and largest magnitudes kept well clear of the float format's limits
PRECISION_RANGE = {"f32": (1e-30, 1e30), "f64": (1e-300, 1e300)}


def estimate(cfg: dict) -> dict:
    """Particles (fluid, wall), the points of the lattice the walls are cut from, and the bytes of a run."""
    s = cfg["scene"]
    dx, dim = s["dx"], s["dim"]
    nl = wall_layers(s["h_factor"] * dx, dx)
    across = s.get("width_particles", 1) if dim == 3 else 1
    if s["case"] == "open_channel":
        nx, ny = round(s["length_over_depth"] * s["depth"] / dx), round(s["depth"] / dx)
        nz = round(s["width_over_depth"] * s["depth"] / dx) if dim == 3 else 1
        fluid, wall, box = nx * ny * nz, nx * nl * nz, 0
    else:
        if s["case"] == "dambreak":
            length, height = s["tank_length"], s["tank_height"]
            fluid_cells = round(s["column_width"] / dx) * round(s["column_height"] / dx)
            periodic = s.get("across") == "periodic"
        else:
            length, height = s["tank_length"], 1.5 * s["depth"]
            fluid_cells = round(s["tank_length"] / dx) * round(s["depth"] / dx)
            periodic = False
        nx, ny = round(length / dx) + 2 * nl, round(height / dx) + nl
        nz = 1 if dim == 2 else across + (0 if periodic else 2 * nl)
        box = nx * ny * nz
        wall = box - round(length / dx) * round(height / dx) * across
        fluid = fluid_cells * across
    n = fluid + wall
    per = BYTES_PER_PARTICLE[dim] * (REAL_BYTES_F64 if cfg["run"]["precision"] == "f64" else 1.0)
    return {"n_fluid": int(fluid), "n_wall": int(wall), "n": int(n), "box_points": int(box),
            "bytes": RUNTIME_BYTES + n * per + box * dim * BYTES_PER_BOX_POINT}


def check_config(cfg: dict) -> None:
    """The guards that depend on the configuration alone."""
    s, ph, tm = cfg["scene"], cfg["physics"], cfg["time"]
    est = estimate(cfg)
    if est["n"] > MAX_PARTICLES:
        key = "scene.dx"
        if est["n_wall"] > est["n_fluid"] and s["case"] == "dambreak":
            key = "scene.tank_height" if s["tank_height"] > s["tank_length"] else "scene.tank_length"
        raise ConfigError(key, s[key.split(".")[1]], f"a scene of at most {MAX_PARTICLES / 1e6:g} million particles, "
                          f"walls included (here about {est['n']:.3g}: {est['n_fluid']:.3g} fluid, "
                          f"{est['n_wall']:.3g} wall)")
    schedule.output_times(tm["t_end"], tm["frame_interval"], "time.frame_interval", schedule.MAX_FRAMES)
    schedule.output_times(tm["t_end"], tm["snapshot_interval"], "time.snapshot_interval", schedule.MAX_SNAPSHOTS)
    if ph["dt_fixed"] is not None and tm["t_end"] / ph["dt_fixed"] > MAX_STEPS:
        raise ConfigError("physics.dt_fixed", ph["dt_fixed"], f"a time step giving at most {MAX_STEPS:.0e} steps "
                          f"to time.t_end = {tm['t_end']:g} s (at least {tm['t_end'] / MAX_STEPS:.3g} s)")
    prec = cfg["run"]["precision"]
    lo, hi = PRECISION_RANGE[prec]
    mass = ph["rho0"] * s["dx"] ** s["dim"]
    if not (lo <= ph["rho0"] <= hi and lo <= mass <= hi):
        raise ConfigError("physics.rho0", ph["rho0"], f"a density that {prec} arithmetic holds: it and the particle "
                          f"mass rho0 dx^{s['dim']} (here {mass:.3g} kg) within {lo:g} .. {hi:g}")


def memory_available() -> float | None:
    """Bytes of memory available now (Linux: MemAvailable), None where unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        import os
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_threads(key: str, n) -> None:
    """A thread count from 1 to the CPU count (None: all cores)."""
    if n is None:
        return
    top = os.cpu_count() or 1
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= top:
        raise ConfigError(key, n, f"a CPU thread count from 1 to {top} (the CPU count here), or null for all")


def check_resources(cfg: dict, copies: int = 1) -> None:
    """Threads and memory, before Taichi starts; copies: Simulations of the scene held at once."""
    check_threads("run.threads", cfg["run"]["threads"])
    est = estimate(cfg)
    need = est["bytes"] + (copies - 1) * (est["bytes"] - RUNTIME_BYTES)
    avail = memory_available()
    if avail is not None and need > MEMORY_FRACTION * avail:
        raise ConfigError("scene.dx", cfg["scene"]["dx"], f"a scene that fits in memory (estimated "
                          f"{need / 2**30:.3g} GiB for {est['n']:.3g} particles{'' if copies == 1 else f' x {copies}'}; "
                          f"{MEMORY_FRACTION * avail / 2**30:.3g} GiB may be used here)")

