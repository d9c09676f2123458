"""app.validate: the error-metric wiring, a coarse dam-break validation, bad input."""
import csv
import math

import numpy as np
import pytest

from app.reference import load_front, load_height
from app.validate import CSV_COLUMNS, run_validation, sample_times, summarize
from app.validate_cli import main_validate

A, G = 0.146, 9.81
T_SCALE = math.sqrt(2 * G / A)  # T = t T_SCALE
TAU_SCALE = math.sqrt(G / A)  # tau = t TAU_SCALE


def _hand_rms(nodes_T, nodes_Z, T_exp, Z_exp):
    """RMS of the polyline through (nodes_T, nodes_Z) minus Z_exp at the T_exp inside its range, by a loop."""
    sq = []
    for tj, zj in zip(T_exp, Z_exp):
        if not nodes_T[0] <= tj <= nodes_T[-1]:
            continue
        for i in range(len(nodes_T) - 1):
            if nodes_T[i] <= tj <= nodes_T[i + 1]:
                w = (tj - nodes_T[i]) / (nodes_T[i + 1] - nodes_T[i])
                sq.append((nodes_Z[i] + w * (nodes_Z[i + 1] - nodes_Z[i]) - zj) ** 2)
                break
    return math.sqrt(sum(sq) / len(sq)), len(sq)


def test_summary_matches_a_hand_computation():
    T, Z = load_front()
    keep = Z <= 4.0  # the far wall of the 4a tank: the 4.11 point is not compared
    T, Z = T[keep], Z[keep]
    tau, H = load_height()
    keepH = tau <= 4.2
    tau, H = tau[keepH], H[keepH]

    # 1. the simulated curves pass through the experiment points plus known offsets
    d = np.array([0.1, -0.05] * 8)[: len(T)]
    t_front = T / T_SCALE
    t_height = tau / TAU_SCALE
    # the summary takes one time axis: put both curves on the union of the node times
    t = np.union1d(t_front, t_height)
    x_front = A * np.interp(t * T_SCALE, T, Z + d)
    height = 2 * A * np.interp(t * TAU_SCALE, tau, H + 0.03)
    s = summarize(t, x_front, height, A, G)
    assert s["n_Z"] == len(T) == 14 and s["n_H"] == len(tau) == 15
    assert s["rms_Z"] == pytest.approx(math.sqrt(np.mean(d ** 2)), rel=1e-9)  # = sqrt((0.1^2 + 0.05^2) / 2)
    assert s["rms_Z"] == pytest.approx(math.sqrt((0.01 + 0.0025) / 2), rel=1e-9)
    assert s["rms_H"] == pytest.approx(0.03, rel=1e-9)
    assert s["rms_Z_shifted"] <= s["rms_Z"] + 1e-12 and s["rms_H_shifted"] <= s["rms_H"] + 1e-12

    # 2. a simulation that leads the experiment by dT = 0.2 (reaches each Z earlier)
    t_lead = (T - 0.2) / T_SCALE
    s = summarize(t_lead, Z * A, np.full_like(t_lead, 2 * A), A, G)
    hand, n = _hand_rms(T - 0.2, Z, T, Z)
    assert s["n_Z"] == n
    assert s["rms_Z"] == pytest.approx(hand, rel=1e-9)
    assert s["shift_T"] == pytest.approx(0.2, abs=1e-3)
    assert s["rms_Z_shifted"] < 1e-3
    # H stays 1: the residual height error over the compared points inside the (short) range, by hand
    inside = tau <= t_lead[-1] * TAU_SCALE + 1e-9
    assert s["rms_H"] == pytest.approx(math.sqrt(np.mean((1.0 - H[inside]) ** 2)), rel=1e-9)


def test_sample_times_hit_the_snapshot_instants():
    ts = sample_times(1.0, 0.005)
    assert ts[0] == 0.0 and ts[-1] == 1.0 and len(ts) == 201
    for k in range(1, 11):
        assert round(0.1 * k, 10) in ts
    assert np.all(np.diff(ts) > 0)
    assert sample_times(0.33, 0.1) == [0.0, 0.1, 0.2, 0.3, 0.33]  # 3 x 0.1 != 0.3: the snapshot instant wins


