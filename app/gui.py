"""The interactive window: `sph-app --preset dambreak` without --headless (Taichi GGUI).

The particles coloured by |v|, p, rho or nu_t with the tank walls and a colour
scale (2D: a canvas; 3D: a scene with an orbit camera), a control panel, read-outs
and keys. What the controls do lives in app/gui_state.py (GuiController), which
is tested without a window, and the read-outs' text in app/gui_readouts.py; this
module draws and turns input into its actions.

Display buffers (positions normalised for the canvas, per-particle colours) belong
to this module's ParticleView and are filled by one Taichi kernel per drawn frame
from the solver's read-out (Simulation.readout(): fields by particle id): no copy
to numpy.

GGUI needs Vulkan (Mesa's CPU driver lavapipe is enough, in a window under Xvfb
or offscreen). Without it, or without a display, run_gui says so in one line and
returns 2.
"""

import contextlib
import json
import math
import os
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import taichi as ti

from solver import DivergenceError
from solver.errors import ConfigError
from solver.params import METHODS
from solver.schema import PRESSURE_SOLVERS
from solver.scene import FLUID

from . import exits, guards
from . import gui_script
from . import gui_state as gs
from .driver import view_box
from .gui_draw import ColourBar, OrbitCamera, ParticleView, layout, tank_edges, tick_text
from .gui_readouts import READOUT_LINES, readout_lines

FIX_HINT = ("on Debian or Ubuntu install Mesa's Vulkan driver (sudo apt-get install mesa-vulkan-drivers), "
            "or run without a window: sph-app --headless --frames DIR")
DISPLAY_HINT = ("run it in a desktop session or under xvfb-run (sudo apt-get install xvfb), render offscreen with "
                "--gui-offscreen, or run without a window: sph-app --headless --frames DIR")
BACKGROUND = (1.0, 1.0, 1.0)
HEAD_RGB = (0.55, 0.80, 1.0)
OK_RGB, WARN_RGB, BAD_RGB = (0.35, 0.95, 0.35), (1.0, 0.85, 0.3), (1.0, 0.25, 0.25)
VIDEO_FPS = 25
IMGUI_INI = "imgui.ini"
# the read-outs in every status record of --gui-log; besides them view_time (the solver's read-out and the
# colour kernel), panel_time (canvas and panel calls) and show_time (rendering and presenting the frame)
STATUS_KEYS = ("state", "dt", "method", "pressure", "solver_iterations", "density_error", "cs", "visc_mult",
               "delta_sph", "field", "steps_per_frame", "auto_steps", "fps", "steps_per_s", "sim_per_wall",
               "step_share", "step_time", "draw_time", "energy", "energy_change", "probes")


# ---------------------------------------------------------------- availability
def vulkan_problem() -> str | None:
    """None when GGUI can use Vulkan here, else why not (one phrase)."""
    from taichi._lib import core as ti_core
    from taichi.lang.misc import is_arch_supported
    if not getattr(ti_core, "GGUI_AVAILABLE", False):
        return "this Taichi build has no GGUI"
    with _quiet_stderr():  # the Vulkan loader and Taichi's RHI print their own lines
        ok = is_arch_supported(ti.vulkan)
    return None if ok else "no Vulkan driver found (GGUI needs Vulkan)"


@contextlib.contextmanager
def _quiet_stderr():
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, fd)
        os.close(saved)


def _no_window(reason: str, hint: str = FIX_HINT) -> int:
    sys.stderr.write(f"sph-app: error: cannot open the window: {reason}; {hint}\n")
    return exits.CONFIG  # no window can open: like bad input, nothing ran


