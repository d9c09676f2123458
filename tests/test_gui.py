"""The interactive window: its controller without a window, its pieces, no-Vulkan / no-display exits,
and a real window under Xvfb driven by xdotool (skipped where xvfb-run, xdotool or lavapipe are missing)."""
import glob
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app import gui_script
from app import gui_state as gs
from solver import Params, Simulation, scene

ROOT = Path(__file__).resolve().parents[1]
LAVAPIPE = glob.glob("/usr/share/vulkan/icd.d/lvp_icd*.json")  # Mesa's CPU Vulkan (mesa-vulkan-drivers)
COARSE = ["--preset", "dambreak", "--dx", "0.0073"]


@pytest.fixture(scope="module")
def sim():
    return Simulation(scene.dam_break(0.0073), Params(method="sph"))


@pytest.fixture
def ctrl(sim):
    events = []
    c = gs.GuiController(sim, ranges=gs.default_ranges(sim.scene), log=events.append, steps_per_frame=3)
    c.events = events
    c.set_restart_on_method(False)
    yield c
    sim.params.cs, sim.params.visc_mult, sim.params.dt_fixed = 0.1, None, None
    sim.set_method("sph")
    c.set_pressure("wcsph")
    c.reset()


def _x(sim):
    return sim.snapshot().x


# ---------------------------------------------------------------- the controller
@pytest.mark.slow
def test_sliders_set_the_running_model_clamped(ctrl, sim):
    ctrl.apply("cs", 0.25)
    assert sim.params.cs == 0.25
    ctrl.apply("cs", 0.9)
    assert sim.params.cs == gs.CS_RANGE[1]
    ctrl.apply("cs", -1)
    assert sim.params.cs == 0.0
    assert sim.params.effective_visc_mult == 100.0  # sph's default
    ctrl.apply("visc", gs.log_visc_to_mult(2.5))
    assert sim.params.visc_mult == pytest.approx(10**2.5)
    ctrl.apply("visc", 5000)
    assert sim.params.visc_mult == 1000.0
    ctrl.apply("visc", 0.1)
    assert sim.params.visc_mult == 1.0
    ctrl.apply("visc_default")
    assert sim.params.visc_mult is None and sim.params.effective_visc_mult == 100.0
    assert gs.log_visc_to_mult(0) == 1.0 and gs.log_visc_to_mult(3) == pytest.approx(1000.0)
    assert gs.mult_to_log_visc(100.0) == pytest.approx(2.0)
    assert [e["event"] for e in ctrl.events].count("cs") == 3


def test_a_slider_change_acts_at_the_next_step(ctrl, sim):
    ctrl.set_method("present")
    for _ in range(30):
        sim.step()
    st = sim.state()
    ctrl.apply("cs", 0.3)
    ctrl.single_step()
    with_sps = _x(sim)
    sim.load_state(st)
    ctrl.apply("cs", 0.0)
    ctrl.single_step()
    without = _x(sim)
    sim.load_state(st)
    ctrl.apply("visc", 1000)
    ctrl.single_step()
    viscous = _x(sim)
    assert np.abs(with_sps - without).max() > 0  # the SPS stress of C_S = 0.3 moved the particles
    assert np.abs(viscous - without).max() > 0


def test_method_switch_continues_or_restarts(ctrl, sim):
    x0 = _x(sim)
    ctrl.run_frame()
    ctrl.run_frame()
    t1, s1 = sim.t, sim.step_count
    assert s1 == 6 and t1 > 0
    ctrl.apply("method", "xsph")  # continue from the current state
    assert sim.params.method == "xsph" and (sim.t, sim.step_count) == (t1, s1)
    ctrl.apply("restart_on_method", True)
    ctrl.apply("method", 3)  # the key '3'
    assert sim.params.method == "present" and sim.t == 0.0 and sim.step_count == 0
    assert np.array_equal(_x(sim), x0)
    assert sim.params.effective_visc_mult == 1.0  # an untouched multiplier follows the method
    ev = [e for e in ctrl.events if e["event"] == "method"]
    assert [(e["value"], e["restart"]) for e in ev] == [("xsph", False), ("present", True)]
    with pytest.raises(ValueError):
        ctrl.apply("method", "lbm")
    with pytest.raises(ValueError):
        ctrl.apply("method", 4)


