"""The run driver: configuration -> backend -> scene -> Simulation -> output schedule -> writers.

Set-up half (all a window needs):
    setup = start(cfg)                the guards, Taichi, the scene (settled), the Simulation, the view box and
                                      an offscreen renderer (renderer=False: none)
Stepping, with interrupt handling:
    with SignalGuard() as guard:      SIGINT, SIGTERM, SIGHUP only set a flag; the step in hand is finished and
        advance(sim, t, guard)        guard.check() raises exits.Interrupted between two steps
Writing half (the headless run):
    Run(cfg, out).run()               frames, metrics.csv, probes.csv, snapshots, run.json; divergence,
                                      interrupts and file-system errors each end it with one line and an exit
                                      status, keeping what was written
"""
from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver import DivergenceError, Simulation, backend
from solver import probes as probe_specs

from . import config, exits, guards, metrics, schedule
from .colours import snapshot_label
from .fileio import WriteQueue, atomic_savez, atomic_write_text, json_text
from .outdir import (METRICS_CSV, PROBES_CSV, PVD, RUN_JSON, SNAP_INTERRUPTED, SNAP_LAST, SNAPSHOTS_DIR, VTK_DIR,
                     frame_file, snapshot_name, subfolder, vtk_file)
from .progress import Progress, solver_text
from .provenance import machine, versions


# ---------------------------------------------------------------- set-up half

def view_box(scene):
    """The rectangle the frames show: all particles with one dx of margin (x, y)."""
    lo = scene.x[:, :2].min(0) - scene.dx
    hi = scene.x[:, :2].max(0) + scene.dx
    if scene.info.get("case") == "dambreak":  # the paper's frame: twice the column height, not the tall walls
        hi[1] = min(hi[1], 2.0 * scene.info["column_height"] + scene.dx)
    return tuple(lo), tuple(hi)


def start_backend(cfg: dict, copies: int = 1) -> str:
    """The resource guards (threads, memory for `copies` Simulations), then Taichi with cfg's run settings."""
    guards.check_resources(cfg, copies)
    r = cfg["run"]
    return backend.use(r["arch"], r["precision"], r["threads"])


def build_scene(cfg: dict, progress: bool = False, settled: bool = True, guard=None):
    """config.build_scene with a 'settling' progress bar for a tank that settles first; a signal during the
    settling raises exits.Interrupted, a divergence DivergenceError."""
    t_settle = cfg["scene"].get("settle_time", 0.0) if settled else 0.0
    bar = Progress(t_settle, enabled=progress and t_settle > 0, label="settling")

    def on_step(s):
        bar.update(s.t, s.step_count)
        if guard is not None:
            guard.check()

    try:
        return config.build_scene(cfg, on_step, settled=settled)
    finally:
        bar.close()


def frame_renderer(scene, render_cfg: dict, view=None, size=None, cls=None):
    """An offscreen renderer of the view box (or view=(lo, hi)) at render_cfg's size (or size=(w, h))."""
    from .render import FrameRenderer
    lo, hi = view if view is not None else view_box(scene)
    w, h = size if size is not None else (render_cfg["width"], render_cfg["height"])
    return (cls or FrameRenderer)(w, h, lo, hi, scene.dim, render_cfg["radius_factor"] * scene.dx, render_cfg["vmax"])


@dataclass
class Setup:
    cfg: dict
    scene: object
    sim: Simulation
    view_lo: tuple
    view_hi: tuple
    renderer: object = None


def start(cfg: dict, params=None, progress: bool = False, settled: bool = True, renderer: bool = True,
          guard=None, backend_started: bool = False) -> Setup:
    """Everything before the first step: guards, backend (unless the caller started it: backend_started),
    scene, Simulation (params: cfg's by default)."""
    if not backend_started:
        start_backend(cfg)
    scene = build_scene(cfg, progress=progress, settled=settled, guard=guard)
    if cfg.get("probes"):  # the probes' checks that need the scene (its box, its walls), before the Simulation
        probe_specs.plan(cfg["probes"], scene)
    sim = Simulation(scene, params if params is not None else config.build_params(cfg),
                     max_lost_fraction=cfg["run"]["max_lost_fraction"])
    lo, hi = view_box(scene)
    ren = frame_renderer(scene, cfg["render"], (lo, hi)) if renderer else None
    return Setup(cfg, scene, sim, lo, hi, ren)


