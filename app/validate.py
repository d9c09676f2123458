"""Dam-break validation against Martin & Moyce (1952) (physics.md 5.2).

    sph-app validate dambreak [--methods sph,xsph,present] [--dx 0.0073 --dx 0.005 ...]
                              [--t-end 1.0] [--sample-dt 0.005] [--set KEY.SUB=VALUE ...]
                              --out DIR [--quiet] [--overwrite]

A --methods entry is a method, optionally with physics keys of its own: METHOD+KEY=VALUE[+KEY=VALUE],
e.g. sph+delta_sph=0.1, present+div_v_term=false, present+delta_sph=0 (the paper's verbatim equations).
For each entry (with its method's default viscosity multiplier: sph and xsph 100 x water,
present 1 x) and each particle spacing dx, the preset's scene is run to t_end; the
surge front x_f and the residual column height at the left wall (app.metrics) are
sampled every sample_dt of physical time and compared with Tables 2 and 6 of
Martin & Moyce (app.reference): RMS in Z = x_f / a over the experiment points with
Z <= 4 inside the simulated time range, the best-fit time shift in T = t sqrt(2g/a)
and the RMS after it; the same for H = y / 2a against tau = t sqrt(g/a) (tau <= 4.2).
Snapshots at t = 0.1, 0.2, ..., 1.0 s are rendered as the paper's figure panels.
Every sample also books the energy audit (Simulation.energy, physics.md 3.4.2): the largest rise of
E - E0 (less the -v div v term's own work), the largest closure error and walls' work, all in % of E0;
the lost particles and those inside a wall.

Output folder:
    report.md                   the tables of this page as markdown, with the command, commit and CPU that made them
    validation.csv              one row per run (CSV_COLUMNS)
    validation.json             the same, plus the time series and the settings
    front.png, height.png       Z(T) and H(tau): experiment as markers, runs as lines
    convergence.png             rms_Z against dx per method (with >= 3 distinct dx)
    energy.png                  per entry: E - E0, the works and the closure error against t, finest dx
    panels_<entry>.png          2 x 5 tiles t = 0.1 ... 1.0 s at the finest dx
    panels_<entry>_dx<mm>mm.png   the same for every dx
The tables and plots are rewritten after every run, so a long validation can be
watched (and an interrupted one keeps the runs it finished).

A run that diverges (solver.DivergenceError) is recorded with status "diverged" and
the series up to the last good step; the others go on. Exit status: 0, 2 for bad
input (one line on stderr), 3 when a run diverged (all files still written), 130
on Ctrl-C.
"""
from __future__ import annotations

import csv
import io
import math
import time
from pathlib import Path

import numpy as np

from solver.errors import ConfigError

from . import guards, schedule
from .argbase import check_positive
from .colours import run_label
from .fileio import atomic_write_text, json_text
from .validate_plots import plot_convergence, plot_energy, plot_front, plot_height
from .validate_runs import GAP_DT, GAP_WINDOW, collect, command, overridden, prepare, runs

DEFAULT_METHODS = ("sph", "xsph", "present")
DEFAULT_DXS = (0.00365,)
SNAPSHOT_TIMES = tuple(round(0.1 * k, 10) for k in range(1, 11))  # the paper's figures 2 to 6
PANEL_TILE = (440, 380)  # width, height of one tile in px (the tank is square, plus the colour bar)
PANEL_GRID = (2, 5)  # rows, columns
PANEL_HEADER_PX = 34
CSV_COLUMNS = ["label", "method", "delta_sph", "div_v_term", "walls", "integrator", "dx", "n_fluid", "status",
               "t_reached", "rms_Z", "shift_T", "rms_Z_shifted", "rms_H", "shift_tau", "rms_H_shifted",
               "max_dE_pct", "max_closure_pct", "max_walls_pct", "work_div_v_pct", "n_lost", "n_in_wall_max",
               "max_wall_depth_dx", "gap_bed", "gap_far", "wall_s", "steps"]
OUTPUTS = (r"report\.md", r"validation\.csv", r"validation\.json", r"front\.png", r"height\.png", r"convergence\.png",
           r"energy\.png", r"panels_(sph|xsph|present)[a-z0-9_.=+-]*(_dx[0-9.e+-]+mm)?\.png")
