"""The wall models of physics.md 3.6 behind one interface: what the walls' pass (WallPass._wall_cell_state)
gathers for a wall particle, and how it turns that into the particle's density and pressure.

The pass computes, for each wall particle w of a wet wall cell, the sums over its fluid neighbours f within 2h
that the model asks for (`sums`), always with sum_f W_wf and sum_f v_f W_wf for the no-slip ghost velocity
(walls.ghost_velocity):

    "pressure"     sum_f p_f W_wf and sum_f rho_f r_wf W_wf                    (Adami et al. 2012)
    "continuity"   D = sum_f m (v_w - v_f) . grad_w W_wf, and under XSPH its part from the fluid's displacement
                   velocity, D_xs = sum_f m (-eps x^_f) . grad_w W_wf           (3.3, 3.6)

and calls the model's `state`, which returns rho_w and writes p_w and the reductions of the energy its walls
store. A model is registered by its class here (a WallModel with a `name`) and that name in schema.WALL_MODELS;
its equations are in walls.py and physics.md 3.6. A Simulation holds one instance of every model (bound to it: `sim` gives
the fields and the constants; a fresh dbc scene runs one pass of adami's). What else a model declares:

    own_density   its walls carry a density of their own: it feeds the time step's sound speed (RHO_WALL_ERR,
                  3.7), a dry wall keeps it, and it stores the energy m e_w(rho_w), `walls_stored` (3.4.2)
    written_dry   a wall cell that dries is computed once more: its dry state is not its last wet one
    fresh_start   the model whose state a fresh scene's walls start from, None for its own (dbc: adami's
                  hydrostatic extrapolation, then one pass of its own for p_w = EOS(rho_w))
    contact       the faces' contact potential acts on the fluid (walls.contact_acceleration, 3.6)
    solid_sum     its density reads each wall particle's own kernel sum over the solid (WallPass.wall_sum): the
                  wall particles' and the solid's sites beyond them (walls.solid_beyond_sum, 3.6)
"""
import numpy as np
import taichi as ti

from . import eos, terms, walls
from .passes import DE_STORED, DE_STORED_XSPH, RHO_WALL_ERR
from .schema import WALL_MODELS


class WallModel:
    """What every model has: the Simulation it serves (its fields and constants, read at compile time)."""

    contact = False
    solid_sum = False

    def __init__(self, sim):
        self.sim = sim


@ti.data_oriented
class Dbc(WallModel):
    """Dynamic boundary particles (Crespo et al. 2007): rho_w += dt D, kept >= rho0 (walls.dbc_density)."""

    name = "dbc"
    sums = ("continuity",)
    own_density = True
    written_dry = False
    fresh_start = "adami"

    @ti.func
    def pressure(self, rho):
        """p_w = EOS(rho_w) (eq. 16)."""
        return eos.pressure(rho, self.sim.rho0, self.sim.B)

    @ti.func
    def p_over_rho2(self, rho):
        """p_w / rho_w^2 (de = p / rho^2 drho of the stored energy, 3.4.2)."""
        return self.pressure(rho) / (rho * rho)

    @ti.func
    def density(self, a, sW, D, D_xs, dt_wall):
        return walls.dbc_density(self.sim.rho[a], D + D_xs, dt_wall, self.sim.rho0)

    @ti.func
    def book_stored(self, a, rho_w, D, D_xs, dt_wall, with_xs: ti.template()):
        """The change of the energy stored in the wall's density, m [e(rho_new) - e(rho_old)] (3.4.2); the XSPH
        displacement's share of it, by the ratio of the rates D_xs / (D + D_xs), is XSPH's work."""
        sim = self.sim
        de = terms.internal_energy_change(ti.static(sim.mass), self.p_over_rho2, sim.rho[a], rho_w)
        share = 0.0
        if ti.static(with_xs):
            if D + D_xs != 0.0:
                share = D_xs / (D + D_xs)
        sim.red[DE_STORED][None] += (1.0 - share) * de
        sim.red[DE_STORED_XSPH][None] += share * de

    @ti.func
    def state(self, a, sW, spW, srW, D, D_xs, dt_wall, with_xs: ti.template()):
        """rho_w of the model; writes p_w, books the stored energy's change and the compression (3.7)."""
        sim = self.sim
        rho_w = self.density(a, sW, D, D_xs, dt_wall)
        self.book_stored(a, rho_w, D, D_xs, dt_wall, with_xs)
        sim.p[a] = self.pressure(rho_w)
        ti.atomic_max(sim.red[RHO_WALL_ERR][None], rho_w / sim.rho0 - 1.0)  # compression (3.7)
        return rho_w

    def stored_energy(self, rho_w: np.ndarray, rho0: float, B: float) -> np.ndarray:
        """e_w(rho_w) [J/kg] of each wall particle (numpy, the budget's walls_stored)."""
        return eos.internal_energy(rho_w, rho0, B)


