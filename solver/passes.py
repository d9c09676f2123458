"""What the pair passes share (particle_passes.py, lanes.py): the compile-time options of the force pass, the slots
of the reductions they write into the numpy array `stats`, and the passes' coefficients."""
from dataclasses import dataclass

# bits of the force pass's compile-time options (`force_options`): the Verlet pass (physics.md 3.7) and which of
# its extra terms it sums; WITH_SPS: the SPS stress is on (the lane pass compiles it in or out, the pass
# over particles tests use_sps at run time)
ONE_PASS, WITH_GRAD, WITH_XSPH, WITH_DELTA, WITH_SPS = 1, 2, 4, 8, 16
# the pair sums (ParticlePasses._pair_sums, LanePasses._lane_sums): the forces too, not only the kinematic sums;
# of the lane pass's forces, only the inviscid part (pressure, continuity, XSPH, delta-SPH) or only the viscous
# part (laminar, SPS, grad v): the lane force pass sums them in two loops where the SPS stress or grad v is on.
# ONLY_VISCOUS in force_options: the force pass sums the viscous terms alone, in one loop (DFSPH, physics.md 3.10,
# whose pressure comes from its solves and whose density is a kernel sum)
WITH_FORCES, ONLY_INVISCID, ONLY_VISCOUS = 32, 64, 128
# the pressure force of fluid pairs with the corrected kernel gradient (physics.md 4.5; the force pass over
# particles only: with it on, a simulation with lanes runs the passes over particles)
WITH_KGC = 256
# the symplectic update's continuity of wall pairs over the step's displacement, m_b [W(r_ab + dt v_ab) - W(r_ab)] / dt
# (physics.md 3.7): v_ab . grad W at r^n drifts a particle's density at every bounce on a wall
WITH_STEP_CONTINUITY = 512