def test_reset_returns_to_t0_and_keeps_the_model(ctrl, sim):
    x0 = _x(sim)
    ctrl.apply("cs", 0.2)
    for _ in range(3):
        ctrl.run_frame()
    assert sim.t > 0
    ctrl.apply("reset")
    assert sim.t == 0.0 and sim.step_count == 0 and sim.params.cs == 0.2
    assert np.array_equal(_x(sim), x0)
    ctrl.run_frame()
    assert sim.step_count == 3  # still running


def test_pause_and_single_step(ctrl, sim):
    ctrl.apply("toggle_pause")
    assert ctrl.paused and ctrl.run_frame() == 0 and sim.step_count == 0
    ctrl.apply("step")
    assert sim.step_count == 1 and ctrl.paused
    assert ctrl.run_frame() == 0 and sim.step_count == 1
    ctrl.apply("resume")
    assert ctrl.run_frame() == 3 and sim.step_count == 4
    ctrl.apply("steps_per_frame", 7)
    assert ctrl.run_frame() == 7 and not ctrl.auto_steps
    assert ctrl.status()["state"] == "running"


def test_divergence_turns_the_status_red_and_reset_recovers(ctrl, sim):
    ctrl.run_frame()
    sim.params.dt_fixed = 30 * sim.dt_cfl  # far beyond the acoustic limit
    ctrl.apply("steps_per_frame", 50)
    for _ in range(20):
        ctrl.run_frame()
        if ctrl.diverged:
            break
    st = ctrl.status()
    assert st["state"] == "diverged" and "diverged at t =" in st["diverged"] and ctrl.paused
    t_bad = sim.t
    assert ctrl.run_frame() == 0 and sim.t == t_bad  # stays put, the window stays open
    assert np.all(np.isfinite(_x(sim)))  # the state before the failing step
    assert any(e["event"] == "diverged" for e in ctrl.events)
    sim.params.dt_fixed = None
    ctrl.apply("reset")
    assert ctrl.status()["state"] == "running" and ctrl.diverged is None and sim.t == 0.0
    assert ctrl.run_frame() == 50


def test_the_pressure_solver_switches_the_running_simulation_at_the_next_step(ctrl, sim, monkeypatch):
    """WCSPH -> DFSPH from the current state: DFSPH's solves run (iterations > 0), its dt follows the flow
    speed (several times WCSPH's acoustic one), the status and the read-outs name the solver and its solve, and
    the energy read-out's reference moves with the Simulation's (the internal energy that WCSPH stores and DFSPH
    does not is no loss)."""
    from app import gui
    ctrl.run_frame()
    dt_wcsph, t1, s1 = sim.dt, sim.t, sim.step_count
    internal = sim.energy()["internal"]
    st = ctrl.status()
    assert st["pressure"] == "wcsph" and st["solver_iterations"] is None and st["density_error"] is None
    assert "pressure solver: wcsph" in gui.readout_lines(st, dim=2)
    ctrl.apply("pressure", "dfsph")
    assert sim.params.pressure == "dfsph" and (sim.t, sim.step_count) == (t1, s1)  # acts at the next step
    assert [e["value"] for e in ctrl.events if e["event"] == "pressure"] == ["dfsph"]
    ctrl.run_frame()
    stats = sim.solver_stats
    assert stats["iterations_density"] > 0 and 0 <= stats["density_error"] <= sim.params.dfsph_density_error
    assert sim.dt > 5 * dt_wcsph and sim.step_count == s1 + 3
    monkeypatch.setattr(gs, "ENERGY_EVERY_S", 0.0)  # the energy read-out recomputed now
    st = ctrl.status()
    assert (st["pressure"], st["solver_iterations"], st["density_error"]) == \
        ("dfsph", stats["iterations_density"], stats["density_error"])
    e = sim.energy()  # DFSPH's budget, its reference moved by WCSPH's internal energy at the switch
    assert st["energy_change"] == pytest.approx(e["total"] - e["total_0"], rel=1e-9, abs=1e-12)
    assert internal > 0 and abs(st["energy_change"]) < 0.5 * internal
    text = "\n".join(gui.readout_lines(st, dim=2))
    assert f"pressure solver: dfsph {stats['iterations_density']} it, {stats['density_error']:.3f} %" in text
    assert "DFSPH, div v = 0" in text
    ctrl.apply(*gs.key_action("p"))  # p toggles back
    assert sim.params.pressure == "wcsph"
    ctrl.run_frame()
    assert sim.dt < 2 * dt_wcsph and ctrl.status()["solver_iterations"] is None


