"""The pair terms of physics.md 3.3 - 3.4 against analytic values on waves in a fully periodic box.

Continuity and pressure: a plane wave along x (last test). The viscous terms: a shear wave
u = (U sin(k y), 0), uniform density (so p = 0 and div v = 0):
- laminar (Morris et al. 1997): a_x = m nu d2u/dy2 = -m nu k^2 U sin(k y);
- SPS stress (present): a_x = div(2 nu_t S)_x = d/dy (nu_t du/dy), nu_t = (C_S h)^2 |du/dy|,
  so a_x = (C_S h)^2 d/dy(|u'| u') = -2 (C_S h)^2 U^2 k^3 |cos(k y)| sin(k y).
"""
import numpy as np
import pytest

from solver import Params, Simulation, scene

DX, U, NX = 0.01, 1.0, 8  # 8 columns: the periodic x axis must hold 3 x 2h


def sine_wave(counts, along):
    """u_x = U sin(k x_along) on a periodic lattice, one wavelength over the `along` axis; returns (scene, k)."""
    k = 2 * np.pi / (counts[along] * DX)
    sc = scene.periodic_box(counts, dx=DX, velocity=lambda x: np.stack([U * np.sin(k * x[:, along]), 0 * x[:, 0]], 1))
    return sc, k


def shear_wave(ny):
    return sine_wave((NX, ny), along=1)


def laminar_error(ny, m=100.0):
    sc, k = shear_wave(ny)
    sim = Simulation(sc, Params(method="sph", visc_mult=m))
    a, y = sim.evaluate_acceleration(), sim.snapshot().x[:, 1]
    amp = m * sc.nu * k**2 * U
    return np.abs(a[:, 0] + amp * np.sin(k * y)).max() / amp, np.abs(a[:, 1]).max() / amp


@pytest.mark.slow
def test_laminar_term_is_nu_times_the_laplacian_to_second_order():
    """Measured: 2.07 % of the amplitude at 16 particles a wavelength (k h = 0.51), 0.54 % at 32."""
    coarse, _ = laminar_error(16)
    fine, across = laminar_error(32)
    assert fine < 0.01 and across < 1e-5
    assert coarse / fine > 3.0  # second order: 4 for an error ~ (k h)^2


@pytest.mark.slow
def test_sps_stress_divergence_matches_the_smagorinsky_shear_wave():
    """present minus present at C_S = 0 is the SPS acceleration alone (div v = 0 here, so -v div v is 0).
    Measured at 64 particles a wavelength (k h = 0.13): 1.6 % above the analytic amplitude in a least-squares
    fit, 0.8 % at most where |cos(k y)| > 0.3 (near cos = 0 the kink of |u'| is smoothed over 2h). The lattice
    itself sets part of that: its SPH du/dy of a linear shear is 1.0105 gamma, and the term is cubic in it.
    Delta = dx instead of h would be 41 % low, a missing factor 2 in T 50 %."""
    cs = 0.1
    sc, k = shear_wave(64)
    sim = Simulation(sc, Params(method="present", visc_mult=100.0, cs=cs))
    a_on = sim.evaluate_acceleration()
    sim.params.cs = 0.0
    a_sps = a_on - sim.evaluate_acceleration()
    y = sim.snapshot().x[:, 1]
    amp = 2 * (cs * sc.h) ** 2 * U**2 * k**3
    expected = -amp * np.abs(np.cos(k * y)) * np.sin(k * y)
    fit = (a_sps[:, 0] * expected).sum() / (expected**2).sum()
    away = np.abs(np.cos(k * y)) > 0.3
    assert fit == pytest.approx(1.0, abs=0.03)
    assert np.abs(a_sps[away, 0] - expected[away]).max() < 0.02 * amp
    assert np.abs(a_sps[:, 1]).max() < 1e-3 * amp


@pytest.mark.slow
def test_continuity_and_pressure_terms_of_a_plane_wave():
    """v = (U sin(k x), 0) gives drho/dt = -rho0 U k cos(k x) (physics.md 3.3); rho = rho0 (1 + e sin(k x)) gives
    a_x = -(dp/dx) / rho with p from Tait (3.2, 3.4). Largest error, as a share of the amplitude, at 16 / 32 / 64
    particles a wavelength (k h = 0.51 / 0.26 / 0.13): continuity 3.1 / 0.01 / 0.79 %, pressure 3.2 / 0.16 / 0.84 %.
    Two errors of opposite sign: the kernel's smoothing, ~ (k h)^2, and the lattice's, whose SPH gradient of a
    linear field is 1.0105 x the exact one at h = 1.3 dx (they cancel near 32). Tested at 64."""
    ny, n_wave, e = 8, 64, 1e-3
    sc, k = sine_wave((n_wave, ny), along=0)
    sim = Simulation(sc, Params(method="sph"))
    x = sim.snapshot().x[:, 0]
    amp = sc.rho0 * U * k
    drho = sim.density_rate()
    assert np.abs(drho + amp * np.cos(k * x)).max() < 0.015 * amp

    still = scene.periodic_box((n_wave, ny), dx=DX)
    still.rho[:] = still.rho0 * (1 + e * np.sin(k * still.x[:, 0]))
    sim = Simulation(still, Params(method="sph"))
    a, x = sim.evaluate_acceleration(), sim.snapshot().x[:, 0]
    rho = still.rho0 * (1 + e * np.sin(k * x))
    dp_drho = 7 * still.B / still.rho0 * (rho / still.rho0) ** 6  # d/drho of B [(rho/rho0)^7 - 1]
    expected = -dp_drho * still.rho0 * e * k * np.cos(k * x) / rho
    scale = np.abs(expected).max()
    assert np.abs(a[:, 0] - expected).max() < 0.015 * scale
    assert np.abs(a[:, 1]).max() < 1e-4 * scale