# the physics keys an entry may set (METHOD+KEY=VALUE): the live ones but the method and the viscosity
ENTRY_KEYS = ("cs", "delta", "xsph_eps", "div_v_term", "delta_sph", "integrator", "cfl", "dt_fixed")
ENERGY_LIMIT = 0.005  # the share of E0 beyond which a rise, a closure error or a wall work is reported


# ---------------------------------------------------------------- numbers of one run

def summarize(t, front_x, column_height, a: float, g: float) -> dict:
    """Error metrics of one run's series (SI units) against Martin & Moyce.

    rms_Z / shift_T / rms_Z_shifted / n_Z from app.reference.compare_front (Z <= 4),
    rms_H / shift_tau / rms_H_shifted / n_H from compare_height (tau <= 4.2).
    """
    from .reference import compare_front, compare_height
    f = compare_front(t, front_x, a, g)
    h = compare_height(t, column_height, a, g)
    return {"rms_Z": f["rms"], "shift_T": f["shift"], "rms_Z_shifted": f["rms_shifted"], "n_Z": f["n_points"],
            "n_Z_shifted": f["n_points_shifted"], "rms_H": h["rms"], "shift_tau": h["shift"],
            "rms_H_shifted": h["rms_shifted"], "n_H": h["n_points"], "n_H_shifted": h["n_points_shifted"]}


def sample_times(t_end: float, sample_dt: float) -> list[float]:
    """0, sample_dt, 2 sample_dt, ... up to t_end (t_end included), merged with SNAPSHOT_TIMES <= t_end."""
    ts = schedule.output_times(t_end, sample_dt, "--sample-dt", schedule.MAX_SAMPLES)
    for s in SNAPSHOT_TIMES:
        if s <= t_end + schedule.tolerance(t_end):
            ts = [u for u in ts if abs(u - s) > 1e-7] + [s]  # the snapshot instant exactly
    return sorted(ts)


def parse_entry(entry: str) -> tuple[str, list]:
    """'present+div_v_term=false' -> ('present', [(['physics', 'div_v_term'], False)]); values read as YAML."""
    import yaml

    from solver.params import METHODS
    parts = [p.strip() for p in entry.split("+")]
    allowed = (f"METHOD[+KEY=VALUE...] with METHOD one of {', '.join(METHODS)} and KEY one of "
               f"{', '.join(ENTRY_KEYS)}, e.g. sph+delta_sph=0.1")
    if parts[0] not in METHODS:
        raise ConfigError("--methods", entry, allowed)
    ov = []
    for p in parts[1:]:
        key, sep, raw = p.partition("=")
        if not sep or key.strip() not in ENTRY_KEYS or not raw.strip():
            raise ConfigError("--methods", entry, allowed)
        if any(o[0][1] == key.strip() for o in ov):
            raise ConfigError("--methods", entry, f"each KEY at most once in an entry ({key.strip()} is there twice)")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        ov.append((["physics", key.strip()], value))
    return parts[0], ov


def _run_config(preset: str, entry: str, dx: float, overrides) -> dict:
    from . import config
    method, own = parse_entry(entry)
    ov = list(overrides) + own + [(["physics", "method"], method), (["physics", "visc_mult"], None),
                                  (["scene", "dx"], float(dx))]
    cfg = config.resolve(preset, overrides=ov)
    if cfg["scene"]["case"] != "dambreak":
        raise ConfigError("preset", preset, "a dam-break preset (scene.case = dambreak), e.g. dambreak")
    return cfg


