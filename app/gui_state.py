"""What the interactive window's controls do, without a window.

GuiController owns the running Simulation and everything the panel, the keys and
the --gui-script file can change: method, pressure solver (WCSPH or DFSPH), C_S,
viscosity multiplier, pause, single step, reset to t = 0, steps per frame (fixed,
or chosen by choose_steps() to give stepping at least MIN_STEP_SHARE of the wall
time at MIN_FPS or more), the colour field and its range; and the read-outs (rates,
the step / draw split of a frame, the total energy, DFSPH's iterations and density
error). app/gui.py draws it and feeds it input, app/gui_script.py reads the
--gui-script file for it; tests/test_gui.py drives it directly.

Parameter changes go into sim.params and act at the next step; nothing here
recompiles a kernel. A DivergenceError pauses the run with the message in
`diverged`; the state before the failing step is still in the Simulation, so
reset() (or a change of model and resume()) recovers.
"""
from __future__ import annotations

import collections
import math
import time


from solver import DivergenceError
from solver.params import METHODS
from solver.schema import PRESSURE_SOLVERS

from .progress import solver_text

# the automatic steps per frame (choose_steps): stepping gets at least MIN_STEP_SHARE of the wall time and the
# display at least MIN_FPS; within those bounds it aims at STEP_SHARE_AIM, and draws no faster than MAX_FPS_AIM
MIN_STEP_SHARE = 0.6
MIN_FPS = 10.0
STEP_SHARE_AIM = 0.7
MAX_FPS_AIM = 30.0
UNTIMED_FRAMES = 3          # frames whose drawing time is not measured (compilation)
ENERGY_EVERY_S = 0.5        # the total energy read-out is recomputed at most this often (wall s)
CS_RANGE = (0.0, 0.3)
VISC_RANGE = (1.0, 1000.0)  # viscosity multiplier slider, log scale
SPF_RANGE = (1, 400)        # steps per drawn frame
RATE_WINDOW_S = 1.0         # steps/s, sim s per wall s and fps are averaged over about this long

FIELDS = ("speed", "pressure", "density", "nu_t")
FIELD_LABELS = {"speed": "|v| [m/s]", "pressure": "p [Pa]", "density": "rho [kg/m^3]", "nu_t": "nu_t [m^2/s]"}
FIELD_NAMES = {"speed": "velocity magnitude", "pressure": "pressure", "density": "density",
               "nu_t": "eddy viscosity nu_t"}
PRESSURE_NAMES = {"wcsph": "WCSPH (equation of state)", "dfsph": "DFSPH (divergence-free)"}  # PRESSURE_SOLVERS


def default_ranges(scene, vmax: float = 3.0) -> dict:
    """Colour-scale ranges per field: |v| 0..vmax; p 0..2 rho0 g H (twice hydrostatic at the floor);
    rho the same pressures through the equation of state; nu_t 0..100 x water (the SPH methods'
    artificial viscosity, the scale the present method's nu_t replaces)."""
    g = abs(float(min(scene.body_force))) if len(scene.body_force) else 9.81
    depth = float(scene.info.get("column_height", scene.info.get("depth", 0.3)))
    p_hi = 2.0 * scene.rho0 * max(g, 1e-6) * depth
    rho_hi = scene.rho0 * (1.0 + p_hi / scene.B) ** (1.0 / 7.0)  # EOS p = B((rho/rho0)^7 - 1)
    return {"speed": (0.0, float(vmax)), "pressure": (0.0, float(p_hi)),
            "density": (float(scene.rho0), float(rho_hi)), "nu_t": (0.0, float(100.0 * max(scene.nu, 1e-9)))}


def total_energy(sim) -> float:
    """E [J; J/m in 2D]: the solver's energy budget (Simulation.energy, physics.md 3.4.2), its total."""
    return float(sim.energy()["total"])


def state_solver(sim) -> str:
    """The pressure solver the Simulation's current state belongs to (Simulation.state_pressure), which differs
    from sim.params.pressure between a change and the next step."""
    return getattr(sim, "state_pressure", sim.params.pressure)