# ---------------------------------------------------------------- stepping

class SignalGuard:
    """While active, SIGINT, SIGTERM and SIGHUP set a flag instead of raising: the step in hand finishes, and check()
    raises exits.Interrupted at the next safe point. A signal the parent process ignores (nohup, a background
    job of a script) stays ignored; outside the main thread this does nothing."""

    SIGNALS = exits.STOP_SIGNALS

    def __init__(self):
        self.signum = None
        self._old = {}

    def _handler(self, signum, frame):
        self.signum = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                if signal.getsignal(s) is not signal.SIG_IGN:
                    self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}
        return False

    def check(self) -> None:
        if self.signum is not None:
            raise exits.Interrupted(self.signum)


def advance(sim, t_target: float, guard: SignalGuard | None = None, progress=None, on_step=None,
            check_at_target: bool = True) -> int:
    """sim.advance_to(t_target), with a progress bar, an after-step hook and the interrupt check after each step;
    check_at_target=False leaves out the check after the step that reaches t_target, so that the caller writes
    that time's outputs first and checks then (Run.run: a run interrupted there resumes with them written)."""
    end = t_target - 1e-12 * max(1.0, t_target)  # Simulation.advance_to's

    def callback(s):
        if progress is not None:
            progress.update(s.t, s.step_count, extra=solver_text(s))
        if on_step is not None:
            on_step(s)
        if guard is not None and (check_at_target or s.t < end):
            guard.check()

    return sim.advance_to(t_target, callback=callback)


# ---------------------------------------------------------------- writing half

@dataclass
class ResumePoint:
    """Where a resumed run continues (app.headless.resume builds it, every input checked)."""

    snapshot: Path
    state: dict  # Simulation.state() as stored in the snapshot
    rows: list  # the metrics.csv rows up to the snapshot (one per frame kept)
    snapshots_kept: int  # regular snapshots (snap_NNNNN) up to the snapshot
    previous: dict  # the run.json being continued
    stale: list = field(default_factory=list)  # outputs of the earlier run after the snapshot
    probe_lines: list = field(default_factory=list)  # the probes.csv rows up to the snapshot, as written


@dataclass
class StartPoint:
    """Where a run from another run's snapshot starts (--from-snapshot; app.headless.read_start builds it)."""

    snapshot: Path
    state: dict  # Simulation.state() as stored in the snapshot
    source: dict  # run.json's from_snapshot: the file, its t and step, the run it came from and that run's config


class ProbeLog:
    """The rows of probes.csv: t and the probes' columns (solver.probes), one row per sample.

    The stepping thread formats each row once, as the csv module writes it (a float's repr: it reads back to the
    same number), and appends it to `lines`; a write hands the writer thread the first n lines, which it joins
    and writes whole (so rows are never formatted twice, and a write that is dropped loses nothing)."""

    # a frame rewrites probes.csv once it holds this share more rows than the last write (the rewrites then
    # cost O(rows) in all); a snapshot and the end of a run always write it
    GROWTH = 0.1

    def __init__(self, columns, lines=()):
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(["t", *columns])
        self.header = buf.getvalue()
        self.lines = list(lines)
        self.written = -1  # rows in the last write handed over (-1: none yet)

    def __len__(self) -> int:
        return len(self.lines)

    def add(self, t: float, values) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([float(t), *(float(v) for v in values)])
        self.lines.append(buf.getvalue())

    def due(self) -> bool:
        """Whether a frame should rewrite the file (it grew by GROWTH since the last write)."""
        return len(self.lines) > self.written and len(self.lines) - self.written >= self.GROWTH * self.written

    def job(self, path: Path):
        """The write of the rows so far (a callable for the write queue)."""
        n, lines, header = len(self.lines), self.lines, self.header
        self.written = n
        return lambda: atomic_write_text(path, header + "".join(lines[:n]))