def run_one(cfg: dict, t_end: float, sample_dt: float, quiet: bool = True, guard=None) -> dict:
    """One simulation; returns the run record (series, snapshots at SNAPSHOT_TIMES, counts, status).

    guard: a driver.SignalGuard; a signal ends the run with exits.Interrupted between two steps."""
    from solver import DivergenceError

    from . import driver
    from .energyplot import budget_series, record_budget
    from .metrics import column_height, front_x, time_mean, wall_gaps

    times = sample_times(t_end, sample_dt)
    setup = driver.start(cfg, renderer=False, guard=guard)
    scene, sim, params = setup.scene, setup.sim, setup.sim.params
    label = cfg.get("_label", params.method)
    method, dx = params.method, float(scene.dx)
    a, g = float(scene.info["column_width"]), float(scene.info["g"])
    L = float(scene.info["tank_length"])
    face, h = float(scene.info["far_face"]), float(scene.h)
    t_star = math.sqrt(g / float(scene.info["column_height"]))  # t* = t sqrt(g/H) of the gaps' window
    t0 = time.perf_counter()
    series = {"t": [], "front_x": [], "column_height": [], "runup": []}
    gaps = {"t": [], "bed": [], "far": []}
    energy = budget_series()
    snaps = {}

    def sample(full: bool):
        x, kind = sim.positions()
        xf = x[kind == 0]
        series["t"].append(float(sim.t))
        series["front_x"].append(front_x(xf, dx))
        series["column_height"].append(column_height(xf, dx))
        # run-up on the far wall: the column height of the mirrored fluid
        mirrored = xf.copy()
        mirrored[:, 0] = L - mirrored[:, 0]
        series["runup"].append(column_height(mirrored, dx))
        record_budget(energy, sim)
        if not gaps["t"] or sim.t >= gaps["t"][-1] + GAP_DT * (1 - 1e-6):  # every GAP_DT, or every sample if longer
            gp = wall_gaps(xf, dx, h, face)
            gaps["t"].append(float(sim.t))
            gaps["bed"].append(gp["bed"])
            gaps["far"].append(gp["far"])
        return sim.snapshot() if full else None

    status, message = "completed", ""
    try:
        sample(False)
        for tk in times[1:]:
            driver.advance(sim, tk, guard)
            at = [ts for ts in SNAPSHOT_TIMES if abs(ts - tk) <= 1e-7]
            snap = sample(bool(at))
            for ts in at:
                snaps[ts] = _light_snapshot(snap)
    except DivergenceError as e:
        status, message = "diverged", str(guards.divergence_hint(cfg, params, e))
    wall = time.perf_counter() - t0
    rec = {"label": label, "method": method, "delta_sph": params.effective_delta_sph,
           "div_v_term": bool(params.div_v_term), "walls": scene.walls, "integrator": params.integrator,
           "dx": dx, "n_fluid": int(scene.n_fluid), "n_particles": int(scene.n),
           "status": status, "message": message, "t_reached": float(sim.t), "wall_s": wall,
           "steps": int(sim.step_count), "compile_s": float(sim.compile_time),
           "visc_mult": float(params.effective_visc_mult), "cs": float(params.cs), "c0": float(scene.c0),
           "a": a, "g": g, "series": series, "energy": energy, "runup_max": _nanmax(series["runup"]),
           "diffusion": params.diffusion_label(), "E0": float(sim.energy0), "gaps": gaps,
           "gap_bed": time_mean(np.multiply(gaps["t"], t_star), gaps["bed"], GAP_WINDOW),
           "gap_far": time_mean(np.multiply(gaps["t"], t_star), gaps["far"], GAP_WINDOW)}
    rec.update(summarize(series["t"], series["front_x"], series["column_height"], a, g))
    rec.update(energy_summary(energy, sim.energy0, sim.max_wall_depth / dx, len(sim.lost)))
    rec["_snaps"] = snaps
    rec["_scene"] = scene
    rec["_render"] = cfg["render"]
    return rec


def energy_summary(energy: dict, E0: float, max_wall_depth_dx: float, n_lost: int) -> dict:
    """The audit of one run in % of E0: the largest rise of E - E0 less the -v div v term's own work, the largest
    |closure error| and walls' work, the -v div v work at the end; and, for each work and the closure, the first
    time it exceeds ENERGY_LIMIT of E0 ('growth': what feeds a run that gains energy, and when)."""
    E0 = abs(E0) or 1.0
    dE = np.asarray(energy["dE"]) - np.asarray(energy["work_div_v"])
    pct = 100.0 / E0
    growth = {}
    for k in [k for k in energy if k.startswith("work_")] + ["closure"]:
        above = [t for t, v in zip(energy["t"], energy[k]) if v > ENERGY_LIMIT * E0]
        if above:
            growth[k] = above[0]
    return {"max_dE_pct": float(dE.max() * pct), "max_closure_pct": float(np.abs(energy["closure"]).max() * pct),
            "max_walls_pct": float(np.max(energy["work_walls"]) * pct),
            "work_div_v_pct": float(energy["work_div_v"][-1] * pct), "n_lost": int(n_lost),
            "n_in_wall_max": int(max(energy["n_in_wall"])), "max_wall_depth_dx": float(max_wall_depth_dx),
            "growth": growth}


