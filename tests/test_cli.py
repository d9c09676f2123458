"""The command line end to end: the headless run, its outputs, bad input, overwrite, resume, divergence, Ctrl-C."""
import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from app import cli
from app.metrics import METRIC_COLUMNS
from solver import scene
from conftest import assert_same_metrics

ROOT = Path(__file__).resolve().parents[1]
COARSE = ["--preset", "dambreak", "--dx", "0.0073", "--size", "320x200", "--quiet"]


def run_cli(args, timeout=300, **kw):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, **kw)


@pytest.mark.slow
def test_headless_run_end_to_end(tmp_path):
    out = tmp_path / "out"
    r = run_cli([*COARSE, "--headless", "--frames", str(out), "--t-end", "0.1", "--vtk"])
    assert r.returncode == 0, r.stderr
    frames = sorted(out.glob("frame_*.png"))
    assert [f.name for f in frames] == [f"frame_{k:05d}.png" for k in range(6)]  # t = 0, 0.02, ..., 0.1
    imgs = [iio.imread(f) for f in frames]
    assert all(im.shape == (200, 320, 3) for im in imgs)
    assert all(len(np.unique(im.reshape(-1, 3), axis=0)) > 20 for im in imgs)  # not blank
    assert np.abs(imgs[0].astype(int) - imgs[-1].astype(int)).mean() > 1.0  # the water moved
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0].keys()) == METRIC_COLUMNS and len(rows) == 6
    t = [float(r["t"]) for r in rows]
    assert t == sorted(t) and abs(t[-1] - 0.1) < 1e-9
    front = [float(r["front_x"]) for r in rows]
    assert front[-1] > front[0] + 0.02  # the surge moved right
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "completed" and run["n_fluid"] == 800 and run["steps"] > 100
    assert run["particle_steps_per_s"] > 0 and run["versions"]["taichi"].startswith("1.7")
    assert run["config"]["scene"]["dx"] == 0.0073
    snaps = sorted((out / "snapshots").glob("snap_*.npz"))
    assert len(snaps) == 2 and {"x", "v", "rho", "p", "nu_t", "kind"} <= set(np.load(snaps[-1]).files)
    assert (out / "vtk" / "particles_00001.vtk").read_bytes().startswith(b"# vtk DataFile")


