"""Every physical term of the three methods (docs/physics.md 3.3 - 3.6, 4.2), one function each.

Notation: r_ab = r_a - r_b, v_ab = v_a - v_b, gW = grad_a W_ab = F r_ab (kernel.grad_w_factor),
V_b = m_b / rho_b, and r_dot_gW = r_ab . gW = F r^2, inv_r2e = 1 / (r^2 + 0.01 h^2).
A pair function returns the contribution of one neighbour b to particle a. Vectors are ti.Vector (the
passes over particles) or lists of lane vectors (the lane passes, lanes.py; 2D and 3D alike); solver/vec.py
has the algebra, elementwise over the lanes. So each formula below is written once, and both pass
families call it; tests/test_lanes.py checks them against each other.
"""
import taichi as ti

from . import vec

ETA2 = 0.01  # Morris et al. (1997) regulariser eta^2 = 0.01 h^2 (physics.md 3.4)


# ---------------------------------------------------------------- pair terms
@ti.func
def continuity(m_b, v_ab: ti.template(), gW: ti.template()):
    """drho_a/dt += m_b v_ab . grad_a W_ab   (physics.md 3.3; = -rho_a div v_a)"""
    return m_b * vec.dot(v_ab, gW)


@ti.func
def continuity_over_step(m_b, W_step, W_ab, v_ab: ti.template(), gW: ti.template(), dt):
    """drho_a/dt += m_b [W(r_ab + dt v_ab) - W(r_ab)] / dt, the change of W over the step's displacement (physics.md
    3.7: a wall pair under the symplectic scheme); m_b v_ab . grad_a W_ab (continuity) where dt = 0"""
    return ti.select(dt > 0.0, m_b * (W_step - W_ab) / ti.max(dt, 1e-30), m_b * vec.dot(v_ab, gW))


@ti.func
def smooth_wall_gradient(gW: ti.template(), axis: ti.template()):
    """grad_a W_ab -> (grad_a W_ab . n) n, n = e_axis the normal of a smooth plane wall b: its pressure and
    continuity terms then push and sense normally only, and the wall's tangential stress is the wall
    model's alone (physics.md 3.6, smooth slip walls; as the plane-wall boundary term of Ferrand et al. 2013)"""
    return vec.along(gW, axis)


@ti.func
def pressure(m_b, pa_r2, pb_r2, gW: ti.template()):
    """dv_a/dt += -m_b (p_a/rho_a^2 + p_b/rho_b^2) grad_a W_ab   (physics.md 3.4)"""
    return vec.scale(-m_b * (pa_r2 + pb_r2), gW)


@ti.func
def laminar(m_b, nu_m, inv_rho_sum, r_dot_gW, inv_r2e, v_ab: ti.template()):
    """dv_a/dt += m_b (mu_a + mu_b) (r_ab . gW) / (rho_a rho_b (r^2 + 0.01 h^2)) v_ab, mu = rho nu m, so
    (mu_a + mu_b) / (rho_a rho_b) = nu m (1/rho_a + 1/rho_b) = nu_m inv_rho_sum   (Morris et al. 1997, 3.4)"""
    return vec.scale(m_b * nu_m * inv_rho_sum * r_dot_gW * inv_r2e, v_ab)


@ti.func
def sps_stress(m_b, Ta_r2: ti.template(), Tb_r2: ti.template(), gW: ti.template()):
    """dv_a/dt += m_b (T_a/rho_a^2 + T_b/rho_b^2) . grad_a W_ab, T = 2 rho nu_t S   (present, physics.md 3.4)"""
    return vec.matvec(m_b, Ta_r2, Tb_r2, gW)


@ti.func
def velocity_gradient(V_b, v_ab: ti.template(), gW: ti.template()):
    """(grad v)_a^{ij} += -V_b v_ab^i (grad_a W_ab)^j   (physics.md 3.5)"""
    return vec.outer(-V_b, v_ab, gW)


@ti.func
def xsph(m_b, rho_a, rho_b, W_ab, v_ba: ti.template()):
    """dr_a/dt extra: (m_b / rho_ab) (v_b - v_a) W_ab, rho_ab = (rho_a + rho_b)/2   (Monaghan 1994, physics.md 2)"""
    return vec.scale(m_b / (0.5 * (rho_a + rho_b)) * W_ab, v_ba)


