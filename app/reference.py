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


# ---------------------------------------------------------------- Buchner (2002): the pressure on the far wall

BUCHNER_CITATION = ("Buchner, B. (2002) Green Water on Ship-type Offshore Structures, PhD thesis, TU Delft: 2D dam "
                    "break, H = 0.6 m, column 2H wide, tank 5.366H long, pressure sensor P1 on the far wall at "
                    "y = 0.2 H (the geometry of Colagrossi & Landrini 2003, J. Comput. Phys. 191, 448-475); "
                    "digitised by TrixiParticles.jl.")
MARRONE_CITATION = ("Marrone, S., Antuono, M., Colagrossi, A., Colicchio, G., Le Touze, D. & Graziani, G. (2011) "
                    "delta-SPH model for simulating violent impact flows. Comput. Methods Appl. Mech. Engrg. 200, "
                    "1526-1542: P1 with delta-SPH at H/dx = 40, 80, 320; digitised by TrixiParticles.jl.")
BUCHNER_FILE = "buchner_2002_p1.csv"
MARRONE_FILE = "marrone_2011_delta_sph_p1.csv"
MARRONE_COLUMNS = ("h40", "h80", "h320")  # H / dx of Marrone et al.'s curves
P1_HEIGHT = 0.2  # the sensor's height on the far wall, in H
P1_TANK_LENGTH = 5.366  # the tank's length, in H
P1_COLUMN_WIDTH = 2.0  # the column's width, in H
# the P1 metric (p1_summary), in t* = t sqrt(g/H): the moving mean's width and the windows
P1_SMOOTH = 0.1
P1_WINDOW = (2.0, 7.0)  # after the impact (t* ~ 2.4) to the end of the run
P1_WINDOW_EARLY = (2.0, 5.5)  # before the plunging wave's second impact (t* ~ 5.8)
P1_MEAN_WINDOW = (3.0, 5.0)  # the quasi-steady load between the two impacts
P1_PEAK_WINDOW = (2.0, 3.5)  # the first impact's peak (the experiment's at t* = 2.77)
P1_PEAK2_WINDOW = (5.5, 7.0)  # the second impact's peak (the experiment's at t* = 5.8)
P1_PEAK_GRID = 0.001  # the smoothed signal's peak is searched on a grid of this step in t*


def _load_table(name: str) -> tuple[list[str], np.ndarray]:
    """The header and the numeric rows of a packaged CSV ('#' lines are comments)."""
    text = resources.files("app").joinpath("data", name).read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    header = [c.strip() for c in lines[0].split(",")]
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=float)
    return header, rows


def load_buchner_p1() -> tuple[np.ndarray, np.ndarray]:
    """(t*, P1) of the experiment: t* = t sqrt(g/H), P1 = p / (rho g H) (Buchner 2002)."""
    return _load(BUCHNER_FILE)


def load_marrone_p1() -> dict:
    """{'h40': (t*, P1), 'h80': ..., 'h320': ...}: Marrone et al. (2011)'s delta-SPH P1 at H/dx = 40, 80, 320."""
    header, rows = _load_table(MARRONE_FILE)
    return {c: (rows[:, 0].copy(), rows[:, header.index(c)].copy()) for c in MARRONE_COLUMNS}


def to_p1_nondim(t, p, H: float, g: float, rho0: float) -> tuple[np.ndarray, np.ndarray]:
    """(t*, P1) = (t sqrt(g/H), p / (rho0 g H))."""
    t, p = np.asarray(t, dtype=float), np.asarray(p, dtype=float)
    return t * np.sqrt(g / H), p / (rho0 * g * H)


def _clean(ts, ys) -> tuple[np.ndarray, np.ndarray]:
    """Finite samples sorted by time, one sample per time (the last of equal times)."""
    ts, ys = np.asarray(ts, dtype=float).ravel(), np.asarray(ys, dtype=float).ravel()
    ok = np.isfinite(ts) & np.isfinite(ys)
    ts, ys = ts[ok], ys[ok]
    order = np.argsort(ts, kind="stable")
    ts, ys = ts[order], ys[order]
    if ts.size > 1:
        last = np.append(np.diff(ts) > 0, True)
        ts, ys = ts[last], ys[last]
    return ts, ys


def _integral(ts, ys, q) -> np.ndarray:
    """F(q) = integral from ts[0] to q of the piecewise-linear interpolant of (ts, ys), exact; q clipped to the
    range."""
    q = np.clip(np.asarray(q, dtype=float), ts[0], ts[-1])
    if ts.size == 1:
        return np.zeros_like(q)
    dt = np.diff(ts)
    F = np.concatenate([[0.0], np.cumsum(0.5 * (ys[1:] + ys[:-1]) * dt)])
    k = np.clip(np.searchsorted(ts, q, side="right") - 1, 0, ts.size - 2)
    s = q - ts[k]
    slope = (ys[k + 1] - ys[k]) / dt[k]
    return F[k] + ys[k] * s + 0.5 * slope * s * s


