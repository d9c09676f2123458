"""sph-app compare: the side-by-side video, lock-step runs, divergence, bad input, the GIF fallback."""
import json
import subprocess
import sys
from pathlib import Path

import imageio.v2 as imageio
import imageio.v3 as iio
import numpy as np
import pytest

from app import compare_plan
from app.compare import main_compare
from app.compare_frames import geometry, layout
from app.compare_plan import parse_per_method
from solver.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
COARSE = ["--preset", "dambreak", "--dx", "0.0073", "--quiet"]  # 800 fluid particles


def _json(path):
    return json.loads(Path(path).read_text())


def _panel(img, box, skip_label=True):
    """A panel of a frame, without its label band and its separator line."""
    top = 30 if skip_label else 0
    return img[box["y"] + top:box["y"] + box["h"], box["x"] + 2:box["x"] + box["w"]].astype(int)


def _video_frames(path):
    with imageio.get_reader(str(path)) as rd:
        meta = rd.get_meta_data()
        frames = [f for f in rd]
    return frames, meta


@pytest.mark.slow
def test_side_by_side_video(tmp_path):
    video, frames_dir = tmp_path / "out" / "compare.mp4", tmp_path / "frames"
    rc = main_compare([*COARSE, "--t-end", "0.1", "--size", "480x192", "--video", str(video), "--frames",
                       str(frames_dir), "--overlay-experiment"])
    assert rc == 0
    frames, meta = _video_frames(video)
    assert len(frames) == 6  # t = 0, 0.02, ..., 0.1
    assert all(f.shape == (192, 480, 3) for f in frames)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and meta["fps"] == 25
    pngs = sorted(frames_dir.glob("frame_*.png"))
    assert [p.name for p in pngs] == [f"frame_{k:05d}.png" for k in range(6)]
    last = iio.imread(pngs[-1])
    assert np.abs(frames[-1].astype(int) - last.astype(int)).mean() < 4  # the video holds the composed frames
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1  # the water moved

    rec = _json(video.parent / "compare.json")
    assert rec["status"] == "completed" and rec["frames"] == 6 and rec["video_format"] == "mp4"
    assert rec["frame_times"] == pytest.approx([0.0, 0.02, 0.04, 0.06, 0.08, 0.1])
    runs = rec["runs"]
    assert [r["method"] for r in runs] == ["sph", "xsph", "present"]
    assert all(r["status"] == "completed" and r["t_reached"] == pytest.approx(0.1) for r in runs)
    assert [r["visc_mult"] for r in runs] == [100, 100, 1]
    assert runs[2]["label"].startswith("present") and "C_S = 0.10" in runs[2]["label"]
    # lock-step output: one time per frame for all, but each method its own steps; and the methods differ
    assert len({r["state_sha1"] for r in runs}) == 3
    boxes = [r["panel"] for r in runs]
    assert len({b["y"] for b in boxes}) == 1 and len({b["x"] for b in boxes}) == 3  # side by side
    panels = [_panel(last, b) for b in boxes]
    w = min(p.shape[1] for p in panels)
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.abs(panels[i][:, :w] - panels[j][:, :w]).mean() > 0.2, (i, j)
    # one colour scale: the bar to the right of the panels holds the whole jet map
    bar = last[:, boxes[-1]["x"] + boxes[-1]["w"]:]
    assert (bar[..., 0] > 240).any() and (bar[..., 2] > 240).any() and (bar[..., 1] > 240).any()
    # the experiment's front is drawn (magenta, which the jet map never uses)
    magenta = (last[..., 0] > 150) & (last[..., 1] < 80) & (last[..., 2] > 150)
    assert all(magenta[b["y"]:b["y"] + b["h"], b["x"]:b["x"] + b["w"]].sum() > 20 for b in boxes)


@pytest.mark.slow
def test_a_diverging_method_is_frozen_and_the_others_go_on(tmp_path, capsys):
    video, frames_dir = tmp_path / "c.mp4", tmp_path / "frames"
    # a fixed dt of 1 ms is ten times the acoustic limit at dx = 7.3 mm: sph blows up within a few steps
    rc = main_compare(["--preset", "dambreak", "--dx", "0.0073", "--t-end", "0.1", "--size", "480x192",
                       "--methods", "sph,present", "--dt-fixed", "sph=0.001", "--video", str(video),
                       "--frames", str(frames_dir)])
    assert rc == 3
    err = capsys.readouterr().err
    assert "sph diverged at t = " in err and "Traceback" not in err
    frames, _ = _video_frames(video)
    assert len(frames) == 6
    rec = _json(tmp_path / "compare.json")
    sph, present = rec["runs"]
    assert sph["status"] == "diverged" and sph["diverged"]["t"] < 0.02 and sph["dt_fixed"] == 0.001
    assert "dt = 0.001 s fixed" in sph["label"]
    assert present["status"] == "completed" and present["t_reached"] == pytest.approx(0.1)
    assert present["dt_fixed"] is None and present["steps"] > 500
    imgs = [iio.imread(p) for p in sorted(frames_dir.glob("frame_*.png"))]
    b_sph, b_pr = sph["panel"], present["panel"]
    # frozen from the first frame after the divergence on, and labelled in red
    assert all(np.array_equal(_panel(imgs[1], b_sph, False), _panel(im, b_sph, False)) for im in imgs[2:])
    red = (imgs[-1][..., 0] > 150) & (imgs[-1][..., 1] < 60) & (imgs[-1][..., 2] < 60)
    assert red[b_sph["y"]:b_sph["y"] + b_sph["h"], b_sph["x"]:b_sph["x"] + b_sph["w"]].sum() > 50
    assert red[b_pr["y"]:b_pr["y"] + b_pr["h"], b_pr["x"]:b_pr["x"] + b_pr["w"]].sum() == 0
    # the other method goes on
    assert np.abs(_panel(imgs[1], b_pr) - _panel(imgs[-1], b_pr)).mean() > 0.5


