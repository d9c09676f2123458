"""The Buchner (2002) pressure dam break: the load on the far wall after the impact, and the wall gaps.

    sph-app validate dambreak_pressure [--methods ENTRY,...] [--dx M ...] [--t-end S] [--sample-dt S]
                                       [--set KEY.SUB=VALUE ...] --out DIR [--jobs N] [--quiet] [--overwrite]

The geometry of Colagrossi & Landrini (2003) and Marrone et al. (2011): a column H = 0.6 m high and 2H wide
against the left wall of a tank 5.366 H long; the pressure sensor P1 on the far wall at y = 0.2 H. Each
--methods entry (METHOD[+KEY=VALUE...], as for `validate dambreak`; default: every method with and without
delta-SPH) runs at each dx (default H/40 and H/80) to t* = t sqrt(g/H) = 7 (--t-end, in s, overrides). Every
--sample-dt (1e-3 s) the run samples P1 with solver.probes.Probes: a pressure probe on the far wall's face
(scene.info["far_face"], y = 0.2 H) reads the wall's load, the kernel interpolation of the fluid pressure at the
face (air at p = 0); and the run-up on the far wall (app.metrics.runup_height, the connected water within 3 dx
of the face walked up from the bed in steps of at most 3 dx: dbc walls keep the fluid 1.5 dx off). Every
GAP_DT (0.05 s) it samples the wall gaps (app.metrics.wall_gaps) and the energy audit (as `validate dambreak`).

The numbers (app.reference.p1_summary; t* = t sqrt(g/H), P1 = p / (rho0 g H), H the column's height):
    rms_P1         the RMS of m(t_i) - P1_i over the experiment's points t_i in [2, 7], m the simulated P1's
                   centred moving mean over 0.1 in t* (app.reference.moving_mean) interpolated at t_i
    rms_P1_early   the same over [2, 5.5], before the plunging wave's second impact (t* = 5.8)
    mean_P1        the time mean of P1 over [3, 5] (the quasi-steady load between the impacts)
    peak_P1, t_peak      the largest m over [2, 3.5] and its t* (the first impact; the experiment's 0.68 at 2.78)
    peak2_P1, t_peak2    the largest m over [5.5, 7] and its t* (the second impact)
    runup_max, t_runup   the largest run-up on the far wall in H and its t*
    gap_bed, gap_far     the time means over t* in [3, 7] of the wall gaps in dx (0.5 on a lattice at rest)
The experiment's own moving mean and Marrone et al.'s three delta-SPH curves are summarised by the same
functions (rows 'reference' of the table).

Output folder: report.md, validation.csv (CSV_COLUMNS, one row per run and per reference curve),
validation.json (the same with the time series), p1.png, gaps.png, runup.png, energy.png; rewritten after
every run. Exit status as `validate dambreak`: 0, 2 for bad input (one line), 3 when a run diverged, 130 on
Ctrl-C.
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
from .colours import pyplot
from .fileio import atomic_write_text, json_text, save_figure
from .validate import _check_dxs, _check_methods, _f2, _f3, _fmt, _run_config, energy_line, energy_summary
from .validate_plots import _colour, _status_note, _styles
from .validate_runs import GAP_DT, GAP_WINDOW, collect, command, overridden, prepare, runs

PRESET = "dambreak_pressure"
PRESETS = (PRESET,)  # the presets `sph-app validate` runs this validation for
DEFAULT_METHODS = ("sph", "sph+delta_sph=0.1", "xsph", "xsph+delta_sph=0.1", "present", "present+delta_sph=0")
DEFAULT_H_OVER_DX = (40, 80)
T_STAR_END = 7.0
PROBE_DT = 1e-3  # s: P1 and the run-up
CSV_COLUMNS = ["label", "method", "delta_sph", "walls", "integrator", "dx", "H_over_dx", "n_fluid", "status",
               "t_star_reached", "rms_P1", "n_P1", "rms_P1_early", "n_P1_early", "mean_P1", "peak_P1", "t_peak",
               "peak2_P1", "t_peak2", "runup_max", "t_runup", "gap_bed", "gap_far", "max_dE_pct", "max_closure_pct",
               "max_walls_pct", "n_lost", "n_in_wall_max", "max_wall_depth_dx", "wall_s", "steps"]
OUTPUTS = (r"report\.md", r"validation\.csv", r"validation\.json", r"p1\.png", r"gaps\.png", r"runup\.png",
           r"energy\.png")
MARRONE_LABELS = {"h40": "Marrone et al. 2011, H/40", "h80": "Marrone et al. 2011, H/80",
                  "h320": "Marrone et al. 2011, H/320"}
MARRONE_STYLES = {"h40": ("0.7", ":"), "h80": ("0.45", "--"), "h320": ("0.2", "-")}


def is_pressure_preset(name: str) -> bool:
    return name in PRESETS


def p1_spec(cfg: dict, scene) -> dict:
    """The probe P1: a pressure probe on the far wall's face at y = 0.2 H, whatever the geometry (H: the column's
    height); the size of the configuration's probe P1 if it lists one."""
    from .reference import P1_HEIGHT
    spec = {"name": "P1", "kind": "pressure", "at": [float(scene.info["far_face"]),
                                                     P1_HEIGHT * float(scene.info["column_height"])]}
    for p in cfg.get("probes") or ():
        if isinstance(p, dict) and p.get("name") == "P1" and p.get("size") is not None:
            spec["size"] = p["size"]
    return spec