class GuiController:
    """The model of the window: a Simulation plus the state of every control."""

    def __init__(self, sim, ranges: dict | None = None, t_end: float | None = None, log=None,
                 clock=time.perf_counter, steps_per_frame: int | None = None, energy=total_energy, probes=None,
                 explain=None):
        self.sim = sim
        # explain(DivergenceError) -> DivergenceError with the hint that fits the run (app.guards.divergence_hint)
        self._explain = explain
        # the configuration's probes (solver.probes.Probes of sim, or None), read at every status
        self.probes = probes
        self.probe_units = probe_units(probes.specs, sim.dim) if probes is not None else []
        self.initial = sim.state()  # t = 0, for reset
        self.clock = clock
        self._energy_fn = energy
        self.energy0 = energy(sim)    # E at t = 0
        # the Simulation's reference energy then: a change of pressure solver moves it by the internal energy that
        # WCSPH stores and DFSPH does not, and the read-out's reference moves with it (energy())
        self._sim_energy0 = getattr(sim, "energy0", None)
        self._energy = (self.energy0, clock())  # (E, when computed)
        self._log_sink = log
        self.paused = False
        self.pause_reason = ""        # "user", "diverged", "t_end" or ""
        self.diverged = None          # the DivergenceError message while diverged
        self.restart_on_method = False  # False: a method change continues from the current state
        self.auto_steps = steps_per_frame is None
        self.steps_per_frame = 1 if steps_per_frame is None else _clamp_int(steps_per_frame, *SPF_RANGE)
        self.field = "speed"
        self.ranges = dict(ranges or {f: (0.0, 1.0) for f in FIELDS})
        self.default_ranges = dict(self.ranges)
        self.auto_range = False
        self.t_end = t_end
        self._t_end_done = False
        self.requests = []            # window-side actions: "save", "record", "quit"
        self.frames = 0
        self.steps_total = 0          # steps taken by this controller (over resets)
        # timing
        self._step_time = None        # EMA of one step's wall time [s]
        self._other_time = None       # EMA of the rest of a frame (drawing, panel, display) [s]
        self._last_solver_time = 0.0
        self._last_steps = 0
        self._solver_total = 0.0      # wall time spent stepping, summed
        self._rate = collections.deque()    # (wall, step_count, t, solver time so far) samples
        self._frame_marks = collections.deque()
        self.log("start", n=sim.n, n_fluid=sim.n_fluid, **self.model())

    # ------------------------------------------------------------ logging
    def log(self, event: str, **kw) -> None:
        if self._log_sink is not None:
            self._log_sink({"event": event, "t": self.sim.t, "step": self.sim.step_count, **kw})

    def model(self) -> dict:
        p = self.sim.params
        return {"method": p.method, "pressure": p.pressure, "cs": float(p.cs), "visc_mult": p.effective_visc_mult,
                "visc_default": p.visc_mult is None, "delta_sph": p.effective_delta_sph}

    # ------------------------------------------------------------ model controls
    def set_cs(self, value: float) -> None:
        value = _clamp(float(value), *CS_RANGE)
        if value != self.sim.params.cs:
            self.sim.params.cs = value
            self.log("cs", value=value)

    def set_visc_mult(self, value) -> None:
        """A multiplier from 1 to 1000 (clamped), or None for the method's default."""
        if value is not None:
            value = _clamp(float(value), *VISC_RANGE)
        if value != self.sim.params.visc_mult:
            self.sim.params.visc_mult = value
            self.log("visc_mult", value=self.sim.params.effective_visc_mult, default=value is None)

    def set_method(self, method) -> None:
        """'sph' | 'xsph' | 'present' or 1 | 2 | 3. Continues from the current state, or restarts at
        t = 0 when restart_on_method is set."""
        if isinstance(method, int) or (isinstance(method, str) and method.isdigit()):
            k = int(method)
            if not 1 <= k <= len(METHODS):
                raise ValueError(f"method number {k}: 1 to {len(METHODS)}")
            method = METHODS[k - 1]
        if method not in METHODS:
            raise ValueError(f"method {method!r}: one of {', '.join(METHODS)}")
        if method == self.sim.params.method:
            return
        self.sim.set_method(method)
        self.log("method", value=method, restart=self.restart_on_method,
                 visc_mult=self.sim.params.effective_visc_mult)
        if self.restart_on_method:
            self.reset()

    def set_pressure(self, solver: str) -> None:
        """'wcsph' | 'dfsph': the Simulation switches at the next step, from the current state."""
        if solver not in PRESSURE_SOLVERS:
            raise ValueError(f"pressure {solver!r}: one of {', '.join(PRESSURE_SOLVERS)}")
        if solver == self.sim.params.pressure:
            return
        self.sim.params.pressure = solver
        self.log("pressure", value=solver)

    def toggle_pressure(self) -> None:
        """The other pressure solver (the key p)."""
        now = PRESSURE_SOLVERS.index(self.sim.params.pressure)
        self.set_pressure(PRESSURE_SOLVERS[(now + 1) % len(PRESSURE_SOLVERS)])

    def set_restart_on_method(self, on: bool) -> None:
        on = bool(on)
        if on != self.restart_on_method:
            self.restart_on_method = on
            self.log("restart_on_method", value=on)

    # ------------------------------------------------------------ run controls
    def pause(self, reason: str = "user") -> None:
        if not self.paused:
            self.paused, self.pause_reason = True, reason
            self.log("pause", reason=reason)

    def resume(self) -> None:
        if self.paused:
            self.paused, self.pause_reason = False, ""
            if self.diverged:
                self.log("retry", after=self.diverged)
                self.diverged = None
            self.log("resume")

    def toggle_pause(self) -> None:
        self.resume() if self.paused else self.pause()

    def single_step(self) -> int:
        """Pause and take exactly one step; returns the steps taken (0 if it diverged)."""
        self.pause()
        if self.diverged:
            self.log("retry", after=self.diverged)
            self.diverged = None
            self.pause_reason = "user"
        n = self._steps(1)
        self.log("single_step", done=n)
        return n

    def reset(self) -> None:
        """Back to t = 0 with the current model (the pressure solver too); a pause caused by divergence or t_end
        ends."""
        self.sim.load_state(self.initial)  # the initial solver's state: under the other, the next step converts it
        was = self.diverged
        self.diverged = None
        self._t_end_done = False
        if self.paused and self.pause_reason in ("diverged", "t_end"):
            self.paused, self.pause_reason = False, ""
        self._rate.clear()
        self._energy = (self.energy0, self.clock())
        self.log("reset", recovered=was is not None)

    def set_steps_per_frame(self, value) -> None:
        """An integer, or 'auto' (chosen each frame by choose_steps)."""
        if value == "auto" or value is None:
            if not self.auto_steps:
                self.auto_steps = True
                self.log("steps_per_frame", value="auto")
            return
        value = _clamp_int(int(value), *SPF_RANGE)
        if self.auto_steps or value != self.steps_per_frame:
            self.auto_steps = False
            self.steps_per_frame = value
            self.log("steps_per_frame", value=value)

    def set_field(self, name: str) -> None:
        if name not in FIELDS:
            raise ValueError(f"field {name!r}: one of {', '.join(FIELDS)}")
        if name != self.field:
            self.field = name
            self.log("field", value=name)

    def set_auto_range(self, on: bool) -> None:
        on = bool(on)
        if on != self.auto_range:
            self.auto_range = on
            if not on:
                self.ranges[self.field] = self.default_ranges[self.field]
            self.log("auto_range", value=on)

    def observe_range(self, lo: float, hi: float) -> None:
        """With auto_range, the window reports the current field's fluid min / max each frame."""
        if self.auto_range and math.isfinite(lo) and math.isfinite(hi):
            if hi - lo < 1e-12 * max(1.0, abs(hi)):
                hi = lo + max(1e-12, 1e-6 * abs(lo))
            self.ranges[self.field] = (float(lo), float(hi))

    def request(self, what: str) -> None:
        """save | record | quit: done by the window at the end of this frame."""
        self.requests.append(what)
        self.log("request", value=what)

    def take_requests(self) -> list:
        out, self.requests = self.requests, []
        return out

    # ------------------------------------------------------------ one action by name
    ACTIONS = ("pause", "resume", "toggle_pause", "step", "reset", "method", "pressure", "toggle_pressure", "cs",
               "visc", "visc_default", "steps_per_frame", "field", "auto_range", "restart_on_method", "save", "record",
               "quit")

    def apply(self, action: str, value=None) -> None:
        """The panel, the keys and --gui-script all end up here."""
        if action == "pause":
            self.pause()
        elif action == "resume":
            self.resume()
        elif action == "toggle_pause":
            self.toggle_pause()
        elif action == "step":
            self.single_step()
        elif action == "reset":
            self.reset()
        elif action == "method":
            self.set_method(value)
        elif action == "pressure":
            self.set_pressure(value)
        elif action == "toggle_pressure":
            self.toggle_pressure()
        elif action == "cs":
            self.set_cs(float(value))
        elif action == "visc":
            self.set_visc_mult(None if value in (None, "default") else float(value))
        elif action == "visc_default":
            self.set_visc_mult(None)
        elif action == "steps_per_frame":
            self.set_steps_per_frame(value)
        elif action == "field":
            self.set_field(value)
        elif action == "auto_range":
            self.set_auto_range(on_off(value))
        elif action == "restart_on_method":
            self.set_restart_on_method(on_off(value))
        elif action in ("save", "record", "quit"):
            self.request(action)
        else:
            raise ValueError(f"unknown action {action!r}: one of {', '.join(self.ACTIONS)}")

    # ------------------------------------------------------------ stepping
    def run_frame(self) -> int:
        """The solver's share of one drawn frame: steps_per_frame steps unless paused."""
        self.frames += 1
        if self.paused:
            self._last_steps, self._last_solver_time = 0, 0.0
            return 0
        n = self.steps_per_frame
        if self.t_end is not None and not self._t_end_done and self.sim.t >= self.t_end:
            self._t_end_done = True
            self.pause("t_end")
            return 0
        return self._steps(n)

    def _steps(self, n: int) -> int:
        sim = self.sim
        first_ever = sim.step_count == 0 and sim.compile_time == 0.0
        t0 = self.clock()
        done = 0
        try:
            for _ in range(n):
                sim.step()
                done += 1
        except DivergenceError as e:
            if self._explain is not None:
                e = self._explain(e)
            self.diverged = str(e)
            self.paused, self.pause_reason = True, "diverged"
            self.log("diverged", message=self.diverged, quantity=e.quantity)
        elapsed = self.clock() - t0
        self._solver_total += elapsed
        self.steps_total += done
        self._last_steps = done
        self._last_solver_time = elapsed
        if done > 1 or (done == 1 and not first_ever):
            per = (elapsed - (sim.compile_time if first_ever else 0.0)) / (done - (1 if first_ever else 0) or 1)
            if per > 0:
                self._step_time = per if self._step_time is None else 0.7 * self._step_time + 0.3 * per
        return done

    def frame_done(self, frame_time: float) -> None:
        """The window reports the wall time of the whole frame; auto mode picks the next step count."""
        now = self.clock()
        self._frame_marks.append(now)
        self._rate.append((now, self.sim.step_count, self.sim.t, self._solver_total))
        while len(self._frame_marks) > 2 and now - self._frame_marks[0] > RATE_WINDOW_S:
            self._frame_marks.popleft()
        while len(self._rate) > 2 and now - self._rate[0][0] > RATE_WINDOW_S:
            self._rate.popleft()
        other = frame_time - self._last_solver_time
        # the first frames compile the display's kernels and pipelines, and a frame that opens a video writer
        # can take a second: neither measures drawing
        if self.frames > UNTIMED_FRAMES and 0.0 <= other < 1.0:
            self._other_time = other if self._other_time is None else 0.8 * self._other_time + 0.2 * other
        if self.auto_steps:
            self.steps_per_frame = self.choose_steps()

    def choose_steps(self) -> int:
        """Steps per frame from the measured step time s and drawing time d (the rest of a frame).

        n steps give frames of n s + d, stepping n s / (n s + d) of the wall time. The bounds: at least
        n_share = ceil(d MIN_STEP_SHARE / ((1 - MIN_STEP_SHARE) s)) steps (the share) and at most
        n_fps = floor((1 / MIN_FPS - d) / s) (the frame rate). Within them it aims at frames of
        max(d / (1 - STEP_SHARE_AIM), 1 / MAX_FPS_AIM): the aimed share, and when drawing is cheap, no more
        frames than MAX_FPS_AIM a second. Where drawing alone takes over (1 - MIN_STEP_SHARE) / MIN_FPS
        (40 ms) no n meets both bounds: the share holds and the display runs as fast as drawing then allows.
        """
        n = self.steps_per_frame
        s, d = self._step_time, self._other_time
        if s is None or d is None:
            return n
        n_share = math.ceil(d * MIN_STEP_SHARE / ((1.0 - MIN_STEP_SHARE) * s) - 1e-9)
        n_fps = math.floor((1.0 / MIN_FPS - d) / s + 1e-9)
        frame = max(d / (1.0 - STEP_SHARE_AIM), 1.0 / MAX_FPS_AIM)
        want = max(min(round((frame - d) / s), n_fps), n_share)
        want = _clamp_int(want, *SPF_RANGE)
        if want > n:  # grow gently (the estimates lag), shrink at once
            want = min(want, max(n + 1, int(n * 1.5)))
        return want

    # ------------------------------------------------------------ read-outs
    def rates(self) -> dict:
        """Over the last RATE_WINDOW_S: steps_per_s, sim_per_wall (simulated s per wall s), fps and step_share
        (the share of the wall time spent stepping)."""
        out = {"steps_per_s": 0.0, "sim_per_wall": 0.0, "fps": 0.0, "step_share": 0.0}
        if len(self._rate) >= 2:
            (w0, s0, t0, c0), (w1, s1, t1, c1) = self._rate[0], self._rate[-1]
            if w1 > w0 and s1 >= s0:
                out["steps_per_s"] = (s1 - s0) / (w1 - w0)
                out["sim_per_wall"] = (t1 - t0) / (w1 - w0)
                out["step_share"] = (c1 - c0) / (w1 - w0)
        if len(self._frame_marks) >= 2:
            span = self._frame_marks[-1] - self._frame_marks[0]
            if span > 0:
                out["fps"] = (len(self._frame_marks) - 1) / span
        return out

    def energy(self) -> tuple:
        """(E, E - E(t = 0)) [J; J/m in 2D], recomputed at most every ENERGY_EVERY_S. E(t = 0) is the solver's
        in use: after a change of pressure solver, the reference moves as the Simulation's does."""
        sim = self.sim
        e, when = self._energy
        now = self.clock()
        # between a change of pressure solver and the next step, E would already be the new solver's and its
        # reference still the old one's: the last E stands
        if now - when >= ENERGY_EVERY_S and sim.params.pressure == state_solver(sim):
            e = self._energy_fn(sim)
            self._energy = (e, now)
        shift = 0.0 if self._sim_energy0 is None else float(sim.energy0) - self._sim_energy0
        return e, e - self.energy0 - shift

    def status(self) -> dict:
        sim = self.sim
        energy, d_energy = self.energy()
        state = "diverged" if self.diverged else ("paused" if self.paused else "running")
        df = sim.params.pressure == "dfsph"
        solves = sim.solver_stats if df else {}  # DFSPH's last step
        return {"t": sim.t, "step": sim.step_count, "dt": sim.dt, "n": sim.n, "n_fluid": sim.n_fluid,
                "steps_per_frame": self.steps_per_frame, "auto_steps": self.auto_steps, "state": state,
                "pause_reason": self.pause_reason, "diverged": self.diverged, "field": self.field,
                "range": self.ranges[self.field], "restart_on_method": self.restart_on_method,
                "step_time": self._step_time, "draw_time": self._other_time,
                "steps_time": None if self._step_time is None else self._step_time * self.steps_per_frame,
                "energy": energy, "energy_change": d_energy, "density_diffusion": sim.params.diffusion_label(),
                "solver_iterations": solves.get("iterations_density"), "density_error": solves.get("density_error"),
                "solver_text": solver_text(sim).strip() if df else "",
                "probes": self.probe_values(), **self.model(), **self.rates()}

    def probe_values(self) -> list:
        """[(column, value, unit)] of the probes now (solver.probes; one kernel launch), [] without probes."""
        if self.probes is None:
            return []
        return [(c, float(v), u) for c, v, u in zip(self.probes.columns, self.probes.sample(), self.probe_units)]


