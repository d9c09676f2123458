"""The read-outs of a Simulation: the numpy snapshot, the device fields a renderer draws from, the energy
budget, the lost particles, and the diagnostics the tests use.

They read the state a step leaves whole (the walls included) and change nothing in it: the pre-pass they run
gives nu_t for the current parameters.
"""
from dataclasses import dataclass, field

import numpy as np
import taichi as ti

from . import backend, eos
from . import kernel as K
from .scene import FLUID, LOST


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


@ti.data_oriented
class Readouts:
    """Mixin of Simulation: its public read-outs."""

    def readout(self) -> "Readout":
        """Device fields by particle id (the scene's order), refreshed now for the current parameters:
        x, v, rho, p, nu_t and kind. For renderers that draw from Taichi fields without a host copy (the GUI);
        snapshot() gives the same as numpy arrays."""
        if self._readout is None:
            self._readout = Readout(self.dim, self.n, self.real)
        c = self._coefficients()
        self._prepass(c.cs_delta2, c.use_sps)  # nu_t for the current parameters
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
        self._prepass(c.cs_delta2, c.use_sps)  # nu_t for the current parameters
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

    def _energy_terms(self, pressure: "str | None" = None) -> dict:
        """The energy's parts [J]; pressure: the solver whose definition to take (default: the current one)."""
        x, v, rho = (f.to_numpy()[: self.n].astype(np.float64) for f in (self.x, self.v, self.rho))
        n_act = int(self.fgrid.n_active[None])
        f = slice(0, n_act)
        g = np.asarray(self.body, np.float64)
        m = self.mass
        kin = 0.5 * m * float(np.sum(v[f] * v[f]))
        pot = -m * float(np.sum(x[f] @ g))
        internal, stored = 0.0, 0.0
        dfsph = (pressure or self.params.pressure) == "dfsph"  # an incompressible fluid stores no internal energy (3.10)
        if not dfsph:
            internal = m * float(np.sum(eos.internal_energy(rho[f], self.rho0, self.B)))
        model = self.wall_models[self.wall_model]
        if model.own_density and self.nw and not dfsph:
            stored = m * float(np.sum(model.stored_energy(rho[self.nf:], self.rho0, self.B)))
        return {"kinetic": kin, "potential": pot, "internal": internal, "walls_stored": stored,
                "total": kin + pot + internal + stored}

    def evaluate_acceleration(self) -> np.ndarray:
        """a(r^n, rho^n, v^n) with the current parameters, by particle id, without stepping."""
        if not self.grad_valid:
            self._refresh_grad()
        c = self._coefficients()
        self._prepass(c.cs_delta2, c.use_sps)
        self._forces_pass(c.nu_m, c.use_sps, c.div_v, 0.0, 0, self.stats)
        return self._by_id(self.acc)

    def _refresh_grad(self):
        """grad v of the current state into grad_v (after Verlet steps of a method that needed none)."""
        self._prepass(0.0, 0)
        # dt = 0: grad v into grad_v_n, in the current (sorted) order; the pass over particles, which _load compiled
        # already: a Verlet run then compiles no lane update pass (a part of a run's start, performance.md)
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
        self._prepass(c.cs_delta2, c.use_sps)
        self.acc.fill(0.0)
        self._update_pass(0.0, 0.0, c.delta_coeff, self.stats)  # dt = 0: v^{n+1} = v^n, nothing moves
        d, pid = self.drho.to_numpy()[: self.nf], self.pid.to_numpy()[: self.nf]
        out = np.zeros(self.n, d.dtype)
        out[pid] = d
        return out

    def fresh_velocity_gradient(self) -> np.ndarray:
        """grad v computed now from the current state (by id), for comparison with the stored, reused one."""
        c = self._coefficients()
        self._prepass(c.cs_delta2, c.use_sps)
        self.acc.fill(0.0)
        self._update_pass(0.0, 0.0, 0.0, self.stats)  # dt = 0: writes grad v of the current state into grad_v_n, moves nothing
        g, pid = self.grad_v_n.to_numpy()[: self.nf], self.pid_n.to_numpy()[: self.nf]
        out = np.zeros((self.n, self.dim, self.dim), g.dtype)
        out[pid] = g
        return out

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