def test_a_bad_pressure_solver_is_refused_and_changes_nothing(ctrl, sim):
    with pytest.raises(ValueError, match=r"^pressure 'iisph': one of wcsph, dfsph$"):
        ctrl.apply("pressure", "iisph")
    with pytest.raises(ValueError, match="one of wcsph, dfsph"):
        ctrl.apply("pressure", None)
    assert sim.params.pressure == "wcsph" and not [e for e in ctrl.events if e["event"] == "pressure"]
    with pytest.raises(gui_script.ScriptError, match="pressure takes a pressure solver: one of wcsph, dfsph"):
        gui_script.parse_script("5 pressure iisph\n")
    with pytest.raises(gui_script.ScriptError, match="pressure takes"):
        gui_script.parse_script("5 pressure\n")


def test_reset_keeps_the_pressure_solver_and_starts_it_from_t0(ctrl, sim):
    """After a reset under DFSPH the run is the one DFSPH starts at t = 0: the energy audit closes, as it does
    where the run was DFSPH from the start (the t = 0 state is WCSPH's, internal energy included)."""
    ctrl.run_frame()
    ctrl.apply("pressure", "dfsph")
    ctrl.run_frame()
    ctrl.apply("reset")
    assert sim.params.pressure == "dfsph" and sim.t == 0.0 and sim.step_count == 0
    assert ctrl.energy() == (ctrl.energy0, 0.0)
    ctrl.run_frame()
    e = sim.energy()
    assert sim.solver_stats["iterations_density"] > 0 and sim.dt > 1e-3
    assert abs(e["closure"]) < 1e-5 * abs(e["total"])  # without the conversion: WCSPH's internal energy, 2e-3
    assert ctrl.status()["pressure"] == "dfsph"


class _Clock:
    now = 0.0

    def __call__(self):
        return self.now


class _FakeSim:
    """Each step costs `step` s of the fake clock."""
    n, n_fluid, t, step_count, dt, compile_time = 10, 5, 0.0, 0, 1e-4, 0.1
    params = Params(method="sph")

    def __init__(self, clock, step):
        self.clock, self.step_cost = clock, step

    def state(self):
        return {}

    def step(self):
        self.clock.now += self.step_cost
        self.t += self.dt
        self.step_count += 1


def _frames(c, clock, draw, n):
    for _ in range(n):
        t0 = clock.now
        c.run_frame()
        clock.now += draw
        c.frame_done(clock.now - t0)


def test_auto_steps_per_frame_keeps_the_stepping_share_and_the_frame_rate():
    clock = _Clock()
    sim = _FakeSim(clock, step=0.002)
    c = gs.GuiController(sim, clock=clock, energy=lambda s: 0.0)
    assert c.auto_steps and c.steps_per_frame == 1
    _frames(c, clock, 0.016, 60)
    # drawing 16 ms: the aimed 70 % gives frames of 53.3 ms, (53.3 - 16) / 2 = 18.7 -> 19 steps (54 ms, 18.5 fps)
    r = c.rates()
    assert c.steps_per_frame == 19
    assert r["step_share"] == pytest.approx(38 / 54, rel=1e-6) and r["fps"] == pytest.approx(1 / 0.054, rel=1e-6)
    assert r["steps_per_s"] == pytest.approx(19 / 0.054, rel=1e-6)
    _frames(c, clock, 0.035, 30)
    # drawing 35 ms: 70 % would need 117 ms frames (8.6 fps); 10 fps allows (100 - 35) / 2 = 32 steps, and 60 %
    # needs 27: 32 steps, 99 ms frames
    r = c.rates()
    assert c.steps_per_frame == 32 and r["fps"] >= gs.MIN_FPS and r["step_share"] >= gs.MIN_STEP_SHARE
    _frames(c, clock, 0.002, 60)
    # drawing 2 ms: no more than 30 frames a second, the rest steps: (33.3 - 2) / 2 = 15.7 -> 16 steps (34 ms)
    r = c.rates()
    assert c.steps_per_frame == 16 and r["step_share"] == pytest.approx(32 / 34, rel=1e-6)
    assert r["fps"] == pytest.approx(1 / 0.034, rel=1e-6)
    sim.step_cost = 0.006  # the steps got slower (the flow sped up): fewer per frame from the next frame on
    _frames(c, clock, 0.016, 1)
    assert c.steps_per_frame < 16
    _frames(c, clock, 0.016, 30)  # (53.3 - 16) / 6 = 6.2
    r = c.rates()
    assert c.steps_per_frame == 6 and r["step_share"] == pytest.approx(36 / 52, rel=1e-6)


