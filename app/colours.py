"""The look shared by every picture sph-app makes: the |v| colour map, the greys, and the method labels.

Pure numpy, no Taichi and no Pillow, so that any renderer (the frame writer, the comparison video, the
window) can take its colours from here.
"""
from __future__ import annotations

import numpy as np

# Jet-like colour map of |v|: (position in [0, 1], R, G, B), linear in between
COLORMAP_POINTS = (
    (0.00, 0, 0, 255),      # blue: slow
    (0.25, 0, 255, 255),    # cyan
    (0.50, 0, 255, 0),      # green
    (0.75, 255, 255, 0),    # yellow
    (1.00, 255, 0, 0),      # red: fast (and everything above vmax)
)
SPEED_LABEL = "|v| [m/s]"  # the colour bar's title

BACKGROUND = (255, 255, 255)
WALL_GREY = (128, 128, 128)
SLIP_GREY = (170, 170, 170)
TEXT_COLOUR = (0, 0, 0)
TEXT_OUTLINE = (255, 255, 255)
SEPARATOR = (150, 150, 150)
DIVERGED_RED = (200, 0, 0)
EXPERIMENT_COLOUR = (200, 0, 200)  # magenta: not in the colour map
FROZEN_WHITE = 0.55  # a frozen (diverged) panel is blended this far towards white

# matplotlib colours of the methods in every plot
METHOD_COLOURS = {"sph": "tab:red", "xsph": "tab:blue", "present": "tab:green"}
# the validation plots' entries with keys of their own (METHOD+KEY=VALUE): the cycle without the methods' colours
VARIANT_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def colormap(values, vmax: float) -> np.ndarray:
    """(N,) scalars -> (N, 3) uint8 colours; 0 is blue, >= vmax red, NaN blue."""
    if not vmax > 0:
        raise ValueError(f"vmax must be > 0, got {vmax!r}")
    t = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0) / vmax, 0.0, 1.0)
    pts = np.asarray(COLORMAP_POINTS, dtype=np.float64)
    rgb = np.stack([np.interp(t, pts[:, 0], pts[:, c]) for c in (1, 2, 3)], axis=-1)
    return np.floor(rgb + 0.5).astype(np.uint8)


def run_label(method: str, cs=None, visc_mult=None, t=None, name: str | None = None, dt_fixed=None,
              diffusion: str | None = None) -> str:
    """'present   C_S = 0.10   visc x1   delta-SPH 0.1   t = 0.300 s': C_S is '-' for the methods that do not use
    it; diffusion is the density diffusion in use (solver.Params.diffusion_label)."""
    parts = [name or str(method)]
    if cs is not None:
        parts.append(f"C_S = {float(cs):.2f}" if method == "present" else "C_S = -")
    if visc_mult is not None:
        parts.append(f"visc x{float(visc_mult):g}")
    if diffusion is not None:
        parts.append(diffusion)
    if dt_fixed is not None:
        parts.append(f"dt = {float(dt_fixed):g} s fixed")
    if t is not None:
        parts.append(f"t = {float(t):.3f} s")
    return "   ".join(parts)


def snapshot_label(snap) -> str:
    """run_label of a solver Snapshot (its params and t)."""
    p = getattr(snap, "params", None) or {}
    return run_label(p.get("method", "?"), p.get("cs"), p.get("visc_mult_effective"), snap.t,
                     diffusion=p.get("density_diffusion"))


def params_label(params, name: str | None = None, t=None) -> str:
    """run_label of a solver.Params (with its fixed dt, if any)."""
    return run_label(params.method, params.cs, params.effective_visc_mult, t, name, params.dt_fixed,
                     diffusion=params.diffusion_label())


def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, no display)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt
