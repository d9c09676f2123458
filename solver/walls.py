"""The wall models of physics.md 3.6, per wall particle w, from sums over its fluid neighbours f.

Adami, Hu & Adams (2012), the generalised wall:
    p_w   = [sum_f p_f W_wf + (g - a_w) . sum_f rho_f r_wf W_wf] / sum_f W_wf,  clamped at 0 (3.7)
    rho_w = rho0 (p_w / B + 1)^(1/7)
Dynamic boundary particles (Crespo et al. 2007, DualSPHysics' DBC): the wall's density follows the continuity
equation with the fluid, drho_w/dt = sum_f m_f (v_w - v_f) . grad_w W_wf, and p_w = EOS(rho_w); rho_w is kept
>= rho0 (a wall never pulls the fluid: p_w >= 0, as the Adami clamp). The wall-fluid pressure force is then the
fluid-fluid one, so the energy the walls take is stored in their density, m e(rho_w) (physics.md 3.4.2).
Both, for the viscous terms of no-slip walls:
    v_w   = 2 v_wall - sum_f v_f W_wf / sum_f W_wf
Summation walls (physics.md 3.6): the wall particle's density is the kernel sum over its fluid and wall
neighbours, rho_w = sum_b m W_wb, a function of the positions, so that its stored energy m e(rho_w) is the
potential of the fluid-wall pressure force; p_w = EOS(rho_w) clamped at 0. A dry wall has its walls' sum. Their
faces push a fluid particle within the skin s off by the potential U = k max(d_in + s, 0)^2 / 2 per unit mass.
"""
import math

import numpy as np
import taichi as ti

from . import vec
from .kernel import w_np

# the faces' contact potential of summation walls (physics.md 3.6): it acts within CONTACT_SKIN dx of a face, with
# the stiffness k = (CONTACT_FREQUENCY c0 / h)^2, so that omega dt = CONTACT_FREQUENCY cfl at the acoustic step
# (physics.md 3.6 says why not stiffer)
CONTACT_SKIN = 0.25
CONTACT_FREQUENCY = 1.0


@ti.func
def adami_pressure(sum_W, sum_pW, sum_rhorW, g_minus_a):
    """p_w from the Shepard sums over the fluid neighbours, >= 0; a wall with none gets p = 0 (Adami et al. 2012)."""
    p_w = 0.0
    if sum_W > 0.0:
        p_w = ti.max((sum_pW + g_minus_a.dot(sum_rhorW)) / sum_W, 0.0)
    return p_w


@ti.func
def dbc_density(rho_w, drho_w, dt, rho0):
    """rho_w + dt drho_w/dt, kept >= rho0 (dynamic boundary particles, Crespo et al. 2007)."""
    return ti.max(rho_w + dt * drho_w, rho0)


def solid_beyond_sum(x_wall, dx, h, interior, box_lo, box_hi, periodic):
    """sum_v W(x_w - x_v) for each wall particle w (rows of x_wall), over the lattice sites v of the solid that no
    particle holds: outside Scene.interior (the fluid's side of every wall), within 2h of w, and not a wall
    particle's site. The summation walls' own sum with it is that of a solid as thick as the kernel needs from
    every wall particle, not only from the first layer (physics.md 3.6). Sites on a periodic axis wrap into
    [box_lo, box_hi). numpy, once per load: the walls are fixed."""
    x = np.asarray(x_wall, dtype=np.float64)
    n, dim = x.shape
    if n == 0 or interior is None:
        return np.zeros(n)
    lo_i, hi_i = (np.asarray(b, dtype=np.float64) for b in interior)
    lo, hi = np.asarray(box_lo, np.float64), np.asarray(box_hi, np.float64)
    per = np.asarray(periodic, bool)
    cells = np.where(per, np.round((hi - lo) / dx), 0).astype(np.int64)  # lattice sites along a periodic axis
    origin = x[0]

    def site(p):
        k = np.round((p - origin) / dx).astype(np.int64)
        return np.where(per, np.mod(k, np.maximum(cells, 1)), k)

    span = np.int64(1) << np.int64(62 // dim)  # one int64 key per site (2^31 sites an axis in 2D, 2^20 in 3D)

    def key(k):
        out = np.zeros(k.shape[0], np.int64)
        for a in range(dim):
            out = out * span + (k[:, a] + span // 2)
        return out

    occupied = np.unique(key(site(x)))
    r = int(math.ceil(2.0 * h / dx))
    axes = np.arange(-r, r + 1)
    offsets = np.stack([g.ravel() for g in np.meshgrid(*([axes] * dim), indexing="ij")], axis=1) * dx
    w = w_np(np.linalg.norm(offsets, axis=1), h, dim)
    offsets, w = offsets[w > 0.0], w[w > 0.0]
    out = np.zeros(n)
    for i0 in range(0, n, 4096):  # in chunks of wall particles x the stencil
        p = x[i0:i0 + 4096, None, :] + offsets[None, :, :]
        p = np.where(per, lo + np.mod(p - lo, hi - lo), p)
        flat = p.reshape(-1, dim)
        inside = np.all((flat > lo_i) & (flat < hi_i), axis=1)
        free = ~np.isin(key(site(flat)), occupied) & ~inside
        out[i0:i0 + 4096] = (free.reshape(p.shape[:2]) * w[None, :]).sum(axis=1)
    return out


@ti.func
def summation_density(fluid_sum, wall_sum):
    """rho_w = sum_f m W_wf + sum_w' m W_ww': the summation density over fluid and wall particles, a function of
    the positions alone, so that the wall's stored energy m e(rho_w) is a potential of the pair force (summation
    walls, physics.md 3.6)."""
    return fluid_sum + wall_sum


@ti.func
def contact_acceleration(k, overlap, n_out: ti.template()):
    """dv_a/dt += k max(overlap, 0) n_out: the force of the potential U = k max(overlap, 0)^2 / 2 per unit mass, overlap
    = d_in + s the depth inside a wall's solid region plus the skin s, n_out the nearest face's outward normal
    (physics.md 3.6); n_out and overlap scalars or lane vectors."""
    return vec.scale(k * ti.max(overlap, 0.0), n_out)


@ti.func
def ghost_velocity(sum_W, sum_vW, v_wall):
    """v_w = 2 v_wall - sum_f v_f W_wf / sum_f W_wf (no-slip, viscous terms only); v_wall without neighbours."""
    v_g = v_wall
    if sum_W > 0.0:
        v_g = 2.0 * v_wall - sum_vW / sum_W
    return v_g