@ti.data_oriented
class Summation(Dbc):
    """Walls of summation density: rho_w = sum_f m W_wf + sum_w' m W_ww' (walls.summation_density),
    p_w = max(EOS(rho_w), 0)."""

    name = "summation"
    written_dry = True  # a dry wall has its walls' sum alone
    fresh_start = None
    contact = True  # a film under tension is held off the face by the contact potential alone (3.6)
    solid_sum = True  # rho_w includes the solid's own sum, over its particles and its sites beyond them (3.6)

    @ti.func
    def pressure(self, rho):
        """p_w = max(EOS(rho_w), 0): it never pulls (3.6)."""
        return ti.max(eos.pressure(rho, self.sim.rho0, self.sim.B), 0.0)

    @ti.func
    def density(self, a, sW, D, D_xs, dt_wall):
        return walls.summation_density(ti.static(self.sim.mass) * sW, self.sim.wall_sum[a - self.sim.nf])

    @ti.func
    def book_stored(self, a, rho_w, D, D_xs, dt_wall, with_xs: ti.template()):
        """m [e(rho_new) - e(rho_old)] (3.4.2); the displacement's part of drho_w/dt = D + D_xs over the step, at
        the step's mean p/rho^2, is XSPH's work: bounded where D + D_xs is near 0, which the ratio of the rates
        is not."""
        sim = self.sim
        m_b = ti.static(sim.mass)
        de = terms.internal_energy_change(m_b, self.p_over_rho2, sim.rho[a], rho_w)
        de_xs = 0.0
        if ti.static(with_xs):
            de_xs = m_b * 0.5 * (self.p_over_rho2(sim.rho[a]) + self.p_over_rho2(rho_w)) * dt_wall * D_xs
        sim.red[DE_STORED][None] += de - de_xs
        sim.red[DE_STORED_XSPH][None] += de_xs

    def stored_energy(self, rho_w, rho0, B):
        return eos.internal_energy(np.maximum(rho_w, rho0), rho0, B)  # p_w = 0 below rho0: e_w = 0


@ti.data_oriented
class Adami(WallModel):
    """The generalised wall of Adami, Hu & Adams (2012): p_w extrapolated from the fluid (walls.adami_pressure),
    rho_w = EOS^-1(p_w); no energy of its own."""

    name = "adami"
    sums = ("pressure",)
    own_density = False
    written_dry = True  # a dry wall has p = 0
    fresh_start = None

    @ti.func
    def state(self, a, sW, spW, srW, D, D_xs, dt_wall, with_xs: ti.template()):
        sim = self.sim
        p_w = walls.adami_pressure(sW, spW, srW, ti.Vector(sim.body))
        sim.p[a] = p_w
        return eos.density(p_w, sim.rho0, sim.B)

    def stored_energy(self, rho_w, rho0, B):
        return np.zeros_like(rho_w)


def _models() -> dict:
    """Every WallModel class of this module with a name, in the order of schema.WALL_MODELS (the names a
    configuration accepts): a class here and its name there register a model."""
    classes, todo = {}, list(WallModel.__subclasses__())
    while todo:
        cls = todo.pop(0)
        classes[cls.name] = cls
        todo += cls.__subclasses__()
    missing = [n for n in WALL_MODELS if n not in classes] + [n for n in classes if n not in WALL_MODELS]
    if missing:
        raise RuntimeError(f"wall models without a class or a name in schema.WALL_MODELS: {missing}")
    return {name: classes[name] for name in WALL_MODELS}


MODELS = _models()  # the models by name


def bound(sim) -> tuple:
    """One instance of every model, bound to sim, in the order of MODELS; a model's index is its code."""
    return tuple(cls(sim) for cls in MODELS.values())


def code(name: str) -> int:
    """A model's index in MODELS: the compile-time code the walls' pass takes."""
    return list(MODELS).index(name)