# ---------------------------------------------------------------- the corrected kernel gradient (physics.md 4.5)
def _moments(sim):
    """A_a = sum_b V_b r_ab (x) grad_a W_ab of every particle (by id) in numpy, from the solver's neighbour lists."""
    from solver.kernel import dw_np
    s = sim.snapshot()
    L_box = np.asarray(sim.scene.box_hi) - np.asarray(sim.scene.box_lo)
    A = np.zeros((len(s.x), sim.dim, sim.dim))
    for a, nb in enumerate(sim.neighbour_lists()):
        nb = nb[nb != a]
        r = s.x[a] - s.x[nb]
        r -= L_box * np.round(r / L_box)  # minimum image (every axis periodic)
        d = np.linalg.norm(r, axis=1)
        gW = (dw_np(d, sim.h, sim.dim) / d)[:, None] * r
        A[a] = np.einsum("b,bi,bj->ij", sim.mass / s.rho[nb], r, gW)
    return A


@pytest.mark.parametrize("dim", [2, 3])
def test_the_corrected_gradient_is_exact_for_a_linear_field(dim):
    """On a jittered periodic lattice (0.25 dx) every support is full and L_a = beta (-A_a)^-1 + (1 - beta) I,
    beta = clamp((det(-A_a) - 0.5) / 0.35, 0, 1); where beta = 1, sum_b V_b r_ab (x) L_a grad W_ab = -I: the
    corrected gradient of a linear field is exact (the plain sums are off by up to 20 % of I here)."""
    from solver.terms import KGC_DET_FULL, KGC_DET_OFF
    counts = (10, 10) if dim == 2 else (8, 8, 8)
    sim = Simulation(scene.periodic_box(counts, dx=DX, jitter=0.25, seed=3), Params(kernel_correction=True))
    A = _moments(sim)
    L = sim._by_id(sim.L).astype(np.float64)
    beta = np.clip((np.linalg.det(-A) - KGC_DET_OFF) / (KGC_DET_FULL - KGC_DET_OFF), 0.0, 1.0)
    expected = beta[:, None, None] * np.linalg.inv(-A) + (1.0 - beta[:, None, None]) * np.eye(dim)
    assert np.abs(A + np.eye(dim)).max() > 0.05  # the plain kernel gradient is not exact here
    assert np.allclose(L, expected, atol=2e-5)
    whole = beta == 1.0
    assert whole.sum() > 0.5 * len(beta)
    assert np.allclose(np.einsum("aij,ajk->aik", A[whole], np.transpose(L[whole], (0, 2, 1))), -np.eye(dim), atol=2e-5)


def test_the_correction_fades_out_where_the_support_is_cut():
    """The surface layer of a tank away from its side walls (det(-A) = 0.39) keeps grad W: L = I; a particle
    three layers down and away from the walls has the whole correction, that of the square lattice."""
    sc = scene.tank_at_rest(0.02)
    sim = Simulation(sc, Params(kernel_correction=True))
    s = sim.snapshot()
    L = sim._by_id(sim.L)
    f = s.fluid
    inner = f & (s.x[:, 0] > s.x[f, 0].min() + 3 * sc.dx) & (s.x[:, 0] < s.x[f, 0].max() - 3 * sc.dx)
    top = inner & (s.x[:, 1] > s.x[f, 1].max() - 0.5 * sc.dx)  # away from the side walls
    deep = inner & (s.x[:, 1] < s.x[f, 1].max() - 2.5 * sc.dx) & (s.x[:, 1] > 3 * sc.dx)
    assert top.sum() > 5 and deep.sum() > 5
    assert np.allclose(L[top], np.eye(2), atol=1e-6)
    # the square lattice's -A = 1.0105 I (h = 1.3 dx), less the hydrostatic compression's share of V_b = m / rho_b
    assert np.allclose(L[deep], np.eye(2) / 1.0105, atol=0.01) and np.abs(L[deep][:, 0, 1]).max() < 1e-5


def _shear_wave_amplitude(kernel_correction, t_end=1.0, excess=1e-3):
    """u_x = U sin(k y) in a periodic box under a uniform pressure (rho = rho0 (1 + excess): p = 100 Pa),
    inviscid but for water's viscosity and without SPS: the amplitude of the sin(k y) mode at t_end over U."""
    U = 0.05
    sc, k = sine_wave((NX, 32), along=1)
    sc.v *= U
    sc.rho[:] = sc.rho0 * (1.0 + excess)
    sim = Simulation(sc, Params(method="sph", visc_mult=1.0, delta_sph=0.0, kernel_correction=kernel_correction))
    sim.advance_to(t_end)
    s = sim.snapshot()
    return float(2.0 * np.mean(s.v[:, 0] * np.sin(k * s.x[:, 1]))) / U


def test_a_pressurised_lattice_holds_a_shear_wave_only_with_the_corrected_gradient():
    """The continuum keeps the wave: viscous decay exp(-nu k^2 t) = 0.9996 at 1 s. With grad W the lattice under
    100 Pa resists the shear like an elastic solid (its pressure stress 2 p A_xy grows with the shear strain;
    A_xy = 0.07 gamma at h = 1.3 dx) and the wave falls to 0.57 of its amplitude in 1 s; with L grad W in the
    pressure force it keeps 0.994 (measured; the same sums in another order of the float32 additions gave 0.990,
    so the bound, 0.95, leaves room for rounding and none for the plain gradient's 0.57)."""
    assert _shear_wave_amplitude(True) > 0.95
    assert _shear_wave_amplitude(False) < 0.7