def probe_units(specs, dim: int) -> list:
    """The unit of each probes.csv column (solver.probes.columns_of's order): Pa, m, or m/s per component."""
    units = {"pressure": ["Pa"], "level": ["m"], "velocity": ["m/s"] * dim}
    return [u for s in specs for u in units[s["kind"]]]


# ---------------------------------------------------------------- keys
KEY_ACTIONS = {" ": ("toggle_pause", None), "r": ("reset", None), "s": ("save", None),
               "1": ("method", 1), "2": ("method", 2), "3": ("method", 3), "p": ("toggle_pressure", None),
               "q": ("quit", None), "Escape": ("quit", None)}
HELP_LINE = "keys: space pause/resume | r reset | s save PNG | 1/2/3 sph/xsph/present | p wcsph/dfsph | q or Esc quit"


def key_action(key: str):
    """(action, value) for a key name as GGUI reports it (' ', 'r', 'Escape', ...), or None."""
    return KEY_ACTIONS.get(key)


# ---------------------------------------------------------------- helpers
def _clamp(v, lo, hi):
    if v != v:
        return lo
    return min(max(v, lo), hi)


def _clamp_int(v, lo, hi):
    return int(min(max(int(v), lo), hi))


def on_off(v) -> bool:
    """on / off (true, yes, 1 / false, no, 0) or a Python truth value; nothing (None) is on."""
    if isinstance(v, str):
        if v.lower() in ("1", "true", "on", "yes"):
            return True
        if v.lower() in ("0", "false", "off", "no"):
            return False
        raise ValueError(f"{v!r}: on or off")
    return bool(v) if v is not None else True


def log_visc_to_mult(u: float) -> float:
    """Slider position u = log10(m) in [0, 3] -> multiplier m in [1, 1000]."""
    return float(10.0 ** _clamp(float(u), math.log10(VISC_RANGE[0]), math.log10(VISC_RANGE[1])))


def mult_to_log_visc(m: float) -> float:
    return math.log10(_clamp(float(m), *VISC_RANGE))