def test_auto_steps_per_frame_keeps_the_share_where_drawing_alone_exceeds_the_frame_budget():
    """Drawing 61 ms: 10 fps would leave stepping 39 ms, 39 %; the rule keeps 60 %: 61 x 1.5 / 2 = 45.75 -> 46
    steps of 2 ms, 153 ms frames."""
    clock = _Clock()
    c = gs.GuiController(_FakeSim(clock, step=0.002), clock=clock, energy=lambda s: 0.0)
    _frames(c, clock, 0.061, 60)
    r = c.rates()
    assert c.steps_per_frame == 46 and r["step_share"] == pytest.approx(92 / 153, rel=1e-6)
    assert r["step_share"] >= gs.MIN_STEP_SHARE


def test_a_fixed_steps_per_frame_is_kept_whatever_the_timing():
    clock = _Clock()
    c = gs.GuiController(_FakeSim(clock, step=0.002), clock=clock, energy=lambda s: 0.0, steps_per_frame=2)
    _frames(c, clock, 0.016, 20)
    assert c.steps_per_frame == 2 and not c.auto_steps
    assert c.rates()["step_share"] == pytest.approx(4 / 20, rel=1e-6)
    c.apply("steps_per_frame", "auto")
    _frames(c, clock, 0.016, 30)
    assert c.auto_steps and c.steps_per_frame == 19


def test_energy_read_out_is_kinetic_potential_and_internal_and_follows_the_run(sim):
    clock = _Clock()
    c = gs.GuiController(sim, clock=clock, steps_per_frame=5)
    # at rest at t = 0: the column's potential energy rho0 g a (2a)^2 / 2 per metre, plus the small internal
    # energy of the hydrostatic compression
    a = sim.scene.info["column_width"]
    pot = sim.rho0 * 9.81 * a * (2 * a) ** 2 / 2
    assert pot < c.energy0 < 1.005 * pot
    for _ in range(4):
        c.run_frame()
    assert c.energy() == (c.energy0, 0.0)  # not recomputed within ENERGY_EVERY_S
    clock.now += gs.ENERGY_EVERY_S
    e, de = c.energy()
    snap = sim.snapshot()
    f = snap.kind == scene.FLUID
    kin = 0.5 * sim.mass * float(np.sum(snap.v[f].astype(float) ** 2))
    assert kin > 0 and e == pytest.approx(gs.total_energy(sim), rel=1e-12) and de == pytest.approx(e - c.energy0)
    assert abs(de) < 0.01 * c.energy0  # 20 steps of a free fall: potential turned into kinetic energy
    st = c.status()
    assert (st["energy"], st["energy_change"]) == (e, de) and st["density_diffusion"] == "no density diffusion"
    sim.params.delta_sph = 0.1
    try:
        assert c.status()["density_diffusion"] == "delta-SPH 0.1" and c.model()["delta_sph"] == 0.1
    finally:
        sim.params.delta_sph = 0.0
    c.reset()
    assert c.energy() == (c.energy0, 0.0)


def test_t_end_pauses_once(sim):
    c = gs.GuiController(sim, t_end=2e-4, steps_per_frame=5)
    for _ in range(4):
        c.run_frame()
    assert c.paused and c.pause_reason == "t_end" and sim.t >= 2e-4
    c.resume()
    assert c.run_frame() == 5
    c.reset()


def test_keys_field_and_requests(ctrl):
    assert gs.key_action(" ") == ("toggle_pause", None) and gs.key_action("Escape") == ("quit", None)
    assert gs.key_action("x") is None
    for k in ("s", "q"):
        ctrl.apply(*gs.key_action(k))
    assert ctrl.take_requests() == ["save", "quit"] and ctrl.take_requests() == []
    ctrl.apply("field", "pressure")
    assert ctrl.status()["field"] == "pressure" and ctrl.status()["range"][1] > 5000  # 2 rho0 g H
    ctrl.apply("auto_range", "on")
    ctrl.observe_range(10.0, 20.0)
    assert ctrl.status()["range"] == (10.0, 20.0)
    ctrl.apply("auto_range", False)
    assert ctrl.status()["range"] == ctrl.default_ranges["pressure"]
    r = gs.default_ranges(ctrl.sim.scene)
    assert r["density"][0] == 1000.0 and 1000.0 < r["density"][1] < 1020.0 and r["nu_t"] == pytest.approx((0.0, 1e-4))
    with pytest.raises(ValueError):
        ctrl.apply("field", "vorticity")
    with pytest.raises(ValueError):
        ctrl.apply("fly")