def _column(columns, name: str) -> int:
    """The index of probe `name`'s column in Probes.columns (the column named so, or the first that starts so)."""
    cols = list(columns)
    if name in cols:
        return cols.index(name)
    for i, c in enumerate(cols):
        if str(c).startswith(name):
            return i
    return 0


def default_t_end(cfg: dict) -> float:
    """t* = T_STAR_END: 7 sqrt(H/g) [s] of the configuration's column height and g."""
    return T_STAR_END * math.sqrt(cfg["scene"]["column_height"] / cfg["physics"]["g"])


def default_dxs(cfg: dict) -> tuple:
    """H/40 and H/80 of the configuration's column height [m]."""
    return tuple(cfg["scene"]["column_height"] / n for n in DEFAULT_H_OVER_DX)


# ---------------------------------------------------------------- one run

def run_one(cfg: dict, t_end: float, sample_dt: float, guard=None) -> dict:
    """One simulation; returns the run record: the series (t*, P1, run-up, gaps, energy), the numbers, status."""
    from solver import DivergenceError
    from solver.probes import Probes

    from . import driver
    from .energyplot import budget_series, record_budget
    from .metrics import GAP_REACH, runup_height, time_mean, wall_gaps
    from .reference import p1_summary

    times = schedule.output_times(t_end, sample_dt, "--sample-dt", schedule.MAX_SAMPLES)
    gap_every = max(1, int(round(GAP_DT / sample_dt)))
    setup = driver.start(cfg, renderer=False, guard=guard)
    scene, sim, params = setup.scene, setup.sim, setup.sim.params
    dx, h = float(scene.dx), float(scene.h)
    H, g, rho0 = float(scene.info["column_height"]), float(scene.info["g"]), float(scene.rho0)
    face = float(scene.info["far_face"])
    t_scale = math.sqrt(g / H)
    spec = p1_spec(cfg, scene)
    probes = Probes(sim, [spec])
    col = _column(probes.columns, "P1")
    series = {"t_star": [], "P1": [], "runup": []}
    gaps = {"t_star": [], "bed": [], "far": []}
    energy = budget_series()
    t0 = time.perf_counter()

    def sample(k: int, last: bool):
        series["t_star"].append(float(sim.t) * t_scale)
        series["P1"].append(float(np.asarray(probes.sample(), dtype=float).ravel()[col]) / (rho0 * g * H))
        x, kind = sim.positions()
        xf = x[kind == 0]
        series["runup"].append(runup_height(xf, dx, face, strip=GAP_REACH, gap=GAP_REACH) / H)
        if k % gap_every == 0 or last:
            gp = wall_gaps(xf, dx, h, face)
            gaps["t_star"].append(float(sim.t) * t_scale)
            gaps["bed"].append(gp["bed"])
            gaps["far"].append(gp["far"])
            record_budget(energy, sim)

    status, message = "completed", ""
    try:
        sample(0, len(times) == 1)
        for k, tk in enumerate(times[1:], start=1):
            driver.advance(sim, tk, guard)
            sample(k, k == len(times) - 1)
    except DivergenceError as e:
        status, message = "diverged", str(guards.divergence_hint(cfg, params, e))
    wall = time.perf_counter() - t0
    ru = np.asarray(series["runup"], float)
    i_ru = int(np.nanargmax(ru)) if ru.size and np.isfinite(ru).any() else None
    rec = {"label": cfg.get("_label", params.method), "method": params.method,
           "delta_sph": params.effective_delta_sph, "div_v_term": bool(params.div_v_term), "walls": scene.walls,
           "integrator": params.integrator, "dx": dx, "H": H, "H_over_dx": H / dx, "g": g, "rho0": rho0,
           "far_face": face, "probe": spec, "n_fluid": int(scene.n_fluid), "n_particles": int(scene.n),
           "status": status, "message": message, "t_reached": float(sim.t), "t_star_reached": float(sim.t) * t_scale,
           "wall_s": wall, "steps": int(sim.step_count), "compile_s": float(sim.compile_time),
           "visc_mult": float(params.effective_visc_mult), "cs": float(params.cs), "c0": float(scene.c0),
           "diffusion": params.diffusion_label(), "E0": float(sim.energy0), "series": series, "gaps": gaps,
           "energy": energy,
           "runup_max": float(ru[i_ru]) if i_ru is not None else float("nan"),
           "t_runup": float(series["t_star"][i_ru]) if i_ru is not None else float("nan"),
           "gap_bed": time_mean(gaps["t_star"], gaps["bed"], GAP_WINDOW),
           "gap_far": time_mean(gaps["t_star"], gaps["far"], GAP_WINDOW)}
    rec.update(p1_summary(series["t_star"], series["P1"]))
    rec.update(energy_summary(energy, sim.energy0, sim.max_wall_depth / dx, len(sim.lost)))
    return rec