CLOSURE_LIMIT = 0.05  # of |E0|: an energy closure error above it is a warning line and run.json closure_warning
SESSION_KEYS = ("status", "t", "steps", "wall_time_s", "compile_time_s", "step_time_s", "particle_steps_per_s",
                "frames", "resumed_from", "threads")


class Run:
    """One headless run into one folder; run() returns the exit status.

    prepare() is called once every check has passed (the scene built, a resumed state loaded) and before the
    first write: --overwrite removes the earlier run's files there.

    While it steps, the run's files are written by a WriteQueue, in order: a PNG is encoded while the next steps
    run. Every way out (completed, diverged, interrupted, failed) first waits for the writes handed in, then
    writes its snapshot and run.json itself.
    """

    def __init__(self, cfg: dict, out: Path, quiet: bool = False, vtk: bool = False,
                 resume: ResumePoint | None = None, prepare=None, start: StartPoint | None = None):
        self.cfg = cfg
        self.out = Path(out)
        self.quiet = quiet
        self.vtk = vtk
        self.resume = resume
        self.start = start
        self.prepare = prepare
        self.rows: list[dict] = list(resume.rows) if resume else []
        self.closure_worst = max((metrics.closure_of(r) for r in self.rows), default=0.0)  # the largest |closure| [J]
        self.snapshots = resume.snapshots_kept if resume else 0
        self.render_time = 0.0
        self.step_wall = 0.0
        self.writes: WriteQueue | None = None
        self.frames_written = len(self.rows)  # on disk (the writer counts them)
        self.last_snapshot_t = float(resume.state["t"]) if resume else None
        self.lost_warned = len(resume.state.get("lost_ids", ())) if resume else 0
        # the probes (solver.probes.Probes), their rows, the next multiple of time.probe_interval, the time sampling
        self.probes = None
        self.probe_log = (ProbeLog(probe_specs.columns_of(cfg["probes"], cfg["scene"]["dim"]),
                                   resume.probe_lines if resume else ()) if cfg.get("probes") else None)
        self.probe_next = 0
        self.probe_time = 0.0
        self.closure_warned = False  # set once the warning is given (or an earlier session passed the limit)

    # ------------------------------------------------------------ writers
    def metrics_row(self, snap) -> dict:
        """The metrics.csv row of a frame: app.metrics.frame_metrics (a NaN state gives NaNs, not warnings)."""
        with np.errstate(all="ignore"):
            return metrics.frame_metrics(snap, self.scene, self.sim.energy(), self.sim.wall_report(),
                                         self.sim.solver_stats if self.sim.params.pressure == "dfsph" else None)

    def _write(self, job, queued: bool) -> None:
        """Run a write now, or hand it to the write queue (queued, while the run steps)."""
        if queued:
            self.writes.put(job)
        else:
            job()

    def _settle_writes(self) -> None:
        """Wait for the writes handed in; raises the OSError of one that failed."""
        if self.writes is not None:
            self.writes.drain()

    def _write_metrics(self, queued: bool = True):
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=metrics.METRIC_COLUMNS, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        for r in self.rows:
            w.writerow({k: ("" if r.get(k) is None else r[k]) for k in metrics.METRIC_COLUMNS})
        text = buf.getvalue()
        self._write(lambda: atomic_write_text(self.out / METRICS_CSV, text), queued)

    def _frame(self, snap):
        from .render import write_png
        t0 = time.perf_counter()
        img = self.renderer.render_snapshot(snap, label=snapshot_label(snap))
        path = self.out / frame_file(len(self.rows))

        def job():
            write_png(path, img)
            self.frames_written += 1

        self._write(job, queued=True)
        self.render_time += time.perf_counter() - t0
        self.rows.append(self.metrics_row(snap))
        self.closure_worst = max(self.closure_worst, metrics.closure_of(self.rows[-1]))
        self._write_metrics()
        if self.probe_log is not None and self.probe_log.due():
            self._write_probes()

    def _write_probes(self, queued: bool = True):
        """probes.csv with every row so far (nothing without probes, or when the last write handed over, which
        comes first, has them all)."""
        if self.probe_log is not None and len(self.probe_log) != self.probe_log.written:
            self._write(self.probe_log.job(self.out / PROBES_CSV), queued)

    def _probe(self, sim) -> None:
        """Sample the probes now (a row of probes.csv at the actual t); the next sample is due at the next multiple
        of time.probe_interval after t."""
        t0 = time.perf_counter()
        self.probe_log.add(sim.t, self.probes.sample())
        dt = self.cfg["time"]["probe_interval"]
        self.probe_next = math.floor((sim.t + self.probe_eps) / dt) + 1
        self.probe_time += time.perf_counter() - t0

    def _probe_step(self, sim) -> None:
        """After each step: sample where the step's end reached the next multiple of time.probe_interval."""
        if sim.t >= self.probe_next * self.cfg["time"]["probe_interval"] - self.probe_eps:
            self._probe(sim)

    def _snapshot(self, name: str, snap, queued: bool = True):
        self._write_probes(queued)  # first: a snapshot on disk means the probes' rows up to it are
        state = {f"state_{k}": np.asarray(v) for k, v in self.sim.state().items()}  # copies, taken now
        self._write(lambda: self._write_snapshot(name, snap, state), queued)

    def _write_snapshot(self, name: str, snap, state: dict):
        from .vtk import write_vtk
        d = subfolder(self.out / SNAPSHOTS_DIR)
        atomic_savez(d / f"{name}.npz", **state, t=snap.t, step=snap.step, x=snap.x, v=snap.v, rho=snap.rho,
                     p=snap.p, nu_t=snap.nu_t, kind=snap.kind)
        if self.vtk:
            from .vtk import read_pvd, write_pvd
            subfolder(self.out / VTK_DIR)
            rel = f"{VTK_DIR}/particles_{name[len('snap_'):]}.vtk"
            write_vtk(str(self.out / rel), snap.x,
                      {"velocity": snap.v, "speed": np.linalg.norm(snap.v, axis=1), "density": snap.rho,
                       "pressure": snap.p, "nu_t": snap.nu_t, "kind": snap.kind.astype(float)})
            # the series with its physical times (a resumed run keeps the earlier run's entries up to its start)
            pvd = self.out / PVD
            entries = [(t, f) for t, f in read_pvd(pvd) if t < snap.t - 1e-12 and f != rel]
            write_pvd(pvd, entries + [(float(snap.t), rel)])
        if name[len("snap_"):].isdigit():
            self.last_snapshot_t = float(snap.t)

    def record(self, status: str, queued: bool = False, **extra) -> dict:
        """run.json: assembled here and only here (queued: written after the writes handed in before it)."""
        sim = self.sim
        wall = time.perf_counter() - self.t_wall0
        steps_run = sim.step_count - self.step0
        step_wall = max(self.step_wall - sim.compile_time if self.step0 == 0 else self.step_wall, 1e-9)
        steps_timed = steps_run - (1 if self.step0 == 0 and steps_run > 0 else 0)
        prev = self.resume.previous if self.resume else None
        history = list(prev.get("history") or []) + [{k: prev.get(k) for k in SESSION_KEYS}] if prev else []
        data = {
            "status": status,
            "t": sim.t, "steps": sim.step_count, "dt_last": sim.dt,
            "n_particles": sim.n, "n_fluid": sim.n_fluid, "n_wall": sim.n - sim.n_fluid,
            "walls": sim.scene.walls, "density_diffusion": sim.params.diffusion_label(),
            **sim.wall_report(), "lost_particles": sim.lost_particles(),
            "arch": sim.arch, "precision": self.cfg["run"]["precision"], "threads": self.cfg["run"]["threads"],
            "vtk": self.vtk,
            "wall_time_s": wall,
            "wall_time_total_s": wall + sum(h.get("wall_time_s") or 0.0 for h in history),
            "compile_time_s": sim.compile_time,
            "step_time_s": self.step_wall,
            "particle_steps_per_s": sim.n_fluid * steps_timed / step_wall if steps_timed > 0 else None,
            "wall_s_per_sim_s": wall / (sim.t - self.t_start) if sim.t > self.t_start else None,
            "render_time_s": self.render_time,
            "render_fraction": self.render_time / max(wall, 1e-9),
            "write_time_s": self.writes.busy_s if self.writes is not None else 0.0,
            "frames": len(self.rows) if queued else self.frames_written,
            "probes": len(self.cfg.get("probes") or []),
            "probe_samples": len(self.probe_log) if self.probe_log is not None else 0,
            "probe_time_s": self.probe_time,
            "closure_max_fraction": self.closure_fraction(),
            "closure_warning": self.closure_fraction() > CLOSURE_LIMIT,
            "resumed_from": None if self.resume is None else str(self.resume.snapshot),
            "from_snapshot": self.start.source if self.start is not None else (prev or {}).get("from_snapshot"),
            "history": history,
            "versions": versions(), "machine": machine(),
            "config": self.cfg,
            **extra,
        }
        text = json_text(data)
        self._write(lambda: atomic_write_text(self.out / RUN_JSON, text), queued)
        return data

    # ------------------------------------------------------------ the run
    def run(self) -> int:
        with SignalGuard() as guard:
            self.writes = WriteQueue()
            try:
                return self._run(guard)
            finally:
                self.writes.close()

    def _run(self, guard: SignalGuard) -> int:
        cfg = self.cfg
        self.t_wall0 = time.perf_counter()
        tm = cfg["time"]
        t_end = tm["t_end"]
        frame_times = schedule.output_times(t_end, tm["frame_interval"], "time.frame_interval", schedule.MAX_FRAMES)
        snap_times = schedule.output_times(t_end, tm["snapshot_interval"], "time.snapshot_interval",
                                           schedule.MAX_SNAPSHOTS)
        # a tank that settles first is settled whole, a signal during the settling taking effect once its t = 0
        # outputs are written (a resume then starts from the settled tank)
        settles = self.resume is None and self.start is None and cfg["scene"].get("settle_time", 0.0) > 0
        try:
            setup = start(cfg, progress=not self.quiet, settled=self.resume is None and self.start is None,
                          guard=None if settles else guard)
        except DivergenceError as e:
            exits.say("sph-app", f"settling the scene (scene.settle_time = {cfg['scene']['settle_time']:g} s) {e}; "
                      "nothing was written")
            return exits.DIVERGED
        self.scene, self.sim, self.renderer = setup.scene, setup.sim, setup.renderer
        sim = self.sim
        if self.resume is not None:
            sim.load_state(self.resume.state)
            self.closure_warned = self.closure_fraction() > CLOSURE_LIMIT  # the earlier session said so
        if self.start is not None:
            sim.load_state(self.start.state)
        if self.probe_log is not None:
            self.probes = probe_specs.Probes(sim, cfg["probes"])
            self.probe_eps = schedule.tolerance(t_end)
            dt = tm["probe_interval"]
            self.probe_next = 0 if self.resume is None else math.floor((sim.t + self.probe_eps) / dt) + 1
        try:
            if not settles:
                guard.check()
        except exits.Interrupted as e:
            exits.say("sph-app", f"interrupted ({e.name}) before the first step; nothing was "
                      + ("changed" if self.resume else "written"))
            return e.code
        try:
            if self.prepare is not None:
                self.prepare()
            if self.resume is not None:
                self._write_metrics(queued=False)  # the rows up to the snapshot: frames after it are written again
                self._write_probes(queued=False)  # the probes' rows up to the snapshot: later ones are sampled again
        except OSError as e:
            exits.say("sph-app", f"error: {exits.os_reason(e)}")
            return exits.CONFIG
        self.t_start, self.step0 = sim.t, sim.step_count
        k, j = schedule.after(frame_times, sim.t, t_end), schedule.after(snap_times, sim.t, t_end)
        eps = schedule.tolerance(t_end)
        progress = Progress(t_end, enabled=not self.quiet)
        try:
            if self.resume is None:
                if self.probes is not None:
                    self._probe(sim)  # t = 0
                snap = sim.snapshot()
                self._frame(snap)
                self._snapshot(snapshot_name(0), snap)
                self.snapshots = 1  # k, j: the outputs after t = 0 (or after the --from-snapshot state's t)
            self.record("running", queued=True)
            guard.check()  # a signal while the tank settled: its settled state is snap_00000
            while k < len(frame_times) or j < len(snap_times):
                t_next = min(frame_times[k] if k < len(frame_times) else math.inf,
                             snap_times[j] if j < len(snap_times) else math.inf)
                t0 = time.perf_counter()
                try:
                    advance(sim, t_next, guard, progress, self._probe_step if self.probes is not None else None,
                            check_at_target=False)
                finally:
                    self.step_wall += time.perf_counter() - t0
                self._warn_lost(progress)
                snap = sim.snapshot()
                if k < len(frame_times) and abs(frame_times[k] - t_next) <= eps:
                    self._frame(snap)
                    self._check_closure(progress)
                    k += 1
                if j < len(snap_times) and abs(snap_times[j] - t_next) <= eps:
                    self._snapshot(snapshot_name(self.snapshots), snap)
                    self.snapshots += 1
                    self.record("running", queued=True)  # a run killed outright still says how far it got
                    j += 1
                if guard is not None:
                    guard.check()  # after t_next's outputs: an interrupted run resumes past them, none missing
        except DivergenceError as e:
            progress.close()
            return self._stop_diverged(e)
        except exits.Interrupted as e:
            progress.close()
            return self._stop_interrupted(e)
        except OSError as e:
            progress.close()
            return self._stop_failed(e)
        progress.update(sim.t, sim.step_count, force=True, extra=solver_text(sim))
        progress.close()
        try:
            self._write_probes()
            self._settle_writes()
            data = self.record("completed")
            self._remove_interrupted()
        except OSError as e:
            return self._stop_failed(e)
        if not self.quiet:
            pss = data["particle_steps_per_s"]
            exits.say("sph-app", f"completed t = {sim.t:.4g} s in {sim.step_count} steps, {data['wall_time_s']:.1f} s "
                      f"wall ({pss / 1e6 if pss else 0:.2f} M particle-steps/s, compile {sim.compile_time:.1f} s, "
                      f"frames {100 * data['render_fraction']:.1f} % of the wall time); output in {self.out}/")
        return exits.OK

    def _remove_interrupted(self) -> None:
        """A completed run keeps no interrupted state: the snapshot (and VTK file) of an interrupted session
        before it, which a later resume would otherwise prefer to nothing, is removed."""
        for rel in (f"{SNAPSHOTS_DIR}/{snapshot_name(SNAP_INTERRUPTED)}.npz", vtk_file(SNAP_INTERRUPTED)):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.out / rel)
        pvd = self.out / PVD
        if self.vtk and pvd.is_file():
            from .vtk import read_pvd, write_pvd
            entries = read_pvd(pvd)
            kept = [(t, f) for t, f in entries if f != vtk_file(SNAP_INTERRUPTED)]
            if kept != entries:
                write_pvd(pvd, kept)

    def closure_fraction(self) -> float:
        """The largest |energy closure error| of the metrics rows so far, over |E0| (0 where E0 is 0); kept up as
        each row is added, not searched for in every row at each frame."""
        e0 = abs(float(self.sim.energy0 or 0.0))
        return self.closure_worst / e0 if e0 > 0 else 0.0

    def _check_closure(self, progress) -> None:
        """One warning line, the first time the energy closure error passes CLOSURE_LIMIT of E0 (run.json then has
        closure_warning: true): a run that completes can still be far off (physics.md 3.4.2)."""
        if self.closure_warned or self.closure_fraction() <= CLOSURE_LIMIT:
            return
        self.closure_warned = True
        row, e0 = self.rows[-1], float(self.sim.energy0)
        why = guards.cause(self.cfg, self.sim.params) or "a smaller physics.cfl or a finer scene.dx reduce it"
        progress.message(f"sph-app: warning: the energy closure error E - E0 - sum W is {row['closure_error']:.3g} J "
                         f"at t = {self.sim.t:.4g} s, {100 * abs(row['closure_error']) / abs(e0):.3g} % of E0 = "
                         f"{e0:.3g} J (more than {100 * CLOSURE_LIMIT:g} %: the energy budget does not close, "
                         f"physics.md 3.4.2); {why}")

    def _warn_lost(self, progress) -> None:
        """One warning line on stderr for the particles lost since the last one (Simulation.lost_particles)."""
        lost = self.sim.lost
        if len(lost) <= self.lost_warned:
            return
        new, self.lost_warned = lost[self.lost_warned:], len(lost)
        r = new[-1]
        what = {"spray": "over the walls", "wall": "through a wall"}[r["reason"]]
        progress.message(f"sph-app: warning: {len(new)} particle{'s' if len(new) > 1 else ''} left the domain by "
                         f"t = {self.sim.t:.4g} s (the last, {r['id']}, {what} at "
                         f"{tuple(round(c, 4) for c in r['position'])} m) and {'were' if len(new) > 1 else 'was'} "
                         f"taken out: {len(lost)} of {self.sim.n_fluid} lost, limit "
                         f"{self.sim.max_lost_fraction:g} of the fluid (run.max_lost_fraction)")

    def _kept(self) -> str:
        snap = "" if self.last_snapshot_t is None else f" and the snapshots to t = {self.last_snapshot_t:.6g} s"
        return f"kept {self.frames_written} frames{snap} in {self.out}/"

    def _stop_diverged(self, e: DivergenceError) -> int:
        e = guards.divergence_hint(self.cfg, self.sim.params, e)
        try:
            self._settle_writes()
            self._snapshot(snapshot_name(SNAP_LAST), self.sim.snapshot(), queued=False)  # the state before the failing step
            self.record("diverged", diverged={"t": e.t, "step": e.step, "quantity": e.quantity, "value": str(e.value),
                                              "message": str(e)})
        except OSError as err:
            return self._stop_failed(err)
        exits.say("sph-app", f"{e}. Kept {self.frames_written} frames and a snapshot of t = {self.sim.t:.6g} s in "
                  f"{self.out}/")
        return exits.DIVERGED

    def _stop_interrupted(self, e: exits.Interrupted) -> int:
        try:
            self._settle_writes()
            self._snapshot(snapshot_name(SNAP_INTERRUPTED), self.sim.snapshot(), queued=False)
            self.record("interrupted", interrupted_by=e.name)
        except OSError as err:
            return self._stop_failed(err)
        exits.say("sph-app", f"interrupted ({e.name}) at t = {self.sim.t:.6g} s (step {self.sim.step_count}); "
                  f"continue with: sph-app --resume {self.out}")
        return e.code

    def _stop_failed(self, e: OSError) -> int:
        try:
            self._settle_writes()  # the writes after the failed one were dropped
        except OSError:
            pass
        try:
            self.record("failed", error=exits.os_reason(e))
        except OSError:
            pass
        exits.say("sph-app", f"error: {exits.os_reason(e)}; {self._kept()}; continue with: sph-app --resume "
                  f"{self.out}")
        return exits.CONFIG