def test_script_parsing_and_timing():
    items = gui_script.parse_script("# comment\n5 cs 0.2\n1.5s method present\nt=0.01 key space\n\n90 quit\n")
    assert items == [("frame", 5, "cs", 0.2), ("wall", 1.5, "method", "present"), ("sim", 0.01, "key", "space"),
                     ("frame", 90, "quit", None)]
    p = gui_script.ScriptPlayer(items)
    assert p.due(4, 9.0, 1.0) == []
    assert p.due(5, 0.0, 0.0) == [("cs", 0.2)]
    assert p.due(6, 1.6, 0.0) == [("method", "present")]
    assert p.due(7, 1.7, 0.02) == [("key", "space")]
    assert p.due(90, 2.0, 0.02) == [("quit", None)] and p.done
    assert gui_script.parse_script("40 pressure dfsph\n2s toggle_pressure\n") == \
        [("frame", 40, "pressure", "dfsph"), ("wall", 2.0, "toggle_pressure", None)]
    for bad in ("5", "x cs 1", "5 fly", "5 key", "1 cs 1 2"):
        with pytest.raises(gui_script.ScriptError):
            gui_script.parse_script(bad)


# ---------------------------------------------------------------- drawing helpers (no window)
def test_layout_letterboxes_the_view_left_of_the_colour_bar_and_panel():
    from app import gui_draw
    lay = gui_draw.layout(1280, 720, (-0.02, -0.02), (0.6, 0.6))
    assert lay["panel_px"] == 400 and lay["plot_w"] == 1280 - 400 - gui_draw.BAR_PX
    u, v = gui_draw.world_to_canvas(lay, np.array([-0.02, 0.6]), np.array([-0.02, 0.6]))
    assert u[0] >= 0 and u[1] * 1280 <= lay["plot_w"] + 1e-6 and lay["bar"][0] > lay["plot_w"]
    assert v[0] == pytest.approx(0.0) and v[1] == pytest.approx(1.0)  # height-limited, aspect kept
    assert (u[1] - u[0]) * 1280 == pytest.approx((v[1] - v[0]) * 720)
    assert gui_draw.tick_text(0) == "0" and gui_draw.tick_text(2.25) == "2.25" and gui_draw.tick_text(1e-4) == "1.0e-4"
    segs = gui_draw.stroke_text("8.5", 0, 0, 10)
    assert len(segs) == 7 + 1 + 5 and all(0 <= c <= 20 for s in segs for p in s for c in p)


def test_read_outs_show_energy_the_frame_split_and_the_density_diffusion(ctrl):
    from app import gui
    ctrl.run_frame()
    lines = gui.readout_lines(ctrl.status(), dim=2)
    assert len(lines) + 2 == gui.READOUT_LINES  # the stability and recording lines follow
    text = "\n".join(lines)
    e0 = ctrl.sim.energy()["total_0"]  # the solver's budget at t = 0 (kinetic + potential + internal + walls')
    assert f"E = {e0:.2f} J/m   since t = 0: +0" in text and "no density diffusion" in text
    assert "frame: timing after the first frames" in text  # one frame: the first one's steps compiled
    st = {**ctrl.status(), "step_time": 0.003, "draw_time": 0.0172, "steps_per_frame": 13, "step_share": 0.69}
    text = "\n".join(gui.readout_lines(st, dim=2))
    assert "frame: 13 steps 39.0 ms (3.00 ms each), drawing 17.2 ms" in text and "stepping 69 %" in text


def test_read_outs_show_the_configurations_probes_with_their_units(sim):
    """With probes (solver.probes), the read-outs gain a line of their values now, in SI units; they equal a
    sample of the same probes."""
    from app import gui
    from solver.probes import Probes
    specs = [{"name": "P1", "kind": "pressure", "at": [sim.scene.info["far_face"], 0.01]},
             {"name": "H1", "kind": "level", "at": [0.05, 0.0]}, {"name": "U1", "kind": "velocity", "at": [0.05, 0.05]}]
    c = gs.GuiController(sim, ranges=gs.default_ranges(sim.scene), steps_per_frame=2, probes=Probes(sim, specs))
    c.run_frame()
    st = c.status()
    lines = gui.readout_lines(st, dim=2)
    assert len(lines) + 2 == gui.READOUT_LINES + 1
    ref = Probes(sim, specs).sample()
    assert [name for name, _, _ in st["probes"]] == ["P1", "H1", "U1_vx", "U1_vy"]
    assert [u for _, _, u in st["probes"]] == ["Pa", "m", "m/s", "m/s"]
    assert np.allclose([v for _, v, _ in st["probes"]], ref)
    assert lines[-1].startswith("probes: P1 = ") and f"H1 = {ref[1]:.4g} m" in lines[-1]
    assert gs.GuiController(sim, ranges=gs.default_ranges(sim.scene)).status()["probes"] == []


