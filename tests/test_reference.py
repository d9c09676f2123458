"""app.reference: packaged Martin & Moyce data, non-dimensional forms, comparison with a run."""
import math

import numpy as np
import pytest

from app.reference import (CITATION, compare_front, compare_height, load_front, load_height, to_front_nondim,
                           to_height_nondim)

A, G = 0.146, 9.81
SHIFT = 0.2


def test_load_front_rows_and_ends():
    T, Z = load_front()
    assert len(T) == len(Z) == 15
    assert (T[0], Z[0]) == (0.41, 1.11)
    assert (T[-1], Z[-1]) == (3.33, 4.11)
    assert np.all(np.diff(T) > 0)


def test_load_height_rows_and_ends():
    tau, H = load_height()
    assert len(tau) == len(H) == 17
    assert (tau[0], H[0]) == (0.56, 0.94)
    assert (tau[-1], H[-1]) == (7.40, 0.06)
    assert "Martin" in CITATION and "1952" in CITATION


def test_nondim_scales_match_the_csv_notes():
    # CSV comments, a = 0.146 m: t = 0.08626 T s, x = 0.146 Z m; t = 0.12199 tau s, y = 0.292 H m
    T, Z = to_front_nondim(0.08626, 0.146, A, G)
    assert T == pytest.approx(1.0, rel=1e-4) and Z == pytest.approx(1.0)
    tau, H = to_height_nondim(0.12199, 0.292, A, G)
    assert tau == pytest.approx(1.0, rel=1e-4) and H == pytest.approx(1.0)


def _front_series(T, Z):
    """(t, x_front) of a run whose non-dimensional front is (T, Z)."""
    return np.asarray(T) / math.sqrt(2 * G / A), np.asarray(Z) * A


def _hand_rms_of_shifted(T, Z, shift):
    """RMS of Z_sim(T_j) - Z_j, Z_sim the polyline through (T_i - shift, Z_i), by an explicit loop."""
    Ts = [t - shift for t in T]
    sq = []
    for tj, zj in zip(T, Z):
        if not Ts[0] <= tj <= Ts[-1]:
            continue
        for i in range(len(Ts) - 1):
            if Ts[i] <= tj <= Ts[i + 1]:
                w = (tj - Ts[i]) / (Ts[i + 1] - Ts[i])
                sq.append((Z[i] + w * (Z[i + 1] - Z[i]) - zj) ** 2)
                break
    return math.sqrt(sum(sq) / len(sq)), len(sq)


def test_compare_front_recovers_a_time_shift():
    T, Z = load_front()
    keep = Z <= 4.0
    T, Z = list(T[keep]), list(Z[keep])
    assert len(T) == 14
    # the run leads the experiment by dT = SHIFT: Z_sim(T) = Z_exp(T + SHIFT)
    t, x = _front_series(np.array(T) - SHIFT, Z)
    res = compare_front(t, x, A, G)
    hand, n_hand = _hand_rms_of_shifted(T, Z, SHIFT)
    assert n_hand == 12  # T_exp > 3.11 - 0.2 fall outside the run
    assert hand == pytest.approx(0.23646, abs=1e-5)
    assert res["n_points"] == n_hand
    assert res["rms"] == pytest.approx(hand, rel=1e-9)
    assert res["shift"] == pytest.approx(SHIFT, abs=0.01)
    assert res["rms_shifted"] < 1e-3
    assert res["n_points_shifted"] == 14


def test_compare_front_constant_offset_and_unsorted_input():
    T, Z = load_front()
    keep = Z <= 4.0
    t, x = _front_series(T[keep], Z[keep] + 0.1)
    order = np.random.default_rng(0).permutation(len(t))
    res = compare_front(t[order], x[order], A, G)
    assert res["rms"] == pytest.approx(0.1, rel=1e-9)
    assert res["n_points"] == 14
    assert res["rms_shifted"] <= res["rms"] + 1e-12


def test_compare_front_skips_missing_values_and_empty_run():
    T, Z = load_front()
    t, x = _front_series(T[:5], Z[:5])
    x = list(x) + [None]
    t = list(t) + [t[-1] + 1.0]
    res = compare_front(t, x, A, G)
    assert res["n_points"] == 5 and res["rms"] == pytest.approx(0.0, abs=1e-12)
    empty = compare_front([], [], A, G)
    assert empty["n_points"] == 0 and math.isnan(empty["rms"])


def test_compare_height_shift_and_offset():
    tau, H = load_height()
    keep = tau <= 4.2
    tau, H = tau[keep], H[keep]
    assert len(tau) == 15
    scale = math.sqrt(G / A)
    res = compare_height(tau / scale, (H + 0.1) * 2 * A, A, G)
    assert res["rms"] == pytest.approx(0.1, rel=1e-9) and res["n_points"] == 15
    res = compare_height((tau - SHIFT) / scale, H * 2 * A, A, G)
    assert res["shift"] == pytest.approx(SHIFT, abs=0.01)
    assert res["rms_shifted"] < 1e-3
    assert res["rms"] > 0.01