# ---------------------------------------------------------------- recording
class Recorder:
    """Frames to an MP4 (app.video.Mp4Writer: written whole, under a temporary name until the end) or, without
    ffmpeg, to a folder of PNGs."""

    def __init__(self, folder: Path, stem: str):
        from .video import ffmpeg_problem
        self.n = 0
        self.writer = None
        self.folder, self.stem = folder, stem
        self.png = bool(ffmpeg_problem())
        self.path = unique_path(folder, stem, "" if self.png else ".mp4")
        if self.png:
            self.path.mkdir(parents=True, exist_ok=True)

    def add(self, img: np.ndarray):
        from .video import Mp4Writer, even_frame
        if self.png:
            from .render import write_png
            write_png(self.path / f"frame_{self.n:05d}.png", img)
        else:
            frame = even_frame(img)
            if self.writer is None:
                self.writer = Mp4Writer(self.path, (frame.shape[1], frame.shape[0]), VIDEO_FPS)
            self.writer.write(frame)
        self.n += 1

    def close(self):
        if self.writer is not None:
            self.writer.close(keep=True)
            self.writer = None


def window_image(window) -> np.ndarray:
    """The frame drawn so far as (H, W, 3) uint8, top row first."""
    a = window.get_image_buffer_as_numpy()  # (W, H, 4) floats in [0, 1], y up
    return (a.transpose(1, 0, 2)[::-1, :, :3] * 255.0 + 0.5).astype(np.uint8)


def unique_path(folder: Path, stem: str, suffix: str) -> Path:
    p = folder / f"{stem}{suffix}"
    k = 2
    while p.exists():
        p = folder / f"{stem}_{k}{suffix}"
        k += 1
    return p


