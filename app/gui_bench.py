"""The interactive window's measured rates, against the headless run of the same preset.

    python -m app.gui_bench --out docs/results/gui.json [--preset dambreak] [--threads 1 2] [--seconds 20]
                            [--set physics.pressure=dfsph ...]

For each thread count, back to back: the window (sph-app --preset P, under xvfb-run where there is no
display, or --gui-offscreen with --offscreen) runs for --seconds wall seconds with automatic steps per
frame and writes its read-outs (--gui-log); then the headless run of the same preset to the simulated time
the window reached (sph-app --headless). The window's rates are taken over its status records after
--warmup seconds (kernel compilation excluded); the headless rates over its stepping time less the first
step's compilation. Writes one JSON file: per thread count the window's steps/s, simulated s per wall s,
fps, stepping share, step and drawing time per frame (and the drawing's parts), the headless rates, and the
window's share of them; with the particle count, CPU model and versions. --set KEY.SUB=VALUE applies to both
runs (e.g. physics.pressure=dfsph: the incompressible solver).

A benchmark: the figures depend on the machine and its load, and nothing here asserts them.
"""
from __future__ import annotations

import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

XVFB_SCREEN = "-screen 0 1920x1080x24"


def _cli(args: list, cwd: Path, wrap: list | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    root = Path(__file__).resolve().parents[1]
    path = os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "PYTHONPATH": path}
    cmd = [*(wrap or []), sys.executable, "-m", "app.cli", *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def _median(rows: list, key: str):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def window_rates(records: list, warmup: float) -> dict:
    """The window's rates from its --gui-log records: status records while running, after `warmup` s."""
    start = next((r for r in records if r["event"] == "start"), {})
    st = [r for r in records if r["event"] == "status" and r["state"] == "running" and r["wall"] >= warmup]
    if len(st) < 2:
        raise RuntimeError(f"the window logged {len(st)} running status records after {warmup} s: too short a run")
    a, b = st[0], st[-1]
    span = b["wall"] - a["wall"]
    out = {"n_particles": start.get("n"), "n_fluid": start.get("n_fluid"), "window_s": span,
           "t_from": a["t"], "t_to": b["t"], "steps": b["step"] - a["step"],
           "steps_per_s": (b["step"] - a["step"]) / span, "sim_s_per_wall_s": (b["t"] - a["t"]) / span}
    for r in st:  # the share the frame's parts imply (the log's step_share measures it over 1 s)
        if r.get("step_time") and r.get("draw_time") is not None:
            steps = r["step_time"] * r["steps_per_frame"]
            r["step_share_of_frame"] = steps / (steps + r["draw_time"])
    for key in ("fps", "step_share", "step_share_of_frame", "steps_per_frame", "step_time", "draw_time",
                "view_time", "panel_time", "show_time"):
        out[f"median_{key}"] = _median(st, key)
    if out["median_step_time"] is not None and out["median_steps_per_frame"] is not None:
        out["median_steps_time_per_frame"] = out["median_step_time"] * out["median_steps_per_frame"]
    quit_ = next((r for r in records if r["event"] == "quit"), None)
    if quit_ is not None:
        out["frames"], out["mean_fps_whole_run"] = quit_["frames"], quit_["mean_fps"]
    return out


def _set_args(sets) -> list:
    return [a for s in sets for a in ("--set", s)]


def run_window(preset: str, threads: int, seconds: float, warmup: float, work: Path, mode: str,
               sets=()) -> dict:
    log, script = work / "gui.jsonl", work / "gui_script.txt"
    script.write_text(f"{seconds:g}s quit\n")
    args = ["--preset", preset, "--threads", str(threads), "--gui-log", str(log), "--gui-script", str(script),
            "--gui-out", str(work), *_set_args(sets)]
    wrap = None
    if mode == "offscreen":
        args.append("--gui-offscreen")
    elif mode == "xvfb":
        wrap = ["xvfb-run", "-a", "-s", XVFB_SCREEN]
    r = _cli(args, cwd=work, wrap=wrap, timeout=seconds + 300)
    if r.returncode != 0:
        raise RuntimeError(f"the window exited {r.returncode}: {r.stderr.strip()[-2000:]}")
    records = [json.loads(ln) for ln in log.read_text().splitlines() if ln.strip()]
    return window_rates(records, warmup)


def run_headless(preset: str, threads: int, t_end: float, work: Path, sets=()) -> dict:
    out = work / "headless"
    r = _cli(["--preset", preset, "--threads", str(threads), "--headless", "--frames", str(out), "--t-end",
              f"{t_end:g}", "--quiet", "--overwrite", *_set_args(sets)], cwd=work)
    if r.returncode != 0:
        raise RuntimeError(f"the headless run exited {r.returncode}: {r.stderr.strip()[-2000:]}")
    d = json.loads((out / "run.json").read_text())
    stepping = d["step_time_s"] - d["compile_time_s"]  # the first step's wall time is mostly compilation
    return {"t_end": d["t"], "steps": d["steps"], "n_particles": d["n_particles"], "n_fluid": d["n_fluid"],
            "wall_time_s": d["wall_time_s"], "compile_time_s": d["compile_time_s"], "step_time_s": d["step_time_s"],
            "render_time_s": d["render_time_s"],
            "steps_per_s": (d["steps"] - 1) / stepping, "sim_s_per_wall_s": d["t"] / stepping,
            "run_json_wall_s_per_sim_s": d["wall_s_per_sim_s"],
            "wall_s_per_sim_s_less_compile": (d["wall_time_s"] - d["compile_time_s"]) / d["t"]}


def display_mode(offscreen: bool) -> str:
    if offscreen:
        return "offscreen"
    if os.environ.get("DISPLAY"):
        return "display"
    if shutil.which("xvfb-run"):
        return "xvfb"
    raise RuntimeError("no display and no xvfb-run: install xvfb, or measure offscreen with --offscreen")


def bench(preset: str, threads: list, seconds: float, warmup: float, offscreen: bool = False,
          headless: bool = True, sets=()) -> dict:
    from .provenance import commit, cpu_model, versions
    mode = display_mode(offscreen)
    runs = []
    for n in threads:
        with tempfile.TemporaryDirectory(prefix="sph_gui_bench_") as tmp:
            work = Path(tmp)
            row = {"threads": n, "window": run_window(preset, n, seconds, warmup, work, mode, sets=sets)}
            if headless:
                t_end = math.ceil(row["window"]["t_to"] * 100) / 100  # the same stretch of the flow
                h = row["headless"] = run_headless(preset, n, max(t_end, 0.01), work, sets=sets)
                w = row["window"]
                row["window_over_headless"] = {"sim_s_per_wall_s": w["sim_s_per_wall_s"] / h["sim_s_per_wall_s"],
                                               "steps_per_s": w["steps_per_s"] / h["steps_per_s"]}
        runs.append(row)
    return {"benchmark": "gui", "preset": preset, "set": list(sets), "display": mode,
            "lavapipe_threads": os.environ.get("LP_NUM_THREADS", "1 where <= 4 cores (app/gui.py)"),
            "cpu_model": cpu_model(), "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "commit": commit(), "seconds": seconds, "warmup_s": warmup, "versions": versions(),
            "command": "python -m app.gui_bench " + " ".join(sys.argv[1:]), "runs": runs}


def main(argv=None) -> int:
    """`sph-app bench gui ...` (or python -m app.gui_bench); returns the exit status."""
    from . import exits
    return exits.run_main("sph-app bench gui", _main, argv)


def _main(argv) -> int:
    from .argbase import Parser
    from .fileio import json_text, atomic_write_text
    p = Parser(prog="sph-app bench gui", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="the JSON file to write")
    p.add_argument("--preset", default="dambreak")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="CPU thread counts, one run each")
    p.add_argument("--seconds", type=float, default=20.0, help="wall seconds the window runs")
    p.add_argument("--warmup", type=float, default=4.0, help="wall seconds of the window's log left out")
    p.add_argument("--offscreen", action="store_true", help="render offscreen (no display, no Xvfb)")
    p.add_argument("--no-headless", action="store_true", help="the window only")
    p.add_argument("--set", action="append", default=[], metavar="KEY.SUB=VALUE",
                   help="override a config key in both runs, e.g. --set physics.pressure=dfsph (repeatable)")
    a = p.parse_args(argv)
    if a.seconds <= a.warmup + 2:
        p.error("--seconds must exceed --warmup by more than 2 s")
    try:
        res = bench(a.preset, a.threads, a.seconds, a.warmup, a.offscreen, not a.no_headless, a.set)
    except (RuntimeError, subprocess.TimeoutExpired) as e:
        print(f"sph-app bench gui: error: {e}", file=sys.stderr)
        return 3
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json_text(res, indent=2))
    sets = "".join(f" --set {s}" for s in res["set"])
    for r in res["runs"]:
        w, h = r["window"], r.get("headless")
        line = (f"gui_bench: {r['threads']} thread(s){sets}: window {w['steps_per_s']:.0f} steps/s, "
                f"{w['sim_s_per_wall_s']:.4f} sim s per wall s, {w['median_fps']:.1f} fps, "
                f"{100 * w['median_step_share_of_frame']:.0f} % of a frame stepping")
        if h is not None:
            line += (f"; headless {h['steps_per_s']:.0f} steps/s, {h['sim_s_per_wall_s']:.4f} sim s per wall s; "
                     f"window / headless {100 * r['window_over_headless']['sim_s_per_wall_s']:.0f} %")
        print(line, file=sys.stderr)
    print(f"gui_bench: wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