def _run_child(cfg, t_end, sample_dt, guard=None):
    """One run (validate --jobs: in a process of its own)."""
    return run_one(cfg, t_end, sample_dt, guard=guard)


def reference_rows() -> list[dict]:
    """The table's rows of the experiment (its own moving mean against its points: the metric's floor) and of
    Marrone et al.'s three curves, by the same numbers (app.reference.p1_summary)."""
    from .reference import load_buchner_p1, load_marrone_p1, p1_summary
    te, pe = load_buchner_p1()
    rows = [{"label": "Buchner 2002 (experiment)", "method": "reference", "status": "reference",
             "H_over_dx": float("nan"), **p1_summary(te, pe)}]
    for key, (t, p) in load_marrone_p1().items():
        rows.append({"label": MARRONE_LABELS[key], "method": "reference", "status": "reference",
                     "H_over_dx": float(key[1:]), **p1_summary(t, p)})
    return rows


# ---------------------------------------------------------------- the whole validation

def run_validation(methods=DEFAULT_METHODS, dxs=None, out_dir="validation", t_end: float | None = None,
                   sample_dt: float = PROBE_DT, quiet: bool = False, preset: str = PRESET, overrides=(),
                   overwrite: bool = False, guard=None, jobs: int = 1) -> dict:
    """Run every entry x dx (default H/40 and H/80) to t_end (default t* = 7), write the table and the plots into
    out_dir; returns the results dict. Bad input raises ConfigError before any run starts."""
    from . import config
    from .reference import BUCHNER_CITATION, MARRONE_CITATION
    methods = _check_methods(methods)
    base = config.resolve(preset, overrides=list(overrides))
    if base["scene"]["case"] != "dambreak":
        raise ConfigError("preset", preset, "a dam-break preset (scene.case = dambreak), e.g. dambreak_pressure")
    dxs = _check_dxs(default_dxs(base) if dxs is None else dxs)
    given_t_end = t_end is not None
    t_end = default_t_end(base) if t_end is None else t_end
    check_positive("--t-end", t_end)
    check_positive("--sample-dt", sample_dt)
    if sample_dt > t_end:
        raise ConfigError("--sample-dt", sample_dt, f"at most --t-end = {t_end:g} s")
    schedule.output_times(t_end, sample_dt, "--sample-dt", schedule.MAX_SAMPLES)
    cfgs, folder = prepare(preset, methods, dxs, overrides, out_dir, OUTPUTS, _run_config)
    results = {"preset": preset, "methods": list(methods), "dxs": list(dxs), "t_end": t_end,
               "t_star_end": t_end * math.sqrt(base["physics"]["g"] / base["scene"]["column_height"]),
               "sample_dt": sample_dt, "gap_dt": GAP_DT, "overrides": [overridden(o) for o in overrides],
               "experiment": BUCHNER_CITATION, "reference": MARRONE_CITATION, "references": reference_rows(),
               "runs": []}
    results["command"] = command(preset, dxs, methods, overrides, out_dir,
                                 ([f"--t-end {t_end:g}"] if given_t_end else [])
                                 + ([f"--sample-dt {sample_dt:g}"] if sample_dt != PROBE_DT else []))

    def line(i, rec):
        m, dx = cfgs[i][0], cfgs[i][1]
        return (f"{m} dx = {dx:g} m (H/{rec['H_over_dx']:.0f}), "
                f"{rec['n_fluid']} fluid: {rec['status']} at t* = {rec['t_star_reached']:.3f}, {rec['steps']} "
                f"steps, {rec['wall_s']:.1f} s wall; RMS P1 {_f3(rec['rms_P1'])} over [2, 7], "
                f"{_f3(rec['rms_P1_early'])} over [2, 5.5]; mean P1 [3, 5] {_f3(rec['mean_P1'])}; peak "
                f"{_f3(rec['peak_P1'])} at t* {_f3(rec['t_peak'])}; gaps bed {_f3(rec['gap_bed'])} dx, far "
                f"wall {_f3(rec['gap_far'])} dx; energy {energy_line(rec)}")

    collect(folder, overwrite, results, runs(cfgs, t_end, sample_dt, jobs, guard, quiet, _run_child), len(cfgs),
            write_outputs, line, quiet)
    return results


