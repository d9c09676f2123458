"""The log-law wall stress at an open channel's bed (`scene.bed: log_law`; physics.md 5.3, docs/channel.md).

At the default size the first fluid layer lies at y+ of several hundred, far above the viscous sublayer, so
the bed's shear cannot come from a no-slip velocity gradient. The bed's particles are free-slip for the
viscous terms (kind WALL_SLIP, physics.md 3.6) and a smooth plane for the continuity and pressure sums, which
take the normal part of grad W only (Scene.slip_plane_axis): the bed blocks the normal motion and pushes along
nothing, and the fluid particles next to the bed feel the log law's wall stress as its only shear.

Per fluid particle a at distance y_a = x_a . n - y_bed from the bed face (n the bed's unit normal, y_bed the
face: the top edge of the bed's lattice cells) with tangential velocity u_t = v_a - (v_a . n) n (the bed is
at rest):

    smooth wall:  u_t / u* = ln(y u* / nu) / kappa + B,    kappa = 0.41, B = 5.0   (physics.md 5.3)
                  below y+ = y u*/nu = 10.8, where that meets u+ = y+, the sublayer law u_t / u* = y u* / nu
    rough wall:   u_t / u* = ln(y / k_s) / kappa + B_r,    B_r = 8.5   (Nikuradse; Nezu & Nakagawa 1993)
    tau_w = rho0 u*^2
    a_a = -(tau_w / rho0) (w(y_a) / S) u_t / |u_t| = -u*^2 (w(y_a) / S) u_t / |u_t|
    w(y) = (2 / delta) (1 - y / delta) for 0 <= y < delta, 0 beyond;  int_0^delta w dy = 1
    S = (dx^d / A) sum_b w(y_b)   over the fluid, A the bed's area (its length in 2D)

delta is a whole number of layers, delta = n dx: the fluid layers whose kernel support 2h reaches the bed's
first particle layer (spread_layers; n = 2 at h = 1.3 dx). A particle nearer the face than Y_MIN dx takes the
stress at that distance (the sublayer's u* = sqrt(u_t nu / y) has no bound as y -> 0).

Force per unit bed area: a particle carries m = rho0 dx^d, so the bed's force on the fluid per unit area is
rho0 (dx^d / A) sum_a u*_a^2 w(y_a) / S: the w-weighted mean of tau_w over the particles within delta, and tau_w
itself where they share one u* (a log-law profile), however they are layered. On the lattice, layers at
y_k = (k + 1/2) dx with 1 / dx^(d-1) particles per unit area each, S = dx sum_k w(y_k) = 1 exactly (the midpoint
rule integrates the linear w exactly), so there the weight is w itself; S keeps the force right when the layers
sit elsewhere (dynamic boundary particles hold the fluid off the bed by a gap that grows with the near-bed
noise, docs/channel.md).

The acceleration is added to the force pass's, once per step (Simulation.step), and its power enters the energy
audit as the work 'wall_stress' (physics.md 3.4.2), booked as the pair passes book theirs (passes.py): never
positive, since a_a . v_a = -u*^2 w |u_t| <= 0.
"""

import math

import numpy as np
import taichi as ti

from . import terms
from .passes import booked_work
from .scene import B_ROUGH, KAPPA, LOG_B, Y_MIN, check_roughness, log_law_crossing
NEWTON_STEPS = 8  # from the sublayer's edge the log-law iteration is monotone and converges in 4 to 5 steps
# the reductions of the kernel: m v^n . a, m a^n . a, m v^{n-1} . a (the audit, passes.py), the streamwise
# bed force sum m a_x [N], the number of particles that felt the stress, and the normalisation S
P_WS, Q_WS, R_WS, FX_WS, N_WS, S_WS = 0, 1, 2, 3, 4, 5
N_RED = 6


def spread_layers(h: float, dx: float) -> int:
    """The fluid layers (at (k + 1/2) dx) whose kernel support 2h reaches the bed's first layer (at -dx/2):
    (k + 1) dx < 2h, at least one."""
    return max(1, int(math.ceil(2.0 * h / dx - 1.0 - 1e-9)))


# ---------------------------------------------------------------- numpy (channel-stats, tests)

def bed_area(scene) -> float:
    """The open channel's bed area A = L W (3D) or its length L (2D, per metre of span)."""
    return float(scene.info["length"]) * (float(scene.info["width"]) if scene.dim == 3 else 1.0)