def energy_line(rec: dict) -> str:
    """The end of a run's progress line: energy_summary's closure, walls' work, lost and in-wall counts."""
    return (f"closure {rec['max_closure_pct']:.2f} %, walls {rec['max_walls_pct']:.2f} % of E0, "
            f"{rec['n_lost']} lost, {rec['n_in_wall_max']} in walls")


def _light_snapshot(snap):
    """Only what the renderer needs (x, v, kind, t, params)."""
    from types import SimpleNamespace
    return SimpleNamespace(t=float(snap.t), x=snap.x.copy(), v=snap.v.copy(), kind=snap.kind.copy(),
                           params=dict(snap.params))


def _nanmax(vals) -> float:
    arr = np.asarray(vals, dtype=float)
    return float(np.nanmax(arr)) if arr.size and np.isfinite(arr).any() else float("nan")


# ---------------------------------------------------------------- the whole validation

def run_validation(methods=DEFAULT_METHODS, dxs=DEFAULT_DXS, out_dir="validation", t_end: float = 1.0,
                   sample_dt: float = 0.005, quiet: bool = False, preset: str = "dambreak", overrides=(),
                   overwrite: bool = False, guard=None, jobs: int = 1) -> dict:
    """Run every method x dx, write the tables, plots and panels into out_dir; returns the results dict.

    overrides: extra config overrides (('section.key=value' strings or (['section', 'key'], value)) applied
    before the method and dx. Raises ConfigError for bad input before any run starts. out_dir is locked
    while the validation runs; with overwrite, the files of an earlier validation there are removed once the
    first run has started (and nothing else).
    """
    methods = _check_methods(methods)
    dxs = _check_dxs(dxs)
    check_positive("--t-end", t_end)
    check_positive("--sample-dt", sample_dt)
    if sample_dt > t_end:
        raise ConfigError("--sample-dt", sample_dt, f"at most --t-end = {t_end} s")
    sample_times(t_end, sample_dt)
    cfgs, folder = prepare(preset, methods, dxs, overrides, out_dir, OUTPUTS, _run_config)
    out = folder.path
    results = {"preset": preset, "methods": list(methods), "dxs": list(dxs), "t_end": t_end,
               "sample_dt": sample_dt, "overrides": [overridden(o) for o in overrides],
               "snapshot_times": [s for s in SNAPSHOT_TIMES if s <= t_end + schedule.tolerance(t_end)], "runs": []}
    from .reference import CITATION
    results["experiment"] = CITATION
    results["command"] = command(preset, dxs, methods, overrides, out_dir, [f"--t-end {t_end:g}"])

    def line(i, rec):
        m, dx = cfgs[i][0], cfgs[i][1]
        return (f"{m} dx = {dx:g} m, {rec['n_fluid']} fluid: {rec['status']} "
                f"at t = {rec['t_reached']:.3f} s, {rec['steps']} steps, {rec['wall_s']:.1f} s wall; "
                f"rms Z = {rec['rms_Z']:.3f} (shift T {rec['shift_T']:+.3f}: {rec['rms_Z_shifted']:.3f}), "
                f"rms H = {rec['rms_H']:.3f}; energy: rise {rec['max_dE_pct']:.2f} %, {energy_line(rec)}")

    collect(folder, overwrite, results, runs(cfgs, t_end, sample_dt, jobs, guard, quiet, _run_child), len(cfgs),
            write_outputs, line, quiet, each=lambda i, rec: _write_panel_images(out, rec, finest=(cfgs[i][1] == min(dxs))))
    return results


def _run_child(cfg, t_end, sample_dt, guard=None):
    """One run (in a process of its own with validate --jobs): the record, with its panel image rendered here."""
    return _finish(run_one(cfg, t_end, sample_dt, guard=guard), t_end)


def _finish(rec: dict, t_end: float) -> dict:
    """The run record without the scene and the snapshots, with the panel image they make."""
    rec["_panel"] = render_panels(rec, t_end)
    rec.pop("_snaps"), rec.pop("_scene"), rec.pop("_render")
    return rec