# ---------------------------------------------------------------- the window
class GuiApp:
    def __init__(self, cfg: dict, scene_obj, sim, ctrl: gs.GuiController, args):
        self.cfg, self.scene, self.sim, self.ctrl, self.args = cfg, scene_obj, sim, ctrl, args
        self.offscreen = bool(getattr(args, "gui_offscreen", False))
        self.out_dir = Path(getattr(args, "gui_out", None) or ".")
        self.max_frames = getattr(args, "gui_frames", None)
        script = getattr(args, "_gui_script_items", None)
        self.script = gui_script.ScriptPlayer(script) if script else None
        self.recorder = None
        self.saved = []
        self.title = f"sph-app: {scene_obj.name} (pid {os.getpid()})"
        r = cfg["render"]
        self.W, self.H = int(r["width"]), int(r["height"])
        self.lo, self.hi = view_box(scene_obj)
        self.lay = layout(self.W, self.H, self.lo, self.hi)
        self.keytap = None
        self.quit = False
        self.frame_times = []
        self.timing = {}  # EMA of each part of drawing a frame [s]: "view", "panel", "show" (see STATUS_KEYS)
        self._had_ini = os.path.exists(IMGUI_INI)

    # ---- set-up
    def open(self):
        self.window = ti.ui.Window(self.title, (self.W, self.H), vsync=False, show_window=not self.offscreen,
                                   fps_limit=120)
        self.canvas = self.window.get_canvas()
        self.gui = self.window.get_gui()
        dim = self.sim.dim
        r = self.cfg["render"]
        # 2D: discs of at least 0.75 dx, which leave no uncovered pixel between the discs of a square lattice
        disc = max(r["radius_factor"], 0.75)
        self.view = ParticleView(self.sim, self.lay if dim == 2 else None, wall_reach=disc)
        self.bar = ColourBar(self.lay)
        if dim == 2:
            self.radius = disc * self.scene.dx * self.lay["scale"] / self.H
        else:
            self.radius = 0.5 * self.scene.dx  # touching spheres: lavapipe's cost grows with their area
            self.scene3d = self.window.get_scene()
            lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
            xf = self.scene.x[self.scene.kind == FLUID]
            zc = 0.5 * (xf[:, 2].min() + xf[:, 2].max())
            span = float(max(hi[0] - lo[0], hi[1] - lo[1]))
            dist = 0.7 * span / math.tan(math.radians(OrbitCamera.FOV / 2))
            # aim right of the tank so that it appears in the middle of the part the panel leaves free
            shift = (0.5 - 0.5 * self.lay["plot_w"] / self.W) * 2 * dist * math.tan(
                math.radians(OrbitCamera.FOV / 2)) * self.W / self.H
            self.camera = OrbitCamera((0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), zc), dist)
            self.camera.target += shift * np.array([math.cos(self.camera.yaw), 0.0, -math.sin(self.camera.yaw)])
            edges = tank_edges(self.scene, top=float(hi[1]))
            self.edges = ti.Vector.field(3, ti.f32, shape=len(edges))
            self.edges.from_numpy(edges)
            self.show_walls = False
        if not self.offscreen:
            self.keytap = gs_keytap(self.title)

    # ---- input
    def handle_key(self, key: str):
        act = gs.key_action(key)
        if act is not None:
            self.ctrl.log("key", key=key)
            self.ctrl.apply(*act)

    def poll_input(self, dt: float):
        if self.offscreen:
            return
        for e in self.window.get_events(ti.ui.PRESS):
            self.handle_key(e.key)
        if self.keytap is not None:
            for ch in self.keytap.poll():
                self.handle_key(ch)
        if self.sim.dim == 3:
            x, _ = self.window.get_cursor_pos()
            self.camera.handle(self.window, x >= self.lay["panel_x"], dt)

    # ---- drawing
    def draw(self):
        """The frame's display buffers (the solver's read-out, coloured), then its canvas and panel."""
        c = self.ctrl
        t0 = time.perf_counter()
        lo, hi = c.ranges[c.field]
        self.view.update(c.field, lo, hi)
        if c.auto_range:
            c.observe_range(*self.view.fluid_range())
            lo, hi = c.ranges[c.field]
        self.bar.set_range(lo, hi)
        t1 = time.perf_counter()
        self._canvas()
        self.panel()
        self._time("view", t1 - t0)
        self._time("panel", time.perf_counter() - t1)

    def _time(self, part: str, seconds: float):
        self.timing[part] = _ema(self.timing.get(part), seconds)

    def _canvas(self):
        canvas = self.canvas
        canvas.set_background_color(BACKGROUND)
        v = self.view
        if self.sim.dim == 2:
            if v.wall_tri is not None:
                canvas.triangles(v.wall_tri, per_vertex_color=v.wall_tri_col)
            elif v.nw:
                canvas.circles(v.wall_pos, radius=self.radius, per_vertex_color=v.wall_col)
            if v.nf:
                canvas.circles(v.pos, radius=self.radius, per_vertex_color=v.col)
        else:
            sc = self.scene3d
            pos = self.camera.apply(sc)
            sc.ambient_light((0.75, 0.75, 0.75))
            sc.point_light(pos=tuple(pos), color=(0.45, 0.45, 0.45))
            if v.nf:
                sc.particles(v.pos, radius=self.radius, per_vertex_color=v.col)
            if self.show_walls and v.nw:
                sc.particles(v.wall_pos, radius=self.radius, per_vertex_color=v.wall_col)
            sc.lines(self.edges, width=2.0, color=(0.2, 0.2, 0.2))
            canvas.scene(sc)
        self.bar.draw(canvas)

    def panel(self):
        g, c = self.gui, self.ctrl
        st = c.status()
        actions = []
        lay = self.lay
        # read-outs, top left over the empty part of the tank
        box_w = min(0.36, 420 / self.W)
        lines = readout_lines(st, self.sim.dim)
        n_lines = READOUT_LINES + (1 if st.get("probes") else 0)  # a line of probes where the configuration has them
        g.begin("read-outs", 0.01, 0.01, box_w, (35 + n_lines * 17) / self.H)  # GGUI sizes a window once
        for text in lines:
            g.text(text)
        if st["state"] == "diverged":
            g.text("stability: DIVERGED (below); r resets to t = 0", color=BAD_RGB)
        elif st["state"] == "paused":
            why = {"t_end": f" at t_end = {c.t_end:g} s (space continues)"}.get(st["pause_reason"], "")
            g.text("stability: stable, paused" + why, color=WARN_RGB)
        else:
            g.text("stability: stable, running", color=OK_RGB)
        if self.recorder is not None:
            g.text(f"recording {self.recorder.path.name}: {self.recorder.n} frames", color=BAD_RGB)
        g.end()
        if st["state"] == "diverged":
            g.begin("stability: diverged", 0.01, 0.03 + (35 + READOUT_LINES * 17) / self.H, box_w,
                    (35 + 9 * 17) / self.H)
            for ln in textwrap.wrap(st["diverged"], 58)[:7]:
                g.text(ln, color=BAD_RGB)
            g.text("r: reset to t = 0; or change the model, then space", color=BAD_RGB)
            g.end()

        bx = lay["bar"][0]
        g.begin("colour", (bx - 14) / self.W, 0.004, 118 / self.W, 54 / self.H)
        g.text(gs.FIELD_LABELS[st["field"]])
        g.end()

        g.begin("sph-app controls", lay["panel_x"], 0.0, lay["panel_w"], 1.0)
        g.text("Model (acts at the next step)", color=HEAD_RGB)
        for k, m in enumerate(METHODS):
            on = g.checkbox(f"{k + 1}: {m}", m == st["method"])
            if on and m != st["method"]:
                actions.append(("method", m))
        restart = g.checkbox("method change restarts at t = 0", st["restart_on_method"])
        if restart != st["restart_on_method"]:
            actions.append(("restart_on_method", restart))
        g.text("  now a method change " + ("restarts from t = 0" if st["restart_on_method"]
                                           else "continues from this state"))
        cs = g.slider_float("C_S (present)", st["cs"], *gs.CS_RANGE)
        if abs(cs - st["cs"]) > 1e-6:
            actions.append(("cs", cs))
        u0 = gs.mult_to_log_visc(st["visc_mult"])
        u = g.slider_float("log10(visc mult)", u0, math.log10(gs.VISC_RANGE[0]), math.log10(gs.VISC_RANGE[1]))
        if abs(u - u0) > 1e-6:
            actions.append(("visc", gs.log_visc_to_mult(u)))
        g.text(f"  viscosity x{st['visc_mult']:.3g}" + (" (the method's default)" if st["visc_default"]
                                                         else " (set here)"))
        if g.button("viscosity: the method's default") and not st["visc_default"]:
            actions.append(("visc_default", None))
        for s in PRESSURE_SOLVERS:  # the key p toggles them
            on = g.checkbox(f"pressure: {gs.PRESSURE_NAMES[s]}", s == st["pressure"])
            if on and s != st["pressure"]:
                actions.append(("pressure", s))
        g.text("Run", color=HEAD_RGB)
        if g.button("Resume (space)" if c.paused else "Pause (space)"):
            actions.append(("toggle_pause", None))
        if g.button("Single step"):
            actions.append(("step", None))
        if g.button("Reset to t = 0 (r)"):
            actions.append(("reset", None))
        spf = g.slider_int("steps/frame", st["steps_per_frame"], *gs.SPF_RANGE)
        if spf != st["steps_per_frame"]:
            actions.append(("steps_per_frame", spf))
        auto = g.checkbox(f"auto steps/frame (>= {100 * gs.MIN_STEP_SHARE:.0f} % stepping, "
                          f">= {gs.MIN_FPS:.0f} fps)", st["auto_steps"])
        if auto != st["auto_steps"]:
            actions.append(("steps_per_frame", "auto" if auto else st["steps_per_frame"]))
        if g.button("Save frame as PNG (s)"):
            actions.append(("save", None))
        if g.button("Stop recording" if self.recorder is not None else "Record video"):
            actions.append(("record", None))
        g.text("Colour", color=HEAD_RGB)
        for f in gs.FIELDS:
            on = g.checkbox(f"{gs.FIELD_NAMES[f]}  {gs.FIELD_LABELS[f]}", f == st["field"])
            if on and f != st["field"]:
                actions.append(("field", f))
        ar = g.checkbox("auto range (fluid min .. max)", c.auto_range)
        if ar != c.auto_range:
            actions.append(("auto_range", ar))
        lo, hi = st["range"]
        g.text(f"  scale {tick_text(lo)} (blue) .. {tick_text(hi)} (red) {gs.FIELD_LABELS[st['field']].split()[-1]}")
        if self.sim.dim == 3:
            show = g.checkbox("show wall particles", self.show_walls)
            self.show_walls = show
            g.text("mouse: left-drag orbits, right-drag zooms; arrows too")
        g.text("Keys", color=HEAD_RGB)
        for ln in textwrap.wrap(gs.HELP_LINE[len("keys: "):], 56):
            g.text(ln)
        if self.keytap is None and not self.offscreen:
            g.text("(1/2/3 need X11 here: use the method boxes)")
        g.end()
        for a in actions:
            c.apply(*a)

    # ---- frame-end requests
    def save_frame(self, img=None) -> Path:
        """The frame as drawn (panel included) to a PNG in --gui-out."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        s = self.sim
        path = unique_path(self.out_dir, f"{self.scene.name}_{s.params.method}_t{s.t:.4f}s", ".png")
        if img is None:
            self.window.save_image(str(path))
        else:
            from .render import write_png
            write_png(path, img)
        self.saved.append(path)
        self.ctrl.log("saved", path=str(path))
        print(f"sph-app: saved {path}", file=sys.stderr)
        return path

    def toggle_record(self):
        if self.recorder is None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            s = self.sim
            self.recorder = Recorder(self.out_dir, f"{self.scene.name}_{s.params.method}_t{s.t:.4f}s_video")
            self.ctrl.log("record_start", path=str(self.recorder.path))
        else:
            self.recorder.close()
            self.ctrl.log("record_stop", path=str(self.recorder.path), frames=self.recorder.n)
            print(f"sph-app: recorded {self.recorder.n} frames to {self.recorder.path}", file=sys.stderr)
            self.recorder = None

    # ---- main loop
    def run(self) -> int:
        self.open()
        try:
            return self._loop()
        except KeyboardInterrupt:  # Ctrl-C in the terminal: close the window as q would
            self.ctrl.log("interrupted")
            self.close(0.0)
            return exits.INTERRUPTED

    def _loop(self) -> int:
        ctrl = self.ctrl
        t_start = time.perf_counter()
        t_prev = t_start
        last_status = -1.0
        dt = 0.0
        while not self.quit:
            if not self.offscreen and not self.window.running:
                break
            now = time.perf_counter()
            wall = now - t_start
            self.poll_input(dt)
            if self.script is not None:
                for action, value in self.script.due(ctrl.frames, wall, self.sim.t):
                    ctrl.log("script", action=action, value=value)
                    if action == "key":
                        self.handle_key(" " if value == "space" else str(value))
                    else:
                        ctrl.apply(action, value)
            ctrl.run_frame()
            self.draw()
            tc = time.perf_counter()
            # offscreen, reading the image back ends the frame (as show() does in a window)
            img = window_image(self.window) if self.offscreen else None
            for req in ctrl.take_requests():
                if req == "save":
                    self.save_frame(img)
                elif req == "record":
                    self.toggle_record()
                elif req == "quit":
                    self.quit = True
            if self.recorder is not None:
                self.recorder.add(img if img is not None else window_image(self.window))
            if not self.offscreen:
                self.window.show()
            t1 = time.perf_counter()
            self._time("show", t1 - tc)
            dt = t1 - t_prev
            t_prev = t1
            ctrl.frame_done(dt)
            self.frame_times.append(dt)
            if wall - last_status >= 0.5:
                last_status = wall
                st = ctrl.status()
                ctrl.log("status", **{k: st[k] for k in STATUS_KEYS},
                         **{f"{k}_time": v for k, v in self.timing.items()},
                         **({"camera": self.camera.state()} if self.sim.dim == 3 else {}))
            if self.max_frames is not None and ctrl.frames >= self.max_frames:
                self.quit = True
        return self.close(time.perf_counter() - t_start)

    def close(self, wall: float) -> int:
        if self.recorder is not None:
            self.toggle_record()
        ctrl = self.ctrl
        ft = np.asarray(self.frame_times[5:] or self.frame_times or [0.0])
        mean_fps = 1.0 / ft.mean() if ft.mean() > 0 else 0.0
        st = ctrl.status()
        ctrl.log("quit", frames=ctrl.frames, wall_s=wall, mean_fps=mean_fps,
                 slowest_frame_s=float(ft.max()), **ctrl.model())
        print(f"sph-app: window closed at t = {self.sim.t:.4g} s (step {self.sim.step_count}, {st['method']}, "
              f"{st['pressure']}); {ctrl.frames} frames, {mean_fps:.1f} fps on average", file=sys.stderr)
        if self.keytap is not None:
            self.keytap.close()
        with contextlib.suppress(Exception):
            self.window.destroy()
        if not self._had_ini:  # Dear ImGui leaves its window positions in ./imgui.ini: not ours to keep
            with contextlib.suppress(OSError):
                os.remove(IMGUI_INI)
        return exits.OK


def _ema(old, new, a=0.2):
    return new if old is None else (1 - a) * old + a * new


def gs_keytap(title: str):
    from .gui_x11 import KeyTap
    try:
        return KeyTap.open(title)
    except Exception:  # no usable Xlib: the method boxes remain
        return None


class _JsonLog:
    def __init__(self, path: str | None):
        self.f = open(path, "w") if path else None
        self.t0 = time.perf_counter()

    def __call__(self, rec: dict):
        if self.f is not None:
            rec = {"wall": round(time.perf_counter() - self.t0, 4), **rec}
            self.f.write(json.dumps(rec, default=_json_default) + "\n")
            self.f.flush()

    def close(self):
        if self.f is not None:
            self.f.close()


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def run_gui(cfg: dict, args) -> int:
    """The window; returns the exit status (0, or 2 where no window can open)."""
    offscreen = bool(getattr(args, "gui_offscreen", False))
    script_path = getattr(args, "gui_script", None)
    if script_path:
        p = Path(script_path)
        if not p.is_file():
            raise ConfigError("--gui-script", script_path, "an existing file of timed actions")
        try:
            text = p.read_bytes().decode("utf-8-sig")
        except UnicodeDecodeError as e:
            raise ConfigError("--gui-script", str(p), f"a UTF-8 text file of timed actions (byte {e.start} is not "
                              "UTF-8)") from None
        try:
            args._gui_script_items = gui_script.parse_script(text, str(p))
        except gui_script.ScriptError as e:
            raise ConfigError("--gui-script", str(p), str(e)) from None
    if (os.cpu_count() or 1) <= 4:
        # Mesa's CPU Vulkan (lavapipe) would start a render thread per core, fighting the solver's
        # threads for a few cores: one render thread draws this window fastest (2 cores: 1.7 x the steps/s)
        os.environ.setdefault("LP_NUM_THREADS", "1")
    from . import driver
    driver.start_backend(cfg)
    why = vulkan_problem()
    if why is not None:
        return _no_window(why)
    if not offscreen:
        from .gui_x11 import display_problem
        why = display_problem()
        if why is not None:
            return _no_window(why, DISPLAY_HINT)
    try:  # the run driver's set-up half: scene (settled where asked), Simulation
        setup = driver.start(cfg, progress=True, renderer=False, backend_started=True)
    except DivergenceError as e:
        exits.say("sph-app", f"settling the scene (scene.settle_time = {cfg['scene'].get('settle_time', 0):g} s) {e}")
        return exits.DIVERGED
    scene_obj, sim = setup.scene, setup.sim
    log = _JsonLog(getattr(args, "gui_log", None))
    spf = getattr(args, "steps_per_frame", None)
    from solver.probes import Probes
    ctrl = gs.GuiController(sim, ranges=gs.default_ranges(scene_obj, cfg["render"]["vmax"]),
                            t_end=cfg["time"]["t_end"], log=log,
                            steps_per_frame=None if spf in (None, "auto") else int(spf),
                            probes=Probes(sim, cfg["probes"]) if cfg.get("probes") else None,
                            explain=lambda e: guards.divergence_hint(cfg, sim.params, e))
    app = GuiApp(cfg, scene_obj, sim, ctrl, args)
    try:
        try:
            return app.run()
        except RuntimeError as e:  # GGUI could not create its window or swap chain
            if "Vulkan" in str(e) or "GGUI" in str(e) or "GLFW" in str(e):
                return _no_window(str(e))
            raise
    finally:
        log.close()
