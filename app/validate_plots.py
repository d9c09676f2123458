"""The dam-break validations' plots (`sph-app validate`: app/validate.py, app/validate_pressure.py): the front and
the column height against Martin & Moyce (1952), the energy budgets, the front's convergence in dx, and the
colours and line styles every validation plot shares (colour: the entry's method or variant, style: its dx)."""
from __future__ import annotations

from pathlib import Path

from .colours import METHOD_COLOURS, VARIANT_COLOURS, pyplot
from .fileio import save_figure

DX_STYLES = ("-", "--", ":", "-.")


def _styles(runs):
    dxs = sorted({r["dx"] for r in runs}, reverse=True)
    return {r["dx"]: DX_STYLES[dxs.index(r["dx"]) % len(DX_STYLES)] for r in runs}


def _res_title(runs) -> str:
    dxs = sorted({r["dx"] for r in runs}, reverse=True)
    return ", ".join(f"{1000 * d:g}" for d in dxs) + " mm"


def _colour(r, runs):
    """The method's colour for a plain entry; entries with keys of their own take VARIANT_COLOURS in turn."""
    labels = list(dict.fromkeys(q["label"] for q in runs))
    if r["label"] == r["method"]:
        return METHOD_COLOURS.get(r["method"])
    variants = [lab for lab in labels if "+" in lab]
    return VARIANT_COLOURS[variants.index(r["label"]) % len(VARIANT_COLOURS)]


def _status_note(r) -> str:
    return f"  ({r['status']} at t = {r['t_reached']:.2f} s)" if r["status"] != "completed" else ""


def _plot_series(path: Path, runs, experiment, series: str, nondim, label: str, xlim, ylim, xlabel: str,
                 ylabel: str, title: str, legend: str, mark=None) -> None:
    """The experiment as markers and every run as a line (colour: method, style: dx)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    ax.plot(*experiment, "ko", mfc="none", ms=6, label=label)
    sty = _styles(runs)
    for r in runs:
        x, y = nondim(r["series"]["t"], r["series"][series], r["a"], r["g"])
        lab = f"{r['label']}  dx = {1000 * r['dx']:g} mm" + _status_note(r)
        ax.plot(x, y, sty[r["dx"]], color=_colour(r, runs), lw=1.4, label=lab)
    if mark is not None:
        mark(ax)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title} (dx = {_res_title(runs)}{'; far wall Z = 4' if series == 'front_x' else ''})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc=legend)
    fig.tight_layout()
    save_figure(fig, path)


def plot_front(path: Path, runs) -> None:
    from .reference import load_front, to_front_nondim
    _plot_series(path, runs, load_front(), "front_x", to_front_nondim, "Martin & Moyce 1952 (Table 2)", (0, 4.5),
                 (0.8, 4.3), "T = t sqrt(2g/a)", "Z = x_front / a", "Dam break: surge front", "upper left",
                 lambda ax: ax.axhline(4.0, color="0.6", lw=0.8, ls=":"))


def plot_height(path: Path, runs) -> None:
    from .reference import TAU_MAX, load_height, to_height_nondim

    def mark(ax):
        ax.axvline(TAU_MAX, color="0.6", lw=0.8, ls=":")
        ax.text(TAU_MAX - 0.05, 0.02, "RMS up to here", fontsize=8, color="0.4", ha="right", va="bottom")

    _plot_series(path, runs, load_height(), "column_height", to_height_nondim, "Martin & Moyce 1952 (Table 6)",
                 (0, 8.5), (0, 1.05), "tau = t sqrt(g/a)", "H = y_top / 2a  (at the left wall)",
                 "Dam break: residual column height", "upper right", mark)


def plot_energy(path: Path, runs) -> None:
    """energy.png: the budget of every entry at the finest dx (app.energyplot)."""
    from .energyplot import plot_budgets
    finest = min(r["dx"] for r in runs)
    plot_budgets(path, [r for r in runs if r["dx"] == finest],
                 f"Energy budget, dam break dx = {1000 * finest:g} mm")


def plot_convergence(path: Path, runs) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for m in dict.fromkeys(r["label"] for r in runs):
        rs = sorted((r for r in runs if r["label"] == m), key=lambda r: r["dx"])
        dx = [1000 * r["dx"] for r in rs]
        c = _colour(rs[0], runs)
        ax.plot(dx, [r["rms_Z"] for r in rs], "o-", color=c, label=f"{m}: rms Z")
        ax.plot(dx, [r["rms_Z_shifted"] for r in rs], "s--", color=c, mfc="none", label=f"{m}: rms Z after time shift")
    ax.set_xscale("log")
    ax.set_xlabel("dx [mm]")
    ax.set_ylabel("RMS of Z - Z_exp")
    ax.set_title(f"Surge-front error against particle spacing (dx = {_res_title(runs)})")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