def friction_velocity_np(u_t, y, nu: float, k_s: float = 0.0, kappa: float = KAPPA, b: float = LOG_B):
    """u* of the wall law at tangential speed u_t >= 0 and distance y > 0 (the module's laws), elementwise."""
    u_t, y = np.broadcast_arrays(np.abs(np.asarray(u_t, float)), np.asarray(y, float))
    if k_s > 0.0:
        return u_t / (np.log(y / k_s) / kappa + B_ROUGH)  # rough wall (Nikuradse 1933)
    R = u_t * y / nu  # = y+ u+
    yc = log_law_crossing(kappa, b)
    sub = R <= yc * yc
    # log law: s = ln y+ solves s + ln(s/kappa + B) = ln R; Newton from the crossing (monotone: concave in s)
    s = np.full(R.shape, math.log(yc))
    ln_r = np.log(np.maximum(R, yc * yc))
    for _ in range(60):
        s = s - (s + np.log(s / kappa + b) - ln_r) / (1.0 + 1.0 / (s + kappa * b))
    with np.errstate(divide="ignore", invalid="ignore"):
        us_log = u_t / (s / kappa + b)
        us_sub = np.sqrt(u_t * nu / y)  # sublayer u+ = y+
    return np.where(sub, us_sub, us_log)


def weight_np(y, delta: float):
    """w(y) = (2/delta)(1 - y/delta) on [0, delta), 0 beyond; y < 0 counts as 0 [1/m]."""
    y = np.maximum(np.asarray(y, float), 0.0)
    return np.where(y < delta, 2.0 / delta * (1.0 - y / delta), 0.0)


