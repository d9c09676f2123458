"""Solver speed on the dam break in developed flow: particle-steps per second and wall s per simulated s.

    python benchmarks/bench_speed.py --threads 2 --out benchmarks/results/speed_2threads.json

2D: the column (dx = 2.05 mm, 10k fluid particles) is run with `present` to t = 0.4 s, past the
impact on the far wall. That developed state is also split 4 ways (each particle into 2 x 2 children
at +-dx/4 with its velocity and density, walls rebuilt at dx/2) for 40k and 16 ways for 160k fluid
particles: developed-flow geometry at every size without simulating each to 0.4 s.
3D: the quasi-2D column at dx = 2.92 mm, 10 particles across (50k fluid), from t = 0 after 200 warm-up
steps (not developed: noted in the results).
Compile time (first step, offline cache as found) is reported apart and excluded from the rates.
"""
import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver import Params, Simulation, backend, scene  # noqa: E402
from solver.scene import FLUID, Scene  # noqa: E402

CACHE = Path(__file__).resolve().parent / "cache"
DX_BASE = 0.00205
T_DEV = 0.4


def developed_base():
    CACHE.mkdir(exist_ok=True)
    f = CACHE / f"dambreak_dx{DX_BASE}_t{T_DEV}.npz"
    sc = scene.dam_break(DX_BASE)
    if f.exists():
        z = np.load(f)
        return sc, z["x"], z["v"], z["rho"]
    sim = Simulation(sc, Params(method="sph"))  # present diverged at t = 0.385 s at this dx (see README)
    t0 = time.perf_counter()
    sim.advance_to(T_DEV)
    s = sim.snapshot()
    print(f"developed the base state to t = {T_DEV} s in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    fl = s.kind == FLUID
    np.savez(f, x=s.x[fl], v=s.v[fl], rho=s.rho[fl])
    return sc, s.x[fl], s.v[fl], s.rho[fl]


def refined(level: int) -> Scene:
    """The developed state with every fluid particle split into (2^level)^2 children."""
    base, x, v, rho = developed_base()
    k = 2**level
    dx = DX_BASE / k
    offs = (np.arange(k) + 0.5) / k - 0.5
    o = np.stack(np.meshgrid(offs, offs, indexing="ij"), -1).reshape(-1, 2) * DX_BASE
    xf = (x[:, None, :] + o[None, :, :]).reshape(-1, 2)
    vf = np.repeat(v, k * k, axis=0)
    rf = np.repeat(rho, k * k)
    walls = scene.dam_break(dx)
    wk = walls.kind != FLUID
    return Scene(name=f"dambreak_developed_x{k * k}", dim=2, dx=dx, h=1.3 * dx,
                 x=np.concatenate([xf, walls.x[wk]]), v=np.concatenate([vf, walls.v[wk]]),
                 rho=np.concatenate([rf, walls.rho[wk]]), kind=np.concatenate([np.zeros(len(xf), np.int8),
                                                                              walls.kind[wk]]),
                 box_lo=walls.box_lo, box_hi=walls.box_hi, periodic=walls.periodic, body_force=walls.body_force,
                 c0=walls.c0, info=walls.info)


def measure(sc: Scene, method: str, steps: int, warmup: int = 0) -> dict:
    sim = Simulation(sc, Params(method=method))
    t0 = time.perf_counter()
    sim.step()
    compile_s = time.perf_counter() - t0
    for _ in range(warmup):
        sim.step()
    for k in sim.phase_time:
        sim.phase_time[k] = 0.0
    t_sim0 = sim.t
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    wall = time.perf_counter() - t0
    return {"scene": sc.name, "dim": sc.dim, "method": method, "n_fluid": sc.n_fluid, "n_total": sc.n,
            "steps": steps, "wall_s": wall, "particle_steps_per_s": sc.n_fluid * steps / wall,
            "wall_s_per_sim_s": wall / (sim.t - t_sim0), "mean_dt_s": (sim.t - t_sim0) / steps,
            "first_step_s": compile_s, "phase_ms_per_step": {k: 1e3 * v / steps for k, v in sim.phase_time.items()}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--sizes", default="10k,40k,160k,3d50k")
    ap.add_argument("--methods", default="sph,xsph,present")
    a = ap.parse_args()
    backend.init("cpu", "f32", threads=a.threads)
    import taichi as ti
    cases = {"10k": (lambda: refined(0), 300, 0), "40k": (lambda: refined(1), 150, 0),
             "160k": (lambda: refined(2), 60, 0),
             "3d50k": (lambda: scene.dam_break(0.00292, dim=3, width_particles=10), 60, 100)}
    results = []
    for size in a.sizes.split(","):
        build, steps, warm = cases[size]
        sc = build()
        for m in a.methods.split(","):
            r = measure(sc, m, steps, warm)
            r["developed"] = size != "3d50k"
            results.append(r)
            print(f"{size:6s} {m:8s} N_fluid = {r['n_fluid']:7d}  {r['particle_steps_per_s'] / 1e6:6.2f} M "
                  f"particle-steps/s  {r['wall_s_per_sim_s']:8.1f} wall s / sim s  first step "
                  f"{r['first_step_s']:.2f} s", file=sys.stderr, flush=True)
    out = {"machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "cpu_count": os.cpu_count()},
           "threads": a.threads, "taichi": ".".join(map(str, ti.__version__)), "precision": "f32", "arch": "cpu",
           "date": time.strftime("%Y-%m-%d %H:%M"), "results": results}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
