"""Running a validation's runs and gathering their records (`sph-app validate`: app/validate.py, and the
pressure dam break's, app/validate_pressure.py): in this process or in processes of their own, and into the
output folder under its lock as they finish."""
from __future__ import annotations

import sys
import time

from . import guards
from .outdir import OutputFolder

# both dam breaks' wall gaps (app.metrics.wall_gaps) after the impact: sampled every GAP_DT of physical time, and
# time-averaged over t* = t sqrt(g/H) in GAP_WINDOW, H the column's height
GAP_DT = 0.05  # s
GAP_WINDOW = (3.0, 7.0)


def overridden(o) -> str:
    """A --set override as typed: SECTION.KEY=VALUE."""
    return o if isinstance(o, str) else f"{'.'.join(o[0])}={o[1]}"


def command(preset: str, dxs, methods, overrides, out_dir, options=()) -> str:
    """The command line that makes a validation again: the preset, its --dx, `options` (the flags a caller
    states), --methods, every --set and --out."""
    return "sph-app validate " + " ".join(
        [preset] + [f"--dx {d:g}" for d in dxs] + list(options) + [f"--methods {','.join(methods)}"]
        + [f"--set {overridden(o)}" for o in overrides] + [f"--out {out_dir}"])


def prepare(preset, methods, dxs, overrides, out_dir, outputs, config_of):
    """Every run's configuration (method, dx, config_of(preset, method, dx, overrides)), each checked and its
    resources guarded before any runs, and the output folder (OutputFolder of the file names `outputs`)."""
    cfgs = [(m, dx, config_of(preset, m, dx, overrides)) for dx in dxs for m in methods]  # all checked first
    for m, _, cfg in cfgs:
        cfg["_label"] = m
    for _, _, cfg in cfgs:
        guards.check_resources(cfg)
    return cfgs, OutputFolder(out_dir, "--out", outputs)


def collect(folder, overwrite: bool, results: dict, runs, n: int, write, line, quiet: bool, each=None) -> None:
    """The run records of `runs` ((index, record) as they finish) into results["runs"] in the order of the
    command line, under the output folder's lock (a folder holding another validation needs overwrite): the
    machine and date stamped, the folder's old outputs removed before the first is written, each(i, record)
    for its own files, write(folder.path, results) after each, and line(i, record) on stderr unless quiet
    (the validations of validate.py and validate_pressure.py)."""
    from .provenance import machine
    results["machine"], results["date"] = machine(), time.strftime("%Y-%m-%d")
    with folder.locked():
        folder.require_empty(overwrite, "--overwrite replaces a validation")
        done = {}
        for i, rec in runs:
            if not done:
                folder.remove(folder.ours())
            if each is not None:
                each(i, rec)
            done[i] = rec
            results["runs"] = [done[k] for k in sorted(done)]
            write(folder.path, results)
            if not quiet:
                extra = f"; {rec['message']}" if rec["status"] != "completed" else ""
                print(f"validate: [{i + 1}/{n}] {line(i, rec)}{extra}", file=sys.stderr, flush=True)


def runs(cfgs, t_end, sample_dt, jobs, guard, quiet, child):
    """(index, run record) of every configuration (method, dx, config), as they finish: one after the other
    here (jobs = 1), or in `jobs` processes of their own, each with CPU count / jobs threads unless the
    configuration sets run.threads. child(cfg, t_end, sample_dt, guard=None): the record of one run, a
    module-level function (it is pickled into the processes)."""
    if jobs == 1:
        for i, (m, dx, cfg) in enumerate(cfgs):
            if not quiet:
                print(f"validate: [{i + 1}/{len(cfgs)}] {m} dx = {dx:g} m ...", file=sys.stderr, flush=True)
            yield i, child(cfg, t_end, sample_dt, guard=guard)
        return
    import concurrent.futures as cf
    import multiprocessing as mp
    import os
    threads = max(1, (os.cpu_count() or 1) // jobs)
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = {}
        for i, (m, dx, cfg) in enumerate(cfgs):
            if cfg["run"]["threads"] is None:
                cfg = {**cfg, "run": {**cfg["run"], "threads": threads}}
            futures[pool.submit(child, cfg, t_end, sample_dt)] = i
        if not quiet:
            print(f"validate: {len(cfgs)} runs in {jobs} processes", file=sys.stderr, flush=True)
        pending = set(futures)
        try:
            while pending:
                finished, pending = cf.wait(pending, timeout=1.0, return_when=cf.FIRST_COMPLETED)
                for f in finished:
                    yield futures[f], f.result()
                if guard is not None:
                    guard.check()
        except BaseException:
            for f in pending:
                f.cancel()
            for p in list(getattr(pool, "_processes", {}).values()):
                p.terminate()
            raise