def _check_methods(methods) -> tuple:
    from solver.params import METHODS
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",")]
    methods = tuple(methods)
    if not methods:
        raise ConfigError("--methods", "", f"a comma-separated list of {', '.join(METHODS)}")
    for m in methods:
        parse_entry(m)
    if len(set(methods)) != len(methods):
        raise ConfigError("--methods", ",".join(methods), "each entry at most once")
    return methods


def _check_dxs(dxs) -> tuple:
    if isinstance(dxs, (int, float)):
        dxs = (dxs,)
    dxs = tuple(dxs)
    if not dxs:
        raise ConfigError("--dx", "", "at least one particle spacing > 0 in metres")
    out = []
    for d in dxs:
        check_positive("--dx", d, "a particle spacing > 0 in metres")
        if any(abs(d - e) <= 1e-12 for e in out):
            raise ConfigError("--dx", d, "each spacing at most once")
        out.append(float(d))
    return tuple(out)


# ---------------------------------------------------------------- files

def _fmt(v):
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.6g}"
    return v


def write_outputs(out: Path, results: dict) -> None:
    """validation.csv, validation.json, front.png, height.png and (>= 3 dx) convergence.png."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in results["runs"]:
        w.writerow({k: _fmt(r[k]) for k in CSV_COLUMNS})
    atomic_write_text(out / "validation.csv", buf.getvalue())
    atomic_write_text(out / "validation.json", json_text(results, indent=1))
    plot_front(out / "front.png", results["runs"])
    plot_height(out / "height.png", results["runs"])
    plot_energy(out / "energy.png", results["runs"])
    atomic_write_text(out / "report.md", report(results))
    if len({r["dx"] for r in results["runs"]}) >= 3:
        plot_convergence(out / "convergence.png", results["runs"])


def _f3(v) -> str:
    return f"{v:.3f}" if isinstance(v, float) and math.isfinite(v) else "-"


def _f2(v) -> str:
    return f"{v:.2f}" if isinstance(v, float) and math.isfinite(v) else "-"


def report(results: dict) -> str:
    """report.md: the validation's tables in markdown, stamped with the command, the commit and the CPU."""
    runs = results["runs"]
    m = results.get("machine", {})
    lines = ["# Dam-break validation", "",
             f"Made by `{results.get('command', 'sph-app validate')}` "
             f"(commit {m.get('commit') or 'unknown'}, {m.get('cpu_model', '?')}, {m.get('cpu_count', '?')} cores, "
             f"{results.get('date', '')}). Experiment: {results.get('experiment', '')}", "",
             "## Against Martin & Moyce (1952)", "",
             "Z = x_front / a against T = t sqrt(2g/a) over Z <= 4; H = y_top / 2a at the left wall against "
             "tau = t sqrt(g/a) over tau <= 4.2. RMS differences; the shift is the time shift in T that fits best.",
             "", "| entry | dx [mm] | density diffusion | status | t reached [s] | RMS Z | shift T | RMS Z shifted "
             "| RMS H |", "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['label']} | {1000 * r['dx']:g} | {r['diffusion']} | {r['status']} | {r['t_reached']:.3f} "
                     f"| {_f3(r['rms_Z'])} | {_f3(r['shift_T'])} | {_f3(r['rms_Z_shifted'])} | {_f3(r['rms_H'])} |")
    lines += ["", "## Energy and walls", "",
              "In % of E0 (kinetic + potential + internal energy at t = 0): the largest rise of E - E0 less the "
              "-v div v term's own work, the largest |closure error| (E - E0 - the sum of the works), the largest "
              "cumulative work of the walls, and the -v div v term's work at the end (docs/physics.md 3.4.2). Lost: "
              "particles taken out of the domain; in walls: the most fluid particles inside a wall's solid at a "
              "sample, and the deepest any was at any step, in dx. Gaps: how far the fluid keeps off the bed and off the "
              "far wall after the impact, in dx (app.metrics.wall_gaps every 0.05 s, their time mean over t sqrt(g/H) "
              f"in [{GAP_WINDOW[0]:g}, {GAP_WINDOW[1]:g}], H the column's height; 0.5 on a lattice at rest).", "",
              "| entry | dx [mm] | rise | closure | walls | -v div v | lost | in walls | deepest [dx] | gap bed [dx] "
              "| gap far wall [dx] | first above 0.5 % of E0 |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        growth = ", ".join(f"{k.removeprefix('work_')} at {t:.2f} s" for k, t in sorted(r["growth"].items(),
                                                                                        key=lambda kv: kv[1])) or "-"
        lines.append(f"| {r['label']} | {1000 * r['dx']:g} | {r['max_dE_pct']:.3f} | {r['max_closure_pct']:.3f} | "
                     f"{r['max_walls_pct']:.3f} | {r['work_div_v_pct']:.3f} | {r['n_lost']} | {r['n_in_wall_max']} | "
                     f"{r['max_wall_depth_dx']:.2f} | {_f2(r.get('gap_bed'))} | {_f2(r.get('gap_far'))} | {growth} |")
    lines += ["", "Figures: [front](front.png), [height](height.png), [energy](energy.png)"
              + (", [convergence](convergence.png)" if len({r['dx'] for r in runs}) >= 3 else "")
              + "; panels of the paper's instants: " + ", ".join(f"[{lab}](panels_{lab}.png)" for lab in
                                                                 dict.fromkeys(r["label"] for r in runs)), ""]
    return "\n".join(lines)


