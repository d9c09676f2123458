"""The benches' plots (sph-app bench): throughput and wall seconds against the particle count with the phases'
cost, accuracy against cost, and the stability map."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from solver.schema import METHODS

from .colours import METHOD_COLOURS, pyplot
from .fileio import save_figure



def _save(fig, path: Path):
    save_figure(fig, path, bbox_inches="tight")

# a pressure solver's look: WCSPH as before, DFSPH with open markers and dotted lines
PRESSURE_STYLE = {"wcsph": {}, "dfsph": {"markerfacecolor": "none"}}


def _pressure_of(r) -> str:
    return r.get("pressure") or "wcsph"


def speed(path, rows, phases):
    plt = pyplot()
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.6))
    colours = METHOD_COLOURS
    for dim, style in ((2, "o-"), (3, "s--")):
        for m in METHODS:
            for pr, kw in PRESSURE_STYLE.items():
                rr = sorted((r for r in rows if r["dim"] == dim and r["method"] == m and _pressure_of(r) == pr),
                            key=lambda r: r["n_fluid"])
                if not rr:
                    continue
                n = [r["n_fluid"] for r in rr]
                err = rr[0].get("dfsph_density_error")
                label = f"{m} {dim}D" + ("" if pr == "wcsph" else f" {pr}" + (f" {err:g} %" if err else ""))
                fmt = style if pr == "wcsph" else style[0] + ":"
                ax1.loglog(n, [r["particle_steps_per_s"] for r in rr], fmt, color=colours[m], label=label, **kw)
                ax2.loglog(n, [r["wall_s_per_sim_s"] for r in rr], fmt, color=colours[m], label=label, **kw)
    ax1.set_xlabel("fluid particles")
    ax1.set_ylabel("particle-steps per second")
    ax1.set_title("throughput (compile excluded)")
    ax2.set_xlabel("fluid particles")
    ax2.set_ylabel("wall seconds per simulated second")
    ax2.set_title("what a user waits for")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    names = [k for k in ("prepass", "forces", "update", "sort", "render") if k in phases]
    ax3.bar(names, [phases[k] for k in names], color="0.5")
    ax3.set_ylabel("ms per step (render: per frame)")
    method, n = phases.get("method", "present"), phases.get("n_fluid", "?")
    ax3.set_title(f"cost per phase, {method}, 2D, {n} fluid particles")
    fig.tight_layout()
    _save(fig, path)

def accuracy(path, rows, t_end):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.8))
    colours = METHOD_COLOURS
    for m in METHODS:
        for pr, marker in (("wcsph", "o"), ("dfsph", "s")):
            rr = sorted((r for r in rows if r["method"] == m and _pressure_of(r) == pr), key=lambda r: r["wall_s"])
            if not rr:
                continue
            name = m if pr == "wcsph" else f"{m} {pr}"
            kw = PRESSURE_STYLE[pr]
            ax.semilogx([r["wall_s"] for r in rr], [r["rms_Z"] for r in rr], f"{marker}-", color=colours[m],
                        label=f"{name} raw", **kw)
            ax.semilogx([r["wall_s"] for r in rr], [r["rms_Z_shifted"] for r in rr], f"{marker}:", color=colours[m],
                        alpha=0.6, label=f"{name} after time shift", **kw)
            for r in rr:
                ax.annotate(f"{1000 * r['dx']:g} mm", (r["wall_s"], r["rms_Z"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
    ax.set_xlabel(f"wall seconds for t = 0 .. {t_end:g} s")
    ax.set_ylabel("RMS error of Z = x_front / a (Martin & Moyce, Z < 4)")
    ax.set_title("Dam break: accuracy against cost")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)

def stability(path, rows, methods, deltas, viscs, dxs, t_end):
    plt = pyplot()
    lines = [(m, d) for m in methods for d in deltas]  # a row per method and delta-SPH coefficient
    fig, axes = plt.subplots(1, len(dxs), figsize=(4.6 * len(dxs) + 2, 0.55 * len(lines) + 1.6), squeeze=False)
    for ax, dx in zip(axes[0], dxs):
        grid = np.full((len(lines), len(viscs)), np.nan)  # t reached / t_end of the diverged cells
        for r in rows:
            if r["dx"] == dx and r["status"] != "survived":
                grid[lines.index((r["method"], r["delta_sph"])), viscs.index(r["visc_mult"])] = r["t_reached"] / t_end
        im = ax.imshow(grid, cmap="YlOrRd_r", vmin=0, vmax=1, aspect="auto")
        for i, (m, d) in enumerate(lines):
            for j, v in enumerate(viscs):
                r = next((r for r in rows if r["dx"] == dx and r["method"] == m and r["delta_sph"] == d
                          and r["visc_mult"] == v), None)
                if r is None:
                    continue
                if r["status"] == "survived":
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color="tab:green"))
                    ax.text(j, i, "survived", ha="center", va="center", fontsize=8, color="white")
                else:
                    ax.text(j, i, f"{r['t_reached']:.2f} s", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(viscs)), [f"x{v:g}" for v in viscs])
        ax.set_yticks(range(len(lines)), [f"{m}, delta-SPH {d:g}" if d else f"{m}, no diffusion" for m, d in lines])
        ax.set_xlabel("viscosity multiplier")
        ax.set_title(f"dx = {1000 * dx:g} mm: to t = {t_end:g} s")
    fig.colorbar(im, ax=axes[0].tolist(), label="diverged: t reached / t_end (green: survived)")
    _save(fig, path)