def test_wall_rectangles_cover_exactly_the_wall_particles_cells():
    from app import gui_draw
    sc = scene.dam_break(0.0073)
    kind = sc.kind.copy()
    wall = np.flatnonzero(kind != scene.FLUID)
    kind[wall[::7]] = scene.WALL_SLIP  # mixed kinds: each rectangle holds one
    rects, origin = gui_draw.wall_rectangles(sc.x, kind, sc.dx)
    ij = np.rint((sc.x[wall] - origin) / sc.dx).astype(int)
    want = {(i, j): k for (i, j), k in zip(map(tuple, ij), kind[wall])}
    got = {}
    for i0, j0, i1, j1, k in rects:
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                assert (i, j) not in got  # no overlaps
                got[(i, j)] = k
    assert got == want
    rects, _ = gui_draw.wall_rectangles(sc.x, sc.kind, sc.dx)
    assert len(rects) == 3  # the floor and the two side walls
    x = sc.x.copy()
    x[wall[0], 0] += 0.3 * sc.dx  # off the lattice: the canvas draws discs
    assert gui_draw.wall_rectangles(x, sc.kind, sc.dx) is None


def _cli(args, env=None, timeout=120, cwd=None):
    """sph-app in a subprocess; run from cwd (the window leaves nothing there: imgui.ini is removed)."""
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


@pytest.mark.slow  # a subprocess run of the app
def test_no_vulkan_says_how_to_fix_it_in_one_line_and_exits_2():
    r = _cli(COARSE, env={"VK_ICD_FILENAMES": "/nonexistent/icd.json", "VK_DRIVER_FILES": "/nonexistent/icd.json"})
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Vulkan" in lines[0] and "mesa-vulkan-drivers" in lines[0] and "--headless" in lines[0]


@pytest.mark.slow  # a subprocess run of the app
@pytest.mark.skipif(not LAVAPIPE, reason="no Mesa lavapipe Vulkan driver (apt-get install mesa-vulkan-drivers)")
def test_no_display_says_so_in_one_line_and_exits_2():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "app.cli", *COARSE], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env=env)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "display" in lines[0] and "--headless" in lines[0]


def _image_checks(path: Path):
    import imageio.v3 as iio
    img = iio.imread(path)[:, :, :3].astype(int)
    assert img.shape[:2] == (720, 1280)
    colours = {tuple(c) for c in img.reshape(-1, 3)[:: 7]}
    assert len(colours) > 50  # not blank
    fluid = (img[:, :, 2] > 150) & (img[:, :, 0] < 80)  # the jet colour map's blues
    grey = (np.abs(img[:, :, 0] - 128) < 4) & (np.abs(img[:, :, 1] - 128) < 4) & (np.abs(img[:, :, 2] - 128) < 4)
    assert fluid[:, :800].sum() > 20_000 and grey[:, :800].sum() > 5_000  # water and the tank walls
    panel = img[:, 900:]
    assert (panel.sum(axis=2) < 150).mean() > 0.3  # the control panel is drawn
    return img


