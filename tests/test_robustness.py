"""Nothing lost, nothing hangs: bad input, file-system faults, folder locks, signals and resume, across every
command (run, --resume, validate, compare, bench, channel-stats).

Every case asserts the exit status, exactly one line on stderr and no traceback, and that nothing the user owns
changed; a fault is followed by --resume, which must give the uninterrupted run's frames, metrics and
snapshots byte for byte. Disk-full and read-only cases run on a small tmpfs (skipped where mounting is not
allowed). Runs are the coarse dam break (800 fluid particles) to t = 0.04 s.
"""
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml
import pytest

from app import cli
from conftest import assert_same_metrics
from app.outdir import OutputFolder

ROOT = Path(__file__).resolve().parents[1]
COARSE = ["--preset", "dambreak", "--dx", "0.0073", "--size", "320x200", "--quiet"]
RUN = [*COARSE, "--set", "time.snapshot_interval=0.02", "--set", "time.frame_interval=0.01", "--headless",
       "--t-end", "0.04"]  # 5 frames, snapshots at 0, 0.02, 0.04


# ---------------------------------------------------------------- helpers

def tree(path) -> dict:
    """Every file below path (relative name -> bytes), every folder (-> None) and every link (-> its target)."""
    path = Path(path)
    return {str(p.relative_to(path)): (f"-> {os.readlink(p)}" if p.is_symlink() else None if p.is_dir()
                                       else p.read_bytes()) for p in sorted(path.rglob("*"))}


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# the energy audit's works are sums over particles in parallel reductions, whose order Taichi's threads set:
# equal to rounding, not bit for bit, on more than one thread (docs/what-happens-when.md)
REDUCED_KEYS = ("state_works",)


def assert_same_run(a: Path, b: Path) -> None:
    """Two run folders hold the same frames and regular snapshots, byte for byte (the audit's works to
    rounding), and the same metrics.csv (assert_same_metrics)."""
    frames = sorted(p.name for p in a.glob("frame_*.png"))
    assert frames == sorted(p.name for p in b.glob("frame_*.png"))
    for name in frames:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert_same_metrics(a, b)
    snaps = sorted(p.name for p in a.glob("snapshots/snap_0*.npz"))
    assert snaps == sorted(p.name for p in b.glob("snapshots/snap_0*.npz"))
    for name in snaps:
        za, zb = np.load(a / "snapshots" / name), np.load(b / "snapshots" / name)
        assert set(za.files) == set(zb.files)
        for k in za.files:
            if k in REDUCED_KEYS:
                scale = abs(float(za["state_energy0"])) if "state_energy0" in za.files else 1.0
                assert np.allclose(za[k], zb[k], rtol=0.0, atol=1e-6 * scale), (name, k, za[k] - zb[k])
            else:
                assert np.array_equal(za[k], zb[k]), (name, k)


def metrics_rows(run: Path) -> int:
    return len((run / "metrics.csv").read_text().strip().splitlines()) - 1


