"""The pair terms of the three methods (physics.md 3.3 - 3.5), one function each.

Notation: r_ab = r_a - r_b, v_ab = v_a - v_b, gW = grad_a W_ab, V_b = m_b / rho_b.
Every function returns the contribution of one neighbour b to particle a. The *_coeff forms give the
scalar c of a term c gW or c v_ab; they act elementwise, so the 2D pair passes over lanes of particles
(solver/lanes.py) call them with lane vectors, and the vector forms here with scalars.
"""
import taichi as ti

ETA2 = 0.01  # Morris et al. (1997) regulariser eta^2 = 0.01 h^2 (physics.md 3.4)


@ti.func
def continuity(m_b, v_ab, gW):
    """drho_a/dt += m_b v_ab . grad_a W_ab   (physics.md 3.3; = -rho_a div v_a)"""
    return m_b * v_ab.dot(gW)


@ti.func
def pressure_coeff(m_b, pa_over_rho2, pb_over_rho2):
    """c of the pressure term c grad_a W_ab: c = -m_b (p_a/rho_a^2 + p_b/rho_b^2)   (physics.md 3.4)"""
    return -m_b * (pa_over_rho2 + pb_over_rho2)


@ti.func
def pressure(m_b, pa_over_rho2, pb_over_rho2, gW):
    """dv_a/dt += -m_b (p_a/rho_a^2 + p_b/rho_b^2) grad_a W_ab   (physics.md 3.4)"""
    return pressure_coeff(m_b, pa_over_rho2, pb_over_rho2) * gW


@ti.func
def laminar_coeff(m_b, nu_m, inv_rho_sum, r_dot_gW, inv_r2_eta2):
    """c of the laminar term c v_ab: c = m_b nu_m (1/rho_a + 1/rho_b) (r_ab . gW) / (r^2 + 0.01 h^2),
    inv_r2_eta2 = 1 / (r^2 + 0.01 h^2)   (Morris et al. 1997, physics.md 3.4)"""
    return m_b * nu_m * inv_rho_sum * r_dot_gW * inv_r2_eta2


@ti.func
def laminar(m_b, nu_m, inv_rho_sum, r_ab, r2, eta2, gW, v_ab):
    """dv_a/dt += m_b (mu_a + mu_b) (r_ab . gW) / (rho_a rho_b (r^2 + 0.01 h^2)) v_ab,
    mu = rho nu m, so (mu_a + mu_b) / (rho_a rho_b) = nu m (1/rho_a + 1/rho_b) = nu_m inv_rho_sum
    (Morris et al. 1997, physics.md 3.4)"""
    return laminar_coeff(m_b, nu_m, inv_rho_sum, r_ab.dot(gW), 1.0 / (r2 + eta2)) * v_ab


@ti.func
def sps_stress(m_b, Ta_over_rho2, Tb_over_rho2, gW):
    """dv_a/dt += m_b (T_a/rho_a^2 + T_b/rho_b^2) . grad_a W_ab, T = 2 rho nu_t S   (present, physics.md 3.4)"""
    return m_b * (Ta_over_rho2 + Tb_over_rho2) @ gW


@ti.func
def density_diffusion_lanes(V_b, drho_ab, rho_h_ab, r_dot_gW, inv_r2_eta2, coeff):
    """density_diffusion (below) from r_ab . gW and 1 / (r^2 + 0.01 h^2), elementwise   (physics.md 4.2)"""
    return coeff * V_b * (drho_ab - rho_h_ab) * r_dot_gW * inv_r2_eta2


@ti.func
def density_diffusion(V_b, drho_ab, rho_h_ab, r_ab, r2, eta2, gW, coeff):
    """drho_a/dt += 2 delta h c0 V_b [(rho_a - rho_b) - rho_ab^H] (r_ab . gW) / (r^2 + 0.01 h^2),
    rho_ab^H = rho0 g . r_ab / c0^2, coeff = 2 delta h c0   (delta-SPH of Molteni & Colagrossi 2009 with the
    hydrostatic correction of Fourtakas et al. 2019, linearised; physics.md 4.2). Diffusive: r_ab . gW < 0."""
    return density_diffusion_lanes(V_b, drho_ab, rho_h_ab, r_ab.dot(gW), 1.0 / (r2 + eta2), coeff)


@ti.func
def velocity_gradient(V_b, v_ab, gW):
    """(grad v)_a^{ij} += -V_b v_ab^i (grad_a W_ab)^j   (physics.md 3.5)"""
    return -V_b * v_ab.outer_product(gW)


@ti.func
def xsph_coeff(m_b, rho_a, rho_b, W_ab):
    """c of the XSPH term c (v_b - v_a): c = m_b W_ab / rho_ab, rho_ab = (rho_a + rho_b)/2   (physics.md 2)"""
    return m_b / (0.5 * (rho_a + rho_b)) * W_ab


@ti.func
def xsph(m_b, rho_a, rho_b, v_ba, W_ab):
    """dr_a/dt extra: sum_b (m_b / rho_ab) (v_b - v_a) W_ab, rho_ab = (rho_a + rho_b)/2   (Monaghan 1994, physics.md 2)"""
    return xsph_coeff(m_b, rho_a, rho_b, W_ab) * v_ba


@ti.func
def smagorinsky(grad_v, cs_delta2, rho):
    """S = (grad v + grad v^T)/2, |S| = sqrt(2 S:S), nu_t = (C_S Delta)^2 |S|, T = 2 rho nu_t S
    (paper eq. 17 with the sign of physics.md 1, item 2; physics.md 3.5). Returns (nu_t, T)."""
    S = 0.5 * (grad_v + grad_v.transpose())
    nu_t = cs_delta2 * ti.sqrt(2.0 * (S * S).sum())
    return nu_t, 2.0 * rho * nu_t * S