@pytest.mark.slow  # a subprocess run of the app
@pytest.mark.skipif(not LAVAPIPE, reason="no Mesa lavapipe Vulkan driver (apt-get install mesa-vulkan-drivers)")
def test_offscreen_window_with_a_script(tmp_path):
    script = tmp_path / "s.txt"
    script.write_text("3 cs 0.2\n4 method xsph\n5 field pressure\n6 pressure dfsph\n8 record\n12 record\n12 save\n"
                      "14 quit\n")
    log = tmp_path / "log.jsonl"
    r = _cli([*COARSE, "--gui-offscreen", "--gui-script", str(script), "--gui-log", str(log),
              "--gui-out", str(tmp_path / "out"), "--steps-per-frame", "4"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    ev = [json.loads(ln) for ln in log.read_text().splitlines()]
    quit_ = ev[-1]
    assert quit_["event"] == "quit" and quit_["method"] == "xsph" and quit_["cs"] == 0.2
    assert quit_["step"] == 15 * 4  # frames 0 to 14, 4 steps each
    # DFSPH from frame 6: its dt (about 2 ms here) is over 10 x WCSPH's; 60 WCSPH steps would end near 6 ms
    assert quit_["pressure"] == "dfsph" and quit_["t"] > 0.03
    assert [e["value"] for e in ev if e["event"] == "pressure"] == ["dfsph"]
    saved = [e for e in ev if e["event"] == "saved"]
    assert len(saved) == 1 and Path(saved[0]["path"]).exists()
    _image_checks(Path(saved[0]["path"]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.jsonl", "out", "s.txt"]  # no imgui.ini left
    videos = [e for e in ev if e["event"] == "record_stop"]  # frames 8 to 11
    assert len(videos) == 1 and Path(videos[0]["path"]).exists() and videos[0]["frames"] == 4
    import imageio.v2 as imageio  # the recorder writes on a thread of its own: all 4 frames are in the file
    with imageio.get_reader(videos[0]["path"]) as rd:
        assert sum(1 for _ in rd) == 4


# ---------------------------------------------------------------- a real window, real input
DRIVER = r'''
import json, os, re, subprocess, sys, time
root, out, script = sys.argv[1], sys.argv[2], sys.argv[3]
log = os.path.join(out, "log.jsonl")
app = subprocess.Popen([sys.executable, "-m", "app.cli", "--preset", "dambreak", "--gui-log", log,
                        "--gui-out", out, "--gui-script", script], cwd=out,
                       stdout=open(os.path.join(out, "app.out"), "w"), stderr=subprocess.STDOUT)

def events():
    try:
        return [json.loads(l) for l in open(log) if l.endswith("\n")]
    except FileNotFoundError:
        return []

def wait_for(pred, what, timeout=40):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if app.poll() is not None:
            sys.exit(f"the app exited ({app.returncode}) while waiting for {what}")
        ev = events()
        if pred(ev):
            return ev
        time.sleep(0.1)
    app.kill()
    sys.exit(f"timed out waiting for {what}")

def xdo(*a):
    subprocess.run(["xdotool", *a], check=True, timeout=20)

title = f"sph-app: dambreak (pid {app.pid})"
wid = subprocess.run(["xdotool", "search", "--sync", "--name", "^" + re.escape(title) + "$"],
                     capture_output=True, text=True, timeout=40).stdout.split()[0]
xdo("windowfocus", "--sync", wid)
wait_for(lambda ev: any(e["event"] == "cs" and e["value"] == 0.2 for e in ev), "the scripted C_S")
wait_for(lambda ev: ev[-1]["step"] >= 40, "40 steps")
xdo("key", "3")                        # method present (digits reach us over our own X11 connection)
wait_for(lambda ev: any(e["event"] == "method" and e["value"] == "present" for e in ev), "method 3")
# drag the C_S slider to beyond its right end: C_S = 0.3. Dear ImGui's default layout puts the panel's
# rows at: title bar 19 px, padding 8, text 17, 4 checkboxes of 23, text 17, then the slider (19 px high),
# 8 px in from the panel's left edge (the panel: the right 400 px of the 1280 px window)
x0, y = 1280 - 400 + 8, 19 + 8 + 17 + 4 * 23 + 17 + 9
def frames_pass(k=2):  # k status records, each written by a frame 0.5 s after the last: k frames at least,
    n0 = n_status()       # however slow the window runs (a loaded machine draws a few a second)
    wait_for(lambda ev: n_status() >= n0 + k, f"{k} frames")

def n_status():
    return sum(1 for e in events() if e["event"] == "status")

xdo("mousemove", "--window", wid, str(x0 + 60), str(y))
frames_pass()
xdo("mousedown", "1")     # the slider is active from the frame that sees the button down ...
frames_pass()
xdo("mousemove", "--window", wid, str(x0 + 380), str(y))  # ... and follows the pointer beyond its right end
frames_pass()
xdo("mouseup", "1")
wait_for(lambda ev: any(e["event"] == "cs" and abs(e["value"] - 0.3) < 1e-6 for e in ev), "the C_S drag")
xdo("mousemove", "--window", wid, "400", "400")
xdo("key", "space")                   # pause
wait_for(lambda ev: any(e["event"] == "pause" for e in ev), "pause")
xdo("key", "s")                       # save a frame
wait_for(lambda ev: any(e["event"] == "saved" for e in ev), "the saved frame")
xdo("key", "q")
try:
    rc = app.wait(timeout=20)
except subprocess.TimeoutExpired:
    app.kill()
    sys.exit("q did not close the window")
sys.exit(rc)
'''


@pytest.mark.slow  # a subprocess run of the app
@pytest.mark.skipif(not (shutil.which("xvfb-run") and shutil.which("xdotool") and LAVAPIPE),
                    reason="needs xvfb-run, xdotool and Mesa lavapipe (apt-get install xvfb xdotool "
                           "mesa-vulkan-drivers)")
@pytest.mark.slow
def test_real_window_under_xvfb_with_xdotool(tmp_path):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    script = tmp_path / "script.txt"
    script.write_text("10 cs 0.2   # a scripted slider change; the rest is real input\n")
    r = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1920x1080x24", sys.executable, str(driver), str(ROOT),
                        str(tmp_path), str(script)], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    app_out = (tmp_path / "app.out").read_text() if (tmp_path / "app.out").exists() else ""
    assert r.returncode == 0, f"{r.stdout}\n{r.stderr}\n{app_out}"
    ev = [json.loads(ln) for ln in (tmp_path / "log.jsonl").read_text().splitlines()]
    keys = [e["key"] for e in ev if e["event"] == "key"]
    assert keys == ["3", " ", "s", "q"]
    quit_ = ev[-1]
    assert quit_["event"] == "quit" and quit_["method"] == "present" and quit_["cs"] == pytest.approx(0.3)
    assert quit_["t"] > 0.001 and quit_["step"] >= 40  # time advanced
    saved = Path(next(e["path"] for e in ev if e["event"] == "saved"))
    _image_checks(saved)
    # behaviour, not speed: the window reported its running state while stepping (the frame rate it reached
    # is a benchmark figure, machine-dependent, and not asserted here)
    status = [e for e in ev if e["event"] == "status" and e["state"] == "running"]
    steps = [e["step"] for e in status]
    assert len(steps) >= 2 and steps == sorted(steps) and steps[-1] > steps[0] and max(e["fps"] for e in status) > 0
    assert [e for e in ev if e["event"] == "pause"] and saved.exists()


def test_gui_bench_takes_rates_after_the_warm_up_and_compares_them_with_the_headless_run(monkeypatch):
    """The benchmark's arithmetic and its JSON, with the window and the headless run replaced by fixed records
    (nothing here measures or asserts a speed)."""
    from app import gui_bench
    recs = [{"event": "start", "wall": 0.0, "t": 0.0, "step": 0, "n": 10, "n_fluid": 4}]
    for k in range(11):  # a status record every 1 s: 100 steps of 1e-4 s each
        recs.append({"event": "status", "state": "running", "wall": float(k), "t": 1e-2 * k, "step": 100 * k,
                     "fps": 10.0, "step_share": 0.7, "steps_per_frame": 10, "step_time": 7e-3, "draw_time": 0.03})
    w = gui_bench.window_rates(recs, warmup=4.0)
    assert w["window_s"] == 6.0 and w["steps"] == 600 and w["steps_per_s"] == pytest.approx(100.0)
    assert w["sim_s_per_wall_s"] == pytest.approx(1e-2)
    assert w["median_step_share_of_frame"] == pytest.approx(0.07 / 0.10)
    assert w["median_steps_time_per_frame"] == pytest.approx(0.07)
    with pytest.raises(RuntimeError, match="too short"):
        gui_bench.window_rates(recs, warmup=9.5)
    monkeypatch.setattr(gui_bench, "display_mode", lambda offscreen: "offscreen")
    ends, seen = [], []  # the headless runs' end times; the --set values each run got
    monkeypatch.setattr(gui_bench, "run_window", lambda *a, sets=(): seen.append(("window", *sets)) or dict(w))
    monkeypatch.setattr(gui_bench, "run_headless", lambda preset, n, t_end, work, sets=():
                        seen.append(("headless", *sets)) or ends.append(t_end) or
                        {"steps_per_s": 200.0, "sim_s_per_wall_s": 2e-2})
    res = gui_bench.bench("dambreak", [1, 2], 20.0, 4.0, sets=["physics.pressure=dfsph"])
    assert ends == [0.1, 0.1]  # to the simulated time the window reached
    assert seen == [(run, "physics.pressure=dfsph") for run in ("window", "headless") * 2]  # both runs
    assert res["set"] == ["physics.pressure=dfsph"]
    assert gui_bench._set_args(["a.b=1", "c.d=2"]) == ["--set", "a.b=1", "--set", "c.d=2"]
    assert [r["threads"] for r in res["runs"]] == [1, 2]
    assert res["runs"][0]["window_over_headless"] == {"sim_s_per_wall_s": pytest.approx(0.5),
                                                      "steps_per_s": pytest.approx(0.5)}
    assert {"cpu_model", "commit", "versions", "command"} <= set(res)
    json.dumps(res)
