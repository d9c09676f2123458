"""The energy audit of physics.md 3.4.2: the cumulative works of the non-conservative ingredients, and of the
symplectic scheme's time integrator, booked every step from the powers the passes sum next to the terms (the
slots of passes.py).

A step books, with `weight` the seconds of a rate it stands for (dt for an Euler kick; half the leapfrog's span
dt_{n-1} + dt_n for a Verlet step, whose two interleaved chains alternate):

    viscous, div_v, walls' force, kernel_correction   passes.booked_work of their P, R and Q slots (the kick's
                                                      exact kinetic-energy change, physics.md 3.4.2)
    integrator  symplectic Euler's steps only: dt m a_p . (v^n + dt a / 2) of the pressure force between fluid
                particles + dt m (p/rho^2) D_f of continuity between fluid particles (the trapezoid rule): the
                two cancel in time-continuous form, so their sum is the energy the scheme's discrete exchange
                creates or destroys. The Verlet scheme's two chains give its exchange error no share per step:
                it stays in the closure (second order in dt)
    walls      + weight m (p/rho^2) (drho/dt)_walls   (their share of the fluid's internal energy)
               + the change of the energy stored in the walls' own density (DE_STORED, wall_models.py)
    delta_sph  weight m (p/rho^2) (drho/dt)_diffusion
    xsph       dt m eps x^ . (-g)                     (the positions move by dt) + its share of the stored energy
    wall_stress  the log-law bed's (solver/wall_function.py)
    periodic   -m g . (r - r_free) of the particles that a step wraps across a periodic face (DE_PERIODIC): the
               body force's work along that axis, which the potential -m g . r of the wrapped positions drops
    projection   DFSPH only (physics.md 3.10): the pressure solves' work, the density solve's share of the kick
                 and the divergence solve's change of the kinetic energy; there the integrator is symplectic Euler's
                 gravity mismatch, m dt g . (v^n - v^{n+1}) / 2 (solver/dfsph.py)

`lost` is booked where a particle leaves (Simulation._take_out_lost).
"""
from .passes import (DE_PERIODIC, DE_STORED, DE_STORED_XSPH, P_DELTA, P_DIVV, P_KGC, P_PRES, P_PRES_IE, P_VISC, P_WALL,
                     P_WALL_IE, P_XSPH, P_XSPH_CONTACT, Q_DIVV, Q_KGC, Q_PRES, Q_VISC, Q_WALL, R_DIVV, R_KGC, R_VISC,
                     R_WALL, booked_work)

# the energy audit's works (physics.md 3.4.2); wall_stress: the log-law bed's (solver/wall_function.py)
# integrator: the time integrator's share of the pressure-continuity exchange between fluid particles (WCSPH), or
# its gravity mismatch (DFSPH); projection: the work of DFSPH's pressure solves; periodic: the body force's work
# along a periodic axis, the potential -m g . r that a particle's wrap across the face drops (physics.md 3.8)
WORKS = ("viscous", "div_v", "walls", "delta_sph", "xsph", "lost", "wall_stress", "kernel_correction", "integrator",
         "projection", "periodic")
# the kick's works from the force pass's slots (m a_k . v^n, m a_k . v^{n-1}, m a_k . a), in this order
KICK_SLOTS = ((P_VISC, R_VISC, Q_VISC), (P_DIVV, R_DIVV, Q_DIVV), (P_WALL, R_WALL, Q_WALL), (P_KGC, R_KGC, Q_KGC))


class EnergyAudit:
    """The cumulative works [J] of a Simulation's run (works, by WORKS' names)."""

    def __init__(self):
        self.works = {k: 0.0 for k in WORKS}

    @staticmethod
    def kick(stats, weight: float, leapfrog: bool) -> tuple:
        """The step's kick works of viscous, div_v, the walls' force and the kernel correction (KICK_SLOTS)."""
        return tuple(booked_work(weight, leapfrog, float(stats[p]), float(stats[r]), float(stats[q]))
                     for p, r, q in KICK_SLOTS)

    def book(self, stats, kick: tuple, weight: float, dt: float, leapfrog: bool, kernel_correction: bool,
             xsph_on: bool, wall_fn=None, symplectic: bool = False) -> None:
        """A step's works into the totals, once the walls' pass has written the stored energy's change.
        symplectic: the step was symplectic Euler, whose kick's exchange error is the work 'integrator'."""
        de_stored = float(stats[DE_STORED])
        de_stored_xsph = float(stats[DE_STORED_XSPH]) if xsph_on else 0.0
        self._book_shared(stats, kick, dt, xsph_on, (weight * float(stats[P_WALL_IE]), de_stored), de_stored_xsph)
        w = self.works
        w["delta_sph"] += weight * float(stats[P_DELTA])
        if kernel_correction:
            w["kernel_correction"] += kick[3]
        if symplectic:  # its kick's exchange between fluid particles (the update pass)
            w["integrator"] += booked_work(dt, False, float(stats[P_PRES]), 0.0, float(stats[Q_PRES])) \
                + dt * float(stats[P_PRES_IE])
        if wall_fn is not None:
            w["wall_stress"] += wall_fn.work(weight, leapfrog)

    def book_dfsph(self, stats, kick: tuple, dt: float, projection: float, gravity: float, xsph_on: bool,
                   wall_fn=None) -> None:
        """A DFSPH step's works (physics.md 3.10): the kick's terms (booked at v^n + dt a / 2 by the drift), the
        pressure solves' work, the gravity mismatch of the drift as the integrator's, XSPH's potential energy."""
        self._book_shared(stats, kick, dt, xsph_on, (), 0.0)
        w = self.works
        w["projection"] += projection
        w["integrator"] += gravity
        if wall_fn is not None:
            w["wall_stress"] += wall_fn.work(dt, False)

    def _book_shared(self, stats, kick: tuple, dt: float, xsph_on: bool, walls_rest: tuple, xsph_rest: float):
        """What both schemes book alike: viscous and div_v from the kick; the walls' kick with walls_rest (their
        share of the internal energy, the energy they store); XSPH's potential energy over the positions' move by
        dt with xsph_rest (the dbc walls' stored energy it causes); the wraps' potential. The XSPH displacement's
        share of the faces' contact potential is XSPH's work, not the walls' (physics.md 3.6)."""
        w = self.works
        w["viscous"] += kick[0]
        w["div_v"] += kick[1]
        xsph_contact = dt * float(stats[P_XSPH_CONTACT]) if xsph_on else 0.0
        walls = kick[2]
        for part in walls_rest:
            walls += part
        w["walls"] += walls - xsph_contact
        w["xsph"] += (dt * float(stats[P_XSPH]) + xsph_rest + xsph_contact) if xsph_on else 0.0
        w["periodic"] += float(stats[DE_PERIODIC])