def sph_app(args, timeout=240):
    """The command line in a fresh process."""
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run, the result every fault must resume to."""
    d = tmp_path_factory.mktemp("reference") / "run"
    assert cli.main([*RUN, "--frames", str(d)]) == 0
    return d


@contextlib.contextmanager
def tmpfs(path: Path, size: str):
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or 'mount failed'}): needs root")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def remount(path: Path, options: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{options}", str(path)], check=True)


# ---------------------------------------------------------------- inputs the cases refer to

def _copy_run(ref: Path, d: Path) -> Path:
    shutil.copytree(ref, d)
    return d


def _rewrite_latest(run: Path, change) -> None:
    p = run / "snapshots" / "snap_00002.npz"
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    with open(p, "wb") as f:
        np.savez_compressed(f, **arrays)


def _channel_run(d: Path) -> Path:
    """A run folder of a 2D open channel with two snapshots (the scene's state, no simulation)."""
    from app import config
    cfg = config.resolve("open_channel_super", overrides=["scene.dim=2", f"scene.dx={0.0134 / 5}"])
    sc = config.build_scene(cfg)
    (d / "snapshots").mkdir(parents=True)
    for k, t in enumerate((0.0, 0.002)):
        np.savez_compressed(d / "snapshots" / f"snap_{k:05d}.npz", t=t, x=sc.x, v=sc.v, kind=sc.kind,
                            nu_t=np.zeros(sc.n), rho=sc.rho)
    (d / "run.json").write_text(json.dumps({"status": "completed", "t": 0.002, "config": cfg}))
    return d


class Inputs(dict):
    """{name} in a case's arguments: made on first use inside the test's folder."""

    def __init__(self, tmp: Path, ref: Path):
        super().__init__()
        self.tmp, self.ref = tmp, ref

    def __missing__(self, key):
        t = self.tmp
        made = {
            "out": lambda: t / "out",
            "missing": lambda: t / "missing",
            "long": lambda: t / ("x" * 300),
            "run": lambda: _copy_run(self.ref, t / "run"),
            "channel": lambda: _channel_run(t / "channel"),
        }
        if key in made:
            value = made[key]()
        elif key == "file":
            value = t / "notes.txt"
            value.write_text("the user's\n")
        elif key in YAML_FILES:
            value = t / f"{key}.yaml"
            data = YAML_FILES[key]
            value.write_bytes(data() if callable(data) else data)
        elif key in GUI_SCRIPTS:
            value = t / f"{key}.txt"
            value.write_bytes(GUI_SCRIPTS[key])
        elif key in RUN_DAMAGE:
            value = _copy_run(self.ref, t / key)
            RUN_DAMAGE[key](value)
        else:
            raise KeyError(key)
        self[key] = str(value)
        return self[key]


YAML_FILES = {
    "bomb": b"a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
            b"c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n",
    "utf16": "physics:\n  cs: 0.1\n".encode("utf-16"),
    "binary": bytes(range(256)) * 4,
    "deep": b"[" * 50_000,
    "huge": lambda: b"# " + b"x" * (1 << 20) + b"\n",
    "nul": b"physics:\n  cs: 0.1\x00\n",
    "duplicate": b"physics:\n  cs: 0.1\n  cfl: 0.2\n  cs: 0.3\n",
    "section_list": b"physics: []\n",
    "section_zero": b"physics: 0\n",
    "section_false": b"physics: false\n",
    "tiny_channel": b"scene:\n  case: open_channel\n  dim: 2\n  dx: 0.05\ntime:\n  t_end: 0.002\n",
}
GUI_SCRIPTS = {  # each would fail mid-run, at frame 2, were it not checked up front
    "script_method": b"2 method foo\n",
    "script_cs": b"2 cs abc\n",
    "script_field": b"2 field bogus\n",
    "script_t_nan": b"t=nan quit\n",
    "script_latin1": b"# caf\xe9\n2 quit\n",
}
RUN_DAMAGE = {
    "list_json": lambda r: (r / "run.json").write_text("[1, 2, 3]\n"),
    "null_config": lambda r: (r / "run.json").write_text('{"status": "completed", "config": null}\n'),
    "bad_json": lambda r: (r / "run.json").write_text("{not json\n"),
    "no_run_json": lambda r: (r / "run.json").unlink(),
    "no_state": lambda r: _rewrite_latest(r, lambda a: a.pop("state_x")),
    "bad_shape": lambda r: _rewrite_latest(r, lambda a: a.update(state_x=np.zeros((len(a["state_pid"]), 3)))),
    "nan_state": lambda r: _rewrite_latest(r, lambda a: a["state_v"].__setitem__((0, 0), np.nan)),
    "bad_pid": lambda r: _rewrite_latest(r, lambda a: a["state_pid"].__setitem__(0, a["state_pid"][1])),
    "bad_metrics": lambda r: (r / "metrics.csv").write_text("t,step\n0.0,0\nabc,1\n"),
    "ragged_metrics": lambda r: (r / "metrics.csv").write_text("t,step\n0.0,0,7\n"),
    "no_metrics": lambda r: (r / "metrics.csv").unlink(),
    "no_snapshots": lambda r: shutil.rmtree(r / "snapshots"),
    "str_state": lambda r: _rewrite_latest(r, lambda a: a.update(state_x=a["state_x"].astype(str))),
    "str_history": lambda r: (r / "run.json").write_text(json.dumps(
        {**json.loads((r / "run.json").read_text()), "history": "abc"})),
}
EXTEND = ["--t-end", "0.05"]  # past the reference's end, so that a resume goes on to read its inputs

BAD = [
    # the run: resource guards
    ("threads-huge", [*RUN, "--frames", "{out}", "--threads", "1000000000"], "--threads"),
    ("threads-zero", [*RUN, "--frames", "{out}", "--threads", "0"], "--threads"),
    ("threads-set", [*RUN, "--frames", "{out}", "--set", "run.threads=100000"], "run.threads = 100000"),
    ("frame-interval-tiny", [*RUN, "--frames", "{out}", "--set", "time.frame_interval=1e-12"],
     "time.frame_interval = 1e-12"),
    ("snapshot-interval-tiny", [*RUN, "--frames", "{out}", "--set", "time.snapshot_interval=1e-9"],
     "time.snapshot_interval"),
    ("t-end-huge", [*RUN, "--frames", "{out}", "--t-end", "1e300"], "at most 100000 outputs"),
    ("t-end-nan", [*RUN, "--frames", "{out}", "--t-end", "nan"], "time.t_end = nan"),
    ("dt-fixed-tiny", [*RUN, "--frames", "{out}", "--set", "physics.dt_fixed=1e-300"], "physics.dt_fixed = 1e-300"),
    ("walls-huge", [*RUN, "--frames", "{out}", "--set", "scene.tank_height=100000"], "walls included"),
    ("particles-huge", [*RUN, "--frames", "{out}", "--dx", "0.00001"], "at most 20 million particles"),
    ("rho0-tiny", [*RUN, "--frames", "{out}", "--set", "physics.rho0=1e-40"], "physics.rho0 = 1e-40"),
    ("c0-huge", [*RUN, "--frames", "{out}", "--set", "physics.c0=1e6", "--t-end", "1"],
     "physics.c0 = 1000000.0: a value giving at most 1e+08 time steps to time.t_end = 1 s"),
    ("channel-bulk-velocity-huge", ["--preset", "open_channel_sub", "--set", "scene.bulk_velocity=1e6", "--headless",
                                    "--frames", "{out}"], "scene.bulk_velocity = 1000000.0: a value giving at most"),
    ("t-end-below-one-step", [*RUN, "--frames", "{out}", "--t-end", "1e-12"],
     "time.t_end = 1e-12: an end time of at least one time step"),
    # the run: the key the user set is the one named, not one derived from it
    ("g-zero", [*RUN, "--frames", "{out}", "--set", "physics.g=0"], "physics.g = 0.0: gravity > 0 where physics.c0"),
    ("channel-g-zero", ["--preset", "open_channel_sub", "--set", "physics.g=0", "--headless", "--frames", "{out}"],
     "physics.g = 0.0: gravity > 0 for an open channel"),
    ("channel-nu-zero", ["--preset", "open_channel_sub", "--set", "physics.nu=0", "--headless", "--frames", "{out}"],
     "physics.nu = 0.0: a kinematic viscosity > 0"),
    ("width-particles-huge", ["--preset", "dambreak3d", "--set", "scene.width_particles=100000", "--headless",
                              "--frames", "{out}"], "scene.width_particles = 100000: a scene of at most 20 million"),
    ("dx-as-typed", ["--preset", "dambreak", "--set", "scene.dx=1e-1", "--headless", "--frames", "{out}"],
     "scene.dx = 0.1: at most"),
    # the run: configuration files
    ("yaml-alias-bomb", ["--config", "{bomb}", "--show-config"], "alias"),
    ("yaml-utf16", ["--config", "{utf16}", "--show-config"], "UTF-8"),
    ("yaml-binary", ["--config", "{binary}", "--show-config"], "UTF-8"),
    ("yaml-nul", ["--config", "{nul}", "--show-config"], "NUL"),
    ("yaml-deep", ["--config", "{deep}", "--show-config"], "nested less deeply"),
    ("yaml-huge", ["--config", "{huge}", "--show-config"], "at most 1024 KiB"),
    ("config-is-a-folder", ["--config", "{run}", "--show-config"], "an existing YAML file"),
    ("yaml-duplicate-key", ["--config", "{duplicate}", "--show-config"], "physics.cs = 0.3: each key once"),
    ("yaml-section-a-list", ["--config", "{section_list}", "--show-config"], "physics = []: a mapping"),
    ("yaml-section-zero", ["--config", "{section_zero}", "--show-config"], "physics = 0: a mapping"),
    ("yaml-section-false", ["--config", "{section_false}", "--show-config"], "physics = False: a mapping"),
    ("preset-empty", ["--preset", "", "--show-config"], "--preset = '': one of dambreak"),
    # the window: every line of a script, before it opens
    ("gui-script-method", [*COARSE, "--gui-offscreen", "--gui-frames", "30", "--gui-script", "{script_method}"],
     "'2 method foo': method takes a method"),
    ("gui-script-cs", [*COARSE, "--gui-offscreen", "--gui-frames", "30", "--gui-script", "{script_cs}"],
     "'2 cs abc': cs takes"),
    ("gui-script-field", [*COARSE, "--gui-offscreen", "--gui-frames", "30", "--gui-script", "{script_field}"],
     "'2 field bogus': field takes a field"),
    ("gui-script-t-nan", [*COARSE, "--gui-offscreen", "--gui-frames", "30", "--gui-script", "{script_t_nan}"],
     "'t=nan'"),
    ("gui-script-not-utf8", [*COARSE, "--gui-offscreen", "--gui-frames", "30", "--gui-script", "{script_latin1}"],
     "a UTF-8 text file"),
    ("gui-frames-negative", [*COARSE, "--gui-offscreen", "--gui-frames", "-5"], "--gui-frames '-5'"),
    # the run: output folders
    ("frames-under-a-file", [*RUN, "--frames", "{file}/out"], "is a file"),
    ("frames-is-a-file", [*RUN, "--frames", "{file}"], "a folder (this is a file)"),
    ("frames-name-too-long", [*RUN, "--frames", "{long}"], "File name too long"),
    ("frames-missing", [*COARSE, "--headless"], "--frames"),
    ("frames-holds-a-run", [*RUN, "--frames", "{run}"], "--overwrite replaces a run"),
    # --resume
    ("resume-with-frames", ["--resume", "{run}", "--frames", "{out}"], "--frames"),
    ("resume-with-overwrite", ["--resume", "{run}", "--overwrite"], "--overwrite"),
    ("resume-with-preset", ["--resume", "{run}", "--preset", "dambreak"], "--preset"),
    ("resume-t-end-before-snapshot", ["--resume", "{run}", "--t-end", "0.01"], "time.t_end = 0.01"),
    ("resume-not-a-folder", ["--resume", "{missing}"], "not there"),
    ("resume-a-file", ["--resume", "{file}"], "a file"),
    ("resume-run-json-list", ["--resume", "{list_json}", *EXTEND], "holds a list"),
    ("resume-run-json-null-config", ["--resume", "{null_config}", *EXTEND], "its config is not a mapping"),
    ("resume-run-json-garbage", ["--resume", "{bad_json}", *EXTEND], "not JSON"),
    ("resume-run-json-missing", ["--resume", "{no_run_json}", *EXTEND], "a run folder with run.json"),
    ("resume-snapshot-missing-array", ["--resume", "{no_state}", *EXTEND], "state_x is missing"),
    ("resume-snapshot-wrong-shape", ["--resume", "{bad_shape}", *EXTEND], "state_x has shape"),
    ("resume-snapshot-nan", ["--resume", "{nan_state}", *EXTEND], "state_v holds NaN"),
    ("resume-snapshot-bad-ids", ["--resume", "{bad_pid}", *EXTEND], "state_pid"),
    ("resume-no-snapshots", ["--resume", "{no_snapshots}", *EXTEND], "readable snapshots"),
    ("resume-metrics-garbage", ["--resume", "{bad_metrics}", *EXTEND], "line 3: t = 'abc' is not a number"),
    ("resume-metrics-ragged", ["--resume", "{ragged_metrics}", *EXTEND], "line 2 has"),
    ("resume-metrics-missing", ["--resume", "{no_metrics}", *EXTEND], "it is missing"),
    ("resume-other-scene", ["--resume", "{run}", *EXTEND, "--dx", "0.005"], "--dx = 0.005: the run's own scene.dx"),
    ("resume-snapshot-strings", ["--resume", "{str_state}", *EXTEND], "state_x holds <U"),
    ("resume-history-a-string", ["--resume", "{str_history}", *EXTEND], "its history is a str"),
    ("resume-threads-huge", ["--resume", "{run}", *EXTEND, "--threads", "1000000000"], "--threads"),
    # validate
    ("validate-sample-dt-tiny", ["validate", "dambreak", "--sample-dt", "1e-12", "--out", "{out}"], "--sample-dt"),
    ("validate-t-end-nan", ["validate", "dambreak", "--t-end", "nan", "--out", "{out}"], "--t-end = nan"),
    ("validate-dx-nan", ["validate", "dambreak", "--dx", "nan", "--out", "{out}"], "--dx"),
    ("validate-out-a-file", ["validate", "dambreak", "--out", "{file}"], "a folder (this is a file)"),
    ("validate-out-under-a-file", ["validate", "dambreak", "--out", "{file}/v"], "is a file"),
    ("validate-threads-huge", ["validate", "dambreak", "--set", "run.threads=100000", "--out", "{out}"],
     "run.threads"),
    ("validate-out-holds-a-run", ["validate", "dambreak", "--out", "{run}"], "--overwrite replaces a validation"),
    ("validate-set-t-end", ["validate", "dambreak", "--methods", "sph", "--dx", "0.0146", "--t-end", "0.01", "--set",
                            "time.t_end=0.02", "--out", "{out}"], "not time.t_end (use --t-end"),
    ("validate-methods-key-twice", ["validate", "dambreak", "--methods", "sph+delta_sph=0.1+delta_sph=0.2", "--dx",
                                    "0.0146", "--t-end", "0.01", "--out", "{out}"], "delta_sph is there twice"),
    # compare
    ("compare-frame-interval-tiny", ["compare", "--frame-interval", "1e-12", "--video", "{out}/c.mp4"],
     "--frame-interval = 1e-12"),
    ("compare-frame-interval-nan", ["compare", "--frame-interval", "nan", "--video", "{out}/c.mp4"],
     "--frame-interval"),
    ("compare-threads-huge", ["compare", "--threads", "1000000000", "--video", "{out}/c.mp4"], "--threads"),
    ("compare-video-under-a-file", ["compare", "--video", "{file}/c.mp4"], "is a file"),
    ("compare-dt-fixed-tiny", ["compare", "--set", "physics.dt_fixed=1e-300", "--video", "{out}/c.mp4"],
     "physics.dt_fixed"),
    ("compare-walls-huge", ["compare", "--set", "scene.tank_height=100000", "--video", "{out}/c.mp4"],
     "walls included"),
    # bench
    ("bench-accuracy-t-end-negative", ["bench", "accuracy", "--quick", "--t-end", "-1", "--out", "{out}"],
     "--t-end = -1.0"),
    ("bench-stability-t-end-nan", ["bench", "stability", "--quick", "--t-end", "nan", "--out", "{out}"],
     "--t-end = nan"),
    ("bench-out-a-file", ["bench", "speed", "--quick", "--out", "{file}"], "a folder (this is a file)"),
    ("bench-dx-nan", ["bench", "stability", "--quick", "--dx", "nan", "--out", "{out}"], "--dx"),
    ("bench-visc-nan", ["bench", "stability", "--quick", "--visc", "nan", "--out", "{out}"], "--visc"),
    ("bench-threads-huge", ["bench", "speed", "--quick", "--threads", "1000000000", "--out", "{out}"], "--threads"),
    # channel-stats
    ("channel-bin-zero", ["channel-stats", "{channel}", "--bin", "0", "--quiet"], "--bin = 0.0"),
    ("channel-bin-nan", ["channel-stats", "{channel}", "--bin", "nan", "--quiet"], "--bin = nan"),
    ("channel-bin-negative", ["channel-stats", "{channel}", "--bin", "-1", "--quiet"], "--bin = -1.0"),
    ("channel-bin-tiny", ["channel-stats", "{channel}", "--bin", "1e-12", "--quiet", "--no-images"],
     "at most 100000 bins"),
    ("channel-from-nan", ["channel-stats", "{channel}", "--from", "nan", "--quiet"], "--from"),
    ("channel-log-top", ["channel-stats", "{channel}", "--log-top", "5", "--quiet"], "--log-top"),
    ("channel-out-a-file", ["channel-stats", "{channel}", "--out", "{file}", "--quiet", "--no-images"],
     "a folder (this is a file)"),
    ("channel-run-json-list", ["channel-stats", "{list_json}", "--quiet"], "holds a list"),
    ("channel-no-run", ["channel-stats", "{missing}", "--quiet"], "a run folder with run.json"),
    ("channel-not-a-channel", ["channel-stats", "{run}", "--quiet"], "open_channel"),
    ("channel-run-config-and-preset", ["channel-stats", "{out}", "--run", "--config", "{tiny_channel}", "--preset",
                                       "open_channel_sub", "--quiet"], "either --preset or --config"),
    ("channel-run-threads-huge", ["channel-stats", "{out}", "--run", "--threads", "100000000", "--quiet"],
     "--threads"),
]


@pytest.mark.slow
@pytest.mark.parametrize("argv,needle", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_exit_2_and_touches_nothing(tmp_path, reference, capsys, argv, needle):
    inputs = Inputs(tmp_path, reference)
    args = [a.format_map(inputs) for a in argv]
    before = tree(tmp_path)
    capsys.readouterr()
    rc = cli.main(args)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert needle in one_line(err)
    assert tree(tmp_path) == before


def test_the_memory_estimate_refuses_before_anything_is_allocated(tmp_path, capsys, monkeypatch):
    from app import guards
    monkeypatch.setattr(guards, "memory_available", lambda: 200e6)
    for args in ([*RUN, "--frames", str(tmp_path / "new" / "out")],  # the folders it made go again, parents too
                 ["validate", "dambreak", "--dx", "0.0146", "--out", str(tmp_path / "val")],
                 ["compare", "--dx", "0.0146", "--video", str(tmp_path / "videos" / "c.mp4")]):
        capsys.readouterr()
        assert cli.main(args) == 2
        line = one_line(capsys.readouterr().err)
        assert "a scene that fits in memory" in line and "GiB may be used here" in line
    assert list(tmp_path.iterdir()) == []


def test_memory_under_an_address_space_limit_is_refused_in_one_line(tmp_path):
    """ulimit -v 4 GiB: the guard counts what Taichi's runtime reserves and the limit, not only MemAvailable."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, resource.getrlimit(resource.RLIMIT_AS)[1]))

    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "app.cli", "--preset", "dambreak3d", "--dx", "0.001", "--headless",
                        "--frames", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120, preexec_fn=limit)
    line = one_line(r.stderr)
    assert r.returncode == 2 and "scene.dx = 0.001: a scene that fits in memory" in line, r.stderr
    assert "the address-space limit (ulimit -v)" in line and not out.exists()


@pytest.mark.parametrize("layout", ["v2", "v1"])
def test_memory_under_a_cgroup_limit_is_refused_in_one_line(tmp_path, capsys, monkeypatch, layout):
    from app import guards
    root = tmp_path / "cgroup"
    if layout == "v2":
        d = root / "user.slice" / "job"
        files = {"memory.max": "629145600", "memory.current": "314572800", "memory.stat": "inactive_file 0\n"}
        (root / "user.slice").mkdir(parents=True)
        (root / "user.slice" / "memory.max").write_text("max\n")
        line = "0::/user.slice/job\n"
    else:
        d = root / "memory" / "job"
        files = {"memory.limit_in_bytes": "629145600", "memory.usage_in_bytes": "414572800",
                 "memory.stat": "total_inactive_file 100000000\n"}
        line = "4:memory:/job\n"
    d.mkdir(parents=True)
    for name, text in files.items():
        (d / name).write_text(text)
    (tmp_path / "cgroup.txt").write_text(line)
    monkeypatch.setattr(guards, "PROC_CGROUP", str(tmp_path / "cgroup.txt"))
    monkeypatch.setattr(guards, "CGROUP_ROOT", str(root))
    monkeypatch.setattr(guards, "memory_available", lambda: 64e9)
    assert guards.cgroup_left() == pytest.approx(629145600 - 314572800)  # v1: less the inactive file cache
    capsys.readouterr()
    assert cli.main([*RUN, "--frames", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert "scene.dx = 0.0073: a scene that fits in memory" in line and "the cgroup's memory limit" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("size", ["100x720", "64x8192"])
def test_every_frame_size_the_schema_allows_is_rendered(tmp_path, size):
    """A narrow frame shrinks the colour bar's font instead of failing ("too small for the colour bar")."""
    from PIL import Image
    out = tmp_path / "out"
    assert cli.main(["--preset", "dambreak", "--dx", "0.0146", "--headless", "--quiet", "--t-end", "0.002", "--size",
                     size, "--frames", str(out)]) == 0
    with Image.open(out / "frame_00001.png") as im:
        assert im.size == tuple(int(v) for v in size.split("x"))


def test_an_energy_closure_above_five_percent_is_a_warning_and_a_run_json_flag(tmp_path, reference, capsys,
                                                                              monkeypatch):
    """The kicks' works left unbooked (the viscous work, 10 % of E0 by 0.4 s): the closure passes 5 % of E0."""
    import solver.audit
    monkeypatch.setattr(solver.audit, "booked_work", lambda *args: 0.0)
    out = tmp_path / "out"
    capsys.readouterr()
    assert cli.main(["--preset", "dambreak", "--dx", "0.0146", "--size", "320x200", "--quiet", "--headless",
                     "--t-end", "0.4", "--frames", str(out)]) == 0
    line = one_line(capsys.readouterr().err)
    assert "warning: the energy closure error" in line and "% of E0" in line and "physics.md 3.4.2" in line
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "completed" and rec["closure_warning"] is True and rec["closure_max_fraction"] > 0.05
    ref = json.loads((reference / "run.json").read_text())
    assert ref["closure_warning"] is False and ref["closure_max_fraction"] < 0.05


@pytest.mark.parametrize("change,t_end,cause", [
    (["--set", "physics.cfl=1.0"], "0.3", "physics.cfl = 1 is above its default 0.25"),
    (["--set", "physics.c0=0.01"], "0.05", "physics.c0 = 0.01 m/s is below the flow's"),
    (["--visc-mult", "1e6"], "0.01", "physics.visc_mult = 1e+06 (nu_eff = 1 m^2/s) sets the time step"),
], ids=["cfl", "c0", "viscosity"])
def test_the_divergence_hint_names_the_cause_that_fits(tmp_path, capsys, change, t_end, cause):
    capsys.readouterr()
    rc = cli.main(["--preset", "dambreak", "--dx", "0.0146", "--size", "320x200", "--quiet", "--headless", "--t-end",
                   t_end, *change, "--frames", str(tmp_path / "out")])
    err = capsys.readouterr().err
    last = err.splitlines()[-1]
    assert rc == 3 and "diverged at t =" in last and cause in last and "delta-SPH" not in last, err
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert cause in rec["diverged"]["message"]


def test_validate_records_the_divergence_hint_that_fits():
    from app import validate
    cfg = validate._run_config("dambreak", "sph", 0.0146, [(["physics", "c0"], 0.01)])
    run = validate.run_one(cfg, 0.01, 0.005)  # a run of sph-app validate, without its plots
    assert run["status"] == "diverged" and "physics.c0 = 0.01 m/s is below the flow's" in run["message"]


def test_the_window_shows_the_divergence_hint_that_fits():
    from app import config, driver, guards
    from app.gui_state import GuiController
    from solver import Simulation
    cfg = config.resolve("dambreak", overrides=["scene.dx=0.0146", "physics.c0=0.01"])
    driver.start_backend(cfg)
    sim = Simulation(config.build_scene(cfg), config.build_params(cfg))
    ctrl = GuiController(sim, explain=lambda e: guards.divergence_hint(cfg, sim.params, e))
    assert ctrl.single_step() == 0 and ctrl.pause_reason == "diverged"
    assert "physics.c0 = 0.01 m/s is below the flow's" in ctrl.diverged and "delta-SPH" not in ctrl.diverged


def test_the_divergence_hint_of_density_noise_and_of_the_rest():
    """Without a setting out of line, density noise (no diffusion) is the cause named; with diffusion on, the
    CFL factor and dx; particles lost keep the solver's own hint."""
    from app import config, guards
    from solver import DivergenceError
    e = DivergenceError(0.3, 700, "max |rho/rho0 - 1|", 0.6, "the solver's hint")
    for method, delta, hint in (("sph", None, "density noise without density diffusion: turn on delta-SPH"),
                                ("present", 0.0, "density noise without density diffusion: turn on delta-SPH"),
                                ("present", None, "try a smaller cfl (physics.cfl) or a finer dx")):
        cfg = config.resolve("dambreak", overrides=[f"physics.method={method}", "physics.delta_sph=" +
                                                    ("null" if delta is None else str(delta))])
        said = str(guards.divergence_hint(cfg, config.build_params(cfg), e))
        assert said.startswith("diverged at t = 0.3 s (step 700): max |rho/rho0 - 1| = 0.6; ") and hint in said, said
    lost = DivergenceError(0.3, 700, "lost particles", "3 of 800", "spray over the walls: raise the walls")
    assert guards.divergence_hint(cfg, config.build_params(cfg), lost) is lost


def test_a_damaged_bench_cell_is_named_and_computed_again(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["bench", "stability", "--quick", "--methods", "sph", "--visc", "100", "--dx", "0.0146", "--t-end", "0.002",
            "--out", str(out), "--quiet"]
    assert cli.main(argv) == 0
    cells = sorted((out / "cells").glob("stability_*.json"))
    assert len(cells) == 2
    good = [json.loads(p.read_text()) for p in cells]
    cells[0].write_text(cells[0].read_text()[:40])  # truncated
    cells[1].write_text("[1, 2, 3]\n")  # list-shaped
    capsys.readouterr()
    assert cli.main(argv) == 0
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and all("warning: skipped the damaged cell" in ln for ln in lines)
    assert str(cells[0]) in lines[0] and "truncated or not JSON" in lines[0]
    assert str(cells[1]) in lines[1] and "it holds a list" in lines[1]
    again = [json.loads(p.read_text()) for p in cells]
    assert [r["status"] for r in again] == [r["status"] for r in good]


# ---------------------------------------------------------------- --overwrite

def _user_files(run: Path) -> None:
    (run / "snapshots_backup").mkdir()
    (run / "snapshots_backup" / "snap_00000.npz").write_bytes(b"my copy")
    (run / "run.json.bak").write_text("{}")
    (run / "metrics.csv.orig").write_text("t\n")
    (run / "frame_notes.txt").write_text("notes")
    (run / "frame_00001.png.mine").write_text("mine")
    (run / "snapshots" / "keep").mkdir()
    (run / "snapshots" / "keep" / "snap_00009.npz").write_bytes(b"kept")
    (run / "snapshots" / "README").write_text("mine")


@pytest.mark.slow
def test_overwrite_removes_only_the_files_a_run_writes(tmp_path, reference, capsys):
    run = _copy_run(reference, tmp_path / "run")
    _user_files(run)
    mine = {k: v for k, v in tree(run).items() if not OutputFolder(run, "--frames").is_ours(k)}
    assert cli.main([*RUN, "--frames", str(run), "--overwrite", "--t-end", "0.02"]) == 0
    assert {k: v for k, v in tree(run).items() if k in mine} == mine  # the user's, byte for byte
    assert sorted(p.name for p in run.glob("frame_*.png")) == [f"frame_{k:05d}.png" for k in range(3)]
    assert sorted(p.name for p in run.glob("snapshots/snap_*.npz")) == ["snap_00000.npz", "snap_00001.npz"]
    assert metrics_rows(run) == 3 and json.loads((run / "run.json").read_text())["t"] == pytest.approx(0.02)
    assert not (run / "run.lock").exists()


@pytest.mark.parametrize("outputs,ours,theirs", [
    ("run", ["frame_00012.png", "metrics.csv", "run.json", "snapshots/snap_00003.npz", "snapshots/snap_last.npz",
             "vtk/particles_00001.vtk", ".frame_00001.png.123.0a1b2c3d.tmp", "metrics.csv.tmp"],
     ["frame_notes.txt", "frame_1.png", "frame_00001.png.mine", "run.json.bak", "metrics.csv.orig",
      "snapshots_backup", "snapshots/keep/snap_00001.npz", "snapshots/snap_mine.npz", ".run.json.swp", "vtk/a.vtk"]),
    ("validate", ["validation.csv", "front.png", "panels_sph.png", "panels_present_dx7.3mm.png"],
     ["validation.csv.bak", "panels_mine.png", "front.png.orig", "notes.txt"]),
])
def test_only_the_names_a_command_writes_are_its_own(tmp_path, outputs, ours, theirs):
    from app import validate
    folder = OutputFolder(tmp_path, "--out", validate.OUTPUTS) if outputs == "validate" else OutputFolder(tmp_path, "-")
    assert [n for n in ours if not folder.is_ours(n)] == []
    assert [n for n in theirs if folder.is_ours(n)] == []


def test_overwrite_empties_nothing_when_a_later_check_fails(tmp_path, reference):
    run = _copy_run(reference, tmp_path / "run")
    _user_files(run)
    before = tree(run)
    r = sph_app([*RUN, "--frames", str(run), "--overwrite", "--arch", "cuda", "--threads", "1"])
    assert r.returncode == 2 and "arch" in one_line(r.stderr)
    assert tree(run) == before


# ---------------------------------------------------------------- the folder lock

def test_a_live_lock_refuses_a_run_and_a_resume_naming_the_holder(tmp_path, reference, capsys):
    run = _copy_run(reference, tmp_path / "run")
    holder = OutputFolder(run, "--frames")
    holder.lock()
    try:
        before = tree(run)
        for args in ([*RUN, "--frames", str(run), "--overwrite"], ["--resume", str(run), *EXTEND]):
            capsys.readouterr()
            assert cli.main(args) == 2
            line = one_line(capsys.readouterr().err)
            assert f"PID {os.getpid()} on {socket.gethostname()}" in line and "run.lock" in line
            assert tree(run) == before
    finally:
        holder.unlock()
    assert not (run / "run.lock").exists()


@pytest.mark.slow
def test_a_stale_lock_is_taken_over_with_a_warning(tmp_path, reference, capsys):
    run = _copy_run(reference, tmp_path / "run")
    pid = dead_pid()
    (run / "run.lock").write_text(json.dumps({"pid": pid, "host": socket.gethostname(), "started": "earlier"}))
    capsys.readouterr()
    assert cli.main(["--resume", str(run), *EXTEND, "--quiet"]) == 0
    line = one_line(capsys.readouterr().err)
    assert f"PID {pid}" in line and "no longer running" in line
    assert json.loads((run / "run.json").read_text())["status"] == "completed" and not (run / "run.lock").exists()


@pytest.mark.slow
def test_two_runs_into_one_folder_one_runs_the_other_names_the_holder(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "app.cli", *RUN, "--frames", str(out), "--threads", "1"]
    procs = [subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [(p.wait(timeout=240), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    loser = next(err for rc, err in results if rc == 2)
    winner = next(p for p, (rc, _) in zip(procs, results) if rc == 0)
    assert f"run.lock is held by PID {winner.pid}" in one_line(loser)
    assert metrics_rows(out) == 5 and json.loads((out / "run.json").read_text())["status"] == "completed"


# ---------------------------------------------------------------- signals

def _default_sighup():
    """In the child: SIGHUP as a terminal delivers it, whatever the suite's own disposition (under nohup it is
    ignored, and a run keeps an ignored SIGHUP ignored: exits.py)."""
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _start_and_signal(out: Path, sig, when_frame: int | None, delay: float = 0.0):
    """The RUN in a process of its own, signalled once frame when_frame is on disk. A run stops at the output time
    after a signal; after frame 2 its steps take 0.07 s on a fast CPU, so the tests signal at frame 0 (the first
    steps, which compile, come after it)."""
    p = subprocess.Popen([sys.executable, "-m", "app.cli", *RUN, "--frames", str(out), "--threads", "1"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sighup)
    deadline = time.time() + 120
    if when_frame is not None:
        while not (out / f"frame_{when_frame:05d}.png").exists() and time.time() < deadline and p.poll() is None:
            time.sleep(0.05)
    time.sleep(delay)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    return p.returncode, err


@pytest.mark.slow
def test_sigterm_finishes_the_step_and_resume_is_bit_identical(tmp_path, reference):
    out = tmp_path / "out"
    rc, err = _start_and_signal(out, signal.SIGTERM, when_frame=0)
    assert rc == 143 and "SIGTERM" in one_line(err) and "--resume" in err
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted" and run["interrupted_by"] == "SIGTERM"
    assert (out / "snapshots" / "snap_interrupted.npz").exists() and metrics_rows(out) == len(list(out.glob("f*.png")))
    r = sph_app(["--resume", str(out), "--quiet"])
    assert r.returncode == 0 and r.stderr == ""
    assert_same_run(reference, out)
    assert json.loads((out / "run.json").read_text())["history"][0]["status"] == "interrupted"


@pytest.mark.parametrize("stage", ["loading", "first step"])
def test_ctrl_c_while_loading_or_compiling_is_one_line_and_exit_130(tmp_path, capsys, monkeypatch, stage):
    """Ctrl-C at a chosen stage, sent by the process to itself: while the Simulation loads, and in the first
    step, where Taichi compiles. Either is one line and exit 130, and leaves what what-happens-when.md says:
    nothing written while loading; after the first step, its snapshot and run.json 'interrupted'."""
    from solver import Simulation
    from solver import simulation
    # the first step's hook is a module function it calls (the time step), not a method: Simulation's method
    # look-up is cached per class (backend.fast_instance_attributes), past a patch of the class
    owner, name = (Simulation, "__init__") if stage == "loading" else (simulation, "adaptive_dt")
    original, sent = getattr(owner, name), []

    def interrupted(*args, **kwargs):
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGINT)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, interrupted)
    out = tmp_path / "out"
    capsys.readouterr()
    rc = cli.main([*RUN, "--frames", str(out), "--threads", "1"])
    err = capsys.readouterr().err
    assert sent and rc == 130 and "interrupted (Ctrl-C)" in one_line(err)
    if stage == "loading":
        assert not out.exists() or [p.name for p in out.iterdir()] == []
    else:
        assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
        assert (out / "snapshots" / "snap_interrupted.npz").exists()


# ---------------------------------------------------------------- full disk and read-only file systems

@pytest.mark.slow
def test_a_full_disk_mid_run_is_one_line_and_the_run_resumes_to_the_same_result(tmp_path, reference):
    with tmpfs(tmp_path / "mnt", "120k") as mnt:
        out = mnt / "out"
        r = sph_app([*RUN, "--frames", str(out), "--threads", "1"])
        line = one_line(r.stderr)
        assert r.returncode == 2 and "No space left on device" in line and "--resume" in line
        assert len(list(out.glob("frame_*.png"))) >= 2  # mid-run: the disk filled after the first frames
        assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # no partial files
        remount(mnt, "size=4m")
        r = sph_app(["--resume", str(out), "--quiet"])
        assert r.returncode == 0, r.stderr
        assert_same_run(reference, out)


READ_ONLY = [
    ("run-new-folder", [*RUN, "--frames", "{ro}/new"], "Read-only file system"),
    ("run-empty-folder", [*RUN, "--frames", "{ro}/empty"], "Read-only file system"),
    ("resume", ["--resume", "{ro}/run", *EXTEND], "Read-only file system"),
    ("validate", ["validate", "dambreak", "--dx", "0.0146", "--t-end", "0.01", "--out", "{ro}/val", "--quiet"],
     "Read-only file system"),
    ("channel-stats-out", ["channel-stats", "{channel}", "--out", "{ro}/stats", "--quiet", "--no-images"],
     "Read-only file system"),
    ("bench-out", ["bench", "stability", "--quick", "--out", "{ro}/bench", "--quiet"], "Read-only file system"),
    ("compare-video", ["compare", "--dx", "0.0146", "--t-end", "0.004", "--video", "{ro}/c.mp4", "--quiet"],
     "Read-only file system"),
]


@pytest.mark.slow
@pytest.mark.parametrize("argv,needle", [c[1:] for c in READ_ONLY], ids=[c[0] for c in READ_ONLY])
def test_a_read_only_file_system_is_one_line_and_changes_nothing(tmp_path, reference, capsys, argv, needle):
    inputs = Inputs(tmp_path, reference)
    with tmpfs(tmp_path / "ro", "4m") as ro:
        _copy_run(reference, ro / "run")
        (ro / "empty").mkdir()
        remount(ro, "ro")
        inputs["ro"] = str(ro)
        args = [a.format_map(inputs) for a in argv]
        before = tree(tmp_path)
        capsys.readouterr()
        rc = cli.main(args)
        err = capsys.readouterr().err
        assert rc == 2 and needle in one_line(err)
        assert tree(tmp_path) == before


# ---------------------------------------------------------------- resume

def test_resuming_a_completed_run_changes_nothing(tmp_path, reference, capsys):
    run = _copy_run(reference, tmp_path / "run")
    before = tree(run)
    capsys.readouterr()
    assert cli.main(["--resume", str(run)]) == 0
    assert "nothing to do" in one_line(capsys.readouterr().err)
    assert tree(run) == before  # run.json (its wall time, its speed) untouched


@pytest.mark.slow
def test_a_truncated_latest_snapshot_is_named_and_the_run_resumes_to_the_same_result(tmp_path, reference, capsys):
    run = _copy_run(reference, tmp_path / "run")
    latest = run / "snapshots" / "snap_00002.npz"
    latest.write_bytes(latest.read_bytes()[:1000])
    rec = json.loads((run / "run.json").read_text())
    rec["status"] = "running"  # as a run killed while it wrote its last snapshot
    (run / "run.json").write_text(json.dumps(rec))
    capsys.readouterr()
    assert cli.main(["--resume", str(run), "--quiet"]) == 0
    line = one_line(capsys.readouterr().err)
    assert "snapshots/snap_00002.npz" in line and "truncated or damaged" in line
    assert "resuming from snapshots/snap_00001.npz (t = 0.02 s)" in line
    assert_same_run(reference, run)


@pytest.mark.slow
def test_a_resumed_run_that_diverges_leaves_no_frames_of_the_earlier_run(tmp_path, reference, capsys):
    run = _copy_run(reference, tmp_path / "run")
    (run / "snapshots" / "snap_00002.npz").write_bytes(b"damaged")  # resume from t = 0.02 s
    rec = json.loads((run / "run.json").read_text())
    rec["config"]["physics"]["dt_fixed"] = 0.0008  # a run whose fixed step is far too long (a resume keeps it)
    (run / "run.json").write_text(json.dumps(rec))
    capsys.readouterr()
    rc = cli.main(["--resume", str(run), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3 and "diverged at t =" in err.splitlines()[-1]
    assert len(list(run.glob("frame_*.png"))) == metrics_rows(run) == 3  # t = 0, 0.01, 0.02: nothing after
    assert not (run / "snapshots" / "snap_00002.npz").exists() and (run / "snapshots" / "snap_last.npz").exists()
    assert json.loads((run / "run.json").read_text())["status"] == "diverged"


# ---------------------------------------------------------------- accepted as typed, and the help

def test_numbers_are_read_as_people_type_them(tmp_path, capsys):
    assert cli.main(["--preset", "dambreak", "--set", "physics.cs=1e-1", "--set", "physics.nu=1E-6",
                     "--show-config"]) == 0
    out = capsys.readouterr().out
    cfg = yaml.safe_load(out)  # --show-config: the resolved YAML, its keys commented
    assert cfg["physics"]["cs"] == 0.1 and cfg["physics"]["nu"] == 1.0e-6
    f = tmp_path / "mine.yaml"
    f.write_text("physics:\n  cs: 2e-1\n")
    assert cli.main(["--config", str(f), "--show-config"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["physics"]["cs"] == 0.2


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in cli.SUBCOMMANDS:
        assert sum(line.strip().startswith(name + " ") for line in out.splitlines()) == 1, name


# ---------------------------------------------------------------- one rule for every command that writes

def _user_outputs(d: Path) -> Path:
    """A folder of the user's own files, named as channel-stats and bench name theirs."""
    d.mkdir(parents=True)
    for name in ("stats.json", "profile.csv", "surface.png", "accuracy.csv"):
        (d / name).write_text(f"the user's {name}\n")
    return d


def _lock_record(pid: int) -> str:
    return json.dumps({"pid": pid, "host": socket.gethostname(), "started": "earlier"})


def test_channel_stats_and_bench_refuse_a_folder_of_the_users_files(tmp_path, reference, capsys):
    inputs = Inputs(tmp_path, reference)
    mine = _user_outputs(tmp_path / "mine")
    before = tree(tmp_path)
    for args in (["channel-stats", inputs["channel"], "--out", str(mine), "--no-images", "--quiet"],
                 ["bench", "accuracy", "--quick", "--out", str(mine), "--quiet"]):
        before = tree(tmp_path)
        capsys.readouterr()
        assert cli.main(args) == 2, args
        line = one_line(capsys.readouterr().err)
        assert str(mine) in line and "--overwrite" in line, line
        assert tree(tmp_path) == before
    # with --overwrite channel-stats replaces its own files and keeps the user's others
    (mine / "notes.txt").write_text("mine")
    assert cli.main(["channel-stats", inputs["channel"], "--out", str(mine), "--no-images", "--quiet",
                     "--overwrite"]) == 0
    assert (mine / "notes.txt").read_text() == "mine"
    assert (mine / "accuracy.csv").read_text() == "the user's accuracy.csv\n"
    assert json.loads((mine / "stats.json").read_text())["window_snapshots"] >= 1 and not (mine / "run.lock").exists()


def test_bench_and_channel_stats_take_the_folders_lock(tmp_path, reference, capsys):
    inputs = Inputs(tmp_path, reference)
    for args, d in ((["bench", "stability", "--quick", "--out", "{d}", "--quiet"], tmp_path / "bench"),
                    (["channel-stats", inputs["channel"], "--out", "{d}", "--no-images", "--quiet"], tmp_path / "st")):
        holder = OutputFolder(d, "--out")
        holder.lock()  # another bench (or statistics) writing there now
        try:
            capsys.readouterr()
            assert cli.main([a.format(d=d) for a in args]) == 2
            line = one_line(capsys.readouterr().err)
            assert f"run.lock is held by PID {os.getpid()} on {socket.gethostname()}" in line
            assert [p.name for p in d.iterdir()] == ["run.lock"]
        finally:
            holder.unlock()


def test_compare_takes_the_lock_of_the_folders_it_writes(tmp_path, capsys):
    args = ["compare", "--dx", "0.0146", "--t-end", "0.004", "--quiet"]
    for folder, more in ((tmp_path / "videos", ["--video", str(tmp_path / "videos" / "c.mp4")]),
                         (tmp_path / "frames", ["--video", str(tmp_path / "c.mp4"), "--frames", str(tmp_path / "frames")])):
        holder = OutputFolder(folder, "--out")
        holder.lock()  # a run, a bench or another compare writing there now
        try:
            before = tree(tmp_path)
            capsys.readouterr()
            assert cli.main([*args, *more]) == 2
            line = one_line(capsys.readouterr().err)
            assert f"run.lock is held by PID {os.getpid()} on {socket.gethostname()}" in line, line
            assert tree(tmp_path) == before
        finally:
            holder.unlock()


def test_compare_writes_its_video_through_no_link(tmp_path):
    """A link where compare's temporary video used to go (a name anyone could foresee) is not followed."""
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "out"
    out.mkdir()
    theirs = tmp_path / "theirs.txt"
    theirs.write_text("the user's\n")
    (out / f".c.{os.getpid()}.tmp.mp4").symlink_to(theirs)
    assert cli.main(["compare", "--methods", "sph", "--dx", "0.0146", "--t-end", "0.004", "--quiet", "--video",
                     str(out / "c.mp4")]) == 0
    assert theirs.read_text() == "the user's\n"
    assert not (out / "c.mp4").is_symlink() and (out / "c.mp4").stat().st_size > 0


@pytest.mark.parametrize("args,needle", [
    (["--delta", "5"], "--delta = '5'"),
    (["--dx", "1"], "scene.dx = 1.0"),
])
def test_a_bench_refused_up_front_leaves_no_folder(tmp_path, capsys, args, needle):
    out = tmp_path / "new" / "bench"
    capsys.readouterr()
    assert cli.main(["bench", "stability", "--quick", *args, "--out", str(out), "--quiet"]) == 2
    assert needle in one_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("target", ["record", "dangling"])
def test_run_lock_is_never_opened_through_a_link(tmp_path, reference, capsys, target):
    """DIR/run.lock -> the user's file (a lock record naming this host and a dead PID, or no file at all): the run
    and the resume are refused, the file is not written, nor created."""
    v = tmp_path / "v.json"
    if target == "record":
        v.write_text(_lock_record(dead_pid()))
    for args, d in (([*RUN, "--frames", "{d}"], tmp_path / "empty"), (["--resume", "{d}", *EXTEND], tmp_path / "run")):
        if d.name == "run":
            _copy_run(reference, d)
        else:
            d.mkdir()
        (d / "run.lock").symlink_to(v)
        before = tree(tmp_path)
        capsys.readouterr()
        assert cli.main([a.format(d=d) for a in args]) == 2
        line = one_line(capsys.readouterr().err)
        assert "run.lock is a symbolic link" in line and "?" not in line, line
        assert tree(tmp_path) == before and (v.exists() == (target == "record"))


def test_channel_stats_does_not_follow_a_link_in_the_run_folder(tmp_path, reference, capsys):
    run = Path(Inputs(tmp_path, reference)["channel"])
    mine = _user_outputs(tmp_path / "mine")
    (run / "channel_stats").symlink_to(mine)
    before = tree(tmp_path)
    capsys.readouterr()
    assert cli.main(["channel-stats", str(run), "--no-images", "--quiet"]) == 2
    assert "channel_stats, the default, is a symbolic link" in one_line(capsys.readouterr().err)
    assert tree(tmp_path) == before


@pytest.mark.parametrize("what", ["link", "file"])
def test_overwrite_never_follows_or_replaces_a_users_snapshots(tmp_path, reference, capsys, what):
    """snapshots/ a link to the user's folder, or the user's plain file: --overwrite is refused before anything is
    removed, and the resume it would suggest is not needed (the earlier run is whole)."""
    run = _copy_run(reference, tmp_path / "run")
    theirs = tmp_path / "theirs"
    shutil.move(run / "snapshots", theirs)
    if what == "link":
        (run / "snapshots").symlink_to(theirs)
    else:
        (run / "snapshots").write_text("the user's notes\n")
    before = tree(tmp_path)
    capsys.readouterr()
    assert cli.main([*RUN, "--frames", str(run), "--overwrite"]) == 2
    line = one_line(capsys.readouterr().err)
    assert f"{run / 'snapshots'} is a {'symbolic link' if what == 'link' else 'file'}" in line, line
    assert "--resume" not in line
    assert tree(tmp_path) == before


# ---------------------------------------------------------------- a resume is the same run

@pytest.mark.parametrize("args,needle", [
    (["--method", "xsph"], "--method = 'xsph': the run's own physics.method = 'sph'"),
    (["--set", "scene.h_factor=1.5"], "--set scene.h_factor = 1.5"),
    (["--set", "physics.g=5"], "--set physics.g = 5"),
    (["--size", "640x400"], "--size = '640x400': the run's own render.width"),
    (["--dx", "0.005"], "--dx = 0.005"),
    (["--set", "time.frame_interval=0.005"], "--set time.frame_interval"),
    (["--vtk"], "--vtk = True: not with --resume of a run without VTK files"),
    (["--set", "run.precision=f64"], "--set run.precision = 'f64'"),
])
def test_a_resume_that_changes_the_run_is_refused_naming_the_flag(tmp_path, reference, capsys, args, needle):
    run = _copy_run(reference, tmp_path / "run")
    before = tree(run)
    capsys.readouterr()
    assert cli.main(["--resume", str(run), *EXTEND, *args, "--threads", "1"]) == 2
    line = one_line(capsys.readouterr().err)
    assert needle in line and "--from-snapshot" in line, line
    assert tree(run) == before


@pytest.mark.slow
def test_a_changed_run_starts_from_a_snapshot_and_says_where_it_came_from(tmp_path, reference, capsys):
    snap = reference / "snapshots" / "snap_00001.npz"  # t = 0.02 s
    out = tmp_path / "xsph"
    assert cli.main([*RUN, "--frames", str(out), "--from-snapshot", str(snap), "--method", "xsph",
                     "--t-end", "0.03"]) == 0
    rec = json.loads((out / "run.json").read_text())
    src = rec["from_snapshot"]
    assert src["snapshot"] == str(snap.resolve()) and src["t"] == pytest.approx(0.02) and src["step"] > 0
    assert src["run"] == str(reference.resolve()) and src["config"]["physics"]["method"] == "sph"
    assert rec["config"]["physics"]["method"] == "xsph" and rec["status"] == "completed"
    t = [float(line.split(",")[0]) for line in (out / "metrics.csv").read_text().splitlines()[1:]]
    assert t == pytest.approx([0.02, 0.03]) and len(list(out.glob("frame_*.png"))) == 2
    with np.load(out / "snapshots" / "snap_00000.npz") as z, np.load(snap) as s:
        assert np.array_equal(z["state_x"], s["state_x"])  # frame 0 is the snapshot's state
    # it resumes as any run, from its own start where the shorter run's end is off the schedule
    assert cli.main(["--resume", str(out), "--t-end", "0.04", "--quiet"]) == 0
    rec = json.loads((out / "run.json").read_text())
    assert rec["from_snapshot"] == src and rec["resumed_from"].endswith("snap_00000.npz")
    t = [float(line.split(",")[0]) for line in (out / "metrics.csv").read_text().splitlines()[1:]]
    assert t == pytest.approx([0.02, 0.03, 0.04]) and len(list(out.glob("frame_*.png"))) == 3
    # another scene's snapshot, one at or after the end time, one of text: one line, nothing made
    text = tmp_path / "text.npz"
    with np.load(snap) as z:
        np.savez(text, **{**{k: z[k] for k in z.files}, "state_x": np.full(len(z["state_x"]), "x")})
    for f, args, needle in ((snap, ["--dx", "0.005"], "--from-snapshot"), (snap, ["--t-end", "0.02"], "time.t_end = 0.02"),
                            (text, [], "state_x holds <U1")):
        capsys.readouterr()
        assert cli.main([*RUN, "--frames", str(tmp_path / "other"), "--from-snapshot", str(f), *args]) == 2
        assert needle in one_line(capsys.readouterr().err)
        assert not (tmp_path / "other").exists()


@pytest.mark.parametrize("t_end", ["0.035", "0.03"])
def test_extending_a_completed_run_gives_the_straight_runs_frames_and_state(tmp_path, reference, t_end):
    """A run to 0.035 s (its last frame and snapshot off the 0.01 / 0.02 s grid), or to 0.03 s (its last snapshot
    off the grid), extended to 0.04 s: the frames, metrics and snapshots of the straight run to 0.04 s, numbered
    as they are, and its state bit for bit."""
    run = tmp_path / "run"
    assert cli.main([*RUN, "--frames", str(run), "--t-end", t_end]) == 0
    first = json.loads((run / "run.json").read_text())
    assert cli.main(["--resume", str(run), "--t-end", "0.04", "--quiet"]) == 0
    assert_same_run(reference, run)
    assert sorted(p.name for p in run.glob("snapshots/*")) == ["snap_00000.npz", "snap_00001.npz", "snap_00002.npz"]
    rec = json.loads((run / "run.json").read_text())
    assert rec["resumed_from"].endswith("snap_00001.npz") and rec["history"][0]["wall_time_s"] == first["wall_time_s"]
    assert rec["wall_time_total_s"] > rec["wall_time_s"]


# ---------------------------------------------------------------- signals

def test_sighup_is_sigterm_and_the_resumed_run_keeps_no_interrupted_state(tmp_path, reference):
    out = tmp_path / "out"
    rc, err = _start_and_signal(out, signal.SIGHUP, when_frame=0)
    assert rc == 129 and "interrupted (SIGHUP)" in one_line(err) and "--resume" in err
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "interrupted" and rec["interrupted_by"] == "SIGHUP"
    assert (out / "snapshots" / "snap_interrupted.npz").exists()
    assert cli.main(["--resume", str(out), "--quiet"]) == 0
    assert not (out / "snapshots" / "snap_interrupted.npz").exists()
    assert_same_run(reference, out)


def test_sigterm_while_a_tank_settles_keeps_the_settling(tmp_path, capsys, monkeypatch):
    from app import config
    settle = config.settle

    def settle_then_signal(sc, t, callback=None):  # SIGTERM after the first settling step
        def on_step(sim):
            if sim.step_count == 1:
                os.kill(os.getpid(), signal.SIGTERM)
            callback(sim)
        return settle(sc, t, callback=on_step)

    monkeypatch.setattr(config, "settle", settle_then_signal)
    args = ["--preset", "tank_at_rest", "--dx", "0.0146", "--size", "160x120", "--quiet", "--headless",
            "--set", "scene.settle_time=0.004", "--t-end", "0.002"]
    out = tmp_path / "out"
    capsys.readouterr()
    assert cli.main([*args, "--frames", str(out)]) == 143
    assert "interrupted (SIGTERM) at t = 0 s" in one_line(capsys.readouterr().err)
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    monkeypatch.setattr(config, "settle", settle)
    lattice = config.build_scene(config.resolve("tank_at_rest", overrides=["scene.dx=0.0146"]))
    with np.load(out / "snapshots" / "snap_00000.npz") as z:  # settled: moved off the lattice, then at rest
        fluid = z["kind"] == 0
        assert not np.allclose(z["x"][fluid], lattice.x[fluid], rtol=0, atol=1e-7) and not z["v"].any()
    assert cli.main(["--resume", str(out), "--quiet"]) == 0
    assert json.loads((out / "run.json").read_text())["status"] == "completed"


# ---------------------------------------------------------------- the Python API (Simulation)
@pytest.fixture(scope="module")
def small_sim():
    from solver import Params, Simulation, scene
    return Simulation(scene.dam_break(0.02), Params(method="present"))


def test_set_method_refuses_an_unknown_method_and_keeps_the_old_one(small_sim):
    from solver import ConfigError
    with pytest.raises(ConfigError, match="method"):
        small_sim.set_method("foo")
    assert small_sim.params.method == "present"
    small_sim.step()  # the parameters still validate


@pytest.mark.parametrize("dt_max", [-1.0, 0.0, float("nan"), float("inf"), "0.1", True])
def test_step_refuses_a_dt_max_that_is_not_a_positive_span(small_sim, dt_max):
    """step(dt_max=-1) stepped backwards and dt_max=0 counted a step of no length: both are refused in one
    line naming dt_max, and the state is left as it was."""
    from solver import ConfigError
    t, n = small_sim.t, small_sim.step_count
    with pytest.raises(ConfigError, match="dt_max"):
        small_sim.step(dt_max=dt_max)
    assert (small_sim.t, small_sim.step_count) == (t, n)
    assert small_sim.step(dt_max=1e-5) <= 1e-5 and small_sim.t > t
