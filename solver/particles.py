"""The particle state of a Simulation: its fields, the load, the sort by cell, and the checkpoints.

Fluid particles occupy indices [0, n_fluid) and are re-sorted by cell every step (_sort: a counting sort of the
*_n buffers, which a step's update writes, into the state fields, grid.py); the fixed wall particles follow,
sorted once into a grid of their own (wall_pass.py). state() and load_state() carry everything a run needs to
continue bit-identically.
"""
import numpy as np
import taichi as ti

from . import eos
from .audit import WORKS
from .errors import ConfigError
from .lanes import LANES
from .passes import N_STATS
from .scene import FLUID


def _padded(a, n, dtype):
    """a as a contiguous array of `dtype`, zero rows appended to n rows (the lane fields' padding)."""
    out = np.zeros((n,) + a.shape[1:], dtype)
    out[: len(a)] = a
    return out


@ti.data_oriented
class ParticleState:
    """Mixin of Simulation: the particles' fields (state in cell order, the *_n buffers of step n+1, the
    Verlet scheme's step n-1, per-step scratch), their load and sort, and the checkpoint."""

    def _allocate_state(self):
        """The particles' fields and the reductions' (from __init__, after the grids)."""
        F, d, real = self.fields, self.dim, self.real
        N = self.n
        # the fields that the lane passes read a chunk at a time, LANES particles from its first (lanes.py), are
        # LANES longer (those lanes past the end are read, never used); x, v and v_n as structs of arrays, so
        # that a chunk's x (or y) components lie side by side (elsewhere arrays of structs)
        Nl = N + (LANES if self.lanes_capable else 0)
        lane_layout = ti.Layout.SOA if self.lanes_capable else ti.Layout.AOS
        # state (sorted by cell) and the next-step buffers (*_n) that _sort gathers from
        self.x, self.x_n = F.vector(d, real, Nl, lane_layout), F.vector(d, real, N)
        self.v, self.v_n = F.vector(d, real, Nl, lane_layout), F.vector(d, real, Nl, lane_layout)
        self.rho, self.rho_n = F.scalar(real, Nl), F.scalar(real, N)
        self.grad_v, self.grad_v_n = F.matrix(d, d, real, N), F.matrix(d, d, real, N)
        self.m, self.m_n = F.scalar(real, N), F.scalar(real, N)
        self.kind, self.kind_n = F.scalar(ti.i32, N), F.scalar(ti.i32, N)
        self.pid, self.pid_n = F.scalar(ti.i32, N), F.scalar(ti.i32, N)
        # the Verlet scheme's step n-1 (physics.md 3.7)
        self.v_prev = F.vector(d, real, Nl, lane_layout)  # read by the lanes
        self.v_prev_n = F.vector(d, real, N)
        self.rho_prev, self.rho_prev_n = F.scalar(real, N), F.scalar(real, N)
        # per-step scratch
        self.p = F.scalar(real, N)
        self.acc = F.vector(d, real, N)
        self.acc_last = F.vector(d, real, N)  # the last step's acc, carried into the sorted order (read-out only)
        self.drho = F.scalar(real, N)
        self.drho_diff = F.scalar(real, N)  # the delta-SPH part of drho (Verlet: applied lagged, see integrator.py)
        # the terms the audit books per particle in the kick (particle_passes._book_kick), as the force pass
        # stores them: the viscous, -v div v and walls' accelerations, the pressure force between fluid particles
        # (the integrator's share, 3.4.2), and the walls' share of the density rate
        self.a_visc, self.a_divv, self.a_wall, self.a_pres = (F.vector(d, real, max(self.nf, 1)) for _ in range(4))
        self.drho_wall = F.scalar(real, max(self.nf, 1))
        self.xs = F.vector(d, real, N)  # XSPH correction of the one-pass scheme
        # the XSPH displacement velocity eps x^ of step n+1 (by the update's order), and of the current state (cell
        # order): the dbc walls' continuity sees the velocity the fluid moves with (_wall_cell_state)
        self.xs_n, self.xs_g = F.vector(d, real, N), F.vector(d, real, N)
        self.nu_t = F.scalar(real, Nl)
        self.tau_r2 = F.matrix(d, d, real, Nl)  # T / rho^2 of the SPS stress (present)
        # the kernel-gradient correction L_a (physics.md 4.5), fluid: L in cell order, as the passes read it; L_n
        # as the force pass computes it for the next step, from the positions of its own
        self.L, self.L_n = F.matrix(d, d, real, N), F.matrix(d, d, real, N)
        self.L_valid = False  # L holds a correction for these particles (the last step's positions or these)
        self.L_next = False  # a force pass wrote L_n since the last sort
        self.p_r2 = F.scalar(real, Nl)  # p / rho^2
        self.inv_rho = F.scalar(real, Nl)  # 1 / rho
        self.v_ghost = F.vector(d, real, N)
        self.lost_flag = F.scalar(ti.i32, max(self.nf, 1))  # load order: 1 for a particle lost before the load
        # the reductions, written by the kernel that computes them straight into this array (a kernel's
        # ndarray argument): a field's to_numpy() is one more parallel task a read
        self.stats = np.zeros(N_STATS, np.float64 if real == ti.f64 else np.float32)
        # one 0-D field per reduction: Taichi keeps an atomic on a 0-D field in thread-local storage, while
        # atomics on slots of one vector field contend across threads
        self.red = {k: F.scalar(real, ()) for k in range(N_STATS)}

    def _load(self, x, v, rho, m, kind, pid, grad_v, v_prev=None, rho_prev=None, lost_ids=(), p_walls=None):
        """Fluid first (stable order), walls after; walls are sorted into their grid once, fluid every step.
        lost_ids: particles taken out before (a resumed state): they go straight into the lost bin. p_walls: the
        walls' pressure of a resumed state, in its (the walls' own, fixed) order: a dry wall keeps the one the
        walls' kernel gave it, to the last bit."""
        N, d = self.n, self.dim
        np_real = np.float64 if self.real == ti.f64 else np.float32
        for _, grid in self.grids:
            grid.reset()
        kind, m = np.asarray(kind), np.asarray(m)
        if not np.allclose(m, self.mass, rtol=1e-6, atol=0.0):
            bad = float(m.flat[np.argmax(np.abs(m - self.mass))])
            raise ConfigError("state.m", bad, f"rho0 dx^d = {self.mass:.6g} kg for every particle (the lane passes "
                              "take the mass as a constant, and the sort does not move it)")
        order = np.concatenate([np.flatnonzero(kind == FLUID), np.flatnonzero(kind != FLUID)])
        g = np.zeros((N, d, d)) if grad_v is None else np.asarray(grad_v)
        self.x_n.from_numpy(np.ascontiguousarray(np.asarray(x)[order], dtype=np_real))
        self.v_n.from_numpy(_padded(np.asarray(v)[order], self.v_n.shape[0], np_real))
        self.rho_n.from_numpy(np.ascontiguousarray(np.asarray(rho)[order], dtype=np_real))
        self.m_n.from_numpy(np.ascontiguousarray(np.asarray(m)[order], dtype=np_real))
        self.kind_n.from_numpy(np.ascontiguousarray(kind[order], dtype=np.int32))
        pid_sorted = np.ascontiguousarray(np.asarray(pid)[order], dtype=np.int32)
        self.pid_n.from_numpy(pid_sorted)
        self.grad_v_n.from_numpy(np.ascontiguousarray(g[order], dtype=np_real))
        self.v_prev_n.from_numpy(np.ascontiguousarray(np.asarray(v if v_prev is None else v_prev)[order], dtype=np_real))
        self.rho_prev_n.from_numpy(np.ascontiguousarray(np.asarray(rho if rho_prev is None else rho_prev)[order],
                                                        dtype=np_real))
        self.lost_flag.from_numpy(np.isin(pid_sorted[: self.nf], np.asarray(list(lost_ids), np.int32)).astype(np.int32)
                                  if self.nf else np.zeros(1, np.int32))
        self.verlet_steps = 0 if v_prev is None else self.verlet_steps
        self.acc.fill(0.0)
        self._sort_walls()
        self._init_walls(self._wall_pass)
        self._walls_full = True
        if p_walls is not None and self.nw:
            self._set_wall_pressure(np.ascontiguousarray(np.asarray(p_walls), dtype=np_real))
        self._sort(after_load=True)
        self._walls(from_fluid=grad_v is None)  # a fresh scene: dbc walls start from the Adami extrapolation
        if grad_v is None and self.wall_models[self.wall_model].fresh_start is not None:
            self._walls()  # and take their pressure from that density, as every later state does (p = EOS(rho_w))
        fluid_rho = np.asarray(rho)[np.asarray(kind) == FLUID]
        self.rho_comp = float(max((fluid_rho / self.rho0 - 1.0).max(), 0.0)) if len(fluid_rho) else 0.0
        if grad_v is None:
            # grad v of the initial state: one _update with dt = 0 (computes it, moves nothing)
            c = self._coefficients()
            self._prepass(c.cs_delta2, c.use_sps)
            self._update(0.0, 0.0, 0.0, self.stats)
            self._copy_prev()
            self._sort()
        if self.params.kernel_correction:  # a loaded state's L from its own positions (read-outs, tests)
            self._ensure_correction()

    def _sort(self, after_load: bool = False):
        """Fluid particles into cell order. after_load: the *_n buffers come from a load, so their bounding
        box and their cells are computed here (a step's _write_next has both already)."""
        if after_load:
            self._bin_loaded()
        self.fgrid.build(self.x_n, self.nf, binned=True)
        # step n-1 travels only when a Verlet step can read it (symplectic steps reset verlet_steps to 0,
        # and a Verlet step after them is an Euler step)
        with_prev = self.params.integrator == "verlet" or self.verlet_steps > 0
        # grad v travels only when the last pass wrote it (Verlet steps of sph and xsph do not: grad_valid); the
        # XSPH displacement only where it is in use
        # L travels when a force pass with the kernel correction wrote it (else it is computed when a pass needs it)
        with_L = self.params.kernel_correction and self.L_next and not after_load
        self._gather(self.fgrid.perm, 0, self.nf, with_prev, self.grad_valid, after_load, self._xsph_on(), with_L)
        self.L_valid, self.L_next = with_L, False

    @ti.kernel
    def _bin_loaded(self):
        """After a load: the fluid's bounding box and cells; particles lost before the load into the lost bin."""
        self._reset_box()
        for a in range(self.nf):
            if self.lost_flag[a] != 0:
                self.fgrid.bin_lost(a)
            else:
                self.fgrid.bin(a, self.x_n[a])
                self._grow_box(self.x_n[a])

    @ti.kernel
    def _gather(self, perm: ti.template(), base: ti.i32, n: ti.i32, with_prev: ti.template(),
                with_grad: ti.template(), with_const: ti.template(), with_xs: ti.template(), with_L: ti.template()):
        """Particles base .. base + n - 1 from the *_n buffers into cell order. with_const: mass and kind too (a
        load; every fluid particle has the same, so a step's sort leaves them, and the steps do not write them)."""
        ti.loop_config(serialize=self.serial_light)
        for k in range(n):
            i, j = base + k, perm[k]
            self.x[i] = self.x_n[j]
            self.v[i] = self.v_n[j]
            self.rho[i] = self.rho_n[j]
            if ti.static(with_grad):
                self.grad_v[i] = self.grad_v_n[j]
            if ti.static(with_const):
                self.m[i] = self.m_n[j]
                self.kind[i] = self.kind_n[j]
            self.pid[i] = self.pid_n[j]
            self.acc_last[i] = self.acc[j]  # acc is in the order of the step that computed it
            if ti.static(with_prev):
                self.v_prev[i] = self.v_prev_n[j]
                self.rho_prev[i] = self.rho_prev_n[j]
            if ti.static(with_xs):
                self.xs_g[i] = self.xs_n[j]
            if ti.static(with_L):
                self.L[i] = self.L_n[j]
            p = eos.pressure(self.rho_n[j], self.rho0, self.B)  # eq. 16 (Adami walls: overwritten in _walls)
            self.p[i] = p
            self._pair_factors(i, 1.0 / self.rho_n[j])

    @ti.kernel
    def _copy_prev(self):
        """Step n-1 := step n in the *_n buffers (the start of the Verlet scheme, or its Euler step)."""
        for a in range(self.nf):
            self.v_prev_n[a] = self.v_n[a]
            self.rho_prev_n[a] = self.rho_n[a]

    @ti.func
    def _reset_box(self):
        for k in ti.static(range(self.dim)):
            self.fluid_lo[k][None] = 1e30
            self.fluid_hi[k][None] = -1e30

    @ti.func
    def _grow_box(self, x1):
        for k in ti.static(range(self.dim)):
            ti.atomic_min(self.fluid_lo[k][None], x1[k])
            ti.atomic_max(self.fluid_hi[k][None], x1[k])

    @ti.func
    def _pair_factors(self, a, inv_rho):
        """Per-particle factors of the pair terms, so the pair loops divide once."""
        self.inv_rho[a] = inv_rho
        self.p_r2[a] = self.p[a] * inv_rho * inv_rho

    def state(self) -> dict:
        """Everything needed to continue bit-identically: arrays in the internal (cell-sorted) order, the energy
        audit and the lost particles."""
        return {"t": self.t, "step": self.step_count, "dt": self.dt, "dt_cfl": self.dt_cfl,
                "dt0": -1.0 if self.dt0 is None else self.dt0,
                "x": self.x.to_numpy()[: self.n], "v": self.v.to_numpy()[: self.n],
                "rho": self.rho.to_numpy()[: self.n],
                "grad_v": self.grad_v.to_numpy(), "m": self.m.to_numpy(), "kind": self.kind.to_numpy(),
                "pid": self.pid.to_numpy(), "v_prev": self.v_prev.to_numpy()[: self.n], "rho_prev": self.rho_prev.to_numpy(),
                "verlet_steps": self.verlet_steps, "grad_valid": self.grad_valid, "rho_comp": self.rho_comp,
                "rho_comp_walls": self.rho_comp_walls, "p_walls": self.p.to_numpy()[self.nf: self.n],
                "energy0": self.energy0, "works": np.array([self.works[k] for k in WORKS]),
                "lost_ids": np.array([r["id"] for r in self.lost], np.int64),
                "lost_t": np.array([r["t"] for r in self.lost]), "lost_step": np.array([r["step"] for r in self.lost]),
                "lost_x": np.array([r["position"] for r in self.lost]).reshape(-1, self.dim),
                "lost_v": np.array([r["velocity"] for r in self.lost]).reshape(-1, self.dim),
                "lost_wall": np.array([r["reason"] == "wall" for r in self.lost]),
                "n_in_wall": self.n_in_wall, "max_wall_depth": self.max_wall_depth, "dfsph_state": int(self._pressure_last == "dfsph"),
                **self._df_state()}

    def load_state(self, st: dict) -> None:
        """Restore a state() dict (same scene)."""
        if len(st["pid"]) != self.n:
            raise ConfigError("state.particles", len(st["pid"]), f"{self.n} particles (the scene's count)")
        self.verlet_steps = int(st.get("verlet_steps", 0))  # older checkpoints: restart Verlet with an Euler step
        self.grad_valid = bool(st.get("grad_valid", True))
        lost_ids = [int(i) for i in np.asarray(st.get("lost_ids", []), np.int64)]
        self._load(st["x"], st["v"], st["rho"], st["m"], st["kind"], st["pid"], st["grad_v"], st.get("v_prev"),
                   st.get("rho_prev"), lost_ids=lost_ids, p_walls=st.get("p_walls"))
        self.t, self.step_count, self.dt = float(st["t"]), int(st["step"]), float(st["dt"])
        self.dt_cfl = float(st.get("dt_cfl", 0.0))
        self.dt0 = None if float(st["dt0"]) < 0 else float(st["dt0"])
        if "rho_comp" in st:
            self.rho_comp, self.rho_comp_walls = float(st["rho_comp"]), float(st["rho_comp_walls"])
        if "works" in st:
            self.works = {**{k: 0.0 for k in WORKS},  # a checkpoint from before a work was added: 0
                          **{k: float(w) for k, w in zip(WORKS, np.asarray(st["works"], float))}}
            self.energy0 = float(st["energy0"])
        self._lost_ids = set(lost_ids)
        self.lost = [{"t": float(t), "step": int(s), "id": i, "position": [float(c) for c in x],
                      "velocity": [float(c) for c in v], "reason": "wall" if w else "spray"}
                     for i, t, s, x, v, w in zip(lost_ids, np.asarray(st.get("lost_t", [])),
                                                 np.asarray(st.get("lost_step", [])),
                                                 np.asarray(st.get("lost_x", np.zeros((0, self.dim)))),
                                                 np.asarray(st.get("lost_v", np.zeros((0, self.dim)))),
                                                 np.asarray(st.get("lost_wall", [])))]
        self.n_in_wall = int(st.get("n_in_wall", 0))
        self.max_wall_depth = float(st.get("max_wall_depth", 0.0))
        if "dfsph_state" in st:  # the solver the state belongs to: under the other, the next step converts it
            self._pressure_last = "dfsph" if int(st["dfsph_state"]) else "wcsph"
        self._df_load_state(st)