def moving_mean(ts, ys, q, width: float = P1_SMOOTH) -> np.ndarray:
    """The centred moving mean of a signal at the times q: (1/w) times the integral of the signal's
    piecewise-linear interpolant over [q - w/2, q + w/2], the window clipped to the signal's time range (the mean
    over the part inside); nan at a q outside the range. For evenly spaced samples this is the boxcar mean of the
    samples within w/2 (up to the half-weights of the two end samples), and it leaves a linear signal unchanged
    where the whole window lies inside the range."""
    ts, ys = _clean(ts, ys)
    q = np.atleast_1d(np.asarray(q, dtype=float))
    out = np.full(q.shape, np.nan)
    if ts.size == 0:
        return out
    inside = (q >= ts[0] - RANGE_TOL) & (q <= ts[-1] + RANGE_TOL)
    lo = np.clip(q[inside] - 0.5 * width, ts[0], ts[-1])
    hi = np.clip(q[inside] + 0.5 * width, ts[0], ts[-1])
    span = hi - lo
    mean = np.interp(q[inside], ts, ys)  # a single sample (or zero width): the value itself
    ok = span > 0
    mean[ok] = (_integral(ts, ys, hi[ok]) - _integral(ts, ys, lo[ok])) / span[ok]
    out[inside] = mean
    return out


def p1_rms(ts, ps, window=P1_WINDOW, reference=None, width: float = P1_SMOOTH) -> tuple[float, int]:
    """(RMS, n): the RMS of moving_mean(signal, width)(t_i) - P1_i over the reference points (t_i, P1_i) with t_i
    in the window (both ends included) and inside the signal's time range, and their number; (nan, 0) without
    any. reference: (t*, P1) arrays, default the experiment (load_buchner_p1); ts, ps: the signal in t*, P1."""
    te, pe = load_buchner_p1() if reference is None else (np.asarray(reference[0], float),
                                                          np.asarray(reference[1], float))
    ts, ps = _clean(ts, ps)
    if ts.size == 0:
        return float("nan"), 0
    keep = (te >= window[0]) & (te <= window[1]) & (te >= ts[0] - RANGE_TOL) & (te <= ts[-1] + RANGE_TOL)
    if not keep.any():
        return float("nan"), 0
    d = moving_mean(ts, ps, te[keep], width) - pe[keep]
    return float(np.sqrt(np.mean(d * d))), int(np.count_nonzero(keep))


def window_mean(ts, ys, window=P1_MEAN_WINDOW) -> float:
    """The time mean of the signal's piecewise-linear interpolant over the window; nan unless the signal covers
    the whole window."""
    ts, ys = _clean(ts, ys)
    lo, hi = window
    if ts.size < 2 or ts[0] > lo + RANGE_TOL or ts[-1] < hi - RANGE_TOL:
        return float("nan")
    F = _integral(ts, ys, np.array([lo, hi]))
    return float((F[1] - F[0]) / (hi - lo))


def smoothed_peak(ts, ys, window=P1_PEAK_WINDOW, width: float = P1_SMOOTH) -> tuple[float, float]:
    """(value, t*) of the largest moving_mean(signal, width) on a grid of step P1_PEAK_GRID over the window (the
    part of it the signal covers); (nan, nan) where the signal does not reach the window."""
    ts, ys = _clean(ts, ys)
    if ts.size == 0:
        return float("nan"), float("nan")
    lo, hi = max(window[0], ts[0]), min(window[1], ts[-1])
    if hi < lo:
        return float("nan"), float("nan")
    q = np.linspace(lo, hi, max(2, int(round((hi - lo) / P1_PEAK_GRID)) + 1))
    m = moving_mean(ts, ys, q, width)
    k = int(np.nanargmax(m))
    return float(m[k]), float(q[k])


def p1_summary(ts, ps) -> dict:
    """The P1 numbers of one signal (t*, P1) against the experiment:
    rms_P1 / n_P1 over P1_WINDOW and rms_P1_early / n_P1_early over P1_WINDOW_EARLY (p1_rms), mean_P1 over
    P1_MEAN_WINDOW (window_mean of the raw signal), peak_P1 / t_peak over P1_PEAK_WINDOW and peak2_P1 / t_peak2
    over P1_PEAK2_WINDOW (smoothed_peak)."""
    rms, n = p1_rms(ts, ps, P1_WINDOW)
    rms_e, n_e = p1_rms(ts, ps, P1_WINDOW_EARLY)
    peak, t_peak = smoothed_peak(ts, ps, P1_PEAK_WINDOW)
    peak2, t_peak2 = smoothed_peak(ts, ps, P1_PEAK2_WINDOW)
    return {"rms_P1": rms, "n_P1": n, "rms_P1_early": rms_e, "n_P1_early": n_e,
            "mean_P1": window_mean(ts, ps, P1_MEAN_WINDOW), "peak_P1": peak, "t_peak": t_peak,
            "peak2_P1": peak2, "t_peak2": t_peak2}
