"""Speed against accuracy, and stability where methods fail: `sph-app bench speed|accuracy|stability`.

    sph-app bench speed     [--quick] [--out DIR] [--methods ...] [--pressure wcsph,dfsph] [--threads N]
    sph-app bench overhead  [--quick] [--out DIR] [--threads N]
    sph-app bench accuracy  [--quick] [--out DIR] [--dx 0.0073 --dx 0.005 ...] [--pressure ...] [--t-end 0.3]
    sph-app bench stability [--quick] [--out DIR] [--dx ...] [--visc 1,3,10,30,100] [--t-end 1.0]

Every cell of a sweep is stored as DIR/cells/<name>.json when it finishes; a sweep that
is stopped and started again skips the cells it already has (--fresh recomputes). The
results are DIR/<bench>.csv and DIR/<bench>.png.

speed: particle-steps per second (fluid particles x steps / wall seconds, the first
step and its JIT compile excluded) and wall seconds per simulated second against the
fluid particle count, per method, from 800 to 161k fluid particles. 2D: the dam break
developed with sph to t = 0.4 s (past the far-wall impact) at dx = a/71 = 2.06 mm (10k
fluid particles), split 2 x 2 per level for 40k and 161k (developed-flow geometry without
simulating each size to 0.4 s). 3D: the column periodic across, 12 particles across, about
10k, 50k and 150k, from t = 0 after warm-up steps. Each cell times REPEATS runs of its
steps back to back and keeps the median and the range (this shared VM varied 1.8 x within an hour).
Beside each cell, a fixed compute-bound loop is timed before and after it (machine_probe, `probe_ms`):
the VM's speed of that minute, to read the cell's rate against.
Also the Taichi compile time cold (empty offline cache, a fresh process) and warm,
and the cost per phase (prepass, forces, update, sort, rendering) at one size.

speed and accuracy chart each pressure solver of --pressure (default both, physics.md 3.10): DFSPH's cells take a
quarter of the steps (each is several WCSPH steps' cost and covers about 16 times their simulated time), and
wall seconds per simulated second is the figure that compares the two. A DFSPH speed cell runs with the DFSPH keys
of the preset a user runs its scene with (dambreak's density error of 0.05 % in 2D, dambreak3d's 0.01 % in 3D);
its name and its row carry that tolerance.

overhead: the fixed cost of a step (kernel launches, syncs, Python), the intercept of the step time of sph
on the dam break at 50, 200 and 800 fluid particles (the default Verlet scheme), as
DIR/overhead_<T>threads.csv and .json.
"""
from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from solver.errors import ConfigError
from solver.schema import METHODS

from . import bench_plots, exits
from .argbase import Parser, add_config_options, check_positive
from .fileio import atomic_savez, atomic_write_text, write_json
from .outdir import OutputFolder, subfolder

SPEED_COLUMNS = ["dim", "method", "pressure", "integrator", "n_fluid", "n_total", "steps", "wall_s", "particle_steps_per_s",
                 "wall_s_per_sim_s", "developed", "threads", "repeats", "particle_steps_per_s_min",
                 "particle_steps_per_s_max", "probe_ms", "dfsph_density_error"]
ACCURACY_COLUMNS = ["method", "pressure", "dx", "n_fluid", "status", "t_end", "wall_s", "steps", "rms_Z", "shift_T",
                    "rms_Z_shifted", "rms_H"]
STABILITY_COLUMNS = ["method", "delta_sph", "visc_mult", "dx", "n_fluid", "status", "t_reached", "reason",
                     "max_density_error", "wall_s", "steps"]
# what a bench writes into its --out folder (app.outdir): the sweeps' tables, charts and summaries, and the
# finished cells (and the developed dam break they start from) in cells/
OUTPUTS = (r"(speed|overhead|accuracy|stability)(_[\w.]+)?\.(csv|json|png)", r"cells/[\w.+-]+\.(json|npz)")
DEV_DX, DEV_T = 0.146 / 71, 0.4  # 71 x 142 = 10,082 fluid particles
REPEATS = 3  # timed runs per speed cell (the median is reported)
DFSPH_STEP_SHARE = 4  # a DFSPH speed cell times 1/4 of a WCSPH cell's steps (about as many wall seconds)
PRESSURES = ("wcsph", "dfsph")


