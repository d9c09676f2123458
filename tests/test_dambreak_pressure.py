"""The Buchner (2002) pressure dam break: the P1 metric, the wall gaps, the preset, `validate dambreak_pressure`."""
import math

import numpy as np
import pytest

from app.metrics import runup_height, wall_gaps
from app.reference import (BUCHNER_CITATION, MARRONE_CITATION, load_buchner_p1, load_marrone_p1, moving_mean,
                           p1_rms, p1_summary, smoothed_peak, window_mean)

DX, H_SM = 0.01, 0.013


def lattice(nx, ny, dx=DX, x0=0.0, y0=0.0):
    """Cell-centred lattice [x0, x0 + nx dx] x [y0, y0 + ny dx], like solver.scene.lattice."""
    gx, gy = np.meshgrid(x0 + (np.arange(nx) + 0.5) * dx, y0 + (np.arange(ny) + 0.5) * dx, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


# ---------------------------------------------------------------- the reference data

def test_the_packaged_data_load_with_their_citations():
    t, p = load_buchner_p1()
    assert len(t) == 98 and (t[0], p[0]) == (2.02512, -0.01792) and np.all(np.diff(t) > 0)
    m = load_marrone_p1()
    assert set(m) == {"h40", "h80", "h320"}
    for tm, pm in m.values():
        assert len(tm) == len(pm) == 525 and np.all(np.diff(tm) > 0) and tm[0] < 2.01 and tm[-1] > 7.0
    assert "Buchner" in BUCHNER_CITATION and "Marrone" in MARRONE_CITATION
    from importlib import resources
    for name in ("buchner_2002_p1.csv", "marrone_2011_delta_sph_p1.csv"):
        head = resources.files("app").joinpath("data", name).read_text().splitlines()[0]
        assert head.startswith("#") and ("Buchner" in head or "Marrone" in head)


# ---------------------------------------------------------------- the P1 metric

def test_moving_mean_keeps_a_line_and_averages_a_step():
    t = np.linspace(0.0, 10.0, 2001)
    line = 0.3 + 0.2 * t
    q = np.array([1.0, 4.321, 9.9])
    assert moving_mean(t, line, q, 0.1) == pytest.approx(0.3 + 0.2 * q, abs=1e-12)
    # at the end of the range the window is clipped: the mean of the line over [9.95, 10]
    assert moving_mean(t, line, [10.0], 0.1)[0] == pytest.approx(0.3 + 0.2 * 9.975, abs=1e-12)
    assert np.isnan(moving_mean(t, line, [10.5], 0.1)[0])
    # unevenly spaced samples of a step: the mean is the share of the window above it
    ts = np.array([0.0, 0.3, 0.999999, 1.000001, 1.7, 3.0])
    ys = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    assert moving_mean(ts, ys, [0.98], 0.1)[0] == pytest.approx(0.3, abs=1e-5)


def test_p1_rms_is_zero_for_the_signal_itself_and_the_offset_for_a_shifted_one():
    # a reference that the moving mean leaves unchanged (a line), sampled like a simulation
    te = np.linspace(2.0, 7.0, 60)
    pe = 0.6 - 0.02 * te
    ts = np.linspace(0.0, 7.1, 1800)
    ps = 0.6 - 0.02 * ts
    rms, n = p1_rms(ts, ps, (2.0, 7.0), reference=(te, pe))
    assert rms == pytest.approx(0.0, abs=1e-12) and n == 60
    for c in (0.05, -0.13):
        rms, n = p1_rms(ts, ps + c, (2.0, 5.5), reference=(te, pe))
        assert rms == pytest.approx(abs(c), abs=1e-12) and n == np.count_nonzero(te <= 5.5)


def test_p1_rms_against_the_experiment_by_hand():
    te, pe = load_buchner_p1()
    ts = np.linspace(0.0, 7.0, 1733)
    c = 0.55
    rms, n = p1_rms(ts, np.full_like(ts, c))  # a constant signal: its moving mean is itself
    inside = (te >= 2.0) & (te <= 7.0)
    assert n == np.count_nonzero(inside) == 87
    assert rms == pytest.approx(math.sqrt(np.mean((c - pe[inside]) ** 2)), rel=1e-12)
    # a run that ended at t* = 4 is compared over the points it reached
    short = ts <= 4.0
    rms, n = p1_rms(ts[short], np.full(np.count_nonzero(short), c))
    assert n == np.count_nonzero((te >= 2.0) & (te <= 4.0))
    assert p1_rms(ts[ts < 1.0], ts[ts < 1.0]) == (pytest.approx(float("nan"), nan_ok=True), 0)


def test_window_mean_and_smoothed_peak():
    t = np.linspace(0.0, 7.0, 7001)
    assert window_mean(t, 2.0 * t, (3.0, 5.0)) == pytest.approx(8.0, rel=1e-12)
    assert math.isnan(window_mean(t[t < 4.5], t[t < 4.5], (3.0, 5.0)))  # does not cover the window
    bump = np.exp(-((t - 2.8) / 0.2) ** 2)
    peak, tp = smoothed_peak(t, bump, (2.0, 3.5), 0.1)
    assert tp == pytest.approx(2.8, abs=1e-3) and 0.95 < peak < 1.0  # the moving mean lowers a bump a little
    s = p1_summary(t, bump)
    assert s["t_peak"] == pytest.approx(2.8, abs=1e-3) and s["n_P1"] == 87 and s["n_P1_early"] == 41


def test_the_experiment_and_marrone_by_the_metric():
    """The numbers the report's reference rows show (a regression guard: the data and the metric)."""
    te, pe = load_buchner_p1()
    s = p1_summary(te, pe)
    assert s["rms_P1"] < 0.03  # the moving mean of the experiment itself: the metric's floor
    assert s["t_peak"] == pytest.approx(2.78, abs=0.02) and s["peak_P1"] == pytest.approx(0.68, abs=0.01)
    m = {k: p1_summary(*v) for k, v in load_marrone_p1().items()}
    for k in m:
        assert 0.5 < m[k]["mean_P1"] < 0.62 and 2.8 < m[k]["t_peak"] < 3.1
        assert m[k]["rms_P1_early"] < m[k]["rms_P1"]  # their second impact comes late (t* 6.3 against 5.8)
    assert m["h320"]["rms_P1_early"] < m["h80"]["rms_P1_early"] < m["h40"]["rms_P1_early"]


# ---------------------------------------------------------------- the wall gaps

def test_wall_gaps_of_a_lattice_at_rest_are_half_a_spacing():
    x = lattice(50, 20)  # the tank [0, 0.5] full to 0.2 m
    g = wall_gaps(x, DX, H_SM, face=0.5)
    assert g["bed"] == pytest.approx(0.5, abs=1e-12) and g["far"] == pytest.approx(0.5, abs=1e-12)
    assert g["contact_height"] == pytest.approx(0.2, abs=1e-12)
    assert runup_height(x, DX, 0.5) == pytest.approx(0.2, abs=1e-12)
    rng = np.random.default_rng(1)
    assert wall_gaps(x[rng.permutation(len(x))], DX, H_SM, face=0.5) == g  # the order does not matter
    x3 = np.column_stack([x, np.full(len(x), 0.5 * DX)])  # 3D positions: x and y are axes 0 and 1
    assert wall_gaps(x3, DX, H_SM, face=0.5)["bed"] == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("sx, sy", [(-0.3, 0.4), (-1.2, 1.1), (0.0, 0.25)])
def test_wall_gaps_follow_a_shifted_lattice(sx, sy):
    x = lattice(50, 20) + np.array([sx, sy]) * DX
    g = wall_gaps(x, DX, H_SM, face=0.5)
    assert g["bed"] == pytest.approx(0.5 + sy, abs=1e-9)
    assert g["far"] == pytest.approx(0.5 - sx, abs=1e-9)


def test_wall_gaps_leave_out_the_corners_the_spray_and_dry_columns():
    x = lattice(50, 20)
    lifted = x.copy()
    corner = lifted[:, 0] < 2 * H_SM  # the fluid next to the left wall rides high: outside the columns compared
    lifted[corner, 1] += 0.7 * DX
    near_far = lifted[:, 0] > 0.5 - 2 * H_SM
    lifted[near_far, 1] += 0.7 * DX
    assert wall_gaps(lifted, DX, H_SM, face=0.5)["bed"] == pytest.approx(0.5, abs=1e-12)
    # a third of the bed lifted 2 dx: still the median's 0.5; a droplet 10 dx up is no column
    half = x.copy()
    half[half[:, 0] < 0.15, 1] += 2 * DX
    spray = np.array([[0.25, 0.3]])
    assert wall_gaps(np.concatenate([half, spray]), DX, H_SM, face=0.5)["bed"] == pytest.approx(0.5, abs=1e-12)
    # the far wall: only the rows below the contact height and 2h above the bed; a run-up jet counts
    jet = lattice(2, 30, x0=0.5 - 2 * DX, y0=0.2) + np.array([-0.6 * DX, 0.0])
    g = wall_gaps(np.concatenate([x, jet]), DX, H_SM, face=0.5)
    assert g["contact_height"] == pytest.approx(0.5, abs=1e-9)
    assert g["far"] == pytest.approx(1.1, abs=1e-9)  # the median of rows 3 .. 19 at 0.5 dx and rows 20 .. 49 at 1.1
    below = wall_gaps(np.concatenate([x, jet[jet[:, 1] < 0.3]]), DX, H_SM, face=0.5)  # rows 3 .. 19 and 20 .. 29
    assert below["contact_height"] == pytest.approx(0.3, abs=1e-9) and below["far"] == pytest.approx(0.5, abs=1e-9)
    empty = wall_gaps(np.zeros((0, 2)), DX, H_SM, face=0.5)
    assert all(math.isnan(v) for v in empty.values())
    far_off = lattice(20, 20)  # water that does not reach the far wall
    g = wall_gaps(far_off, DX, H_SM, face=0.5)
    assert g["bed"] == pytest.approx(0.5) and math.isnan(g["far"])


# ---------------------------------------------------------------- the preset and `validate dambreak_pressure`

def test_the_preset_is_the_buchner_tank():
    from app import config
    cfg = config.resolve("dambreak_pressure")
    s = cfg["scene"]
    H = s["column_height"]
    assert H == 0.6 and s["column_width"] == pytest.approx(2 * H) and s["tank_length"] == pytest.approx(5.366 * H)
    assert cfg["time"]["t_end"] == pytest.approx(7 * math.sqrt(H / cfg["physics"]["g"]), abs=1e-4)
    assert s["dx"] == pytest.approx(H / 40) and cfg["physics"]["method"] == "present"
    for dx in (H / 40, H / 80, 0.06):
        sc = config.build_scene(config.resolve("dambreak_pressure", overrides=[(["scene", "dx"], dx)]))
        assert abs(sc.info["far_face"] - 5.366 * H) <= dx / 2 + 1e-12
        assert sc.info["far_face"] == sc.interior[1][0]  # the probes' wall faces
    assert "dambreak_pressure" in config.preset_names()
    # the preset's probe P1 is a wall-load sensor moved onto the far wall's face, at 0.2 H
    from solver import probes
    assert [p["name"] for p in cfg["probes"]] == ["P1"] and cfg["time"]["probe_interval"] == 0.001
    sc = config.build_scene(cfg)
    plan = probes.plan(cfg["probes"], sc)
    assert plan["faces"] == [(0, 1)] and plan["mode"][0] == probes.WALL_PRESSURE
    assert plan["points"][0] == pytest.approx([sc.info["far_face"], 0.2 * H])



def test_a_short_validation_writes_the_table_and_the_plots(tmp_path):
    """H/10 (dx = 0.06 m, 200 fluid), sph, to t = 0.6 s (t* = 2.43): just past the first impact."""
    import csv

    from app.validate_cli import main_validate
    from app.validate_pressure import CSV_COLUMNS
    out = tmp_path / "vp"
    assert main_validate(["dambreak_pressure", "--methods", "sph", "--dx", "0.06", "--t-end", "0.6", "--out",
                          str(out), "--quiet"]) == 0
    for name in ("report.md", "validation.csv", "validation.json", "p1.png", "gaps.png", "runup.png", "energy.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 500, name
    with open(out / "validation.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == CSV_COLUMNS
    assert [r["label"] for r in rows] == ["sph", "Buchner 2002 (experiment)", "Marrone et al. 2011, H/40",
                                          "Marrone et al. 2011, H/80", "Marrone et al. 2011, H/320"]
    run = rows[0]
    assert run["status"] == "completed" and float(run["H_over_dx"]) == pytest.approx(10)
    assert float(run["t_star_reached"]) == pytest.approx(0.6 * math.sqrt(9.81 / 0.6), rel=1e-6)
    te, _ = load_buchner_p1()
    assert int(run["n_P1"]) == np.count_nonzero((te >= 2) & (te <= float(run["t_star_reached"]))) == 7
    assert run["mean_P1"] == ""  # the run does not reach t* = 3
    assert int(run["n_lost"]) == 0
    import json
    res = json.loads((out / "validation.json").read_text())
    r = res["runs"][0]
    assert len(r["series"]["t_star"]) == 601 and len(r["gaps"]["t_star"]) == 13  # every 1 ms, every 50 ms
    assert r["probe"]["at"] == [pytest.approx(3.24), pytest.approx(0.12)]  # the face at round(L / dx) dx, 0.2 H
    text = (out / "report.md").read_text()
    assert "| sph | 10 | summation | completed |" in text and "Marrone et al. 2011, H/320" in text
    assert "`sph-app validate dambreak_pressure --dx 0.06 --t-end 0.6 --methods sph --out" in text


def test_bad_input_to_the_pressure_validation_is_one_line_and_exit_2(tmp_path, capsys):
    from app.validate_cli import main_validate
    out = str(tmp_path / "vp")
    for argv, needles in [(["--methods", "sph,sphx"], ("--methods", "sphx")),
                          (["--methods", "present+walls=adami"], ("--methods", "present+walls=adami")),
                          (["--dx", "0.5"], ("scene.dx", "0.5")),
                          (["--set", "scene.walls=glass"], ("scene.walls", "glass")),
                          (["--t-end", "-1"], ("--t-end", "-1")),
                          (["--sample-dt", "2", "--t-end", "1"], ("--sample-dt", "2"))]:
        assert main_validate(["dambreak_pressure", *argv, "--out", out]) == 2, argv
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in err, err
        for n in needles:
            assert n in lines[0], (n, lines[0])
    assert not (tmp_path / "vp").exists()