@pytest.mark.slow
def test_coarse_validation_all_methods(tmp_path):
    """dx = 0.0073 m (the paper's), t_end = 0.3 s: the whole front record of Table 2 up to the far wall."""
    res = run_validation(methods=("sph", "xsph", "present"), dxs=(0.0073,), out_dir=tmp_path, t_end=0.3, quiet=True)
    runs = {r["method"]: r for r in res["runs"]}
    for m, r in runs.items():
        print(f"{m}: rms_Z {r['rms_Z']:.4f}  shift_T {r['shift_T']:+.4f}  rms_Z_shifted {r['rms_Z_shifted']:.4f}  "
              f"rms_H {r['rms_H']:.4f}  wall {r['wall_s']:.1f} s  steps {r['steps']}")
    # Regression guards, not accuracy claims. Measured with this code (CPU, f32; same with 4a and 8a walls):
    # raw rms_Z sph 0.193, xsph 0.188, present 0.213 (all lead the experiment by dT ~ 0.15-0.18,
    # rms after the shift about 0.05-0.06); the bounds are about 1.6 x those values.
    bounds = {"sph": 0.30, "xsph": 0.30, "present": 0.33}
    for m, bound in bounds.items():
        r = runs[m]
        assert r["status"] == "completed"
        assert r["n_Z"] == 14  # every Table 2 point with Z <= 4 lies inside T <= 0.3 sqrt(2g/a) = 3.48
        assert r["rms_Z"] < bound, (m, r["rms_Z"])
        assert r["rms_H"] < 0.05, (m, r["rms_H"])  # measured 0.008-0.012
        # the wall gaps every 0.05 s; 0.5 dx off the bed on the lattice start; their window (t* >= 3, t >= 0.52 s)
        # lies beyond 0.3 s, so no time mean
        assert r["gaps"]["t"] == pytest.approx([0.05 * k for k in range(7)], abs=1e-9)
        assert r["gaps"]["bed"][0] == pytest.approx(0.5, abs=1e-3)
        assert math.isnan(r["gap_bed"]) and math.isnan(r["gap_far"])

    with open(tmp_path / "validation.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        assert reader.fieldnames == CSV_COLUMNS
    assert [r["method"] for r in rows] == ["sph", "xsph", "present"]
    for r in rows:
        assert float(r["dx"]) == 0.0073 and int(r["n_fluid"]) == 800 and r["status"] == "completed"
        assert float(r["rms_Z"]) == pytest.approx(runs[r["method"]]["rms_Z"], rel=1e-5)
        assert int(r["steps"]) > 0 and float(r["wall_s"]) > 0
    for name in ("front.png", "height.png", "panels_sph.png", "panels_xsph.png", "panels_present.png",
                 "validation.json"):
        p = tmp_path / name
        assert p.is_file() and p.stat().st_size > 1000, name
    assert not (tmp_path / "convergence.png").exists()  # needs >= 3 distinct dx


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    out = str(tmp_path / "v")
    assert main_validate(["dambreak", "--methods", "sph,sphx", "--out", out]) == 2
    _one_line_error(capsys, "--methods", "sphx", "sph, xsph, present")
    assert main_validate(["dambreak", "--dx", "-0.001", "--out", out]) == 2
    _one_line_error(capsys, "--dx", "-0.001")
    assert main_validate(["dambreak", "--dx", "0.2", "--out", out]) == 2
    _one_line_error(capsys, "scene.dx", "0.2")
    assert main_validate(["dambreak", "--t-end", "soon", "--out", out]) == 2
    _one_line_error(capsys, "--t-end", "soon")
    assert main_validate(["tank_at_rest", "--out", out]) == 2
    _one_line_error(capsys, "preset", "tank_at_rest")
    assert main_validate(["nosuch", "--out", out]) == 2
    _one_line_error(capsys, "nosuch")
    assert main_validate(["dambreak"]) == 2  # argparse: --out is required
    _one_line_error(capsys, "--out")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "validation.csv").write_text("x\n")
    assert main_validate(["dambreak", "--out", str(tmp_path / "full")]) == 2
    _one_line_error(capsys, "--out", "--overwrite")
    assert not (tmp_path / "v").exists()  # nothing was written for bad input


def test_every_entry_of_a_plot_has_a_colour_of_its_own():
    """The plots tell the entries apart by colour (the line style is the dx): a method's own colour for a plain
    entry, and for METHOD+KEY=VALUE entries colours that no method has."""
    from matplotlib.colors import to_rgb

    from app.validate_plots import _colour
    labels = ["sph", "sph+delta_sph=0.1", "xsph", "xsph+delta_sph=0.1", "present", "present+delta_sph=0"]
    runs = [{"label": lab, "method": lab.split("+")[0]} for lab in labels]
    colours = [to_rgb(_colour(r, runs)) for r in runs]  # "C3" and "tab:red" are the same red
    assert len(set(colours)) == len(labels), colours