# ---------------------------------------------------------------- cells and files

class Cells:
    """A folder of finished sweep cells, one JSON file each (resumable sweeps)."""

    def __init__(self, out: Path, fresh: bool):
        self.dir = out / "cells"  # made with the first cell: a sweep refused before one leaves no folder
        self.fresh = fresh

    def get(self, name: str, keys=()):
        """The stored cell, or None (recompute it) where there is none, with --fresh, or where the file is not a
        cell sph-app wrote (truncated, not JSON, not a mapping, without the columns `keys`): that one is named on
        stderr."""
        p = self.dir / f"{name}.json"
        if self.fresh or not p.exists():
            return None
        return read_cell(p, keys)

    def put(self, name: str, rec: dict) -> dict:
        write_json(subfolder(self.dir) / f"{name}.json", rec, indent=1, strict=False)
        return rec


def read_cell(p: Path, keys=()):
    """A stored cell's record (a mapping with the columns `keys`); None, with a warning line naming the file, for
    one that is damaged."""
    try:
        rec = json.loads(p.read_bytes().decode("utf-8"))
    except (OSError, ValueError) as e:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        why = str(e).splitlines()[0][:80] if str(e) else type(e).__name__
        exits.say("sph-app bench", f"warning: skipped the damaged cell {p} (truncated or not JSON: {why}); it is "
                  "computed again")
        return None
    if not isinstance(rec, dict):
        exits.say("sph-app bench", f"warning: skipped the damaged cell {p} (it holds a {type(rec).__name__}, not a "
                  "cell's record); it is computed again")
        return None
    missing = [k for k in keys if k not in rec]
    if missing:
        exits.say("sph-app bench", f"warning: skipped the damaged cell {p} (it has no {missing[0]}); it is computed "
                  "again")
        return None
    return rec


def write_csv(path: Path, rows, columns) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({c: ("" if r.get(c) is None else r.get(c)) for c in columns})
    atomic_write_text(path, buf.getvalue())


def _machine(threads) -> dict:
    from .provenance import machine, versions
    return {**machine(), "threads": threads, "taichi": versions()["taichi"], "date": time.strftime("%Y-%m-%d")}


def _say(quiet, msg):
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- speed

def _developed_2d(levels, cache: Path):
    """The developed dam break at DEV_DX and its 2 x 2 splits (level k: 4^k times the particles)."""
    from solver import Params, Simulation, scene
    from solver.scene import FLUID, Scene
    f = cache / f"developed_dx{DEV_DX:.6g}_t{DEV_T}.npz"
    if f.exists():
        z = np.load(f)
        x, v, rho = z["x"], z["v"], z["rho"]
    else:
        sim = Simulation(scene.dam_break(DEV_DX), Params(method="sph"))
        sim.advance_to(DEV_T)
        s = sim.snapshot()
        fl = s.kind == FLUID
        x, v, rho = s.x[fl], s.v[fl], s.rho[fl]
        atomic_savez(subfolder(cache) / f.name, x=x, v=v, rho=rho)
    out = []
    for lev in levels:
        k = 2**lev
        dx = DEV_DX / k
        offs = ((np.arange(k) + 0.5) / k - 0.5) * DEV_DX
        o = np.stack(np.meshgrid(offs, offs, indexing="ij"), -1).reshape(-1, 2)
        xf = (x[:, None, :] + o[None]).reshape(-1, 2)
        walls = scene.dam_break(dx)
        wk = walls.kind != FLUID
        out.append(Scene(name=f"dambreak2d_developed_x{k * k}", dim=2, dx=dx, h=1.3 * dx,
                         x=np.concatenate([xf, walls.x[wk]]),
                         v=np.concatenate([np.repeat(v, k * k, 0), walls.v[wk]]),
                         rho=np.concatenate([np.repeat(rho, k * k), walls.rho[wk]]),
                         kind=np.concatenate([np.zeros(len(xf), np.int8), walls.kind[wk]]),
                         box_lo=walls.box_lo, box_hi=walls.box_hi, periodic=walls.periodic,
                         body_force=walls.body_force, c0=walls.c0, info=walls.info))
    return out


def _scene_3d(n_target: int):
    from solver import scene
    across = 12
    dx = 0.146 / np.sqrt(n_target / (2 * across))
    return scene.dam_break(float(dx), dim=3, width_particles=across, across="periodic")


# the DFSPH solves' keys that a speed cell takes from the dam-break preset of its dimension (physics.md 3.10)
DFSPH_KEYS = ("dfsph_density_error", "dfsph_divergence_error", "dfsph_max_iterations", "dfsph_cfl")


def _dfsph_keys(dim: int) -> dict:
    """The DFSPH keys of the preset a user runs the scene with: dambreak's in 2D (a density error of 0.05 %,
    SPlisHSPlasH's dam-break scene), dambreak3d's in 3D (0.01 %), not the schema's defaults."""
    from . import config
    phys = config.resolve("dambreak" if dim == 2 else "dambreak3d")["physics"]
    return {k: phys[k] for k in DFSPH_KEYS}


def _with_tolerance(rec: dict) -> dict:
    """A stored speed cell with its DFSPH density tolerance: a DFSPH cell from before the cells recorded it (named
    `..._dfsph`) ran with the schema's default."""
    if rec.get("pressure") == "dfsph" and rec.get("dfsph_density_error") is None:
        from solver import Params
        rec["dfsph_density_error"] = Params().dfsph_density_error
    return rec


def _pressure_tag(pressure: str, dim: int = 2) -> str:
    """A cell name's suffix: WCSPH's cells keep the names they had before the pressure solver was a choice;
    DFSPH's carry the density error they ran with (cells at another tolerance are not reused)."""
    if pressure == "wcsph":
        return ""
    return f"_{pressure}{_dfsph_keys(dim)['dfsph_density_error']:g}"


