"""Martin & Moyce (1952) dam-break measurements and comparison with a run (physics.md 5.2).

Non-dimensional forms for n^2 = 2 (column a wide, 2a high):
    front:  Z = x_front / a,       T   = t sqrt(2 g / a)
    height: H = y_top / (2 a),     tau = t sqrt(g / a)
"""
from __future__ import annotations

from importlib import resources

import numpy as np

CITATION = ("Martin, J.C. & Moyce, W.J. (1952) An experimental study of the collapse of liquid columns "
            "on a rigid horizontal plane. Phil. Trans. R. Soc. Lond. A 244, 312-324 "
            "(Table 2: surge front; Table 6: residual column height; n^2 = 2).")
FRONT_FILE = "martin_moyce_1952_front.csv"
HEIGHT_FILE = "martin_moyce_1952_height.csv"
COLUMN_ASPECT = 2.0  # n^2 = height / width of the column
Z_MAX = 4.0  # the far wall of a 4a tank
TAU_MAX = 4.2  # the wave reflected from the far wall reaches the column later (see the CSV)
SHIFT_RANGE = (-0.5, 1.0)  # searched time shift, in units of T (or tau)
SHIFT_COARSE_STEP = 0.005
SHIFT_FINE_POINTS = 201  # refinement grid over +- one coarse step
SHIFT_MIN_FRACTION = 0.5  # a shift must keep at least half the unshifted points ...
SHIFT_MIN_POINTS = 2  # ... and at least 2, so that it cannot win by dropping the hard ones
RANGE_TOL = 1e-9  # slack on the ends of the simulated range (round-off of t -> T)


def _load(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Two numeric columns of a packaged CSV; '#' lines are comments, the first other line the header."""
    text = resources.files("app").joinpath("data", name).read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=float)
    return rows[:, 0].copy(), rows[:, 1].copy()


def load_front() -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) of the surge front, Martin & Moyce Table 2."""
    return _load(FRONT_FILE)


def load_height() -> tuple[np.ndarray, np.ndarray]:
    """(tau, H) of the residual column height, Martin & Moyce Table 6."""
    return _load(HEIGHT_FILE)


def to_front_nondim(t, x_front, a: float, g: float) -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) = (t sqrt(2 g / a), x_front / a)."""
    t, x = np.asarray(t, dtype=float), np.asarray(x_front, dtype=float)
    return t * np.sqrt(COLUMN_ASPECT * g / a), x / a


def to_height_nondim(t, height, a: float, g: float) -> tuple[np.ndarray, np.ndarray]:
    """(tau, H) = (t sqrt(g / a), height / (2 a))."""
    t, y = np.asarray(t, dtype=float), np.asarray(height, dtype=float)
    return t * np.sqrt(g / a), y / (COLUMN_ASPECT * a)


def _rms_at_shift(ts, zs, te, ze, shift: float) -> tuple[float, int]:
    """RMS of z_sim(te - shift) - ze over the te - shift inside [ts_0, ts_-1] (linear interpolation)."""
    tq = te - shift
    inside = (tq >= ts[0] - RANGE_TOL) & (tq <= ts[-1] + RANGE_TOL)
    n = int(np.count_nonzero(inside))
    if n == 0:
        return float("nan"), 0
    d = np.interp(tq[inside], ts, zs) - ze[inside]
    return float(np.sqrt(np.mean(d * d))), n


def _compare(ts, zs, te, ze) -> dict:
    """rms, n_points at zero shift; shift (positive: the simulation leads) minimising the RMS, rms_shifted."""
    ts, zs = np.asarray(ts, dtype=float).ravel(), np.asarray(zs, dtype=float).ravel()
    ok = np.isfinite(ts) & np.isfinite(zs)
    ts, zs = ts[ok], zs[ok]
    order = np.argsort(ts, kind="stable")  # time is the monotone axis, whatever z does
    ts, zs = ts[order], zs[order]
    nan = float("nan")
    if ts.size == 0:
        return {"rms": nan, "n_points": 0, "shift": nan, "rms_shifted": nan, "n_points_shifted": 0}
    rms, n = _rms_at_shift(ts, zs, te, ze, 0.0)
    n_min = max(SHIFT_MIN_POINTS, int(np.ceil(SHIFT_MIN_FRACTION * n)))

    def objective(s):
        r, m = _rms_at_shift(ts, zs, te, ze, s)
        return r if m >= n_min else np.inf

    lo, hi = SHIFT_RANGE
    coarse = np.linspace(lo, hi, int(round((hi - lo) / SHIFT_COARSE_STEP)) + 1)
    best = coarse[int(np.argmin([objective(s) for s in coarse]))]
    fine = np.linspace(max(lo, best - SHIFT_COARSE_STEP), min(hi, best + SHIFT_COARSE_STEP), SHIFT_FINE_POINTS)
    fine_vals = [objective(s) for s in fine]
    if not np.isfinite(np.min(fine_vals)):
        return {"rms": rms, "n_points": n, "shift": nan, "rms_shifted": nan, "n_points_shifted": 0}
    shift = float(fine[int(np.argmin(fine_vals))])
    rms_shifted, n_shifted = _rms_at_shift(ts, zs, te, ze, shift)
    return {"rms": rms, "n_points": n, "shift": shift, "rms_shifted": rms_shifted, "n_points_shifted": n_shifted}


def compare_front(t, x_front, a: float, g: float, z_max: float = Z_MAX) -> dict:
    """Simulated front against Table 2 in (T, Z), experiment points with Z <= z_max.

    rms = sqrt(mean (Z_sim(T_i) - Z_i)^2) over the T_i inside the simulated time
    range; shift = dT minimising the RMS of Z_sim(T_i - dT) - Z_i over [-0.5, 1.0]
    (positive: the simulation leads, the experiment lags; coarse grid, then a
    fine one), over the T_i - dT inside the range, at least half as many as
    n_points; rms_shifted at that dT; n_points / n_points_shifted the points used.
    """
    T, Z = to_front_nondim(t, x_front, a, g)
    te, ze = load_front()
    keep = ze <= z_max
    return _compare(T, Z, te[keep], ze[keep])


def compare_height(t, height, a: float, g: float, tau_max: float = TAU_MAX) -> dict:
    """Simulated column height against Table 6 in (tau, H), experiment points with tau <= tau_max.

    Same keys and sign convention as compare_front, the shift in units of tau.
    """
    tau, H = to_height_nondim(t, height, a, g)
    te, he = load_height()
    keep = te <= tau_max
    return _compare(tau, H, te[keep], he[keep])