# slots of the reduction vector `stats`:
# the time step's maxima (force pass) and the divergence checks of the update
A_MAX, V_MAX, NU_MAX, RHO_ERR, CHECKSUM, N_OUT = 0, 1, 2, 3, 4, 5
# fluid particles inside a wall's solid region, and the deepest of them [m] (update)
N_IN_WALL, WALL_DEPTH = 6, 7
# the energy audit (physics.md 3.4.2): powers [W] of the viscous terms (laminar + SPS), the -v div v term, the
# walls' forces on the fluid (booked by the kick) and their share of the fluid's internal energy (update), delta-SPH
# (internal energy) and XSPH (potential energy of its displacement); and the change [J] of the energy stored
# in the walls' own density (dbc and summation walls, the walls' pass)
P_VISC, P_DIVV, P_WALL, P_WALL_IE, P_DELTA, P_XSPH, DE_STORED = 8, 9, 10, 11, 12, 13, 14
RHO_WALL_ERR = 15  # max (rho/rho0 - 1) of the wall particles (dbc and summation walls, the walls' pass; the local sound speed)
# m a_k . a of the same three (the kick): symplectic Euler's kick changes the kinetic energy by exactly
# sum_k [dt m a_k . v^n + dt^2/2 m a_k . a], a = sum_k a_k, so each term's work is booked with v^n + dt a / 2
Q_VISC, Q_DIVV, Q_WALL = 16, 17, 18
RHO_COMP = 19  # max (rho/rho0 - 1) of the fluid, its largest compression (update; the local sound speed)
# m a_k . v^{n-1} of the same three (the Verlet advance): a leapfrog step changes its chain's kinetic energy by
# 2 dt m a_k . (v^{n+1} + v^{n-1}) / 2 = 2 dt m a_k . (v^{n-1} + dt a), of which each step books half
R_VISC, R_DIVV, R_WALL = 20, 21, 22
# the change [J] of the dbc walls' stored energy that the fluid's XSPH displacement causes (walls' state kernel):
# the walls' continuity sees the velocity the fluid moves with, v + eps x^, and this share is XSPH's work
DE_STORED_XSPH = 23
# m a_k . v^n, m a_k . a and m a_k . v^{n-1} of the kernel correction's part of the pressure force (force pass with
# it on): the work continuity does not balance (physics.md 4.5)
P_KGC, Q_KGC, R_KGC = 24, 25, 26
# the largest squared displacement of a fluid particle over the step (update over particles, where the walls'
# pass skips wall particles that stay dry: Simulation.wall_skip), and the wall particles the walls' pass computed
DISP2_MAX, N_WALLS_DONE = 27, 28
# the Euler kick's share of the reversible exchange (physics.md 3.4.2): m a_p . v^n and m a_p . a of the pressure
# force between fluid particles, and the internal-energy rate m (p/rho^2) D_f of continuity between fluid
# particles (the update pass); in time-continuous form the two cancel exactly
P_PRES, Q_PRES, P_PRES_IE = 29, 30, 31
# the potential energy -m g . r that the positions' wrap across a periodic face drops [J] (the update passes, the
# Verlet advance, DFSPH's drift): the body force's work along a periodic axis, booked as the work `periodic`
DE_PERIODIC = 32
# m eps x^ . (-a_c) of the XSPH displacement against the faces' contact potential (physics.md 3.6): what it moves the
# fluid into the potential by, booked as XSPH's work and taken from the walls' (the updates, the Verlet advance,
# DFSPH's drift)
P_XSPH_CONTACT = 33
N_STATS = 34
# the reductions of the checks of step n+1 (update)
NEXT_SLOTS = (RHO_ERR, CHECKSUM, N_OUT, N_IN_WALL, WALL_DEPTH, RHO_COMP, DISP2_MAX)
# the reductions a force pass writes: the time step's maxima, and the kernel correction's powers
FORCE_SLOTS = (A_MAX, V_MAX, NU_MAX, P_KGC, Q_KGC, R_KGC)
# the powers of the terms the force pass stores per particle (a_visc, a_divv, a_wall, a_pres), which the kick books
# (ParticlePasses._book_kick): P and Q in every update, R in the Verlet advance
KICK_POWERS = (P_VISC, Q_VISC, P_DIVV, Q_DIVV, P_WALL, Q_WALL)
LEAPFROG_POWERS = (R_VISC, R_DIVV, R_WALL)
# the density-rate and XSPH powers of the update (symplectic) or of the Verlet advance, and the wraps' potential
UPDATE_POWERS = (P_WALL_IE, P_DELTA, P_XSPH, DE_PERIODIC, P_XSPH_CONTACT)
# symplectic Euler's exchange (the update pass; left at 0 on the Verlet scheme's Euler steps)
EXCHANGE_POWERS = (P_PRES, Q_PRES, P_PRES_IE)



def booked_work(weight: float, leapfrog: bool, p: float, r: float, q: float) -> float:
    """A term's share [J] of the step's kinetic-energy change, from its slots P (m a_k . v^n), R (m a_k . v^{n-1})
    and Q (m a_k . a): weight (P + weight Q / 2) for an Euler kick (weight = dt); weight (R + weight Q) for a
    leapfrog step, weight = (dt_{n-1} + dt_n) / 2, half the span of its chain (physics.md 3.4.2)."""
    return weight * ((r if leapfrog else p) + (weight if leapfrog else 0.5 * weight) * q)



@dataclass(frozen=True)
class Coefficients:
    """The passes' kernel arguments for the current parameters (Simulation._coefficients)."""

    nu_m: float  # the laminar viscosity nu with its multiplier [m^2/s] (physics.md 3.4)
    cs_delta2: float  # (C_S Delta)^2 of the Smagorinsky closure (3.5); 0 where the SPS stress is off
    use_sps: int  # 1 where the SPS stress is on (present, C_S > 0)
    div_v: int  # 1 where present's -v div v term is on (3.4.1)
    eps_xsph: float  # XSPH's eps (physics.md 2); 0 unless xsph
    delta_coeff: float  # 2 delta h c0 of delta-SPH (4.2)
    verlet: bool  # the one-pass Verlet integrator (3.7), else symplectic Euler
    force_options: int  # the Verlet force pass's compile-time bits (ONE_PASS | WITH_GRAD | WITH_XSPH | WITH_DELTA); 0
