"""Generalised wall boundary of Adami, Hu & Adams (2012), physics.md 3.6.

    p_w   = [sum_f p_f W_wf + (g - a_w) . sum_f rho_f r_wf W_wf] / sum_f W_wf,  clamped at 0 (3.7)
    rho_w = rho0 (p_w / B + 1)^(1/7)
    v_w   = 2 v_wall - sum_f v_f W_wf / sum_f W_wf         (no-slip, viscous term only)
"""
import taichi as ti

from . import eos


@ti.func
def wall_state(sum_W, sum_pW, sum_rhorW, sum_vW, g_minus_a, v_wall, rho0, B):
    """(p_w, rho_w, v_ghost) from the Shepard sums over fluid neighbours; a wall with none gets p = 0."""
    p_w = 0.0
    v_g = v_wall
    if sum_W > 0.0:
        p_w = ti.max((sum_pW + g_minus_a.dot(sum_rhorW)) / sum_W, 0.0)
        v_g = 2.0 * v_wall - sum_vW / sum_W
    return p_w, eos.density(p_w, rho0, B), v_g
