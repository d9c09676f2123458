"""sph-app bench --quick: charts written, CSV columns right, a diverging cell recorded, cells reused."""
import csv
import json

import pytest

from app import bench


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_quick_stability_bench(tmp_path):
    out = tmp_path / "b"
    assert bench.main_bench(["stability", "--quick", "--out", str(out), "--quiet"]) == 0
    rows = _rows(out / "stability.csv")
    assert list(rows[0]) == bench.STABILITY_COLUMNS + ["control"]
    control = [r for r in rows if r["control"] == "True"]
    assert len(control) == 1 and control[0]["status"] == "diverged" and control[0]["reason"]
    assert float(control[0]["t_reached"]) < 0.1
    assert all(r["status"] == "survived" for r in rows if r["control"] == "False")
    assert (out / "stability.png").stat().st_size > 5000
    # a second run reuses every stored cell: the cell files are not rewritten
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "cells").iterdir()}
    assert bench.main_bench(["stability", "--quick", "--out", str(out), "--quiet"]) == 0
    assert stamps == {p.name: p.stat().st_mtime_ns for p in (out / "cells").iterdir()}


@pytest.mark.slow
def test_quick_accuracy_bench(tmp_path):
    out = tmp_path / "b"
    assert bench.main_bench(["accuracy", "--quick", "--out", str(out), "--quiet"]) == 0
    rows = _rows(out / "accuracy.csv")
    assert list(rows[0]) == bench.ACCURACY_COLUMNS and len(rows) == 6  # 3 methods x 2 pressure solvers
    assert all(0 <= float(r["rms_Z"]) < 0.5 and float(r["wall_s"]) > 0 for r in rows)
    steps = {(r["method"], r["pressure"]): int(r["steps"]) for r in rows}
    for m in ("sph", "xsph", "present"):  # DFSPH's step follows the flow, not the sound: several times fewer
        assert steps[m, "dfsph"] < steps[m, "wcsph"] / 4
    assert (out / "accuracy.png").stat().st_size > 5000


@pytest.mark.slow
def test_quick_speed_bench(tmp_path):
    out = tmp_path / "b"
    assert bench.main_bench(["speed", "--quick", "--out", str(out), "--quiet", "--methods", "sph"]) == 0
    rows = _rows(out / "speed.csv")
    assert list(rows[0]) == bench.SPEED_COLUMNS and len(rows) == 2  # WCSPH and DFSPH
    assert all(float(r["particle_steps_per_s"]) > 0 for r in rows)  # a rate, not a speed test
    dt = {r["pressure"]: float(r["wall_s"]) / float(r["wall_s_per_sim_s"]) / int(r["steps"]) for r in rows}
    assert dt["dfsph"] > 5 * dt["wcsph"]  # the simulated time a step covers (the wall seconds cancel)
    # DFSPH runs at the dambreak preset's tolerance (0.05 %), not the schema's default (0.01 %)
    err = {r["pressure"]: r["dfsph_density_error"] for r in rows}
    assert err == {"wcsph": "", "dfsph": "0.05"}
    assert any(p.name.endswith("_dfsph0.05.json") for p in (out / "cells").iterdir())
    assert (out / "speed.png").stat().st_size > 5000
    # a DFSPH cell stored before the cells recorded their tolerance (named ..._dfsph) ran at the schema's default
    cell = next(p for p in (out / "cells").iterdir() if p.name.endswith("_dfsph0.05.json"))
    old = json.loads(cell.read_text())
    del old["dfsph_density_error"]
    (out / "cells" / cell.name.replace("_dfsph0.05", "_dfsph")).write_text(json.dumps(old))
    # the one-pass Verlet scheme: its own cells and rows beside the symplectic ones
    assert bench.main_bench(["speed", "--quick", "--out", str(out), "--quiet", "--integrator", "verlet",
                             "--methods", "sph"]) == 0
    rows = _rows(out / "speed.csv")
    assert sorted(r["integrator"] for r in rows) == ["symplectic"] * 3 + ["verlet"] * 2
    assert sorted(r["dfsph_density_error"] for r in rows if r["pressure"] == "dfsph") == ["0.01", "0.05", "0.05"]
    assert (out / "speed_verlet.png").stat().st_size > 5000


def test_bad_bench_input(capsys):
    assert bench.main_bench(["stability", "--quick", "--methods", "lbm", "--out", "/tmp/never"]) == 2
    err = capsys.readouterr().err
    assert "--methods = 'lbm'" in err and err.count("\n") == 1
    assert bench.main_bench(["speed", "--quick", "--dims", "4", "--out", "/tmp/never"]) == 2
    err = capsys.readouterr().err
    assert "--dims = '4'" in err and "2, 3 or 2,3" in err and err.count("\n") == 1


@pytest.mark.slow
def test_speed_cell_reports_the_median_of_its_runs():
    """A speed cell times REPEATS runs back to back: the reported rate is the middle one, inside its range,
    and each run advances the simulation (the runs are consecutive steps, not the same steps again)."""
    from solver import scene
    sc = scene.dam_break(0.0146)
    rec = bench._measure(sc, "sph", 6, 0, False, None, repeats=3)
    lo, mid, hi = rec["particle_steps_per_s_min"], rec["particle_steps_per_s"], rec["particle_steps_per_s_max"]
    runs = rec["particle_steps_per_s_runs"]
    assert rec["repeats"] == 3 and len(runs) == 3
    assert mid == sorted(runs)[1] and lo == min(runs) and hi == max(runs)
    assert mid == sc.n_fluid * rec["steps"] / rec["wall_s"]
    assert rec["wall_s_per_sim_s"] > 0
    assert sum(rec["phase_ms"].values()) > 0  # per step, over all 18 timed steps
    before, after = rec["probe_ms_before_after"]
    assert rec["probe_ms"] == 0.5 * (before + after) and 0 < before < 5e3 and 0 < after < 5e3


def test_overhead_fits_the_fixed_cost_of_a_step(tmp_path, monkeypatch):
    """bench overhead fits t = t_fixed + N t_particle to the step times of its sizes: with steps that take
    0.2 ms + N x 0.25 us (the measurement faked) it reports 0.2 ms fixed and 0.25 us a particle-step, and
    writes its CSV and JSON; the real sizes are the dam break's 50, 200 and 800 fluid particles."""
    import json

    from solver import scene
    sizes = [scene.dam_break(dx).n_fluid for dx in bench.OVERHEAD_DXS]
    assert sizes == [50, 200, 800]

    def fake(sc, method, steps, warmup, developed, threads, integrator="verlet", repeats=1, **kw):
        wall = steps * (0.2e-3 + sc.n_fluid * 0.25e-6)
        return {"n_fluid": sc.n_fluid, "n_total": sc.n, "steps": steps, "wall_s": wall, "threads": threads,
                "integrator": integrator, "repeats": repeats, "probe_ms": 1.0}
    monkeypatch.setattr(bench, "_measure", fake)
    s = bench.bench_overhead(tmp_path, False, 1, True, True)
    assert s["fixed_ms_per_step"] == pytest.approx(0.2, rel=1e-9)
    assert s["us_per_particle_step"] == pytest.approx(0.25, rel=1e-9)
    assert s["fixed_share_at_largest"] == pytest.approx(0.2 / 0.4, rel=1e-9)
    assert len(_rows(tmp_path / "overhead_1threads.csv")) == 3
    assert json.loads((tmp_path / "overhead_1threads.json").read_text())["integrator"] == "verlet"
