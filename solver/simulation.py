"""The solver facade: Simulation(scene, params), step(), snapshot(), energy().

Knows nothing of windows or files. Fluid particles occupy indices [0, n_fluid) and are re-sorted by cell
every step; the fixed wall particles follow, sorted once into a grid of their own, so a tall tank costs
nothing where no water is. Each neighbour loop scans the fluid grid, then the wall grid (ti.static: the kind
of neighbour is known at compile time). A step (physics.md 3.7):

    _prepass  fluid: nu_t and T of the SPS stress (3.5), where present's C_S > 0
    _forces   fluid: a(r^n, rho^n, v^n) = g + pressure + laminar + SPS - v div v, and the walls' forces (3.4)
    (host)    dt from the reductions of _forces (3.7), which it writes into the numpy array `stats`
    _update   fluid: v^{n+1}, rho^{n+1} = rho^n + dt D(r^n, v^{n+1}), grad v for the next step, XSPH,
              r^{n+1} -> written to the *_n buffers (3.3, 3.5, 3.7)
    (host)    divergence check; on failure the state of step n is still in place
    _sort     counting sort of the *_n buffers by cell into the state fields (grid.py), p = EOS(rho)
    _walls    walls: their state for the fluid of step n+1 (3.6): the Adami extrapolation, or the dbc walls'
              continuity over the step
    (host)    energy audit, lost particles

With integrator = 'verlet' (physics.md 3.7) _forces also sums D^n, grad v^n, XSPH and delta-SPH, and
_advance_verlet, a per-particle kernel, replaces _update. Which of those extra terms the pass sums is a
compile-time option, so a live change that switches one on or off compiles that variant once.

In 2D on the CPU, from LANES_MIN_FLUID fluid particles, the two pair passes are _forces_lanes and
_update_lanes (solver/lanes.py): the same terms of terms.py, evaluated for chunks of 8 particles at once,
which the compiler turns into SIMD code. _forces and _update serve 3D (where they are faster than the
lanes, lanes.py), small scenes and the GPU; tests/test_lanes.py checks that both agree, in 2D and 3D.

Every pass sums the energy audit's powers as it sums the terms (physics.md 3.4.2): the viscous terms, the
-v div v term, the walls, delta-SPH and XSPH each keep their own accumulator, so the audit costs a few
reductions a particle and no extra pass. energy() gives the budget and its closure error.

A fluid particle that leaves the domain box is taken out of the simulation: the update bins it into the
grid's lost bin, it sorts after every cell, no stencil reaches it, and it keeps its last state (lost_particles()).

The velocity gradient used by the SPS stress of step n+1 is the one _update computed from v^{n+1} at r^n
(DualSPHysics reuses the previous step's gradient the same way); tests/test_simulation.py checks it against
the same-step one.
"""


import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
import taichi as ti

from . import backend, eos, parallel, terms, wall_models, walls
from .audit import WORKS, EnergyAudit  # noqa: F401  (WORKS: the audit's names, read by app.metrics)
from . import wall_function as wfn
from . import kernel as K
from .errors import ConfigError, DivergenceError
from .grid import NeighbourGrid
from .integrator import DT_COLLAPSE, RHO_ERROR_LIMIT, VERLET_EULER_EVERY, adaptive_dt
from .lanes import LANES, LanePasses
from .params import Params
from .passes import (A_MAX, CHECKSUM, DE_STORED, DE_STORED_XSPH, FORCE_SLOTS, N_IN_WALL, NEXT_SLOTS, RHO_COMP, N_OUT, N_STATS, NU_MAX, ONE_PASS,
                     P_DELTA, P_DIVV, P_KGC, P_VISC, P_WALL, P_WALL_IE, P_XSPH, Q_DIVV, Q_KGC, Q_VISC, Q_WALL, R_DIVV, R_KGC,
                     R_VISC, R_WALL,
                     RHO_ERR, RHO_WALL_ERR, DISP2_MAX, N_WALLS_DONE,
                     V_MAX, WALL_DEPTH, WITH_DELTA, WITH_FORCES, WITH_GRAD, WITH_KGC, WITH_XSPH)
from .scene import FLUID, LOST, WALL, WALL_SLIP, Scene
from .terms import ETA2

# fluid particles from which the step runs the lane passes: from 800 on the lanes' whole step is 1.1 - 2.3 x
# faster (sph and present, 1 and 2 threads, the dam break at 800 - 5,000 fluid), at 50 and 200 the two are
# level within the noise (docs/results/performance.md), and a scene compiles 2 - 2.7 s faster without them.
LANES_MIN_FLUID = 800
# where the lanes may run (CPU, cells of 2h) the fluid grid's cells are 2h / LANE_X_SPLIT wide along x: a chunk of
# lanes packs the particles of up to this many cells of a row, and scans a stencil row of its own width + 4h,
# not 6h (at 40k, sph, 1 thread: 1 -> 4 took the force pass from 5.80 to 5.16 ms, the build from 0.23 to 0.38 ms)
LANE_X_SPLIT = 4
# Taichi's CPU backend starts each parallel loop on its thread pool, which costs about 0.1 ms, on 1 thread as
# on 2 (a serial loop: 0.01 ms). Below SERIAL_LIGHT_MAX_FLUID fluid particles the light loops (per particle, no
# neighbour sum but, in 2D, the wet walls': the sort's gather, the pre-pass, the Verlet advance, the kick) run
# serially.
# It depends on the particle count only, not on the threads: a serial loop may round differently from the
# parallel one (fast math), and runs stay bit-identical on any number of threads.
SERIAL_LIGHT_MAX_FLUID = 20_000
# from SPREAD_MIN_FLUID fluid particles on, the pair passes and the walls' pass lay their items over at least 4
# blocks a thread (parallel.py); below, Taichi's blocks of 512 items stand, which leave a loop of a few hundred
# chunks on one thread. Whole steps on 2 threads, the dam break, sph, against the blocks as Taichi makes them:
# 4 - 36 % slower at 50 - 1,596 fluid particles (waking the second thread costs more than its share of so
# little work); at 2,415 once 27 % faster and once level, 20 % faster at 3,200, 13 - 31 % at 5,000
# (docs/results/performance.md)
SPREAD_MIN_FLUID = 2_000
MAX_LOST_FRACTION = 1e-3  # default share of the fluid that may be lost before a run counts as diverged


@dataclass
class Snapshot:
    """State at time t, arrays ordered by particle id (the scene's order). kind is LOST for a fluid particle
    taken out of the simulation (it keeps its last state)."""

    t: float
    step: int
    dt: float  # the last adaptive (CFL) step; the step actually taken may be shorter to land on an output time
    x: np.ndarray
    v: np.ndarray
    rho: np.ndarray
    p: np.ndarray
    nu_t: np.ndarray
    kind: np.ndarray
    acc: np.ndarray  # the acceleration of the last step (zero before the first)
    grad_v: np.ndarray
    params: dict = field(default_factory=dict)

    @property
    def fluid(self) -> np.ndarray:
        return self.kind == FLUID


@ti.data_oriented
class Readout:
    """Taichi fields by particle id, filled by Simulation.readout(): x, v [m, m/s], rho [kg/m^3], p [Pa],
    nu_t [m^2/s] (the eddy viscosity of the SPS stress, 0 unless present with C_S > 0) and kind
    (scene.FLUID, WALL, WALL_SLIP; a lost particle keeps FLUID here, see Simulation.lost_particles)."""

    def __init__(self, dim: int, n: int, real):
        self.n = n
        F = backend.Fields(self, "readout")
        self.x, self.v = F.vector(dim, real, n), F.vector(dim, real, n)
        self.rho, self.p, self.nu_t = F.scalar(real, n), F.scalar(real, n), F.scalar(real, n)
        self.kind = F.scalar(ti.i32, n)
        F.close()


def _padded(a, n, dtype):
    """a as a contiguous array of `dtype`, zero rows appended to n rows (the lane fields' padding)."""
    out = np.zeros((n,) + a.shape[1:], dtype)
    out[: len(a)] = a
    return out