@ti.func
def density_diffusion(V_b, drho_ab, rho_h_ab, r_dot_gW, inv_r2e, coeff):
    """drho_a/dt += 2 delta h c0 V_b [(rho_a - rho_b) - rho_ab^H] (r_ab . gW) / (r^2 + 0.01 h^2),
    rho_ab^H = rho0 g . r_ab / c0^2, coeff = 2 delta h c0   (delta-SPH of Molteni & Colagrossi 2009 with the
    hydrostatic correction of Fourtakas et al. 2019, linearised; physics.md 4.2). Diffusive: r_ab . gW < 0."""
    return coeff * V_b * (drho_ab - rho_h_ab) * r_dot_gW * inv_r2e


# ---------------------------------------------------------------- the corrected kernel gradient (physics.md 4.5)
# (the passes over particles only: ti.Matrix algebra, not the lanes' tuples)
# the correction fades out where a particle's support is cut by the free surface: on a lattice with h = 1.3 dx,
# det(-A) is 0.39 (2D) / 0.29 (3D) in the surface layer, 0.90 / 0.88 one layer below, 1.02 / 0.98 in the bulk
KGC_DET_OFF, KGC_DET_FULL = 0.5, 0.85


@ti.func
def kernel_moment(V_b, r_ab, gW):
    """A_a += V_b r_ab (x) grad_a W_ab; A_a = -I where a's support is full and the particles uniform
    (Bonet & Lok 1999; physics.md 4.5)"""
    return V_b * r_ab.outer_product(gW)


@ti.func
def kernel_correction(A, dim: ti.template()):
    """L_a = beta (-A_a)^-1 + (1 - beta) I,  beta = clamp((det(-A_a) - 0.5) / (0.85 - 0.5), 0, 1): the
    corrected gradient L_a grad_a W_ab reproduces grad of a linear field exactly (sum_b V_b r_ab (x) L_a gW = -I)
    where a's support is full, and fades to grad W at a free surface, where -A_a loses rank (physics.md 4.5)"""
    eye = ti.Matrix.identity(float, dim)
    d = (-A).determinant()
    beta = ti.min(ti.max((d - KGC_DET_OFF) / (KGC_DET_FULL - KGC_DET_OFF), 0.0), 1.0)
    L = eye
    if beta > 0.0:
        L = beta * (-A).inverse() + (1.0 - beta) * eye
    return L


@ti.func
def corrected_gradient(L_a, L_b, gW):
    """~grad W_ab = (L_a + L_b) grad_a W_ab / 2: antisymmetric in a and b, so that the pair forces keep the
    momentum, and shared by the pressure force and the continuity equation, so that they keep the energy
    (physics.md 4.5). Pairs with a wall particle keep grad_a W_ab."""
    return 0.5 * (L_a + L_b) @ gW


# ---------------------------------------------------------------- per particle
@ti.func
def div_v_term(v_a: ti.template(), drho_a, inv_rho_a):
    """dv_a/dt += -v_a (div v)_a = v_a (drho_a/dt) / rho_a   (the present method's term of paper eq. 13,
    physics.md 3.4 and 3.4.1)"""
    return vec.scale(drho_a * inv_rho_a, v_a)


@ti.func
def smagorinsky(grad_v, cs_delta2, rho):
    """S = (grad v + grad v^T)/2, |S| = sqrt(2 S:S), nu_t = (C_S Delta)^2 |S|, T = 2 rho nu_t S
    (paper eq. 17 with the sign of physics.md 1, item 2; physics.md 3.5). Returns (nu_t, T)."""
    S = 0.5 * (grad_v + grad_v.transpose())
    nu_t = cs_delta2 * ti.sqrt(2.0 * (S * S).sum())
    return nu_t, 2.0 * rho * nu_t * S


# ---------------------------------------------------------------- energy audit (physics.md 3.4.2)
@ti.func
def power(m_a, v_a: ti.template(), a_k: ti.template()):
    """dE/dt of ingredient k on particle a: m_a v_a . a_a^(k)   (physics.md 3.4.2)"""
    return m_a * vec.dot(v_a, a_k)


@ti.func
def internal_energy_change(m_a, p_over_rho2: ti.template(), rho_old, rho_new):
    """m_a [e(rho_new) - e(rho_old)] = m_a int p / rho^2 drho by Simpson's rule, p_over_rho2(rho) = p / rho^2
    (exact to the fourth power of the step, and free of the round-off of e's closed form near rho0)."""
    return m_a * (rho_new - rho_old) / 6.0 * (p_over_rho2(rho_old) + 4.0 * p_over_rho2(0.5 * (rho_old + rho_new))
                                              + p_over_rho2(rho_new))


@ti.func
def internal_energy_rate(m_a, pa_r2, drho_a):
    """d(m_a e(rho_a))/dt = m_a (p_a / rho_a^2) drho_a/dt   (first law, de = p / rho^2 drho; physics.md 3.4.2)"""
    return m_a * pa_r2 * drho_a