# ---------------------------------------------------------------- files

def write_outputs(out: Path, results: dict) -> None:
    """validation.csv (runs, then the reference rows), validation.json, report.md and the plots."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in list(results["runs"]) + list(results.get("references", [])):
        w.writerow({k: _fmt(r.get(k, "")) for k in CSV_COLUMNS})
    atomic_write_text(out / "validation.csv", buf.getvalue())
    atomic_write_text(out / "validation.json", json_text(results, indent=1))
    atomic_write_text(out / "report.md", report(results))
    runs = results["runs"]
    plot_p1(out / "p1.png", runs)
    plot_gaps(out / "gaps.png", runs)
    plot_runup(out / "runup.png", runs)
    from .energyplot import plot_budgets
    finest = min(r["dx"] for r in runs)
    plot_budgets(out / "energy.png", [r for r in runs if r["dx"] == finest],
                 f"Energy budget, pressure dam break dx = {1000 * finest:g} mm")


def report(results: dict) -> str:
    """report.md: the table of every run and of the reference curves, the energy audit, the definitions."""
    runs, refs = results["runs"], results.get("references", [])
    m = results.get("machine", {})
    lines = ["# Pressure dam break: the load on the far wall (Buchner 2002)", "",
             f"Made by `{results.get('command', 'sph-app validate dambreak_pressure')}` "
             f"(commit {m.get('commit') or 'unknown'}, {m.get('cpu_model', '?')}, {m.get('cpu_count', '?')} cores, "
             f"{results.get('date', '')}).", "", f"Experiment: {results.get('experiment', '')}", "",
             f"Reference computations: {results.get('reference', '')}", "",
             "## P1, the run-up and the wall gaps", "",
             "t* = t sqrt(g/H), P1 = p / (rho0 g H) on the far wall at y = 0.2 H. RMS: of the simulated P1's moving "
             "mean over 0.1 in t*, at the experiment's points in the window. Mean: P1's time mean over [3, 5]. Peak: "
             "the largest moving mean over [2, 3.5] (first impact) and over [5.5, 7] (second impact). Run-up: the "
             "highest connected water on the far wall, in H. Gaps: the lowest fluid layer over the bed and the "
             "nearest fluid to the far wall's face, medians along the wall, time means over t* in [3, 7], in dx "
             "(0.5 on a lattice at rest). Reference rows: the experiment's own moving mean (the metric's floor) and "
             "Marrone et al.'s delta-SPH curves by the same metric.", "",
             "| entry | H/dx | walls | status | t* reached | RMS P1 [2, 7] | RMS P1 [2, 5.5] | mean P1 [3, 5] | peak 1 "
             "| t* peak 1 | peak 2 | t* peak 2 | run-up max [H] | t* run-up | gap bed [dx] | gap far wall [dx] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['label']} | {r['H_over_dx']:.0f} | {r['walls']} | {r['status']} | "
                     f"{r['t_star_reached']:.2f} | {_f3(r['rms_P1'])} | {_f3(r['rms_P1_early'])} | "
                     f"{_f3(r['mean_P1'])} | {_f3(r['peak_P1'])} | {_f2(r['t_peak'])} | {_f3(r['peak2_P1'])} | "
                     f"{_f2(r['t_peak2'])} | {_f2(r['runup_max'])} | {_f2(r['t_runup'])} | {_f2(r['gap_bed'])} | "
                     f"{_f2(r['gap_far'])} |")
    for r in refs:
        hdx = f"{r['H_over_dx']:.0f}" if math.isfinite(r["H_over_dx"]) else "-"
        lines.append(f"| {r['label']} | {hdx} | - | reference | - | {_f3(r['rms_P1'])} | {_f3(r['rms_P1_early'])} | "
                     f"{_f3(r['mean_P1'])} | {_f3(r['peak_P1'])} | {_f2(r['t_peak'])} | {_f3(r['peak2_P1'])} | "
                     f"{_f2(r['t_peak2'])} | - | - | - | - |")
    lines += ["", "## Energy and walls", "",
              "In % of E0, as `validate dambreak` gives them (docs/physics.md 3.4.2): the largest rise of E - E0 less "
              "the -v div v term's own work, the largest |closure error|, the largest cumulative work of the walls; "
              "particles lost, the most fluid particles inside a wall at a sample, the deepest any was, in dx.", "",
              "| entry | H/dx | rise | closure | walls | lost | in walls | deepest [dx] | steps | wall time [s] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['label']} | {r['H_over_dx']:.0f} | {r['max_dE_pct']:.3f} | {r['max_closure_pct']:.3f} | "
                     f"{r['max_walls_pct']:.3f} | {r['n_lost']} | {r['n_in_wall_max']} | {r['max_wall_depth_dx']:.2f}"
                     f" | {r['steps']} | {r['wall_s']:.1f} |")
    lines += ["", "Figures: [P1](p1.png), [wall gaps](gaps.png), [run-up](runup.png), [energy](energy.png)", ""]
    return "\n".join(lines)


def _dx_panels(runs):
    return sorted({r["dx"] for r in runs}, reverse=True)


def plot_p1(path: Path, runs) -> None:
    """P1 against t*: the experiment (markers), Marrone et al.'s curves (greys), every run's moving mean (a
    line); one panel a dx."""
    from .reference import P1_SMOOTH, load_buchner_p1, load_marrone_p1, moving_mean
    plt = pyplot()
    dxs = _dx_panels(runs)
    fig, axes = plt.subplots(len(dxs), 1, figsize=(9.0, 4.2 * len(dxs)), squeeze=False, sharex=True)
    te, pe = load_buchner_p1()
    marrone = load_marrone_p1()
    for ax, dx in zip(axes[:, 0], dxs):
        for key, (t, p) in marrone.items():
            c, ls = MARRONE_STYLES[key]
            ax.plot(t, p, ls, color=c, lw=1.2, label=MARRONE_LABELS[key])
        ax.plot(te, pe, "ko", mfc="none", ms=4.5, label="Buchner 2002 (experiment)")
        for r in (q for q in runs if q["dx"] == dx):
            t = np.asarray(r["series"]["t_star"], float)
            if t.size:
                ax.plot(t, moving_mean(t, r["series"]["P1"], t, P1_SMOOTH), "-", color=_colour(r, runs), lw=1.3,
                        label=f"{r['label']}{_status_note(r)}")
        hdx = runs[[q["dx"] for q in runs].index(dx)]["H_over_dx"]
        ax.set_title(f"P1 on the far wall, y = 0.2 H: dx = {1000 * dx:g} mm (H/{hdx:.0f}); runs: moving mean over "
                     f"{P1_SMOOTH:g} in t*", fontsize=10)
        ax.set_xlim(1.5, 7.3)
        ax.set_ylim(-0.1, 1.3)
        ax.set_ylabel("P1 = p / (rho g H)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", ncol=2)
    axes[-1, 0].set_xlabel("t* = t sqrt(g/H)")
    fig.tight_layout()
    save_figure(fig, path)


def _plot_lines(path: Path, runs, panels, ylabel_of, title: str, window=None) -> None:
    """One panel per (key, title) of panels; every run a line (colour: entry, style: dx) against t*."""
    plt = pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(8.0, 3.6 * len(panels)), squeeze=False, sharex=True)
    sty = _styles(runs)
    for ax, (get, sub) in zip(axes[:, 0], panels):
        if window is not None:
            ax.axvspan(*window, color="0.92", zorder=0)
        for r in runs:
            t, v = get(r)
            ax.plot(t, v, sty[r["dx"]], color=_colour(r, runs), lw=1.2,
                    label=f"{r['label']}  H/{r['H_over_dx']:.0f}{_status_note(r)}")
        ax.set_title(sub, fontsize=10)
        ax.set_ylabel(ylabel_of(sub))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", ncol=2)
    axes[-1, 0].set_xlabel("t* = t sqrt(g/H)")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, path)


def plot_gaps(path: Path, runs) -> None:
    panels = [(lambda r: (r["gaps"]["t_star"], r["gaps"]["bed"]), "lowest fluid layer over the bed"),
              (lambda r: (r["gaps"]["t_star"], r["gaps"]["far"]), "nearest fluid to the far wall's face")]
    _plot_lines(path, runs, panels, lambda _: "gap [dx]  (0.5: a lattice at rest)",
                "Wall gaps (medians along the wall; shaded: the time mean's window t* in [3, 7])", GAP_WINDOW)


def plot_runup(path: Path, runs) -> None:
    panels = [(lambda r: (r["series"]["t_star"], r["series"]["runup"]), "run-up on the far wall")]
    _plot_lines(path, runs, panels, lambda _: "connected water height at the far wall / H",
                "Run-up on the far wall")