@pytest.mark.parametrize("args,words", [
    (["--preset", "nope"], "--preset = 'nope'"),
    (["--set", "physics.metod=sph"], "did you mean 'method'"),
    (["--dx", "0"], "scene.dx = 0.0"),
    (["--cs", "-1"], "physics.cs = -1.0"),
    (["--method", "lbm"], "physics.method = 'lbm'"),
    (["--set", "scene.column_width=0.9"], "must fit its tank"),
    (["--config", "/nonexistent.yaml"], "--config = '/nonexistent.yaml'"),
    (["--size", "10x10"], "--size"),
    (["--arch", "tpu"], "run.arch = 'tpu'"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, args, words):
    out = tmp_path / "out"
    rc = cli.main([*args, "--headless", "--frames", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert words in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_malformed_yaml_file(tmp_path, capsys):
    f = tmp_path / "x.yaml"
    f.write_text("physics: {cs: 0.1\n")
    assert cli.main(["--config", str(f), "--show-config"]) == 2
    assert "line" in capsys.readouterr().err


def test_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert cli.main([*COARSE, "--headless", "--frames", str(out), "--t-end", "0.02"]) == 2
    assert "--overwrite" in capsys.readouterr().err and (out / "keep.txt").read_text() == "mine"
    assert not (out / "run.json").exists()


@pytest.mark.slow
def test_resume_equals_an_uninterrupted_run(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    common = [*COARSE, "--set", "time.snapshot_interval=0.03", "--set", "time.frame_interval=0.01"]
    assert cli.main([*common, "--headless", "--frames", str(full), "--t-end", "0.06"]) == 0
    assert cli.main([*common, "--headless", "--frames", str(part), "--t-end", "0.03"]) == 0
    assert cli.main(["--resume", str(part), "--t-end", "0.06", "--quiet"]) == 0
    a, b = np.load(full / "snapshots" / "snap_00002.npz"), np.load(part / "snapshots" / "snap_00002.npz")
    for k in ("x", "v", "rho", "p"):
        assert np.array_equal(a[k], b[k]), k
    assert (full / "frame_00006.png").read_bytes() == (part / "frame_00006.png").read_bytes()
    assert_same_metrics(full, part)  # bit for bit but the audit's works, to rounding on more than one thread
    assert json.loads((part / "run.json").read_text())["resumed_from"].endswith("snap_00001.npz")


@pytest.mark.slow
def test_divergence_exits_3_and_keeps_output(tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli.main([*COARSE, "--headless", "--frames", str(out), "--t-end", "0.2", "--set",
                   "physics.dt_fixed=0.0008", "--set", "time.frame_interval=0.01"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "diverged at t =" in err and err.strip().count("\n") == 0
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "diverged" and run["diverged"]["step"] >= 1
    assert (out / "snapshots" / "snap_last.npz").exists() and (out / "frame_00000.png").exists()
    rows = (out / "metrics.csv").read_text().strip().splitlines()
    assert len(rows) - 1 == len(list(out.glob("frame_*.png")))


@pytest.mark.slow
def test_ctrl_c_finishes_the_frame_and_exits_130(tmp_path):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "app.cli", *COARSE, "--headless", "--frames", str(out),
                          "--t-end", "5"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "frame_00002.png").exists() and time.time() < deadline and p.poll() is None:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted" and "--resume" in err
    assert not list(out.glob("*.tmp")) and (out / "snapshots" / "snap_interrupted.npz").exists()
    n = len(list(out.glob("frame_*.png")))
    assert len((out / "metrics.csv").read_text().strip().splitlines()) - 1 == n


def test_list_show_version(capsys):
    assert cli.main(["--list-presets"]) == 0
    out = capsys.readouterr().out
    assert "dambreak " in out and "tank_at_rest" in out
    assert cli.main(["--preset", "dambreak", "--cs", "0.15", "--show-config"]) == 0
    assert "cs: 0.15" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0


@pytest.mark.slow
def test_settled_tank_run_starts_at_rest_from_the_settled_state(tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli.main(["--preset", "tank_at_rest", "--dx", "0.02", "--size", "320x200", "--headless", "--frames",
                   str(out), "--t-end", "0.02", "--set", "scene.settle_time=0.05"])
    assert rc == 0
    assert "settling [" in capsys.readouterr().err  # the settling phase has its own progress bar
    s0 = np.load(out / "snapshots" / "snap_00000.npz")
    f = s0["kind"] == 0
    assert not s0["v"].any()
    start = scene.tank_at_rest(dx=0.02)
    assert not np.allclose(s0["x"][f], start.x[start.kind == 0])  # not the lattice
    assert json.loads((out / "run.json").read_text())["config"]["scene"]["settle_time"] == 0.05


def test_a_divergence_while_settling_is_one_line_and_exit_3(tmp_path, capsys, monkeypatch):
    from app import config
    from solver import DivergenceError

    def diverging(sc, t, callback=None):
        raise DivergenceError(0.01, 42, "max |rho/rho0 - 1|", "0.6 (limit 0.5)")

    monkeypatch.setattr(config, "settle", diverging)
    out = tmp_path / "out"
    rc = cli.main(["--preset", "tank_at_rest", "--dx", "0.02", "--headless", "--frames", str(out), "--quiet",
                   "--set", "scene.settle_time=0.05"])
    err = capsys.readouterr().err
    assert rc == 3 and err.strip().count("\n") == 0
    assert "settling the scene (scene.settle_time = 0.05 s) diverged at t = 0.01 s (step 42)" in err
    assert not list(out.glob("frame_*.png"))


def read_legacy_vtk(path):
    """A minimal reader of the legacy binary POLYDATA that app/vtk.py writes: points and point arrays."""
    data = Path(path).read_bytes()
    head, rest = data.split(b"POINTS ", 1)
    assert head.startswith(b"# vtk DataFile Version 3.0\n") and b"BINARY\nDATASET POLYDATA\n" in head
    line, rest = rest.split(b"\n", 1)
    n = int(line.split()[0])
    pts = np.frombuffer(rest[: 12 * n], ">f4").reshape(n, 3)
    rest = rest[12 * n:]
    line, rest = rest.split(b"VERTICES ", 1)[1].split(b"\n", 1)
    assert [int(v) for v in line.split()] == [n, 2 * n]
    cells = np.frombuffer(rest[: 8 * n], ">i4").reshape(n, 2)
    assert np.all(cells[:, 0] == 1) and np.array_equal(cells[:, 1], np.arange(n))
    arrays = {}
    body = rest[8 * n:].split(b"POINT_DATA ", 1)[1].split(b"\n", 1)[1]
    while body.strip():
        line, body = body.split(b"\n", 1)
        kind, name = line.split()[:2]
        if kind == b"SCALARS":
            body = body.split(b"\n", 1)[1]  # LOOKUP_TABLE default
            arrays[name.decode()], body = np.frombuffer(body[: 4 * n], ">f4"), body[4 * n + 1:]
        else:
            arrays[name.decode()], body = np.frombuffer(body[: 12 * n], ">f4").reshape(n, 3), body[12 * n + 1:]
    return pts, arrays


@pytest.mark.slow
def test_vtk_series_and_its_pvd_collection(tmp_path):
    """--vtk: each snapshot as legacy binary POLYDATA (points, one vertex each, the arrays), and particles.pvd
    giving each file its physical time, so that ParaView (or pyvista) plays the series at the right times."""
    import xml.etree.ElementTree as ET
    out = tmp_path / "out"
    r = run_cli([*COARSE, "--headless", "--frames", str(out), "--t-end", "0.2", "--vtk"])
    assert r.returncode == 0, r.stderr
    sets = [(float(d.get("timestep")), d.get("file")) for d in ET.parse(out / "particles.pvd").getroot().iter("DataSet")]
    assert sets == [(0.0, "vtk/particles_00000.vtk"), (0.1, "vtk/particles_00001.vtk"),
                    (0.2, "vtk/particles_00002.vtk")]
    pts, arrays = read_legacy_vtk(out / "vtk" / "particles_00002.vtk")
    snap = np.load(out / "snapshots" / "snap_00002.npz")
    np.testing.assert_allclose(pts[:, :2], snap["x"], rtol=0, atol=1e-6)
    assert np.all(pts[:, 2] == 0.0)
    np.testing.assert_allclose(arrays["density"], snap["rho"], rtol=1e-6)
    np.testing.assert_allclose(arrays["velocity"][:, :2], snap["v"], rtol=1e-6, atol=1e-6)
    assert set(arrays) == {"velocity", "speed", "density", "pressure", "nu_t", "kind"}
    try:
        import pyvista as pv
    except ImportError:
        return
    reader = pv.get_reader(str(out / "particles.pvd"))
    assert list(reader.time_values) == [0.0, 0.1, 0.2]


def test_the_command_line_module_imports_neither_taichi_nor_numpy():
    """`sph-app` starts on light imports, so that a Ctrl-C in its first tenth of a second is still the one line
    of exits.run_main, not a traceback from inside Taichi's or numpy's import (they load inside the run)."""
    r = subprocess.run([sys.executable, "-c", "import app.cli, sys; print('taichi' in sys.modules, 'numpy' in sys.modules)"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.split() == ["False", "False"], r.stdout + r.stderr


def test_a_run_checks_for_an_interrupt_after_an_output_times_files_not_before():
    """driver.advance with check_at_target=False leaves out the interrupt check after the step that reaches the
    target time, so that Run writes that time's frame and snapshot first and checks then: a run interrupted by
    a signal during the step onto an output time no longer resumes with that frame missing."""
    from app import driver
    from solver import Params, Simulation, scene

    class Guard:
        def __init__(self, sim):
            self.sim, self.times = sim, []

        def check(self):
            self.times.append(self.sim.t)

    sim = Simulation(scene.dam_break(0.0146), Params(method="sph"))
    for at_target in (True, False):
        g = Guard(sim)
        t1 = sim.t + 5e-4
        driver.advance(sim, t1, g, check_at_target=at_target)
        assert len(g.times) >= 2 and all(t < t1 for t in g.times[:-1])
        assert (g.times[-1] == sim.t) is at_target  # the step onto t1: checked only with check_at_target