BAD = [
    (["--methods", "sph,foo"], "--methods = 'foo'"),
    (["--methods", "sph,sph"], "at most once"),
    (["--visc-mult", "sph=abc"], "--visc-mult = 'sph=abc'"),
    (["--visc-mult", "sph=100,,present=1"], "--visc-mult"),
    (["--visc-mult", "sph=-1"], "--visc-mult"),
    (["--visc-mult", "bogus=1"], "bogus=1"),
    (["--methods", "sph,present", "--visc-mult", "xsph=1"], "a method of --methods"),
    (["--cs", "sph=0.2"], "C_S is used by the present method only"),
    (["--dt-fixed", "sph=0"], "--dt-fixed"),
    (["--size", "10x10"], "--size"),
    (["--size", "64x64", "--methods", "sph,xsph,present"], "panels"),
    (["--fps", "0"], "--fps"),
    (["--set", "physics.method=sph"], "use --methods"),
    (["--dx", "0.5"], "scene.dx"),
    (["--no-such-option"], "unrecognized arguments"),
    (["--preset", "tank_at_rest", "--overlay-experiment"], "dam-break"),
]


@pytest.mark.parametrize("extra,needle", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, extra, needle):
    video = tmp_path / "out" / "c.mp4"
    argv = ["--preset", "dambreak", "--t-end", "0.04", "--video", str(video), "--frames", str(tmp_path / "f")]
    argv = argv[2:] + extra if "--preset" in extra else argv + extra
    assert main_compare(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and needle in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_bad_input_through_the_cli_and_existing_output(tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "compare", "--methods", "sph,bogus", "--video",
                        str(tmp_path / "c.mp4")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "bogus" in r.stderr
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "c.mp4").write_bytes(b"old")
    assert main_compare(["--video", str(tmp_path / "c.mp4"), "--quiet"]) == 2  # no --overwrite
    assert (tmp_path / "c.mp4").read_bytes() == b"old"


def test_per_method_values():
    m = ("sph", "xsph", "present")
    assert parse_per_method("--visc-mult", "sph=100,present=1", m) == ({"sph": 100.0, "present": 1.0},
                                                                        {"sph", "present"})
    assert parse_per_method("--visc-mult", "50,present=1", m)[0] == {"sph": 50.0, "xsph": 50.0, "present": 1.0}
    assert parse_per_method("--cs", "0.2", m)[0] == {"sph": 0.2, "xsph": 0.2, "present": 0.2}
    assert parse_per_method("--dt-fixed", None, m) == ({}, set())
    with pytest.raises(ConfigError):
        parse_per_method("--visc-mult", "1,2", m)
    args = compare_plan.build_parser().parse_args(["--video", "x.mp4", "--visc-mult", "sph=200", "--cs", "0.15",
                                              "--methods", "sph,present,present:b", "--cs", "present:b=0"])
    plan = compare_plan.make_plan(args, ffmpeg_probe=lambda: "")
    p = plan.params
    assert (p["sph"].effective_visc_mult, p["present"].effective_visc_mult) == (200, 1)
    assert (p["present"].cs, p["present:b"].cs, p["present:b"].method) == (0.1, 0.0, "present")
    assert layout(3) == (1, 3) and layout(4) == (2, 2) and layout(5) == (2, 3)
    g = geometry(4, (800, 600), 3.0, 1.0)
    assert g["rows"] == 2 and g["cols"] == 2 and g["pw"] * 2 + g["colourbar"] <= 800


@pytest.mark.slow
def test_gif_fallback_without_ffmpeg_and_a_grid(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(compare_plan, "ffmpeg_problem", lambda: "simulated: no ffmpeg executable")
    video = tmp_path / "c.mp4"
    rc = main_compare([*COARSE, "--t-end", "0.04", "--size", "320x240", "--video", str(video),
                       "--methods", "sph,xsph,present,present:cs0", "--cs", "present:cs0=0"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "no MP4: simulated: no ffmpeg executable" in err and "GIF" in err
    assert not video.exists() and (tmp_path / "c.gif").exists()
    gif = iio.imread(tmp_path / "c.gif", index=None)
    assert gif.shape[0] == 3 and gif.shape[1:3] == (240, 320)
    rec = _json(tmp_path / "compare.json")
    assert rec["video_format"] == "gif" and "simulated" in rec["ffmpeg_missing"]
    boxes = [r["panel"] for r in rec["runs"]]
    assert len({b["y"] for b in boxes}) == 2 and len({b["x"] for b in boxes}) == 2  # 2 x 2 grid
    assert rec["runs"][3]["name"] == "present:cs0" and rec["runs"][3]["cs"] == 0.0


@pytest.mark.slow
def test_a_failed_frame_write_stops_with_one_line_and_keeps_the_frames_before(tmp_path, capsys, monkeypatch):
    """The frames are written on a thread of their own (app.fileio.WriteQueue): a disk that fills at the third
    PNG stops the run with one line naming the file, keeps frames 0 and 1, writes none after the failed one
    and leaves no part of the video."""
    import errno

    from app import render
    real, calls = render.write_png, []

    def failing(path, img):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, img)

    monkeypatch.setattr(render, "write_png", failing)
    video, frames_dir = tmp_path / "c.mp4", tmp_path / "frames"
    rc = main_compare([*COARSE, "--t-end", "0.1", "--size", "320x128", "--video", str(video), "--frames",
                       str(frames_dir), "--methods", "sph,present"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "frame_00002.png" in err[0] and "No space left" in err[0]
    assert sorted(p.name for p in frames_dir.iterdir()) == ["frame_00000.png", "frame_00001.png"]
    assert len(calls) == 3  # frames 3 - 5 were dropped, not written after the missing one
    assert not video.exists() and not list(tmp_path.glob(".c.*"))  # no video, no temporary part of it


@pytest.mark.slow
def test_shared_kernels_equal_one_simulation_per_method(tmp_path):
    recs = []
    for mode in ("shared", "per-method"):
        d = tmp_path / mode
        rc = main_compare([*COARSE, "--t-end", "0.04", "--size", "320x160", "--methods", "xsph,present",
                           "--kernels", mode, "--video", str(d / "c.mp4"), "--frames", str(d / "f")])
        assert rc == 0
        recs.append(_json(d / "compare.json"))
    assert [r["state_sha1"] for r in recs[0]["runs"]] == [r["state_sha1"] for r in recs[1]["runs"]]
    for k in range(3):
        a = iio.imread(tmp_path / "shared" / "f" / f"frame_{k:05d}.png")
        b = iio.imread(tmp_path / "per-method" / "f" / f"frame_{k:05d}.png")
        assert np.array_equal(a, b)


@pytest.mark.slow
def test_3d_preset_side_views(tmp_path):
    video = tmp_path / "c.mp4"
    rc = main_compare(["--preset", "dambreak3d", "--t-end", "0.004", "--frame-interval", "0.002", "--size",
                       "320x160", "--methods", "sph,present", "--video", str(video), "--quiet"])
    assert rc == 0
    frames, _ = _video_frames(video)
    assert len(frames) == 3 and frames[0].shape == (160, 320, 3)
    rec = _json(tmp_path / "compare.json")
    assert rec["dim"] == 3 and all(r["status"] == "completed" for r in rec["runs"])
    for r in rec["runs"]:
        p = _panel(frames[-1], r["panel"])
        assert (p[..., 2] > 200).sum() > 100  # blue water in each side view


@pytest.mark.slow
def test_the_configurations_probes_are_in_compare_json(tmp_path):
    """compare with a configuration's probes: each method's values at every output time, t = 0 first, in
    compare.json; at t = 0 a load sensor on the wall behind the column reads the hydrostatic rho0 g (H - y),
    one on the far wall (dry) 0; the same values whether the methods share one Simulation or have one each."""
    import yaml
    cfg = yaml.safe_load((ROOT / "presets" / "dambreak_pressure.yaml").read_text())
    cfg["probes"].append({"name": "PL", "kind": "pressure", "at": [0.0, 0.3]})
    conf = tmp_path / "c.yaml"
    conf.write_text(yaml.safe_dump(cfg))
    recs = []
    for mode in ("shared", "per-method"):
        d = tmp_path / mode
        rc = main_compare(["--config", str(conf), "--dx", "0.06", "--t-end", "0.1", "--frame-interval", "0.05",
                           "--size", "320x160", "--methods", "sph,present", "--kernels", mode,
                           "--video", str(d / "c.mp4")])
        assert rc == 0
        recs.append(_json(d / "compare.json"))
    H = 0.6  # the preset's column: 10 particles of 0.06 m
    for run in recs[0]["runs"]:
        pr = run["probes"]
        assert pr["t"] == pytest.approx([0.0, 0.05, 0.1]) and len(pr["P1"]) == len(pr["PL"]) == 3
        assert pr["P1"][0] == 0.0  # the column has not reached the far wall
        assert pr["PL"][0] == pytest.approx(1000.0 * 9.81 * (H - 0.3), rel=0.05)
    assert [r["probes"] for r in recs[0]["runs"]] == [r["probes"] for r in recs[1]["runs"]]