def bed_accelerations_np(x, v, dx: float, h: float, nu: float, area: float, k_s: float = 0.0, axis: int = 1,
                         y_bed: float = 0.0):
    """a_a of the wall stress (N, d) for all the fluid's positions x and velocities v (the module's formula);
    area: the bed's A (its length in 2D)."""
    x, v = np.asarray(x, float), np.asarray(v, float)
    delta = spread_layers(h, dx) * dx
    y = x[:, axis] - y_bed
    s_norm = dx ** x.shape[1] / area * float(weight_np(y, delta).sum())
    if s_norm <= 0.0:
        return np.zeros_like(v)
    u_t = v.copy()
    u_t[:, axis] = 0.0
    ut = np.linalg.norm(u_t, axis=1)
    us = friction_velocity_np(ut, np.maximum(y, Y_MIN * dx), nu, k_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(ut > 0.0, us * us * weight_np(y, delta) / (s_norm * ut), 0.0)
    return -f[:, None] * u_t


def bed_shear_velocity(x, v, dx: float, h: float, nu: float, area: float, dim: int, k_s: float = 0.0) -> float:
    """u* of the bed's mean streamwise stress from the wall model, sqrt(-sum_a m_a a_a,x / (rho0 A)) with
    m_a / rho0 = dx^d: the friction velocity that the wall model applies to these particles."""
    a = bed_accelerations_np(x, v, dx, h, nu, area, k_s)
    tau_over_rho = -float(a[:, 0].sum()) * dx**dim / area
    return math.sqrt(tau_over_rho) if tau_over_rho > 0 else float("nan")


# ---------------------------------------------------------------- Taichi

@ti.func
def friction_velocity(u_t, y, nu, k_s):
    """u* of the wall law at tangential speed u_t >= 0 and distance y > 0: the module's smooth (k_s = 0) or
    rough law, with the sublayer u+ = y+ below the crossing (physics.md 5.3)."""
    us = 0.0
    if k_s > 0.0:
        # rough wall (Nikuradse 1933); the max keeps the smooth variant's compile free of a division by 0
        us = u_t / (ti.log(y / ti.max(k_s, 1e-30)) / ti.static(KAPPA) + ti.static(B_ROUGH))
    else:
        yc = ti.static(log_law_crossing(KAPPA, LOG_B))
        R = u_t * y / nu  # = y+ u+
        if R <= ti.static(yc * yc):
            us = ti.sqrt(u_t * nu / y)  # sublayer u+ = y+
        else:
            ln_r = ti.log(R)
            s = 0.0  # s = ln y+, from the crossing
            s += ti.static(math.log(yc))
            for _ in ti.static(range(NEWTON_STEPS)):  # s = ln y+: s + ln(s/kappa + B) = ln R (Newton)
                s -= (s + ti.log(s / ti.static(KAPPA) + ti.static(LOG_B)) - ln_r) / (
                    1.0 + 1.0 / (s + ti.static(KAPPA * LOG_B)))
            us = u_t / (s / ti.static(KAPPA) + ti.static(LOG_B))  # log law u+ = ln(y+)/kappa + B
    return us


@ti.func
def weight(y, delta):
    """w(y) = (2/delta)(1 - y/delta) on [0, delta), 0 beyond (the module's kernel weight) [1/m]."""
    yy = ti.max(y, 0.0)
    return ti.select(yy < delta, 2.0 / delta * (1.0 - yy / delta), 0.0)


@ti.data_oriented
class WallFunction:
    """The log-law bed of a Simulation: apply() adds the wall-stress acceleration of every fluid particle within
    delta of the bed to the force pass's acc, and work() books its share of the step's kinetic-energy change."""

    def __init__(self, sim, area: float, roughness: float = 0.0, axis: int = 1, y_bed: float = 0.0):
        sc = sim.scene
        self.area = float(area)  # the bed's A (its length in 2D)
        self.cell_over_area = float(sc.dx) ** sc.dim / self.area  # dx^d / A, of S
        self.dx, self.h, self.nu, self.mass = float(sc.dx), float(sc.h), float(sc.nu), float(sim.mass)
        self.k_s = check_roughness(roughness, self.dx)
        self.axis, self.y_bed = int(axis), float(y_bed)
        self.layers = spread_layers(self.h, self.dx)
        self.delta = self.layers * self.dx
        self.serial = sim.serial_light
        self.red = [sim.fields.scalar(sim.real, ()) for _ in range(N_RED)]  # the Simulation's (backend.Fields)
        self.out = np.zeros(N_RED, np.float64 if sim.real == ti.f64 else np.float32)

    def apply(self, sim) -> None:
        """a_a += the wall stress, for the fluid in its current (cell-sorted) order; the reductions into out."""
        self._apply(sim.x, sim.v, sim.v_prev, sim.acc, sim.fgrid.n_active, self.out)

    def work(self, weight: float, leapfrog: bool) -> float:
        """The step's work [J], booked as the step's other works (passes.booked_work)."""
        o = self.out
        return booked_work(weight, leapfrog, float(o[P_WS]), float(o[R_WS]), float(o[Q_WS]))

    def normalisation(self) -> float:
        """S of the last step: 1 on the lattice, below 1 where the fluid keeps off the bed."""
        return float(self.out[S_WS])

    def bed_force(self) -> float:
        """The streamwise force of the bed on the fluid in the last step, sum m a_x [N] (per metre of span in 2D)."""
        return float(self.out[FX_WS])

    @ti.kernel
    def _apply(self, x: ti.template(), v: ti.template(), v_prev: ti.template(), acc: ti.template(),
               n_active: ti.template(), out: ti.types.ndarray()):
        for k in ti.static(range(N_RED)):
            self.red[k][None] = 0.0
        ax, y_bed, delta = ti.static(self.axis), ti.static(self.y_bed), ti.static(self.delta)
        nu, k_s, y_min, m = ti.static(self.nu), ti.static(self.k_s), ti.static(Y_MIN * self.dx), ti.static(self.mass)
        ti.loop_config(serialize=self.serial)
        for a in range(n_active[None]):  # S = (dx^d / A) sum_b w(y_b)
            self.red[S_WS][None] += weight(x[a][ax] - y_bed, delta)
        s_norm = self.red[S_WS][None] * ti.static(self.cell_over_area)
        self.red[S_WS][None] = s_norm
        ti.loop_config(serialize=self.serial)
        for a in range(n_active[None]):
            y = x[a][ax] - y_bed
            if y < delta and s_norm > 0.0:
                va = v[a]
                u_t = va
                u_t[ax] = 0.0  # the tangential velocity, relative to the bed at rest
                ut = u_t.norm()
                if ut > 0.0:
                    us = friction_velocity(ut, ti.max(y, y_min), nu, k_s)
                    a_ws = -(us * us * weight(y, delta) / (s_norm * ut)) * u_t  # -(tau_w / rho0) (w / S) e_t
                    a_tot = acc[a] + a_ws
                    acc[a] = a_tot
                    # the energy audit (physics.md 3.4.2; passes.py)
                    self.red[P_WS][None] += terms.power(m, va, a_ws)
                    self.red[Q_WS][None] += terms.power(m, a_tot, a_ws)
                    self.red[R_WS][None] += terms.power(m, v_prev[a], a_ws)
                    self.red[FX_WS][None] += m * a_ws[0]
                    self.red[N_WS][None] += 1.0
        for k in ti.static(range(N_RED)):
            out[k] = self.red[k][None]