@backend.fast_instance_attributes
@ti.data_oriented
class Simulation(LanePasses):
    """WCSPH with the sph / xsph / present methods on one scene.

    params may be changed between steps (sim.params.cs = 0.2, sim.set_method('xsph')).
    max_lost_fraction: the share of the fluid that may leave the domain before step() raises DivergenceError.
    """

    def __init__(self, scene: Scene, params: "Params | None" = None, arch: str = "cpu", precision: str = "f32",
                 grid_reach: "int | None" = None, max_lost_fraction: float = MAX_LOST_FRACTION):
        scene.validate()
        self.scene = scene
        self.params = params if params is not None else Params()
        self.params.validate()
        if not (isinstance(max_lost_fraction, (int, float)) and 0.0 <= max_lost_fraction <= 1.0):
            raise ConfigError("run.max_lost_fraction", max_lost_fraction, "a fraction from 0 to 1")
        self.max_lost_fraction = float(max_lost_fraction)
        self.arch = backend.ensure(arch, precision)
        backend.reserve_field_trees()  # a clear error, not Taichi's crash, at its limit of field trees
        real = backend.real()
        self.real = real
        d = self.dim = scene.dim
        self.n = scene.n
        self.n_fluid = scene.n_fluid
        self.h = float(scene.h)
        self.mass = float(scene.mass)  # rho0 dx^d, every particle's (scene.py)
        self.rho0 = float(scene.rho0)
        self.B = float(scene.B)
        self.c0 = float(scene.c0)
        self.body = tuple(float(g) for g in scene.body_force)
        self.box_lo = tuple(float(v) for v in scene.box_lo)
        self.box_hi = tuple(float(v) for v in scene.box_hi)
        self.periodic = tuple(bool(p) for p in scene.periodic)
        self.solids = tuple((tuple(float(a) for a in lo), tuple(float(b) for b in hi)) for lo, hi in scene.solids)
        self.w_norm = K.norm(d, self.h)
        # rho0 g / c0^2: the hydrostatic density gradient that delta-SPH must not diffuse (Fourtakas et al. 2019)
        self.rho_h_grad = tuple(self.rho0 * g / (self.c0 * self.c0) for g in self.body)
        # the wall models (solver/wall_models.py), each bound to this simulation; the scene's is wall_model, a code
        self.wall_models = wall_models.bound(self)
        self.wall_model = wall_models.code(scene.walls)
        # compile-time: the axis normal to the smooth plane of the WALL_SLIP particles, -1 for none (3.6)
        self.slip_axis = -1 if scene.slip_plane_axis is None else int(scene.slip_plane_axis)
        self.nf = self.n_fluid
        self.nw = self.n - self.nf
        # cells of 2h (3-cell stencil) in 2D; cells of h (5-cell stencil) in 3D, where scanning 125 h^3
        # instead of 216 h^3 wins (measured at 50k fluid: 0.42 vs 0.33 M particle-steps/s; and 106 vs 118 ms a
        # step against cells of 2h split 4 times along x, docs/results/performance.md "3D and the lanes"),
        # unless the walls outnumber the fluid: there the walls' pass (a wall particle's few fluid neighbours in
        # many short stencil rows) weighs more, and cells of 2h split 4 along x (9 rows, not 25) take the
        # dambreak3d step 1.2 x faster ("The walls' pass in 3D")
        if grid_reach is None:
            grid_reach = 2 if d == 3 and self.nw <= self.nf else 1
        grid_args = (d, self.box_lo, self.box_hi, self.periodic, self.h)
        # the fields, those of a collected Simulation of the same layout where there is one (backend.Fields)
        self.fields = F = backend.Fields(self, "simulation")
        # on the CPU with cells of 2h the pair passes can run over lanes of particles (solver/lanes.py); the grid
        # lists the chunks
        self.lanes_capable = self.arch == "cpu" and grid_reach == 1
        self.fgrid = NeighbourGrid(*grid_args, self.nf, offset=0, serial_scatter=(self.arch == "cpu"),
                                   reach=grid_reach, lanes=LANES if self.lanes_capable else 0,
                                   x_split=LANE_X_SPLIT if self.lanes_capable else 1, fields=F)
        self.wgrid = NeighbourGrid(*grid_args, self.nw, offset=self.nf, serial_scatter=True, reach=grid_reach,
                                   fields=F)
        # the lanes map a chunk's fluid cells onto wall cells by cell index: the same edges, x_split to one
        assert (self.fgrid.n_axis[0] == self.fgrid.x_split * self.wgrid.n_axis[0]
                and self.fgrid.n_axis[1:] == self.wgrid.n_axis[1:])
        self.grids = ((0, self.fgrid), (1, self.wgrid))  # iterated with ti.static in the pair loops
        # ... and do in 2D from LANES_MIN_FLUID fluid particles on; in 3D the passes over particles are faster
        # (docs/results/performance.md, "3D and the lanes")
        self.lanes = self.lanes_capable and d == 2 and self.nf >= LANES_MIN_FLUID
        # the kernels of a step, launched past Taichi's Python launch path (backend.FastKernel)
        backend.fast_kernels(self, "_forces", "_update_k", "_advance_verlet", "_gather", "_sps_k", "_walls_k",
                             *(("_forces_lanes_k", "_update_lanes_k") if self.lanes_capable else ()))
        self.choose_passes()
        # compile-time: the threads the pair passes and the walls' pass share their items among (parallel.py);
        # 1 below SPREAD_MIN_FLUID fluid particles, where Taichi's own blocks of 512 are left as they are
        workers = backend.threads() or (os.cpu_count() or 1) if self.arch == "cpu" else 1
        self.spread_threads = workers if self.nf >= SPREAD_MIN_FLUID else 1
        # compile-time: whether the light loops run serially (SERIAL_LIGHT_MAX_FLUID; never on a GPU)
        self.serial_light = self.arch == "cpu" and self.nf < SERIAL_LIGHT_MAX_FLUID
        # the wet walls' pass sums over fluid neighbours: light in 2D, not in 3D (the 3D dam break's, 3,200 fluid
        # particles: 4.4 ms serial, more than half a step), where it runs in parallel at any size
        self.serial_walls = self.serial_light and self.dim == 2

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
        # ndarray argument): a field's to_numpy() is one more parallel task, about 0.2 ms a read
        self.stats = np.zeros(N_STATS, np.float64 if real == ti.f64 else np.float32)
        # one 0-D field per reduction: Taichi keeps an atomic on a 0-D field in thread-local storage, while
        # atomics on slots of one vector field contend across threads
        self.red = {k: F.scalar(real, ()) for k in range(N_STATS)}
        self.wall_cells = F.scalar(ti.i32, max(self.nw, 1))  # the non-empty wall cells (built once), by layer
        self.n_wall_cells = 0
        # the walls' pass visits the layers of wall cells near the fluid only (_wall_cell_range): layers along the
        # body force's axis, where the fluid fills the low ones of a tall tank and most of the box stays dry.
        # wall_layer_start[j]: the first of wall_cells in layer j; wall_layers_last: the layers near the fluid at
        # the last pass; wall_range: the cells [k0, k1) this pass visits
        self.wall_layer_axis = int(np.argmax(np.abs(np.asarray(self.body))))
        self.wall_layer_start = F.scalar(ti.i32, self.wgrid.n_axis[self.wall_layer_axis] + 1)
        self.wall_layers_last = F.scalar(ti.i32, 2)
        self.wall_range = F.scalar(ti.i32, 2)
        self._walls_full = True  # the next walls' pass visits every wall cell (after a load: all start wet)
        # In a wet wall cell the pass skips a wall particle that was dry (no fluid within 2h) when it was last
        # computed and has stayed so: wall_clear, its distance to the nearest fluid then less 2h (<= 0: not
        # dry), less the fluid's largest displacement in each step since, stays > 0. Such a particle's state is
        # what computing it would give (p, rho, the ghost velocity stay; DBC: rho_w >= rho0). wall_wet_pass: the
        # pass that last found the cell wet (wall_clear holds only where that was the pass before; an Adami wall
        # that was wet then is written dry when it dries). In 3D only,
        # where the walls' pass is some 40 % of a step and a quarter of a wet cell's particles are dry (the third
        # wall layer, the cells at the fluid's edges); in 2D it is a few %, and the skip costs the update a
        # reduction a particle (DISP2_MAX).
        self.wall_skip = d == 3 and self.nw > 0
        # compile-time: _write_next measures the displacement, the walls' pass the clearances (wall_skip itself
        # may be turned off later: every particle of a wet cell is then computed, by the same code)
        self._wall_skip_code = self.wall_skip
        self.wall_clear = F.scalar(real, max(self.nw, 1))
        # summation walls: each wall particle's kernel sum over the walls, sum_w' m W_ww' (self included), fixed
        self.wall_sum = F.scalar(real, max(self.nw, 1))
        self.wall_wet_pass = F.scalar(ti.i32, self.wgrid.n_cells)
        self._wall_pass = 0
        self._wall_mode_last = -1  # the wall model of the last walls' pass
        self._disp_measured = False  # the last update measured the fluid's displacement (_update_pass)
        self._sps_clear = True  # nu_t and T / rho^2 of the fluid are all 0 (see _prepass)
        # bounding box of the fluid, one 0-D field per axis and side (thread-local atomics, see red)
        self.fluid_lo = [F.scalar(real, ()) for _ in range(d)]
        self.fluid_hi = [F.scalar(real, ()) for _ in range(d)]
        self._readout = None  # readout()'s fields, made at the first call
        self._coeff_key, self._coeff = None, None  # _coefficients()' cache
        # the log-law wall stress at an open channel's bed (scene.bed: log_law), or None
        self.wall_fn = (wfn.WallFunction(self, wfn.bed_area(scene), scene.info.get("bed_roughness", 0.0))
                        if scene.info.get("bed") == "log_law" else None)
        F.close()

        self.t = 0.0
        self.step_count = 0
        self.dt = 0.0
        self.dt_cfl = 0.0
        self.dt0 = None
        self.compile_time = 0.0
        # public: wall seconds spent in each phase of the steps; with profile = True each phase ends with a
        # ti.sync(), so that the times are the kernels' own (slower: the bench's phase split)
        self.phase_time = {"prepass": 0.0, "forces": 0.0, "update": 0.0, "sort": 0.0, "walls": 0.0}
        self.profile = False
        self.verlet_steps = 0  # Verlet steps since the last Euler step (0: the next one is Euler)
        self.grad_valid = True  # False after a Verlet step that skipped grad v (sph, xsph): recomputed when needed
        self.rho_comp = 0.0  # max (rho/rho0 - 1) of the fluid in the current state: the local sound speed
        self.rho_comp_walls = 0.0  # the same of the dbc walls (rho_w >= rho0)
        self.audit = EnergyAudit()  # the energy audit's cumulative works [J] (physics.md 3.4.2; solver/audit.py)
        self.lost = []  # records of the particles taken out: t, step, id, position, velocity, reason
        self._lost_ids = set()
        self.n_in_wall = 0  # fluid particles inside a wall's solid region after the last step
        self.max_wall_depth = 0.0  # the deepest any fluid particle has been inside a wall [m], over the run
        self._load(scene.x, scene.v, scene.rho, np.full(N, scene.mass), scene.kind,
                   np.arange(N, dtype=np.int32), None)
        self.energy0 = None
        self.energy0 = self._energy_terms()["total"]

    @property
    def works(self) -> dict:
        """The energy audit's cumulative works [J] by name (audit.WORKS)."""
        return self.audit.works

    @works.setter
    def works(self, value: dict) -> None:
        self.audit.works = value

    def choose_passes(self) -> None:
        """The step's pair passes: over lanes of particles where self.lanes (by default 2D on the CPU, from
        LANES_MIN_FLUID fluid particles), over particles elsewhere. Tests set self.lanes by hand (3D with
        grid_reach=1 too) and call this again."""
        if self.lanes and not self.lanes_capable:
            raise ValueError("the lane passes need the CPU and cells of 2h (grid_reach=1)")
        self._forces_family = self._forces_lanes if self.lanes else self._forces
        self._update_family = self._update_lanes if self.lanes else self._update

    @property
    def pair_passes(self) -> str:
        """The pair passes a step runs now, for a reader (bench, tests): 'lanes' or 'particles' (where the lanes
        are off, or the kernel correction is on)."""
        return "lanes" if self.lanes and not self.params.kernel_correction else "particles"

    def _forces_pass(self, nu_m, use_sps, div_v, eps_xsph, delta_coeff, one_pass, stats):
        """The force pass of the chosen family; with the kernel correction on, the one over particles (the lanes
        have none), after L is brought up to date."""
        if self.params.kernel_correction:
            self._ensure_correction()
            self._forces(nu_m, use_sps, div_v, eps_xsph, delta_coeff, one_pass | WITH_KGC, stats)
            self.L_next = True
        else:
            self._forces_family(nu_m, use_sps, div_v, eps_xsph, delta_coeff, one_pass, stats)

    def _update_pass(self, dt, eps_xsph, delta_coeff, stats):
        """The update pass of the chosen family; with the kernel correction on, the one over particles (it needs
        no L: continuity keeps grad W, physics.md 4.5)."""
        if self.params.kernel_correction:
            self._update(dt, eps_xsph, delta_coeff, stats)
            self._disp_measured = True
        else:
            self._update_family(dt, eps_xsph, delta_coeff, stats)
            self._disp_measured = self._update_family == self._update  # the lane update does not measure it

    def _ensure_correction(self):
        """L for the current positions (physics.md 4.5) where the sort brought none: at the first step, after a
        load, after the correction was switched on. Otherwise each force pass computes L_n from its positions in
        the same neighbour loop, and the sort carries it into L for the next step: a lag of one step, which leaves
        the momentum and the energy exact (they need L_a + L_b and the shared gradient, not L's positions)."""
        if not self.L_valid:
            # a force pass gives L_n (the one a step compiles; its forces are not used, and L = 0 in them at first)
            c = self._coefficients()
            self._forces(c["nu_m"], c["use_sps"], c["div_v"], c["eps_xsph"], c["delta_coeff"],
                         c["one_pass"] | WITH_KGC, self.stats)
            self._take_correction()
            self.L_valid = True

    # ------------------------------------------------------------ parameters
    def set_method(self, method: str) -> None:
        """Switch method between steps; an unset viscosity multiplier or delta-SPH coefficient follows the new
        method's default."""
        self.params.method = method
        self.params.validate()

    def _coefficients(self):
        """The passes' coefficients for the current parameters; computed (and the parameters checked) again only
        when a parameter changed since the last call."""
        p = self.params
        key = (id(p), *((type(v), v) for v in p.__dict__.values()))  # typed: True == 1, but only one is valid
        if key == self._coeff_key:
            return self._coeff
        p.validate()
        self._coeff = self._coefficients_of(p)
        self._coeff_key = (id(p), *((type(v), v) for v in p.__dict__.values()))  # after validate() normalised them
        return self._coeff

    def _coefficients_of(self, p):
        delta = self.h if p.delta == "h" else self.scene.dx
        use_sps = 1 if (p.method == "present" and p.cs > 0.0) else 0
        delta_sph = p.effective_delta_sph
        return dict(
            nu_m=self.scene.nu * p.effective_visc_mult,
            cs_delta2=(p.cs * delta) ** 2 if use_sps else 0.0,
            use_sps=use_sps,
            div_v=1 if (p.method == "present" and p.div_v_term) else 0,
            eps_xsph=p.xsph_eps if p.method == "xsph" else 0.0,
            delta_coeff=2.0 * delta_sph * self.h * self.c0,
            one_pass=0 if p.integrator != "verlet" else (ONE_PASS | (WITH_GRAD if use_sps else 0)
                                                         | (WITH_XSPH if p.method == "xsph" and p.xsph_eps > 0 else 0)
                                                         | (WITH_DELTA if delta_sph > 0 else 0)),
        )

    # ------------------------------------------------------------ loading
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
        if self.nw > 0:
            self.wgrid.build(self.x_n, self.nw)
            self._gather(self.wgrid.perm, self.nf, self.nw, False, True, True, False, False)  # walls: no Verlet state
            cells = np.flatnonzero(np.diff(self.wgrid.cell_start.to_numpy()[: self.wgrid.n_cells + 1]) > 0)
            # by layer along wall_layer_axis (stable: the linear order within a layer), and each layer's start
            layer = np.unravel_index(cells, self.wgrid.n_axis[::-1])[self.dim - 1 - self.wall_layer_axis]
            cells = cells[np.argsort(layer, kind="stable")]
            n_layers = self.wgrid.n_axis[self.wall_layer_axis]
            start = np.searchsorted(np.sort(layer), np.arange(n_layers + 1)).astype(np.int32)
            self.wall_cells.from_numpy(np.pad(cells.astype(np.int32), (0, self.wall_cells.shape[0] - len(cells))))
            self.wall_layer_start.from_numpy(start)
            self.n_wall_cells = len(cells)
            self._wall_self_sums()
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
            self._prepass(c["cs_delta2"], c["use_sps"])
            self._update(0.0, 0.0, 0.0, self.stats)
            self._copy_prev()
            self._sort()
        if self.params.kernel_correction:  # a loaded state's L from its own positions (read-outs, tests)
            self._ensure_correction()

    @ti.kernel
    def _set_wall_pressure(self, p: ti.types.ndarray()):
        for k in range(self.nw):
            a = self.nf + k
            self.p[a] = p[k]
            self._pair_factors(a, self.inv_rho[a])

    @ti.kernel
    def _wall_self_sums(self):
        """wall_sum: sum_w' m W_ww' over the wall particles w' within 2h of each wall particle w, w itself
        included (summation walls, physics.md 3.6; the walls are fixed, so it is computed once)."""
        for a in range(self.nf, self.n):
            s = 0.0
            c = self.wgrid.cell_coord(self.x[a])
            for k in range(self.wgrid.n_segments):
                b0, b1 = self.wgrid.segment(c, k)
                for b in range(b0, b1):
                    r = self.wgrid.min_image(self.x[a] - self.x[b]).norm()
                    s += K.w(r * ti.static(1.0 / self.h), self.w_norm)
            self.wall_sum[a - self.nf] = ti.static(self.mass) * s

    @ti.kernel
    def _init_walls(self, last_pass: ti.i32):
        """Walls carry no eddy viscosity or SPS stress; every wall cell counts as wet at the last pass, so that
        the first pass (full) computes them all."""
        for a in range(self.nf, self.n):
            self.nu_t[a] = 0.0
            self.tau_r2[a] = ti.Matrix.zero(float, self.dim, self.dim)
        for c in range(self.wgrid.n_cells):
            self.wall_wet_pass[c] = last_pass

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

    def _xsph_on(self) -> bool:
        return self.params.method == "xsph" and self.params.xsph_eps > 0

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

    # ------------------------------------------------------------ the pre-pass and the walls
    def _prepass(self, cs_delta2, use_sps):
        """Fluid: nu_t and T = 2 rho nu_t S (physics.md 3.5), for the current parameters. Runs only where the SPS
        stress is on, or once after it was, to set nu_t and T back to 0 (the sort's gather gives the fluid its
        pair factors)."""
        if use_sps or not self._sps_clear:
            self._sps_k(cs_delta2, use_sps)
        self._sps_clear = not use_sps

    @ti.kernel
    def _sps_k(self, cs_delta2: float, use_sps: ti.i32):
        ti.loop_config(serialize=self.serial_light)
        for a in range(self.nf):
            nu_t, T = 0.0, ti.Matrix.zero(float, self.dim, self.dim)
            if use_sps != 0:
                nu_t, T = terms.smagorinsky(self.grad_v[a], cs_delta2, self.rho[a])
            self.nu_t[a] = nu_t
            self.tau_r2[a] = T * self.inv_rho[a] * self.inv_rho[a]

    def _walls(self, dt_wall: float = 0.0, from_fluid: bool = False, disp: float = 0.0):
        """The walls' state for the fluid as it is now (physics.md 3.6): Adami's extrapolation; for dbc walls the
        continuity equation over dt_wall (the step just taken; 0 after a load), or the Adami extrapolation where
        from_fluid (a fresh scene). Run after each step's sort and after a load, so that a state between two
        steps is whole: read-outs need not touch the walls. disp: the fluid's largest displacement since the last
        pass [m], < 0 where it is not known (the lane update does not measure it): no wall particle is then
        skipped."""
        if self.n_wall_cells:
            start = self.wall_models[self.wall_model].fresh_start
            mode = wall_models.code(start) if (from_fluid and start is not None) else self.wall_model
            self._wall_pass += 1
            # a dry particle's state is that of the last pass where that ran the same model (after a fresh
            # load's Adami start, p = EOS(rho0) of the first dbc pass is not Adami's p = 0)
            skip = self.wall_skip and not self._walls_full and disp >= 0.0 and mode == self._wall_mode_last
            self._wall_mode_last = mode
            # the fluid's largest displacement, rounded up: the dry walls' clearance shrinks by it (_wall_cell_state)
            disp_up = 1.0001 * disp + 1e-6 * self.h if skip else 0.0
            self._walls_k(dt_wall, mode, self._xsph_on() and not from_fluid, 1 if self._walls_full else 0,
                          self._wall_pass, disp_up, 1 if skip else 0, self.stats)
            self._walls_full = False

    @ti.kernel
    def _walls_k(self, dt_wall: float, mode: ti.template(), with_xs: ti.template(), full: ti.i32, pass_no: ti.i32,
                 disp: float, skip: ti.i32, stats: ti.types.ndarray()):
        """One loop over the non-empty wall cells of the layers near the fluid (every one where full),
        parallel where serial_walls is off. Each of its blocks (parallel.py) holds every nb-th wall cell: the
        wet ones lie together low in the tank, and are so shared out among the threads."""
        self._reset_stats((DE_STORED, RHO_WALL_ERR, DE_STORED_XSPH, N_WALLS_DONE))
        self._wall_cell_range(full)
        k0, n = self.wall_range[0], self.wall_range[1] - self.wall_range[0]
        n_it, nb, _ = parallel.spread(n, ti.static(self.spread_threads))
        ti.loop_config(serialize=self.serial_walls)
        for it in range(n_it):
            k = parallel.strided(it, nb, n)
            if k >= 0:
                self._wall_cell_state(k0 + k, dt_wall, mode, with_xs, pass_no, disp, skip)
        self._pack_stats((DE_STORED, RHO_WALL_ERR, DE_STORED_XSPH, N_WALLS_DONE), stats)

    @ti.func
    def _wall_cell_range(self, full):
        """wall_range := the wall cells of the layers (along wall_layer_axis) that can pass _near_fluid_box now,
        one layer of rounding more each side, and those of the last pass's (a cell wet then is visited once
        more, so that an Adami wall that dried is written dry); every layer where full, or where the fluid's box
        is empty or not finite. The cells left out are dry: the pass would leave them as they are."""
        ax = ti.static(self.wall_layer_axis)
        n_layers = ti.static(self.wgrid.n_axis[self.wall_layer_axis])
        margin = ti.static(2.0 * K.SUPPORT * self.h)  # _near_fluid_box's
        lo, hi = self.fluid_lo[ax][None], self.fluid_hi[ax][None]
        j0, j1 = 0, n_layers - 1
        if lo <= hi and hi - lo < 1e20:  # else no fluid (the box is reset to +-1e30) or a non-finite position
            j0 = ti.max(self.wgrid.cell_axis(lo - margin, ax) - 1, 0)
            j1 = ti.min(self.wgrid.cell_axis(hi + margin, ax) + 1, n_layers - 1)
        v0, v1 = 0, n_layers - 1
        if full == 0:
            v0, v1 = ti.min(j0, self.wall_layers_last[0]), ti.max(j1, self.wall_layers_last[1])
        self.wall_layers_last[0], self.wall_layers_last[1] = j0, j1
        self.wall_range[0], self.wall_range[1] = self.wall_layer_start[v0], self.wall_layer_start[v1 + 1]

    @ti.func
    def _wall_cell_state(self, k, dt_wall, mode: ti.template(), with_xs: ti.template(), pass_no, disp, skip):
        """The wall particles of non-empty wall cell k (physics.md 3.6), one dryness test a cell: Adami's
        extrapolated pressure (walls.adami_pressure), the dbc walls' continuity (walls.dbc_density) or the summation
        walls' kernel sum (walls.summation_density); and the
        no-slip ghost velocity of both (walls.ghost_velocity). with_xs: the fluid moves with v + eps x^ (XSPH),
        and the dbc walls' continuity sees that velocity, so that a drift into the wall compresses it. Where
        skip, a particle that stays dry is left as it is (wall_skip in __init__)."""
        model = self.wall_models[mode]  # compile-time: mode is a template argument
        c = self.wall_cells[k]
        w0, w1 = self.wgrid.cell_start[c] + self.nf, self.wgrid.cell_start[c + 1] + self.nf
        wet = 0
        wc = self.wgrid.coord_of(c)
        if self._near_fluid_box(wc):
            # the fluid cells of wall cell wc: x_split of them along x, the same edges (see __init__)
            fc = wc
            fc[0] = wc[0] * ti.static(self.fgrid.x_split)
            wet = 1 if self.fgrid.has_particles_near(fc, ti.static(self.fgrid.x_split - 1)) else 0
        # most walls of a tall tank stay dry: a model's walls are written when they dry out where its dry state is
        # not its last wet one (written_dry: Adami p = 0, summation the walls' own sum), then left alone; a dry dbc
        # wall keeps its density
        recompute = wet == 1
        if ti.static(model.written_dry):
            recompute = recompute or self.wall_wet_pass[c] == pass_no - 1  # wet at the last pass: write it dry
        # the clearances of this cell's particles are current where the pass before found the cell wet too
        clear_ok = skip != 0 and wet == 1 and self.wall_wet_pass[c] == pass_no - 1
        if wet == 1:
            self.wall_wet_pass[c] = pass_no
        if recompute:
            m_b = ti.static(self.mass)
            for a in range(w0, w1):
                if clear_ok and self.wall_clear[a - self.nf] > disp:  # dry when last computed, and since
                    self.wall_clear[a - self.nf] -= disp
                    if ti.static(model.own_density):  # as computing it would: its (unchanged) density in the maximum
                        ti.atomic_max(self.red[RHO_WALL_ERR][None], self.rho[a] / self.rho0 - 1.0)
                    continue
                self.red[N_WALLS_DONE][None] += 1.0
                xa, va = self.x[a], self.v[a]
                ca = self.fgrid.cell_coord(xa)
                sW, spW, D, D_xs = 0.0, 0.0, 0.0, 0.0
                smooth_a = self.kind[a] == WALL_SLIP  # read once, not in the fluid loop
                srW = ti.Vector.zero(float, self.dim)
                svW = ti.Vector.zero(float, self.dim)
                if wet:
                    for s in range(self.fgrid.n_segments):
                        b0, b1 = self.fgrid.segment(ca, s)
                        for b in range(b0, b1):
                            r_wf = self.fgrid.min_image(xa - self.x[b])
                            r2 = ti.max(r_wf.norm_sqr(), ti.static(1e-12 * self.h * self.h))
                            q, F, _ = K.grad_w_factor(r2, ti.static(1.0 / self.h), ti.static(self.w_norm / self.h),
                                                      ti.static(ETA2 * self.h * self.h))
                            W = K.w(q, self.w_norm)
                            sW += W
                            svW += self.v[b] * W
                            if ti.static("pressure" in model.sums):
                                spW += self.p[b] * W
                                srW += self.rho[b] * W * r_wf
                            if ti.static("continuity" in model.sums):  # with the wall's velocity (3.3, 3.6)
                                gP = F * r_wf
                                if ti.static(self.slip_axis >= 0):
                                    if smooth_a:  # a smooth plane wall: the normal part (3.6)
                                        gP = terms.smooth_wall_gradient(gP, ti.static(self.slip_axis))
                                D += terms.continuity(m_b, va - self.v[b], gP)
                                if ti.static(with_xs):  # and the fluid's XSPH displacement (physics.md 2, 3.6)
                                    D_xs += terms.continuity(m_b, -self.xs_g[b], gP)
                rho_w = model.state(a, sW, spW, srW, D, D_xs, dt_wall, with_xs)  # writes p_w (wall_models.py)
                self.rho[a] = rho_w
                self.v_ghost[a] = walls.ghost_velocity(sW, svW, va)
                self._pair_factors(a, 1.0 / rho_w)
                if ti.static(self._wall_skip_code):
                    self.wall_clear[a - self.nf] = self._wall_clearance(xa, wet == 1 and sW == 0.0)

    @ti.func
    def _wall_clearance(self, xa, dry):
        """A dry wall particle's distance to the nearest fluid particle less 2h (> 0: W = 0 for all), fluid
        outside its stencil lying at least grid.stencil_clearance away; -1 for one with fluid within 2h or in a
        dry cell (no fluid looked at). A loop of its own, so that the wall's sums compile as they would without."""
        clear = -1.0
        if dry:
            r2_min = 1e30
            ca = self.fgrid.cell_coord(xa)
            for s in range(self.fgrid.n_segments):
                b0, b1 = self.fgrid.segment(ca, s)
                for b in range(b0, b1):
                    r2_min = ti.min(r2_min, self.fgrid.min_image(xa - self.x[b]).norm_sqr())
            clear = ti.min(ti.sqrt(r2_min), self.fgrid.stencil_clearance(xa)) - ti.static(K.SUPPORT * self.h)
        return clear

    @ti.func
    def _p_over_rho2(self, rho):
        """p / rho^2 of the Tait equation of state (eq. 16)."""
        return eos.pressure(rho, self.rho0, self.B) / (rho * rho)

    @ti.func
    def _near_fluid_box(self, cc):
        """Whether wall cell cc lies within one stencil of the fluid's bounding box (a cheap dryness test)."""
        near = True
        for k in ti.static(range(self.dim)):
            lo_k = self.wgrid.lo[k] + cc[k] * self.wgrid.cell_size[k]
            hi_k = lo_k + self.wgrid.cell_size[k]
            margin = 2.0 * K.SUPPORT * self.h
            near = near and hi_k > self.fluid_lo[k][None] - margin and lo_k < self.fluid_hi[k][None] + margin
        return near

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

    # ------------------------------------------------------------ the pair passes over particles
    @ti.func
    def _pair_geometry(self, grid: ti.template(), xa, b):
        """r_ab (minimum image, physics.md 3.8), r^2, and kernel.grad_w_factor's q, F, 1/(r^2 + eta^2)."""
        r_ab = grid.min_image(xa - self.x[b])
        r2 = r_ab.norm_sqr()
        q, F, inv_r2e = K.grad_w_factor(ti.max(r2, ti.static(1e-12 * self.h * self.h)), ti.static(1.0 / self.h),
                                        ti.static(self.w_norm / self.h), ti.static(ETA2 * self.h * self.h))
        return r_ab, r2, q, F, inv_r2e

    @ti.func
    def _pair_sums(self, xa, va, vel: ti.template(), rho_a, pa_r2, inv_rho_a, Ta_r2, nu, sps, dc, L_a,
                   on: ti.template()):
        """Particle a's sums over its fluid and wall neighbours, the terms chosen at compile time by the bits of
        on: WITH_FORCES the pressure force ap and the viscous one av (laminar, + SPS where sps != 0; physics.md
        3.4); always the continuity rate D (3.3); WITH_GRAD grad v (3.5); WITH_XSPH the XSPH sum (2);
        WITH_DELTA the delta-SPH rate (4.2, fluid pairs only, as DualSPHysics). Fluid neighbours move with vel
        (v or v_n); walls enter continuity with their own velocity and the viscous terms and grad v with their
        ghost velocity, no-slip walls only (3.6), and a smooth plane's slip walls (slip_axis) with the normal part
        of grad W in pressure and continuity (terms.smooth_wall_gradient); WITH_KGC (with WITH_FORCES): the
        pressure force of fluid pairs with the corrected gradient of L_a and L_b, its part ak from the correction
        (the audit's work), and the kernel moment A of the next step's L (4.5); continuity keeps grad W. Also the
        fluid's share of ap and D (the rest is the walls')."""
        # compile-time constants (ti.static): kernel-scope locals of a multi-loop kernel would be
        # global temporaries, re-read from memory in every pair (measured: forces 14.2 ms -> 8.7 ms)
        support2 = ti.static((K.SUPPORT * self.h) ** 2)
        tiny2 = ti.static(1e-12 * self.h * self.h)
        m = ti.static(self.mass)  # every particle carries rho0 dx^d (scene.py)
        ap = ti.Vector.zero(float, self.dim)  # pressure
        av = ti.Vector.zero(float, self.dim)  # viscous: laminar + SPS
        D, D_diff = 0.0, 0.0
        G = ti.Matrix.zero(float, self.dim, self.dim)
        A = ti.Matrix.zero(float, self.dim, self.dim)  # the kernel moment of L_n (WITH_KGC and WITH_FORCES)
        ak = ti.Vector.zero(float, self.dim)  # the corrected gradient's part of ap (WITH_KGC and WITH_FORCES)
        xs = ti.Vector.zero(float, self.dim)
        ap_f, D_f = ap, D
        for gi, grid in ti.static(self.grids):  # 0: fluid neighbours, 1: wall neighbours
            c = grid.cell_coord(xa)
            for s in range(grid.n_segments):
                b0, b1 = grid.segment(c, s)
                for b in range(b0, b1):
                    r_ab, r2, q, F, inv_r2e = self._pair_geometry(grid, xa, b)
                    if tiny2 < r2 < support2:
                        gW = F * r_ab
                        gP = gW  # the gradient of the pressure and continuity terms
                        if ti.static(gi == 1 and self.slip_axis >= 0):
                            if self.kind[b] == WALL_SLIP:  # a smooth plane wall: its normal part (3.6)
                                gP = terms.smooth_wall_gradient(gW, ti.static(self.slip_axis))
                        if ti.static(on & WITH_FORCES):
                            if ti.static((on & WITH_KGC) and gi == 0):  # fluid pairs; wall pairs keep grad W (4.5)
                                gWc = terms.corrected_gradient(L_a, self.L[b], gW)
                                ap += terms.pressure(m, pa_r2, self.p_r2[b], gWc)
                                ak += terms.pressure(m, pa_r2, self.p_r2[b], gWc - gW)
                            else:
                                ap += terms.pressure(m, pa_r2, self.p_r2[b], gP)
                            if ti.static(on & WITH_KGC):  # A over fluid and wall neighbours
                                A += terms.kernel_moment(m * self.inv_rho[b], r_ab, gW)
                        if ti.static(gi == 0):
                            v_ab = va - vel[b]
                            D += terms.continuity(m, v_ab, gW)
                            if ti.static(on & WITH_FORCES):
                                av += terms.laminar(m, nu, inv_rho_a + self.inv_rho[b], F * r2, inv_r2e, v_ab)
                                if sps != 0:
                                    av += terms.sps_stress(m, Ta_r2, self.tau_r2[b], gW)
                            if ti.static(on & WITH_GRAD):
                                G += terms.velocity_gradient(m * self.inv_rho[b], v_ab, gW)
                            if ti.static(on & WITH_XSPH):
                                xs += terms.xsph(m, rho_a, self.rho[b], K.w(q, self.w_norm), -v_ab)
                            if ti.static(on & WITH_DELTA):
                                D_diff += terms.density_diffusion(m * self.inv_rho[b], rho_a - self.rho[b],
                                                                  ti.Vector(self.rho_h_grad).dot(r_ab), F * r2,
                                                                  inv_r2e, dc)
                        else:
                            D += terms.continuity(m, va - self.v[b], gP)  # the wall's own velocity (3.6)
                            if self.kind[b] == WALL:  # no-slip: the ghost velocity; free-slip walls stay out
                                v_ag = va - self.v_ghost[b]
                                if ti.static(on & WITH_FORCES):
                                    av += terms.laminar(m, nu, inv_rho_a + self.inv_rho[b], F * r2, inv_r2e, v_ag)
                                if ti.static(on & WITH_GRAD):
                                    G += terms.velocity_gradient(m * self.inv_rho[b], v_ag, gW)
                            if ti.static(on & WITH_FORCES):
                                if sps != 0:
                                    av += terms.sps_stress(m, Ta_r2, self.tau_r2[b], gW)  # T of a wall: 0
            if ti.static(gi == 0):
                ap_f, D_f = ap, D
        return ap, av, D, D_diff, G, xs, ap_f, D_f, A, ak

    @ti.func
    def _correction_of(self, a, on: ti.template()):
        """L_a where the pass has the kernel correction (WITH_KGC), else I (not read)."""
        L_a = ti.Matrix.identity(float, self.dim)
        if ti.static(on & WITH_KGC):
            L_a = self.L[a]
        return L_a

    @ti.kernel
    def _take_correction(self):
        """L := L_n, the force pass's L of the current positions (physics.md 4.5)."""
        for a in range(self.nf):
            self.L[a] = self.L_n[a]

    @ti.kernel
    def _forces(self, nu_m: float, use_sps: ti.i32, div_v: ti.i32, eps_xsph: float, delta_coeff: float,
                one_pass: ti.template(), stats: ti.types.ndarray()):
        """a_a = g + pressure + laminar + SPS + v_a drho_a/dt / rho_a (physics.md 3.4), and the walls' forces
        (3.6). one_pass (Verlet, 3.7; bits ONE_PASS | WITH_GRAD | WITH_XSPH | WITH_DELTA, compile-time so that
        the pair loop carries only the terms in use): also D^n with delta-SPH (3.3, 4.2), grad v^n (3.5), XSPH.
        The audit's powers (3.4.2) from the terms' separate sums: pressure ap, viscous av."""
        m = ti.static(self.mass)
        self._reset_stats(FORCE_SLOTS)
        n_it, _blocks, per = parallel.spread(self.fgrid.n_active[None], ti.static(self.spread_threads))
        for it in range(n_it):  # particle a = parallel.contiguous(it, ...): all threads share them (parallel.py)
            a = parallel.contiguous(it, per, self.fgrid.n_active[None])
            if a < 0:
                continue
            # kernel arguments copied into loop-local values, so the pair loop keeps them in registers
            # (read from the argument buffer in every pair otherwise: forces 14.2 ms -> 8.7 ms at 40k)
            nu, sps, dv, eps, dc = nu_m, use_sps, div_v, eps_xsph, delta_coeff
            va, inv_rho_a = self.v[a], self.inv_rho[a]
            ap, av, D, D_diff, G, xs, ap_f, D_f, A, ak = self._pair_sums(
                self.x[a], va, self.v, self.rho[a], self.p_r2[a], inv_rho_a, self.tau_r2[a], nu, sps, dc,
                self._correction_of(a, one_pass), WITH_FORCES | one_pass)
            pa_r2 = self.p_r2[a]
            a_div = ti.Vector.zero(float, self.dim)
            if dv != 0:
                a_div = terms.div_v_term(va, D, inv_rho_a)
            acc = ap + av + a_div
            self.drho[a] = D + D_diff
            if ti.static(one_pass & WITH_DELTA):
                self.drho_diff[a] = D_diff
            if ti.static(one_pass & WITH_GRAD):
                self.grad_v_n[a] = G
            if ti.static(one_pass & WITH_XSPH):
                self.xs[a] = xs
            if ti.static(one_pass & WITH_KGC):  # L for the next step, from these positions
                self.L_n[a] = terms.kernel_correction(A, self.dim)
            a_tot = acc + ti.Vector(self.body)
            self.acc[a] = a_tot
            ti.atomic_max(self.red[A_MAX][None], acc.norm())
            ti.atomic_max(self.red[V_MAX][None], va.norm())
            ti.atomic_max(self.red[NU_MAX][None], self.nu_t[a])
            # the energy audit (physics.md 3.4.2)
            self.red[P_VISC][None] += terms.power(m, va, av)
            self.red[P_DIVV][None] += terms.power(m, va, a_div)
            self.red[P_WALL][None] += terms.power(m, va, ap - ap_f)
            self.red[Q_VISC][None] += terms.power(m, a_tot, av)
            self.red[Q_DIVV][None] += terms.power(m, a_tot, a_div)
            self.red[Q_WALL][None] += terms.power(m, a_tot, ap - ap_f)
            if ti.static(one_pass & WITH_KGC):  # the correction's work: not balanced by continuity's (4.5)
                self.red[P_KGC][None] += terms.power(m, va, ak)
                self.red[Q_KGC][None] += terms.power(m, a_tot, ak)
            if ti.static(one_pass & ONE_PASS):
                v_prev = self.v_prev[a]
                self.red[R_VISC][None] += terms.power(m, v_prev, av)
                self.red[R_DIVV][None] += terms.power(m, v_prev, a_div)
                self.red[R_WALL][None] += terms.power(m, v_prev, ap - ap_f)
                if ti.static(one_pass & WITH_KGC):
                    self.red[R_KGC][None] += terms.power(m, v_prev, ak)
            if ti.static(one_pass & ONE_PASS):  # this pass's density rate is the one applied
                self.red[P_WALL_IE][None] += terms.internal_energy_rate(m, pa_r2, D - D_f)
                self.red[P_DELTA][None] += terms.internal_energy_rate(m, pa_r2, D_diff)
                self.red[P_XSPH][None] += terms.power(m, eps * xs, -ti.Vector(self.body))
        self._pack_stats(FORCE_SLOTS, stats)

    def _update(self, dt, eps_xsph, delta_coeff, stats):
        """_update_k; XSPH and delta-SPH on or off become its compile-time options (as in the lane pass)."""
        self._update_k(dt, eps_xsph, delta_coeff,
                       WITH_GRAD | (WITH_XSPH if eps_xsph != 0.0 else 0) | (WITH_DELTA if delta_coeff != 0.0 else 0),
                       stats)

    @ti.kernel
    def _update_k(self, dt: float, eps_xsph: float, delta_coeff: float, on: ti.template(),
                  stats: ti.types.ndarray()):
        """v^{n+1}, rho^{n+1} with the new velocity (+ delta-SPH diffusion), grad v, XSPH and r^{n+1}
        (physics.md 3.3, 3.5, 3.7, 4.2), with the audit's internal-energy and XSPH powers (3.4.2)."""
        m = ti.static(self.mass)
        self._reset_next_checks()
        self._reset_stats((P_WALL_IE, P_DELTA, P_XSPH))
        self._kick(dt)
        n_it, _blocks, per = parallel.spread(self.fgrid.n_active[None], ti.static(self.spread_threads))
        for it in range(n_it):  # as in _forces
            a = parallel.contiguous(it, per, self.fgrid.n_active[None])
            if a < 0:
                continue
            dt_, eps, dc = dt, eps_xsph, delta_coeff  # loop-local copies of the arguments (see _forces)
            xa, rho_a, pa_r2 = self.x[a], self.rho[a], self.p_r2[a]
            va1 = self.v_n[a]
            _, _, D, D_diff, G, xs, _, D_f, _A, _ak = self._pair_sums(xa, va1, self.v_n, rho_a, pa_r2, 0.0,
                                                                   self.tau_r2[a], 0.0, 0, dc,
                                                                   ti.Matrix.identity(float, self.dim), on)
            rho1 = rho_a + dt_ * (D + D_diff)
            self.drho[a] = D + D_diff  # the density rate applied (overwrites _forces' kinematic one)
            x1 = self.fgrid.wrap(xa + dt_ * (va1 + eps * xs))
            self.xs_n[a] = eps * xs
            self.grad_v_n[a] = G
            self._write_next(a, x1, va1, rho1)
            # p / rho^2 over the step: the mean of its ends (the trapezoid rule of de = p/rho^2 drho, 3.4.2)
            pm_r2 = 0.5 * (pa_r2 + self._p_over_rho2(rho1))
            self.red[P_WALL_IE][None] += terms.internal_energy_rate(m, pm_r2, D - D_f)
            self.red[P_DELTA][None] += terms.internal_energy_rate(m, pm_r2, D_diff)
            self.red[P_XSPH][None] += terms.power(m, eps * xs, -ti.Vector(self.body))
        self._pack_stats(NEXT_SLOTS + (P_WALL_IE, P_DELTA, P_XSPH), stats)

    @ti.func
    def _kick(self, dt):
        """The kick v^{n+1} = v^n + dt a^n, once per particle (physics.md 3.7); a lost particle keeps its state."""
        ti.loop_config(serialize=self.serial_light)
        for i in range(self.nf):
            if i < self.fgrid.n_active[None]:
                self.v_n[i] = self.v[i] + dt * self.acc[i]
            else:
                self._park(i)

    @ti.func
    def _park(self, i):
        """A lost particle (sorted after the active ones): its state into the *_n buffers unchanged, and back
        into the lost bin."""
        self.x_n[i], self.v_n[i], self.rho_n[i], self.pid_n[i] = self.x[i], self.v[i], self.rho[i], self.pid[i]
        self.v_prev_n[i], self.rho_prev_n[i] = self.v_prev[i], self.rho_prev[i]
        self.grad_v_n[i] = ti.Matrix.zero(float, self.dim, self.dim)
        self.xs_n[i] = ti.Vector.zero(float, self.dim)
        self.acc[i] = ti.Vector.zero(float, self.dim)
        self.fgrid.bin_lost(i)

    @ti.kernel
    def _advance_verlet(self, dt: float, span: float, eps_xsph: float, euler: ti.i32, with_delta: ti.i32,
                        stats: ti.types.ndarray()):
        """The one-pass Verlet scheme (physics.md 3.7; integrator.py): per particle, no neighbour loop. span: the
        time from step n-1 to n+1, dt_{n-1} + dt_n, over which the leapfrog carries v and rho (2 dt when the step
        does not change). The delta-SPH diffusion enters lagged (integrator.py): rho_prev of the next step is
        rho^n + 2 dt D_diff^n."""
        self._reset_next_checks()
        ti.loop_config(serialize=self.serial_light)
        for a in range(self.nf):
            if a >= self.fgrid.n_active[None]:
                self._park(a)
            else:
                dt_, span_, eps, wd = dt, span, eps_xsph, with_delta
                va, acc, D = self.v[a], self.acc[a], self.drho[a]
                D_diff = 0.0
                if wd != 0:
                    D_diff = self.drho_diff[a]
                # leapfrog on the kinematic rate; rho_prev already holds the lagged diffusion of step n-1
                va1, rho1 = self.v_prev[a] + span_ * acc, self.rho_prev[a] + span_ * (D - D_diff)
                if euler != 0:
                    va1, rho1 = va + dt_ * acc, self.rho[a] + dt_ * D
                xs = ti.Vector.zero(float, self.dim)
                if eps != 0.0:
                    xs = self.xs[a]
                x1 = self.fgrid.wrap(self.x[a] + dt_ * (va + eps * xs) + 0.5 * dt_ * dt_ * acc)
                self.xs_n[a] = eps * xs
                self.v_n[a] = va1
                self.v_prev_n[a], self.rho_prev_n[a] = va, self.rho[a] + 2.0 * dt_ * D_diff
                self._write_next(a, x1, va1, rho1)
        self._pack_stats(NEXT_SLOTS, stats)

    @ti.func
    def _reset_next_checks(self):
        """Before a pass that writes step n+1: the reductions of the divergence check and the fluid box reset."""
        self._reset_stats(NEXT_SLOTS)
        self._reset_box()

    @ti.func
    def _write_next(self, a, x1, va1, rho1):
        """Step n+1 of particle a into the *_n buffers, with the reductions of the divergence check and its
        cell for the next sort (the lost bin for a particle that left the domain)."""
        self.x_n[a] = x1
        self.rho_n[a] = rho1
        self.pid_n[a] = self.pid[a]  # mass and kind: the same for every fluid particle (_gather)
        if self._outside(x1):
            self.fgrid.bin_lost(a)
            self.red[N_OUT][None] += 1.0
        else:
            self.fgrid.bin(a, x1)
            ti.atomic_max(self.red[RHO_ERR][None], ti.abs(rho1 / self.rho0 - 1.0))
            ti.atomic_max(self.red[RHO_COMP][None], rho1 / self.rho0 - 1.0)
            self.red[CHECKSUM][None] += x1.sum() + va1.sum() + rho1 / self.rho0
            self._grow_box(x1)
            if ti.static(self._wall_skip_code):  # for the walls' pass (wall_skip)
                ti.atomic_max(self.red[DISP2_MAX][None], self.fgrid.min_image(x1 - self.x[a]).norm_sqr())
            depth = self._wall_depth(x1)
            if depth > 0.0:
                self.red[N_IN_WALL][None] += 1.0
                ti.atomic_max(self.red[WALL_DEPTH][None], depth)

    @ti.func
    def _outside(self, x1):
        """Whether position x1 lies outside the domain box on a non-periodic axis."""
        out = False
        for k in ti.static(range(self.dim)):
            if ti.static(not self.periodic[k]):
                out = out or x1[k] < self.box_lo[k] or x1[k] >= self.box_hi[k]
        return out

    @ti.func
    def _wall_depth(self, x1):
        """How deep position x1 lies inside a wall's solid region (Scene.solids): the distance to that region's
        nearest face, 0 outside every region."""
        depth = 0.0
        for lo, hi in ti.static(self.solids):
            d_in = 1e30
            for k in ti.static(range(self.dim)):
                d_in = ti.min(d_in, ti.min(x1[k] - lo[k], hi[k] - x1[k]))
            depth = ti.max(depth, d_in)
        return depth

    @ti.func
    def _reset_stats(self, slots: ti.template()):
        for k in ti.static(slots):
            self.red[k][None] = 0.0

    @ti.func
    def _pack_stats(self, slots: ti.template(), stats: ti.template()):
        """Copy the 0-D reductions into the kernel's `stats` array (a serial task at the end of the kernel)."""
        for k in ti.static(slots):
            stats[k] = self.red[k][None]

    # ------------------------------------------------------------ stepping
    def step(self, dt_max=None) -> float:
        """Advance one step (at most dt_max long); returns dt. Raises DivergenceError. One line a phase
        (physics.md 3.7); the module's docstring names the kernels of each."""
        t_start = time.perf_counter()
        first = self.step_count == 0 and self.compile_time == 0.0
        c = self._coefficients()
        self._forces_phase(c)  # nu_t, T; a^n (Verlet: also D^n, grad v^n, XSPH, delta-SPH); the bed's stress
        dt, dt_cfl = self._time_step(c, dt_max)  # the CFL step; a and v finite, dt not collapsed
        leapfrog, span, weight = self._leapfrog(c, dt)
        kick = self.audit.kick(self.stats, weight, leapfrog)  # the force pass's powers, before the update
        self._update_phase(c, dt, span, leapfrog)  # v, rho, r of step n+1 into the *_n buffers
        self._check(dt)  # the new state's divergence checks; on failure step n is still in place
        self._sort_and_walls(c, dt)  # cell order, p = EOS(rho), the walls' state for step n+1
        self.audit.book(self.stats, kick, weight, dt, leapfrog, self.params.kernel_correction, self._xsph_on(),
                        self.wall_fn)
        self._close_step(dt, dt_cfl)  # the counts, the clock, the lost particles
        if first:
            self.compile_time = time.perf_counter() - t_start
        return dt

    def _forces_phase(self, c):
        """The pre-pass (nu_t, T of the SPS stress) and the force pass; the log-law bed's stress added to acc."""
        if c["use_sps"] and not self.grad_valid:
            self._refresh_grad()
        self._timed("prepass", self._prepass, c["cs_delta2"], c["use_sps"])
        self._timed("forces", self._forces_pass, c["nu_m"], c["use_sps"], c["div_v"], c["eps_xsph"], c["delta_coeff"],
                    c["one_pass"], self.stats)
        if self.wall_fn is not None:  # the log-law bed's stress, added to acc (solver/wall_function.py)
            self._timed("forces", self.wall_fn.apply, self)

    def _time_step(self, c, dt_max):
        """(dt, dt_cfl): the adaptive step of physics.md 3.7 from the force pass's maxima, or dt_fixed, at most
        dt_max; DivergenceError where max |a| or max |v| is not finite or dt_cfl collapsed."""
        st = self.stats
        a_max, v_max = float(st[A_MAX]), float(st[V_MAX])
        nu_max = c["nu_m"] + float(st[NU_MAX])
        for name, val in (("max |a|", a_max), ("max |v|", v_max)):
            if not math.isfinite(val):
                raise DivergenceError(self.t, self.step_count, name, val, self._hint())
        # the acoustic limit with the largest local sound speed, c = c0 (rho/rho0)^3 (Tait, gamma = 7; 3.7): the
        # most compressed particle's (an expanded one, an isolated droplet say, is slower)
        c_max = self.c0 * (1.0 + max(self.rho_comp, self.rho_comp_walls, 0.0)) ** 3
        dt_cfl = adaptive_dt(self.h, c_max, v_max, a_max, nu_max, self.params.cfl)
        if self.dt0 is None:
            self.dt0 = dt_cfl
        if dt_cfl < DT_COLLAPSE * self.dt0:
            raise DivergenceError(self.t, self.step_count, "dt", f"{dt_cfl:.3e} s (initial {self.dt0:.3e} s)",
                                  self._hint())
        dt = self.params.dt_fixed if self.params.dt_fixed is not None else dt_cfl
        if dt_max is not None:
            dt = min(dt, dt_max)
        return dt, dt_cfl

    def _leapfrog(self, c, dt):
        """(leapfrog, span, weight): whether this is a Verlet leapfrog step (not one of its Euler steps), its span
        dt_{n-1} + dt_n, and the seconds of a rate the audit books it for: an Euler kick changes the kinetic
        energy by dt m a_k . (v^n + dt a / 2); a leapfrog step by span m a_k . (v^{n-1} + span a / 2) on one of
        its two chains, of which the step books half (the mean kinetic energy of the two chains is then booked
        exactly; physics.md 3.4.2)."""
        leapfrog = bool(c["one_pass"]) and self.verlet_steps % VERLET_EULER_EVERY != 0
        span = self.dt + dt
        return leapfrog, span, 0.5 * span if leapfrog else dt

    def _update_phase(self, c, dt, span, leapfrog):
        """Verlet: the per-particle advance (an Euler step every VERLET_EULER_EVERY); symplectic: the update pass."""
        if c["one_pass"]:
            euler = not leapfrog
            self._timed("update", self._advance_verlet, dt, span, c["eps_xsph"], 1 if euler else 0,
                        1 if c["one_pass"] & WITH_DELTA else 0, self.stats)
            self.verlet_steps = 1 if euler else self.verlet_steps + 1
            self.grad_valid = bool(c["one_pass"] & WITH_GRAD)
        else:
            self._timed("update", self._update_pass, dt, c["eps_xsph"], c["delta_coeff"], self.stats)
            self.verlet_steps = 0  # a later switch to Verlet starts with an Euler step
            self.grad_valid = True

    def _sort_and_walls(self, c, dt):
        """The sort of step n+1 and the walls' pass over it; the walls' compression for the next time step."""
        # the fluid's largest displacement in this step, for the walls' pass: measured by the updates over
        # particles (_write_next), not by the lane update
        measured = bool(c["one_pass"]) or self._disp_measured
        disp = math.sqrt(max(float(self.stats[DISP2_MAX]), 0.0)) if measured else -1.0
        self._timed("sort", self._sort)
        self._timed("walls", self._walls, dt, False, disp)
        self.rho_comp_walls = float(self.stats[RHO_WALL_ERR])  # the walls' largest compression (3.7)

    def _close_step(self, dt, dt_cfl):
        """The fluid's compression, the wall counts, the clock and the particles that left the domain."""
        st = self.stats
        self.rho_comp = float(st[RHO_COMP])
        self.n_in_wall = int(st[N_IN_WALL])
        self.max_wall_depth = max(self.max_wall_depth, float(st[WALL_DEPTH]))
        self.t += dt
        self.step_count += 1
        self.dt, self.dt_cfl = dt, dt_cfl
        if st[N_OUT] > 0:
            self._take_out_lost()

    def advance_to(self, t_target: float, callback=None) -> int:
        """Step until t reaches t_target exactly (the last step is shortened); returns the steps taken."""
        steps = 0
        while self.t < t_target - 1e-12 * max(1.0, t_target):
            self.step(dt_max=t_target - self.t)
            steps += 1
            if callback is not None:
                callback(self)
        return steps

    def _timed(self, phase, fn, *args):
        t0 = time.perf_counter()
        fn(*args)
        if self.profile:
            ti.sync()
        self.phase_time[phase] += time.perf_counter() - t0

    def _check(self, dt):
        st = self.stats
        t1, s1 = self.t + dt, self.step_count + 1
        if not math.isfinite(float(st[CHECKSUM])):
            raise DivergenceError(t1, s1, "fluid state", "NaN or inf", self._hint())
        if st[RHO_ERR] > RHO_ERROR_LIMIT:
            raise DivergenceError(t1, s1, "max |rho/rho0 - 1|", f"{float(st[RHO_ERR]):.3g} (limit {RHO_ERROR_LIMIT})",
                                  self._hint())
        n_lost = len(self._lost_ids) + int(st[N_OUT])
        if st[N_OUT] > 0 and n_lost > self.max_lost_fraction * self.nf:
            # the newly lost are in the lost bin among the active particles of step n
            n_act = int(self.fgrid.n_active[None])
            i = int(np.flatnonzero(self.fgrid.cell_of.to_numpy()[:n_act] == self.fgrid.lost_bin)[0])
            where = tuple(round(float(c), 5) for c in self.x_n[i])
            reason = self._lost_reason(where)
            raise DivergenceError(t1, s1, "lost particles",
                                  f"{n_lost} of {self.nf} left the domain (limit {self.max_lost_fraction:g} of the "
                                  f"fluid); particle {int(self.pid_n[i])} at {where} m ({reason})",
                                  self._hint("lost", reason))

    def _lost_reason(self, x) -> str:
        """'spray' for a particle that left over the top of the walls, 'wall' for one through a wall."""
        return "spray" if x[1] >= float(self.scene.info.get("wall_top", -math.inf)) else "wall"

    def _take_out_lost(self):
        """Records of the particles that left the domain in the last step (they sit after the active ones) and the
        energy they take with them (the audit's 'lost' work); _check raised before the step if they were too many."""
        n_act = int(self.fgrid.n_active[None])
        pid = self.pid.to_numpy()[n_act: self.nf]
        new = [k for k in range(len(pid)) if int(pid[k]) not in self._lost_ids]
        if not new:
            return
        x, v, rho = (f.to_numpy()[n_act: self.nf] for f in (self.x, self.v, self.rho))
        g = np.asarray(self.body)
        for k in new:
            i = int(pid[k])
            xi = x[k].astype(float)
            reason = self._lost_reason(xi)
            e = self.mass * (0.5 * float(v[k] @ v[k]) - float(g @ xi)
                             + float(eos.internal_energy(np.float64(rho[k]), self.rho0, self.B)))
            self.works["lost"] -= e
            self._lost_ids.add(i)
            self.lost.append({"t": self.t, "step": self.step_count, "id": i, "position": [float(c) for c in xi],
                              "velocity": [float(c) for c in v[k]], "reason": reason})

    def _hint(self, quantity: str = "", reason: str = "") -> str:
        p = self.params
        if quantity == "lost":
            if reason == "spray":
                return "spray over the walls: raise the walls or the box (scene.tank_height), or refine dx"
            return "particles through a wall: refine dx, lower cfl, or try another wall model (scene.walls)"
        if p.dt_fixed is not None:
            return "a fixed dt above the stability limit; drop dt_fixed or reduce it"
        if p.method != "present" and p.effective_visc_mult < 100 and p.effective_delta_sph == 0:
            return (f"{p.method} at {p.effective_visc_mult:g} x water viscosity without density diffusion: turn on "
                    "delta-SPH (physics.delta_sph = 0.1) or raise the viscosity (about 100 x water)")
        if p.effective_delta_sph == 0:
            return "no density diffusion: turn on delta-SPH (physics.delta_sph = 0.1)"
        return "try a smaller cfl or a finer dx"

    # ------------------------------------------------------------ read-out
    def readout(self) -> "Readout":
        """Device fields by particle id (the scene's order), refreshed now for the current parameters:
        x, v, rho, p, nu_t and kind. For renderers that draw from Taichi fields without a host copy (the GUI);
        snapshot() gives the same as numpy arrays."""
        if self._readout is None:
            self._readout = Readout(self.dim, self.n, self.real)
        c = self._coefficients()
        self._prepass(c["cs_delta2"], c["use_sps"])  # nu_t for the current parameters
        r = self._readout
        self._scatter_readout(r.x, r.v, r.rho, r.p, r.nu_t, r.kind)
        return r

    @ti.kernel
    def _scatter_readout(self, x: ti.template(), v: ti.template(), rho: ti.template(), p: ti.template(),
                         nu_t: ti.template(), kind: ti.template()):
        for i in range(self.n):
            j = self.pid[i]
            x[j], v[j], rho[j], p[j], nu_t[j], kind[j] = (self.x[i], self.v[i], self.rho[i], self.p[i],
                                                          self.nu_t[i], self.kind[i])

    def _by_id(self, f):
        arr = f.to_numpy()[: self.n]
        out = np.empty_like(arr)
        out[self.pid.to_numpy()[: self.n]] = arr
        return out

    def snapshot(self) -> Snapshot:
        """numpy copy of the current state, ordered by particle id."""
        pid = self.pid.to_numpy()
        order = np.empty_like(pid)
        order[pid] = np.arange(len(pid))

        def by_id(f):
            return f.to_numpy()[order]

        if not self.grad_valid:
            self._refresh_grad()
        c = self._coefficients()
        self._prepass(c["cs_delta2"], c["use_sps"])  # nu_t for the current parameters
        kind = by_id(self.kind).astype(np.int8)
        if self._lost_ids:
            kind[np.fromiter(self._lost_ids, np.int64)] = LOST
        return Snapshot(t=self.t, step=self.step_count, dt=self.dt_cfl or self.dt, x=by_id(self.x), v=by_id(self.v),
                        rho=by_id(self.rho), p=by_id(self.p), nu_t=by_id(self.nu_t), kind=kind,
                        acc=by_id(self.acc_last), grad_v=by_id(self.grad_v),
                        params={**self.params.as_dict(), "visc_mult_effective": self.params.effective_visc_mult,
                                "delta_sph_effective": self.params.effective_delta_sph,
                                "density_diffusion": self.params.diffusion_label(), "walls": self.scene.walls})

    def wall_report(self) -> dict:
        """n_lost (particles taken out so far), n_in_wall (fluid particles inside a wall's solid region after the
        last step) and max_wall_depth (the deepest any has been, over the run) [m]."""
        return {"n_lost": len(self.lost), "n_in_wall": self.n_in_wall, "max_wall_depth": self.max_wall_depth}

    def positions(self):
        """(x, kind) by particle id, without the pre-pass that snapshot() runs: the cheap read-out for samplers
        that need positions only (the dam break's front and column height); kind is LOST for a lost particle."""
        pid = self.pid.to_numpy()
        x = np.empty((self.n, self.dim), np.float64)
        x[pid] = self.x.to_numpy()[: self.n]
        kind = np.empty(self.n, np.int8)
        kind[pid] = self.kind.to_numpy()
        if self._lost_ids:
            kind[np.fromiter(self._lost_ids, np.int64)] = LOST
        return x, kind

    def lost_particles(self) -> list:
        """The particles taken out of the simulation so far: dicts of t, step, id, position, velocity and reason
        ('wall': through a wall; 'spray': over the walls' top)."""
        return [dict(r) for r in self.lost]

    def energy(self) -> dict:
        """The energy budget now (physics.md 3.4.2), in J (per metre of span in 2D): kinetic, potential (-m g.r)
        and internal (Tait) energy of the fluid in the simulation, the energy stored in the walls (dbc walls: their
        internal energy, m e(rho_w)), total, the cumulative works of the non-conservative
        ingredients (WORKS; 'lost' is the energy of the particles taken out), and the closure error
        total - total(0) - sum of the works."""
        e = self._energy_terms()
        works = dict(self.works)
        e["works"] = works
        e["total_0"] = self.energy0
        e["closure"] = e["total"] - self.energy0 - sum(works.values())
        return e

    def _energy_terms(self) -> dict:
        x, v, rho = (f.to_numpy()[: self.n].astype(np.float64) for f in (self.x, self.v, self.rho))
        n_act = int(self.fgrid.n_active[None])
        f = slice(0, n_act)
        g = np.asarray(self.body, np.float64)
        m = self.mass
        kin = 0.5 * m * float(np.sum(v[f] * v[f]))
        pot = -m * float(np.sum(x[f] @ g))
        internal = m * float(np.sum(eos.internal_energy(rho[f], self.rho0, self.B)))
        stored = 0.0
        model = self.wall_models[self.wall_model]
        if model.own_density and self.nw:
            stored = m * float(np.sum(model.stored_energy(rho[self.nf:], self.rho0, self.B)))
        return {"kinetic": kin, "potential": pot, "internal": internal, "walls_stored": stored,
                "total": kin + pot + internal + stored}

    def evaluate_acceleration(self) -> np.ndarray:
        """a(r^n, rho^n, v^n) with the current parameters, by particle id, without stepping."""
        if not self.grad_valid:
            self._refresh_grad()
        c = self._coefficients()
        self._prepass(c["cs_delta2"], c["use_sps"])
        self._forces_pass(c["nu_m"], c["use_sps"], c["div_v"], 0.0, 0.0, 0, self.stats)
        return self._by_id(self.acc)

    def _refresh_grad(self):
        """grad v of the current state into grad_v (after Verlet steps of a method that needed none)."""
        self._prepass(0.0, 0)
        # dt = 0: grad v into grad_v_n, in the current (sorted) order; the pass over particles, which _load compiled
        # already: a Verlet run then compiles no lane update pass (some 0.5 s of a run's start, performance.md)
        self._update(0.0, 0.0, 0.0, self.stats)
        self._copy_grad()
        self.grad_valid = True

    @ti.kernel
    def _copy_grad(self):
        for a in range(self.nf):
            self.grad_v[a] = self.grad_v_n[a]

    def density_rate(self) -> np.ndarray:
        """drho/dt of the density update (continuity with the current v, plus delta-SPH), by id, fluid only."""
        c = self._coefficients()
        self._prepass(c["cs_delta2"], c["use_sps"])
        self.acc.fill(0.0)
        self._update_pass(0.0, 0.0, c["delta_coeff"], self.stats)  # dt = 0: v^{n+1} = v^n, nothing moves
        d, pid = self.drho.to_numpy()[: self.nf], self.pid.to_numpy()[: self.nf]
        out = np.zeros(self.n, d.dtype)
        out[pid] = d
        return out

    def fresh_velocity_gradient(self) -> np.ndarray:
        """grad v computed now from the current state (by id), for comparison with the stored, reused one."""
        c = self._coefficients()
        self._prepass(c["cs_delta2"], c["use_sps"])
        self.acc.fill(0.0)
        self._update_pass(0.0, 0.0, 0.0, self.stats)  # dt = 0: writes grad v of the current state into grad_v_n, moves nothing
        g, pid = self.grad_v_n.to_numpy()[: self.nf], self.pid_n.to_numpy()[: self.nf]
        out = np.zeros((self.n, self.dim, self.dim), g.dtype)
        out[pid] = g
        return out

    # ------------------------------------------------------------ checkpoints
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
                "n_in_wall": self.n_in_wall, "max_wall_depth": self.max_wall_depth}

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

    # ------------------------------------------------------------ diagnostics (tests)
    def neighbour_lists(self, max_neighbours: int = 128):
        """Sorted particle ids within 2h of each particle (by id), from the grid."""
        nb = ti.field(ti.i32, (self.n, max_neighbours))
        cnt = ti.field(ti.i32, self.n)
        self._collect(nb, cnt, max_neighbours)
        nb_np, cnt_np, pid = nb.to_numpy(), cnt.to_numpy(), self.pid.to_numpy()
        if cnt_np.max() > max_neighbours:
            raise ValueError(f"more than {max_neighbours} neighbours")
        out = [None] * self.n
        for i in range(self.n):
            out[pid[i]] = np.sort(pid[nb_np[i, : cnt_np[i]]])
        return out

    @ti.kernel
    def _collect(self, nb: ti.template(), cnt: ti.template(), cap: ti.i32):
        support2 = ti.static((K.SUPPORT * self.h) ** 2)
        for a in range(self.n):
            k = 0
            for gi, grid in ti.static(self.grids):
                ca = grid.cell_coord(self.x[a])
                for s in range(grid.n_segments):
                    b0, b1 = grid.segment(ca, s)
                    for b in range(b0, b1):
                        if b != a and grid.min_image(self.x[a] - self.x[b]).norm_sqr() < support2:
                            if k < cap:
                                nb[a, k] = b
                            k += 1
            cnt[a] = k