def _write_panel_images(out: Path, rec: dict, finest: bool) -> None:
    img = rec.pop("_panel")
    from .render import write_png
    write_png(out / f"panels_{rec['label']}_dx{1000 * rec['dx']:g}mm.png", img)
    if finest:
        write_png(out / f"panels_{rec['label']}.png", img)


def render_panels(rec: dict, t_end: float) -> np.ndarray:
    """The SNAPSHOT_TIMES tiles of one run in a PANEL_GRID, with a one-line header; (H, W, 3) uint8."""
    from PIL import Image, ImageDraw

    from .driver import frame_renderer, view_box
    from .render import _font
    scene, r = rec["_scene"], rec["_render"]
    lo, hi = view_box(scene)
    if hi[1] - lo[1] > hi[0] - lo[0]:  # a tank taller than long (--set scene.tank_height=...): its lower square
        hi = (hi[0], lo[1] + (hi[0] - lo[0]))
    tw, th = PANEL_TILE
    rows, cols = PANEL_GRID
    ren = frame_renderer(scene, r, view=(lo, hi), size=PANEL_TILE)
    tiles = []
    for ts in SNAPSHOT_TIMES:
        snap = rec["_snaps"].get(ts)
        if snap is not None:
            tiles.append(ren.render_snapshot(snap, label=f"t = {ts:.1f} s"))
        else:
            why = "not run" if ts > t_end + schedule.tolerance(t_end) else f"{rec['status']} at t = {rec['t_reached']:.3f} s"
            empty = np.zeros((0, scene.dim), np.float32)
            tiles.append(ren.render(empty, np.zeros(0, np.float32), np.zeros(0, np.int32),
                                    f"t = {ts:.1f} s: {why}"))
    grid = np.full((rows * th, cols * tw, 3), 255, np.uint8)
    for k, tile in enumerate(tiles):
        i, j = divmod(k, cols)
        grid[i * th:(i + 1) * th, j * tw:(j + 1) * tw] = tile
        grid[i * th:(i + 1) * th, j * tw] = 0  # thin separators
        grid[i * th, j * tw:(j + 1) * tw] = 0
    head = Image.new("RGB", (grid.shape[1], PANEL_HEADER_PX), (255, 255, 255))
    text = (f"{run_label(rec['method'], rec['cs'], rec['visc_mult'], diffusion=rec['diffusion'])}"
            f"{'   no -v div v' if rec['method'] == 'present' and not rec['div_v_term'] else ''}   "
            f"dx = {1000 * rec['dx']:g} mm, "
            f"{rec['n_fluid']} fluid particles, {rec['status']}; colour |v| [m/s], t = 0.1 ... 1.0 s")
    ImageDraw.Draw(head).text((8, 6), text, fill=(0, 0, 0), font=_font(18))
    return np.concatenate([np.asarray(head, np.uint8), grid], axis=0)


# ---------------------------------------------------------------- command line