def _measure(sc, method, steps, warmup, developed, threads, profile=False, integrator="symplectic",
             repeats: int = 1, pressure: str = "wcsph") -> dict:
    from solver import Params, Simulation
    solver_keys = _dfsph_keys(sc.dim) if pressure == "dfsph" else {}
    sim = Simulation(sc, Params(method=method, integrator=integrator, pressure=pressure, **solver_keys))
    if pressure == "dfsph":
        steps = max(5, steps // DFSPH_STEP_SHARE)
    sim.profile = profile
    from .probe import machine_probe
    probe_before = machine_probe()
    t0 = time.perf_counter()
    sim.step()
    first = time.perf_counter() - t0
    for _ in range(warmup):
        sim.step()
    for k in sim.phase_time:
        sim.phase_time[k] = 0.0
    walls, spans = [], []
    for _ in range(repeats):
        ts = sim.t
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        walls.append(time.perf_counter() - t0)
        spans.append(sim.t - ts)
    probe_after = machine_probe()
    k = int(np.argsort(walls)[len(walls) // 2])  # the median run
    wall = walls[k]
    return {"dim": sc.dim, "method": method, "pressure": pressure, "integrator": integrator, "n_fluid": sc.n_fluid, "n_total": sc.n, "steps": steps,
            "wall_s": wall, "particle_steps_per_s": sc.n_fluid * steps / wall,
            "wall_s_per_sim_s": wall / spans[k], "first_step_s": first, "developed": developed,
            "threads": threads, "repeats": repeats,
            "dfsph_density_error": sim.params.dfsph_density_error if pressure == "dfsph" else None,
            "particle_steps_per_s_runs": [sc.n_fluid * steps / w for w in walls],
            "particle_steps_per_s_min": sc.n_fluid * steps / max(walls),
            "particle_steps_per_s_max": sc.n_fluid * steps / min(walls),
            "probe_ms": 0.5 * (probe_before + probe_after), "probe_ms_before_after": [probe_before, probe_after],
            "phase_ms": {k: 1e3 * v / (steps * repeats) for k, v in sim.phase_time.items()},
            "pair_passes": sim.pair_passes}


COMPILE_SNIPPET = """
import time, sys
sys.path.insert(0, {root!r})
t0 = time.perf_counter()
from solver import backend, scene, Simulation, Params
backend.init('cpu')
t1 = time.perf_counter()
sc = scene.dam_break(0.0073)
t2 = time.perf_counter()
sim = Simulation(sc, Params(method='present'))  # the constructor runs (and compiles) the sort and update kernels
sim.step()
t3 = time.perf_counter()
sim.step()
t4 = time.perf_counter()
print(t1 - t0, t3 - t2 - 2 * (t4 - t3), t4 - t3)
"""


def compile_times() -> dict:
    """First step minus a second step, in a fresh process: with an empty offline cache and with it warm."""
    root = str(Path(__file__).resolve().parents[1])
    res = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=cache)
        for label in ("cold", "warm"):
            out = subprocess.run([sys.executable, "-c", COMPILE_SNIPPET.format(root=root)], env=env,
                                 capture_output=True, text=True, timeout=600)
            nums = [float(v) for v in out.stdout.split()[-3:]]
            res[label] = {"import_and_init_s": nums[0], "compile_s": nums[1]}
    return res


def bench_speed(out: Path, quick: bool, methods, threads, fresh: bool, quiet: bool, integrator="symplectic",
                dims=(2, 3), pressures=("wcsph",)) -> dict:
    from solver import backend
    backend.use("cpu", "f32", threads)
    cells = Cells(out, fresh)
    cache = out / "cells"
    rows = []
    levels = [] if 2 not in dims else [0] if quick else [0, 1, 2]
    tag = "" if integrator == "symplectic" else f"_{integrator}"  # symplectic cells keep their old names
    steps2d = {0: 150, 1: 50, 2: 15}  # x REPEATS: about 1 s a run on 2 threads
    if quick:  # the column at rest at the paper's dx: no 0.4 s development
        from solver import scene
        scenes2d = [scene.dam_break(0.0073)]
    else:
        scenes2d = _developed_2d(levels, cache)
    sizes3d = [] if quick or 3 not in dims else [10_000, 50_000, 150_000]
    for sc, lev in zip(scenes2d, levels):
        for m in methods:
            for pr in pressures:
                name = f"speed_2d_{sc.n_fluid}_{m}_t{threads}{tag}{_pressure_tag(pr)}"
                rec = cells.get(name) or cells.put(name, _measure(sc, m, 20 if quick else steps2d[lev], 0,
                                                                   not quick, threads, integrator=integrator,
                                                                   repeats=1 if quick else REPEATS, pressure=pr))
                rows.append(rec)
                _say(quiet, f"speed 2D {m:8s} {pr} {integrator} N = {rec['n_fluid']:7d}: "
                     f"{rec['particle_steps_per_s'] / 1e6:.2f} M/s, {rec['wall_s_per_sim_s']:.3g} s per simulated s")
    for n3 in sizes3d:
        sc = _scene_3d(n3)
        for m in methods:
            for pr in pressures:
                name = f"speed_3d_{sc.n_fluid}_{m}_t{threads}{tag}{_pressure_tag(pr, 3)}"
                steps = max(5, int(1.5e6 / sc.n_fluid))
                rec = cells.get(name) or cells.put(name, _measure(sc, m, steps, 20, False, threads,
                                                                   integrator=integrator, repeats=REPEATS,
                                                                   pressure=pr))
                rows.append(rec)
                _say(quiet, f"speed 3D {m:8s} {pr} {integrator} N = {rec['n_fluid']:7d}: "
                     f"{rec['particle_steps_per_s'] / 1e6:.2f} M/s, {rec['wall_s_per_sim_s']:.3g} s per simulated s")
    # cost per phase at one size, rendering included: present's (the quick sweep: of the first method asked for)
    sc = scenes2d[min(1, len(scenes2d) - 1)] if scenes2d else _developed_2d([1], cache)[0]
    phased = methods[0] if quick else "present"
    name = f"phases_2d_{sc.n_fluid}_t{threads}{tag}" + (f"_{phased}" if phased != "present" else "")
    phases = cells.get(name)
    if phases is None:
        rec = _measure(sc, phased, 10 if quick else 60, 0, True, threads, profile=True, integrator=integrator)
        phases = dict(rec["phase_ms"])
        phases["render"] = 1e3 * _render_time(sc)
        phases["n_fluid"], phases["method"] = sc.n_fluid, phased
        cells.put(name, phases)
    comp = cells.get("compile") if not quick else None
    if comp is None and not quick:
        comp = cells.put("compile", compile_times())
    # the CSV holds every stored speed cell of the folder (all thread counts); the chart this run's
    all_rows = [_with_tolerance({"integrator": "symplectic", "pressure": "wcsph", **rec})
                for p in sorted(cache.glob("speed_*.json")) if (rec := read_cell(p)) is not None]
    write_csv(out / "speed.csv", sorted(all_rows, key=lambda r: (r["threads"] or 0, r["integrator"], r["pressure"],
                                                                 r["dim"], r["method"], r["n_fluid"])),
              SPEED_COLUMNS)
    if not quick:  # the chart and summary: every stored cell of this thread count and integrator, both dims, DFSPH's
        # at the tolerance the sweep runs (a folder may hold cells of an older one)
        rows = [r for r in all_rows if r["threads"] == threads and r["integrator"] == integrator and (
            r["pressure"] != "dfsph" or r["dfsph_density_error"] == _dfsph_keys(r["dim"])["dfsph_density_error"])]
    summary = {"machine": _machine(threads), "rows": rows, "phases_ms_per_step": phases, "compile": comp}
    stem = f"speed_{threads or 'all'}threads{tag}" if not quick else f"speed{tag}"
    write_json(out / f"{stem}.json", summary, strict=False)
    bench_plots.speed(out / f"{stem}.png", rows, phases)
    return summary


OVERHEAD_DXS = (0.0292, 0.0146, 0.0073)  # the dam break at a / 5, a / 10, a / 20: 50, 200, 800 fluid particles
OVERHEAD_STEPS = 400


def bench_overhead(out: Path, quick: bool, threads, fresh: bool, quiet: bool, integrator="verlet") -> dict:
    """The per-step cost that does not grow with the particles (kernel launches, syncs, Python): the step time of
    sph on the dam break at 50, 200 and 800 fluid particles, fitted as t = t_fixed + N t_particle (least
    squares); t_fixed is the intercept and its share of the 800-particle step is reported beside it."""
    from solver import scene
    cells = Cells(out, fresh)
    rows = []
    for dx in OVERHEAD_DXS[1:] if quick else OVERHEAD_DXS:
        sc = scene.dam_break(dx)
        name = f"overhead_{sc.n_fluid}_t{threads}_{integrator}"
        rec = cells.get(name) or cells.put(name, _measure(sc, "sph", 40 if quick else OVERHEAD_STEPS, 20, False,
                                                           threads, integrator=integrator,
                                                           repeats=1 if quick else REPEATS))
        rec = {**rec, "ms_per_step": 1e3 * rec["wall_s"] / rec["steps"]}
        rows.append(rec)
        _say(quiet, f"overhead N = {rec['n_fluid']:4d}: {rec['ms_per_step']:.3f} ms a step")
    n = np.array([r["n_fluid"] for r in rows], float)
    t = np.array([r["ms_per_step"] for r in rows])
    slope, fixed = np.polyfit(n, t, 1)
    at_800 = float(t[np.argmax(n)])
    summary = {"machine": _machine(threads), "integrator": integrator, "method": "sph", "rows": rows,
               "fixed_ms_per_step": float(fixed), "us_per_particle_step": 1e3 * float(slope),
               "largest_n_fluid": int(n.max()), "ms_per_step_at_largest": at_800,
               "fixed_share_at_largest": float(fixed) / at_800}
    write_csv(out / f"overhead_{threads or 'all'}threads.csv", rows,
              ["n_fluid", "n_total", "steps", "ms_per_step", "wall_s", "threads", "integrator", "repeats", "probe_ms"])
    write_json(out / f"overhead_{threads or 'all'}threads.json", summary, strict=False)
    _say(quiet, f"overhead: {fixed:.3f} ms a step fixed, {1e3 * slope:.3f} us a particle-step "
                f"({100 * fixed / at_800:.0f} % of the {int(n.max())}-particle step)")
    return summary


def _render_time(sc, reps: int = 5) -> float:
    from .driver import frame_renderer
    r = frame_renderer(sc, {"width": 1280, "height": 720, "radius_factor": 0.7, "vmax": 3.0})
    speed = np.linalg.norm(sc.v, axis=1)
    r.render(sc.x, speed, sc.kind, "warm-up")
    t0 = time.perf_counter()
    for _ in range(reps):
        r.render(sc.x, speed, sc.kind, "t")
    return (time.perf_counter() - t0) / reps


# ---------------------------------------------------------------- accuracy

def bench_accuracy(out: Path, quick: bool, methods, dxs, t_end, fresh: bool, quiet: bool, threads=None,
                   pressures=("wcsph",)) -> list:
    from . import validate
    cells = Cells(out, fresh)
    rows = []
    for dx in dxs:
        for m in methods:
            for pr in pressures:
                name = f"accuracy_{m}_dx{dx:g}_t{t_end:g}{_pressure_tag(pr)}"
                rec = cells.get(name, [c for c in ACCURACY_COLUMNS if c != "pressure"])
                if rec is None:
                    cfg = validate._run_config("dambreak", m, dx, [(["run", "threads"], threads),
                                                                   (["physics", "pressure"], pr)])
                    r = validate.run_one(cfg, t_end, 0.005)
                    rec = cells.put(name, {k: r[k] for k in ("method", "dx", "n_fluid", "status", "wall_s", "steps",
                                                            "rms_Z", "shift_T", "rms_Z_shifted", "rms_H")}
                                    | {"t_end": t_end, "pressure": pr})
                rec = {"pressure": "wcsph", **rec}
                rows.append(rec)
                _say(quiet, f"accuracy {m:8s} {pr} dx = {dx:g}: rms_Z {rec['rms_Z']:.3f} in {rec['wall_s']:.1f} s")
    write_csv(out / "accuracy.csv", rows, ACCURACY_COLUMNS)
    bench_plots.accuracy(out / "accuracy.png", rows, t_end)
    return rows


# ---------------------------------------------------------------- stability

def _stability_cell(method, visc, dx, t_end, extra=(), threads=None, delta=None) -> dict:
    from solver import DivergenceError

    from . import config, driver
    from .metrics import max_density_error
    cfg = config.resolve("dambreak", overrides=[(["physics", "method"], method), (["physics", "visc_mult"], visc),
                                                (["physics", "delta_sph"], delta), (["scene", "dx"], dx),
                                                (["run", "threads"], threads), *extra])
    setup = driver.start(cfg, renderer=False)
    sc, sim = setup.scene, setup.sim
    t0 = time.perf_counter()
    status, reason = "survived", ""
    try:
        driver.advance(sim, t_end)
    except DivergenceError as e:
        status, reason = "diverged", f"{e.quantity}: {e.value}"
    snap = sim.snapshot()
    return {"method": method, "visc_mult": visc, "delta_sph": sim.params.effective_delta_sph, "dx": dx,
            "n_fluid": sc.n_fluid, "status": status,
            "t_reached": sim.t, "reason": reason, "max_density_error": max_density_error(snap, sc.rho0),
            "wall_s": time.perf_counter() - t0, "steps": sim.step_count}


def bench_stability(out: Path, quick: bool, methods, viscs, dxs, t_end, fresh: bool, quiet: bool,
                    threads=None, deltas=(0.0, 0.1)) -> list:
    """Every method x delta-SPH coefficient x viscosity multiplier x dx: where each survives to t_end."""
    cells = Cells(out, fresh)
    rows = []
    grid = [(m, d, v, dx, ()) for dx in dxs for m in methods for d in deltas for v in viscs]
    if quick:  # a control cell that must diverge: a fixed step far above the acoustic limit
        grid.append(("sph", 0.0, 100.0, dxs[0], ((["physics", "dt_fixed"], 4e-3),)))  # about 20 x the CFL step
    for m, d, v, dx, extra in grid:
        name = f"stability_{m}_d{d:g}_v{v:g}_dx{dx:g}_t{t_end:g}" + ("_dtfixed4ms" if extra else "")
        rec = cells.get(name, STABILITY_COLUMNS) or cells.put(name, _stability_cell(m, v, dx, t_end, extra, threads, d)
                                           | {"control": bool(extra)})
        rows.append(rec)
        _say(quiet, f"stability {m:8s} delta-SPH {d:<4g} visc x{v:<5g} dx = {dx:g}: {rec['status']} at t = "
                    f"{rec['t_reached']:.3f} s" + (f" ({rec['reason']})" if rec["reason"] else ""))
    write_csv(out / "stability.csv", rows, STABILITY_COLUMNS + ["control"])
    bench_plots.stability(out / "stability.png", [r for r in rows if not r.get("control")], methods, deltas, viscs, dxs,
                    t_end)
    return rows


# ---------------------------------------------------------------- command line

def _csv_list(key, text, cast, allowed):
    try:
        vals = [cast(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(key, text, allowed) from None
    if not vals:
        raise ConfigError(key, text, allowed)
    return vals


def main_bench(argv=None) -> int:
    """`sph-app bench ...`; returns the exit status (`sph-app bench gui ...`: app.gui_bench)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["gui"]:
        from .gui_bench import main
        return main(argv[1:])
    return exits.run_main("sph-app bench", _main, argv)


def _main(argv) -> int:
    p = Parser(prog="sph-app bench", description=__doc__.split("\n\n")[0])
    p.add_argument("which", choices=("speed", "overhead", "accuracy", "stability", "gui"),
                   help="the sweep; overhead: the fixed cost of a step at 50 - 800 fluid particles; gui: the window "
                        "against the headless run (sph-app bench gui --help)")
    p.add_argument("--out", default=None, help="output folder (default docs/results/bench, quick: bench_quick)")
    p.add_argument("--quick", action="store_true", help="a tiny version of the sweep (under a minute)")
    p.add_argument("--fresh", action="store_true", help="recompute cells already stored in OUT/cells")
    p.add_argument("--overwrite", action="store_true", help="replace a bench's files in a folder that holds others "
                   "too (only the files a bench writes; an earlier bench's folder alone is continued without it)")
    p.add_argument("--methods", default="sph,xsph,present")
    p.add_argument("--pressure", default="wcsph,dfsph", help="speed, accuracy: the pressure solvers to chart, "
                   "wcsph, dfsph or both (physics.md 3.10)")
    p.add_argument("--dx", action="append", type=float, help="particle spacing in m (repeatable)")
    p.add_argument("--visc", default="1,3,10,30,100", help="viscosity multipliers (stability)")
    p.add_argument("--delta", default="0,0.1", help="delta-SPH coefficients (stability; 0: none)")
    p.add_argument("--t-end", type=float, default=None, help="simulated time in s")
    add_config_options(p, "--threads")
    p.add_argument("--integrator", default=None, choices=("symplectic", "verlet"),
                   help="speed, overhead: the time integration of physics.md 3.7 (default: symplectic for speed, "
                        "the product's default verlet for overhead)")
    p.add_argument("--dims", default="2,3", help="speed: the dimensions to sweep, 2, 3 or 2,3")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    methods = _csv_list("--methods", a.methods, str, "a comma-separated list of sph, xsph, present")
    if any(m not in METHODS for m in methods):
        raise ConfigError("--methods", a.methods, "a comma-separated list of sph, xsph, present")
    pressures = _csv_list("--pressure", a.pressure, str, "a comma-separated list of wcsph, dfsph")
    if any(pr not in PRESSURES for pr in pressures):
        raise ConfigError("--pressure", a.pressure, "a comma-separated list of wcsph, dfsph")
    a.pressures = tuple(pressures)
    viscs = _csv_list("--visc", a.visc, float, "comma-separated multipliers > 0, e.g. 1,3,10,30,100")
    for v in viscs:
        check_positive("--visc", v, "comma-separated multipliers > 0, e.g. 1,3,10,30,100")
    for d in a.dx or []:
        check_positive("--dx", d, "a particle spacing > 0 in metres")
    if a.t_end is not None:
        check_positive("--t-end", a.t_end, "a simulated time > 0 in s")
    dims = _csv_list("--dims", a.dims, int, "2, 3 or 2,3")
    if any(d not in (2, 3) for d in dims):
        raise ConfigError("--dims", a.dims, "2, 3 or 2,3")
    deltas = None
    if a.which == "stability":
        delta = a.delta if not a.quick or a.delta != "0,0.1" else "0.1"
        deltas = _csv_list("--delta", delta, float, "comma-separated coefficients from 0 to 1, e.g. 0,0.1")
        for d in deltas:
            if not 0 <= d <= 1:
                raise ConfigError("--delta", a.delta, "comma-separated coefficients from 0 to 1, e.g. 0,0.1")
    dxs = a.dx or ([0.0146] if a.quick else [0.0073, 0.005, 0.00365, 0.0025] if a.which == "accuracy"
                   else [0.0073, 0.005])
    if a.which in ("accuracy", "stability"):
        _check_cells(methods, dxs, a.threads)
    folder = OutputFolder(a.out or ("bench_quick" if a.quick else "docs/results/bench"), "--out", OUTPUTS)
    with folder.locked():
        folder.require_empty(a.overwrite, "--overwrite replaces an earlier bench's files; the folder of an earlier "
                             "bench continues its sweep", continues="cells")
        if a.overwrite:
            folder.remove(folder.ours())
        return _sweep(a, folder.path, methods, viscs, dims, dxs, deltas)


def _check_cells(methods, dxs, threads) -> None:
    """Every cell's configuration of an accuracy or stability sweep, checked before the folder is touched (a dx the
    dam break does not take is refused up front, not after the cells before it)."""
    from . import config, guards
    for dx in dxs:
        for m in methods:
            cfg = config.resolve("dambreak", overrides=[(["physics", "method"], m), (["scene", "dx"], dx),
                                                        (["run", "threads"], threads)])
            guards.check_resources(cfg)


def _sweep(a, out: Path, methods, viscs, dims, dxs, deltas) -> int:
    from solver import backend
    backend.use("cpu", "f32", a.threads)
    try:
        if a.which == "speed":
            bench_speed(out, a.quick, methods, a.threads, a.fresh, a.quiet, a.integrator or "symplectic",
                        tuple(dims), a.pressures)
        elif a.which == "overhead":
            bench_overhead(out, a.quick, a.threads, a.fresh, a.quiet, a.integrator or "verlet")
        elif a.which == "accuracy":
            bench_accuracy(out, a.quick, methods, dxs, a.t_end or (0.1 if a.quick else 0.3), a.fresh, a.quiet,
                           a.threads, a.pressures)
        else:
            viscs = viscs if not a.quick or a.visc != "1,3,10,30,100" else [1.0, 100.0]
            bench_stability(out, a.quick, methods, viscs, dxs, a.t_end or (0.1 if a.quick else 1.0), a.fresh,
                            a.quiet, a.threads, tuple(deltas))
    except (KeyboardInterrupt, exits.Interrupted) as e:
        name = e.name if isinstance(e, exits.Interrupted) else "Ctrl-C"
        exits.say("sph-app bench", f"interrupted ({name}); the cells finished so far are in {out / 'cells'} (the "
                  "same command continues the sweep)")
        return e.code if isinstance(e, exits.Interrupted) else exits.INTERRUPTED
    return exits.OK
