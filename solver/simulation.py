"""The solver facade: Simulation(scene, params), step(), snapshot(), energy().

Knows nothing of windows or files. Simulation is composed of its parts, one module each:

    particles.py        ParticleState: the fields, the load, the sort by cell, the checkpoint (state, load_state)
    wall_pass.py        WallPass: the wall cells and the walls' pass, by the wall model (wall_models.py)
    particle_passes.py  ParticlePasses: the pre-pass and the pair passes over particles (3D, the GPU, small scenes)
    lanes.py            LanePasses: the same pair passes over lanes of particles (2D on the CPU)
    readouts.py         Readouts: snapshot(), readout(), energy(), the lost particles, the tests' diagnostics
    audit.py            EnergyAudit: the works booked from the passes' powers (physics.md 3.4.2)
    dfsph.py            DivergenceFree: the step of physics.pressure = dfsph, the incompressible solver (3.10)
    dfsph_lists.py      NeighbourLists: DFSPH's per-step neighbour lists and factors

and this module holds what ties them together: the parameters' coefficients, which pass family runs, and
step() as its phases. Each neighbour loop scans the fluid grid, then the wall grid (ti.static: the kind of
neighbour is known at compile time). A step (physics.md 3.7):

    _prepass  fluid: nu_t and T of the SPS stress (3.5), where present's C_S > 0
    _forces   fluid: a(r^n, rho^n, v^n) = g + pressure + laminar + SPS - v div v, and the walls' forces (3.4)
    (host)    dt from the reductions of _forces (3.7), which it writes into the numpy array `stats`
    _update   fluid: v^{n+1}, rho^{n+1} = rho^n + dt D(r^n, v^{n+1}), grad v for the next step, XSPH,
              r^{n+1} -> written to the *_n buffers (3.3, 3.5, 3.7)
    (host)    divergence check; on failure the state of step n is still in place
    _sort     counting sort of the *_n buffers by cell into the state fields (grid.py), p = EOS(rho)
    _walls    walls: their state for the fluid of step n+1 (3.6), by the scene's wall model
    (host)    energy audit, lost particles

With integrator = 'verlet' (physics.md 3.7) _forces also sums D^n, grad v^n, XSPH and delta-SPH, and
_advance_verlet, a per-particle kernel, replaces _update, but for the Euler step every VERLET_EULER_EVERY steps:
_update as symplectic Euler (its verlet_euler flag). Which of those extra terms the pass sums is a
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
import numbers
import os
import time

import numpy as np
import taichi as ti

from . import backend, eos, wall_models, walls
from . import wall_function as wfn
from . import kernel as K
from .audit import EnergyAudit
from .dfsph import DivergenceFree
from .errors import ConfigError, DivergenceError
from .grid import NeighbourGrid
from .integrator import DT_COLLAPSE, RHO_ERROR_LIMIT, VERLET_EULER_EVERY, adaptive_dt
from .lanes import LANES, LanePasses
from .params import Params
from .particle_passes import ParticlePasses
from .particles import ParticleState
from .passes import (A_MAX, CHECKSUM, DISP2_MAX, N_IN_WALL, N_OUT, NU_MAX, ONE_PASS, ONLY_VISCOUS, RHO_COMP, RHO_ERR,
                     RHO_WALL_ERR, V_MAX, WALL_DEPTH, WITH_DELTA, WITH_GRAD, WITH_KGC, WITH_XSPH, Coefficients)
from .readouts import Readouts
from .scene import Scene
from .wall_pass import WallPass

# fluid particles from which the step runs the lane passes: from here on the lanes' whole step is the faster,
# below the two are level and a scene compiles faster without them (the measurements behind this constant and
# the others below: docs/results/performance.md, "The measurements behind the code's choices")
LANES_MIN_FLUID = 800
# where the lanes may run (CPU, cells of 2h) the fluid grid's cells are 2h / LANE_X_SPLIT wide along x: a chunk of
# lanes packs the particles of up to this many cells of a row, and scans a stencil row of its own width + 4h,
# not 6h (fewer neighbour loops a particle, for a somewhat longer build of the grid)
LANE_X_SPLIT = 4
# Taichi's CPU backend starts each parallel loop on its thread pool, which costs about ten times a serial loop's
# start, on 1 thread as on 2. Below SERIAL_LIGHT_MAX_FLUID fluid particles the light loops (per particle, no
# neighbour sum but, in 2D, the wet walls': the sort's gather, the pre-pass, the Verlet advance, the kick) run
# serially.
# It depends on the particle count only, not on the threads: a serial loop may round differently from the
# parallel one (fast math), and runs stay bit-identical on any number of threads.
SERIAL_LIGHT_MAX_FLUID = 20_000
# from SPREAD_MIN_FLUID fluid particles on, the pair passes and the walls' pass lay their items over at least 4
# blocks a thread (parallel.py); below, Taichi's blocks of 512 items stand, which leave a loop of a few hundred
# chunks on one thread. Below, waking the second thread costs more than its share of so little work; above,
# the spread steps are the faster
SPREAD_MIN_FLUID = 2_000
MAX_LOST_FRACTION = 1e-3  # default share of the fluid that may be lost before a run counts as diverged


def pass_layout(dim: int, n_fluid: int, n_walls: int, arch: str, grid_reach=None) -> tuple:
    """(grid_reach, lanes_capable, lanes) of a Simulation. Cells of 2h (reach 1, a 3-cell stencil) in 2D; cells of
    h (reach 2, 5 cells) in 3D, where scanning 125 h^3 instead of 216 h^3 wins, also against cells of 2h split 4
    times along x, unless the walls outnumber the fluid: there the walls' pass (a wall particle's few fluid
    neighbours in many short stencil rows) weighs more, and cells of 2h split 4 along x (9 rows, not 25) are the
    faster. On the CPU with cells of 2h the pair passes can run over lanes of particles (lanes_capable), and do
    in 2D from LANES_MIN_FLUID fluid particles on; in 3D the passes over particles are faster (performance.md)."""
    if grid_reach is None:
        grid_reach = 2 if dim == 3 and n_walls <= n_fluid else 1
    lanes_capable = arch == "cpu" and grid_reach == 1
    return grid_reach, lanes_capable, lanes_capable and dim == 2 and n_fluid >= LANES_MIN_FLUID


@backend.fast_instance_attributes
@ti.data_oriented
class Simulation(ParticleState, WallPass, ParticlePasses, LanePasses, DivergenceFree, Readouts):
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
        # compile-time: the faces' contact potential (walls.contact_acceleration, 3.6): its stiffness k [1/s^2], 0
        # where the scene's wall model has none, and its skin [m]
        contact = self.wall_models[self.wall_model].contact and bool(self.solids)
        self.contact_k = (walls.CONTACT_FREQUENCY * self.c0 / self.h) ** 2 if contact else 0.0
        self.contact_skin = walls.CONTACT_SKIN * float(scene.dx)
        # compile-time: the axis normal to the smooth plane of the WALL_SLIP particles, -1 for none (3.6)
        self.slip_axis = -1 if scene.slip_plane_axis is None else int(scene.slip_plane_axis)
        self.nf = self.n_fluid
        self.nw = self.n - self.nf
        grid_reach, self.lanes_capable, self.lanes = pass_layout(d, self.nf, self.nw, self.arch, grid_reach)
        grid_args = (d, self.box_lo, self.box_hi, self.periodic, self.h)
        # the fields, those of a collected Simulation of the same layout where there is one (backend.Fields)
        self.fields = F = backend.Fields(self, "simulation")
        # where the lanes may run, the grid lists the chunks
        self.fgrid = NeighbourGrid(*grid_args, self.nf, offset=0, serial_scatter=(self.arch == "cpu"),
                                   reach=grid_reach, lanes=LANES if self.lanes_capable else 0,
                                   x_split=LANE_X_SPLIT if self.lanes_capable else 1, fields=F)
        self.wgrid = NeighbourGrid(*grid_args, self.nw, offset=self.nf, serial_scatter=True, reach=grid_reach,
                                   fields=F)
        # the lanes map a chunk's fluid cells onto wall cells by cell index: the same edges, x_split to one
        assert (self.fgrid.n_axis[0] == self.fgrid.x_split * self.wgrid.n_axis[0]
                and self.fgrid.n_axis[1:] == self.wgrid.n_axis[1:])
        self.grids = ((0, self.fgrid), (1, self.wgrid))  # iterated with ti.static in the pair loops
        # the kernels of a step, launched past Taichi's Python launch path (backend.FastKernel)
        backend.fast_kernels(self, "_forces_k", "_update_k", "_advance_verlet", "_gather", "_sps_k", "_walls_k",
                             *(("_forces_lanes_k", "_update_lanes_k") if self.lanes_capable else ()))
        self.choose_passes()
        # compile-time: the threads the pair passes and the walls' pass share their items among (parallel.py);
        # 1 below SPREAD_MIN_FLUID fluid particles, where Taichi's own blocks of 512 are left as they are
        self.workers = backend.threads() or (os.cpu_count() or 1) if self.arch == "cpu" else 1
        self.spread_threads = self.workers if self.nf >= SPREAD_MIN_FLUID else 1
        # compile-time: whether the light loops run serially (SERIAL_LIGHT_MAX_FLUID; never on a GPU)
        self.serial_light = self.arch == "cpu" and self.nf < SERIAL_LIGHT_MAX_FLUID
        # the wet walls' pass sums over fluid neighbours: light in 2D, not in 3D (serial, more than half of the 3D
        # dam break's step), where it runs in parallel at any size
        self.serial_walls = self.serial_light and self.dim == 2

        self._allocate_state()
        self._allocate_walls()
        self._allocate_dfsph()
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
        self.phase_time = {"prepass": 0.0, "forces": 0.0, "update": 0.0, "sort": 0.0, "walls": 0.0, "pressure": 0.0}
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
        self._load(scene.x, scene.v, scene.rho, np.full(self.n, scene.mass), scene.kind,
                   np.arange(self.n, dtype=np.int32), None)
        self.energy0 = None
        self.energy0 = self._energy_terms()["total"]
        self._pressure_last = self.params.pressure  # the pressure solver of the last step (a live switch)

    @property
    def state_pressure(self) -> str:
        """The pressure solver the current state belongs to (its pressure, its reference energy): the last step's,
        or a loaded state's; params.pressure differs from it between a change and the next step, which converts
        the state (_switch_pressure)."""
        return self._pressure_last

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

    def _forces_pass(self, nu_m, use_sps, div_v, delta_coeff, force_options, stats):
        """The force pass of the chosen family; with the kernel correction on, the one over particles (the lanes
        have none), after L is brought up to date."""
        if self.params.kernel_correction and not force_options & ONLY_VISCOUS:  # DFSPH: no pressure force here
            self._ensure_correction()
            self._forces(nu_m, use_sps, div_v, delta_coeff, force_options | WITH_KGC, stats)
            self.L_next = True
        else:
            self._forces_family(nu_m, use_sps, div_v, delta_coeff, force_options, stats)

    def _update_pass(self, dt, eps_xsph, delta_coeff, stats):
        """The update pass of the chosen family, with the walls' continuity over the step's displacement (3.7);
        with the kernel correction on, the one over particles (it needs no L: continuity keeps grad W, 4.5)."""
        if self.params.kernel_correction:
            self._update(dt, eps_xsph, delta_coeff, stats, step_continuity=True)
            self._disp_measured = True
        else:
            self._update_family(dt, eps_xsph, delta_coeff, stats, step_continuity=True)
            self._disp_measured = self._update_family == self._update  # the lane update does not measure it

    def _ensure_correction(self):
        """L for the current positions (physics.md 4.5) where the sort brought none: at the first step, after a
        load, after the correction was switched on. Otherwise each force pass computes L_n from its positions in
        the same neighbour loop, and the sort carries it into L for the next step: a lag of one step, which leaves
        the momentum and the energy exact (they need L_a + L_b and the shared gradient, not L's positions)."""
        if not self.L_valid:
            # a force pass gives L_n (the one a step compiles; its forces are not used, and L = 0 in them at first)
            c = self._coefficients()
            self._forces(c.nu_m, c.use_sps, c.div_v, c.delta_coeff,
                         c.force_options | WITH_KGC, self.stats)
            self._take_correction()
            self.L_valid = True

    # ------------------------------------------------------------ parameters
    def set_method(self, method: str) -> None:
        """Switch method between steps; an unset viscosity multiplier or delta-SPH coefficient follows the new
        method's default. A method it does not know raises ConfigError and leaves the parameters as they were."""
        old = self.params.method
        self.params.method = method
        try:
            self.params.validate()
        except ConfigError:
            self.params.method = old
            raise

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
        verlet = p.integrator == "verlet"
        return Coefficients(
            nu_m=self.scene.nu * p.effective_visc_mult,
            cs_delta2=(p.cs * delta) ** 2 if use_sps else 0.0,
            use_sps=use_sps,
            div_v=1 if (p.method == "present" and p.div_v_term) else 0,
            eps_xsph=p.xsph_eps if p.method == "xsph" else 0.0,
            delta_coeff=2.0 * delta_sph * self.h * self.c0,
            verlet=verlet,
            force_options=0 if not verlet else (ONE_PASS | (WITH_GRAD if use_sps else 0)
                                                | (WITH_XSPH if p.method == "xsph" and p.xsph_eps > 0 else 0)
                                                | (WITH_DELTA if delta_sph > 0 else 0)),
        )

    # ------------------------------------------------------------ loading


    def _xsph_on(self) -> bool:
        return self.params.method == "xsph" and self.params.xsph_eps > 0


    # ------------------------------------------------------------ the pre-pass and the walls


    # ------------------------------------------------------------ the pair passes over particles


    # ------------------------------------------------------------ stepping
    def step(self, dt_max=None) -> float:
        """Advance one step (at most dt_max long); returns dt. Raises DivergenceError. One line a phase
        (physics.md 3.7); the module's docstring names the kernels of each. dt_max: a time span > 0 s, or None."""
        if dt_max is not None and (isinstance(dt_max, bool) or not isinstance(dt_max, numbers.Real)
                                   or not (math.isfinite(dt_max) and dt_max > 0.0)):
            raise ConfigError("dt_max", dt_max, "a time span > 0 s, or None (the adaptive step)")
        t_start = time.perf_counter()
        first = self.step_count == 0 and self.compile_time == 0.0
        c = self._coefficients()
        if self.params.pressure != self._pressure_last:
            self._switch_pressure()
        if self.params.pressure == "dfsph":
            dt = self._step_dfsph(c, dt_max)  # solver/dfsph.py
            if first:
                self.compile_time = time.perf_counter() - t_start
            return dt
        self._forces_phase(c)  # nu_t, T; a^n (Verlet: also D^n, grad v^n, XSPH, delta-SPH); the bed's stress
        dt, dt_cfl = self._time_step(c, dt_max)  # the CFL step; a and v finite, dt not collapsed
        leapfrog, span, weight = self._leapfrog(c, dt)
        self._update_phase(c, dt, span, leapfrog)  # v, rho, r of step n+1 into the *_n buffers; the kick's powers
        kick = self.audit.kick(self.stats, weight, leapfrog)  # the kick's works (solver/audit.py)
        self._check(dt)  # the new state's divergence checks; on failure step n is still in place
        self._sort_and_walls(c, dt)  # cell order, p = EOS(rho), the walls' state for step n+1
        self.audit.book(self.stats, kick, weight, dt, leapfrog, self.params.kernel_correction, self._xsph_on(),
                        self.wall_fn, not c.verlet)
        self._close_step(dt, dt_cfl)  # the counts, the clock, the lost particles
        if first:
            self.compile_time = time.perf_counter() - t_start
        return dt

    def _switch_pressure(self):
        """A live change of physics.pressure: DFSPH's state from the current pressure, or WCSPH's density from
        DFSPH's pressure (eq. 16 inverted) and the walls' state for it. The audit's reference energy moves by the
        internal energies that WCSPH stores and DFSPH does not (3.4.2, 3.10)."""
        e_old = self._energy_terms(self._pressure_last)["total"]
        if self.params.pressure == "dfsph":
            self.df_ready = False
        else:
            self._df_end()
            self._walls_full = True
            self._walls(0.0, False, -1.0, False)
        self._pressure_last = self.params.pressure
        self.energy0 += self._energy_terms()["total"] - e_old

    def _forces_phase(self, c):
        """The pre-pass (nu_t, T of the SPS stress) and the force pass; the log-law bed's stress added to acc."""
        if c.use_sps and not self.grad_valid:
            self._refresh_grad()
        self._timed("prepass", self._prepass, c.cs_delta2, c.use_sps)
        self._timed("forces", self._forces_pass, c.nu_m, c.use_sps, c.div_v, c.delta_coeff,
                    c.force_options, self.stats)
        if self.wall_fn is not None:  # the log-law bed's stress, added to acc (solver/wall_function.py)
            self._timed("forces", self.wall_fn.apply, self)

    def _time_step(self, c, dt_max):
        """(dt, dt_cfl): the adaptive step of physics.md 3.7 from the force pass's maxima, or dt_fixed, at most
        dt_max; DivergenceError where max |a| or max |v| is not finite or dt_cfl collapsed."""
        st = self.stats
        a_max, v_max = float(st[A_MAX]), float(st[V_MAX])
        nu_max = c.nu_m + float(st[NU_MAX])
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
        leapfrog = c.verlet and self.verlet_steps % VERLET_EULER_EVERY != 0
        span = self.dt + dt
        return leapfrog, span, 0.5 * span if leapfrog else dt

    def _update_phase(self, c, dt, span, leapfrog):
        """Verlet: the per-particle advance (an Euler step every VERLET_EULER_EVERY); symplectic: the update pass."""
        if leapfrog:
            self._timed("update", self._advance_verlet, dt, span, c.eps_xsph, 1 if c.force_options & WITH_DELTA else 0,
                        self.stats)
            self.verlet_steps += 1
            self.grad_valid = bool(c.force_options & WITH_GRAD)
            self._disp_measured = True
        elif c.verlet:
            # Verlet's Euler step as symplectic Euler (the density from v^{n+1}, 3.7): forward Euler there puts
            # energy in at every one (a factor 1 + (omega dt)^2 on each acoustic mode)
            # the pass over particles, one step in 40: a lane variant more to compile would cost more than it saves
            self._timed("update", self._update, dt, c.eps_xsph, c.delta_coeff, self.stats, True)
            self._disp_measured = True
            self.verlet_steps = 1
            self.grad_valid = True
        else:
            self._timed("update", self._update_pass, dt, c.eps_xsph, c.delta_coeff, self.stats)
            self.verlet_steps = 0  # a later switch to Verlet starts with an Euler step
            self.grad_valid = True

    def _sort_and_walls(self, c, dt):
        """The sort of step n+1 and the walls' pass over it; the walls' compression for the next time step."""
        # the fluid's largest displacement in this step, for the walls' pass: measured by the updates over
        # particles (_write_next), not by the lane update
        disp = math.sqrt(max(float(self.stats[DISP2_MAX]), 0.0)) if self._disp_measured else -1.0
        self._timed("sort", self._sort)
        self._timed("walls", self._walls, dt, False, disp, not c.verlet)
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
        """fn(*args), its wall time added to phase_time[phase]; returns what fn returns."""
        t0 = time.perf_counter()
        out = fn(*args)
        if self.profile:
            ti.sync()
        self.phase_time[phase] += time.perf_counter() - t0
        return out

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
            e_int = 0.0 if self.params.pressure == "dfsph" else float(eos.internal_energy(np.float64(rho[k]), self.rho0,
                                                                                              self.B))
            e = self.mass * (0.5 * float(v[k] @ v[k]) - float(g @ xi) + e_int)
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


    # ------------------------------------------------------------ checkpoints


    # ------------------------------------------------------------ diagnostics (tests)

