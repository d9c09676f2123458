"""Simulation: strain rate, momentum, live parameter changes, XSPH, the reused gradient, divergence."""
import numpy as np
import pytest

from solver import DivergenceError, Params, Simulation, scene
from solver import kernel as K
from solver.errors import ConfigError
from solver.passes import NU_MAX
from solver.scene import FLUID, Scene, lattice

from conftest import random_box


def shear_scene(gamma=2.0, nx=24, ny=30, dx=0.01):
    """u = gamma y on a lattice, periodic in x, open in y, no body force."""
    x = lattice((0.0, 0.0), (nx, ny), dx)
    v = np.zeros_like(x)
    v[:, 0] = gamma * x[:, 1]
    return Scene(name="shear", dim=2, dx=dx, h=1.3 * dx, x=x, v=v, rho=np.full(len(x), 1000.0),
                 kind=np.zeros(len(x), np.int8), box_lo=(0.0, -0.05), box_hi=(nx * dx, ny * dx + 0.05),
                 periodic=(True, False), body_force=(0.0, 0.0), c0=10.0)


def test_shear_strain_rate_and_eddy_viscosity():
    """physics.md 3.5: |S| = gamma and nu_t = (C_S h)^2 gamma for u = gamma y, away from the free edges."""
    gamma, cs = 2.0, 0.1
    sc = shear_scene(gamma)
    sim = Simulation(sc, Params(method="present", cs=cs))
    s = sim.snapshot()
    y = s.x[:, 1]
    inner = (y > 2 * sc.h + 0.5 * sc.dx) & (y < 0.30 - 2 * sc.h - 0.5 * sc.dx)
    G = s.grad_v[inner]
    S = 0.5 * (G + G.transpose(0, 2, 1))
    mag = np.sqrt(2 * (S * S).sum(axis=(1, 2)))
    assert np.abs(mag / gamma - 1).max() < 0.02
    assert np.abs(G[:, 0, 1] / gamma - 1).max() < 0.02  # du/dy
    assert np.abs(s.nu_t[inner] / ((cs * sc.h) ** 2 * gamma) - 1).max() < 0.02
    # sph and xsph carry no eddy viscosity
    sim.set_method("sph")
    assert np.all(sim.snapshot().nu_t == 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["sph", "xsph", "present"])
def test_pair_forces_conserve_momentum(method):
    """Fully periodic, no gravity: total momentum is constant (pressure, laminar and SPS pair terms are
    antisymmetric). The present method's -v div v term is not a pair term and is tested apart."""
    sc = random_box()
    sim = Simulation(sc, Params(method=method, visc_mult=100.0, div_v_term=False))
    m = sc.mass
    s0 = sim.snapshot()
    P0 = m * s0.v.astype(float).sum(0)
    scale = m * np.abs(s0.v).sum()
    for _ in range(60):
        sim.step()
    P = m * sim.snapshot().v.astype(float).sum(0)
    assert np.linalg.norm(P - P0) / scale < 1e-5
    # and it moved: the test is not trivially passing
    assert np.abs(sim.snapshot().v - s0.v).max() > 1e-4


@pytest.mark.slow
def test_present_div_v_term_is_minus_v_div_v():
    """a(with term) - a(without) = -v_a (div v)_a = v_a (drho/dt)_a / rho_a (physics.md 3.4)."""
    sc = random_box(seed=5)
    sim = Simulation(sc, Params(method="present"))
    a_on = sim.evaluate_acceleration()
    sim.params.div_v_term = False
    a_off = sim.evaluate_acceleration()
    s = sim.snapshot()
    div_v = np.trace(s.grad_v, axis1=1, axis2=2)  # uniform density: D/rho = -trace(grad v)
    expected = -s.v * div_v[:, None]
    assert np.allclose(a_on - a_off, expected, atol=1e-3 * np.abs(expected).max())
    assert np.abs(expected).max() > 0.1


@pytest.mark.slow
def test_cs_and_method_changes_act_at_the_next_step():
    """The SPS acceleration scales with C_S^2; a method switch changes the next step's accelerations."""
    sc = random_box(seed=7)
    sim = Simulation(sc, Params(method="present", visc_mult=1.0, div_v_term=False))
    a = {}
    for cs in (0.0, 0.1, 0.2):
        sim.params.cs = cs
        a[cs] = sim.evaluate_acceleration()
    d1, d2 = a[0.1] - a[0.0], a[0.2] - a[0.0]
    assert np.abs(d1).max() > 1e-3
    assert np.allclose(d2, 4.0 * d1, rtol=1e-3, atol=1e-3 * np.abs(d2).max())
    # a running simulation picks the change up at its next step
    sim.params.cs = 0.1
    sim.step()
    sim.params.cs = 0.2
    expected = sim.evaluate_acceleration()
    sim.step()
    assert np.allclose(sim.snapshot().acc, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    # switching to sph: no SPS, its default 100 x viscosity
    sim.set_method("sph")
    sim.params.visc_mult = None
    a_sph = sim.evaluate_acceleration()
    sim.params.visc_mult = 100.0
    assert np.array_equal(a_sph, sim.evaluate_acceleration())
    sim.set_method("present")
    sim.params.cs = 0.0
    assert np.allclose(a_sph, sim.evaluate_acceleration(), rtol=1e-5, atol=1e-6 * np.abs(a_sph).max())


@pytest.mark.slow
def test_xsph_moves_particles_with_the_smoothed_velocity():
    """x^{n+1} - x^n = dt (v^{n+1} + eps sum_b m_b/rho_ab (v_b - v_a) W_ab) with the new velocities."""
    sc = random_box(seed=11)
    sims = {m: Simulation(sc, Params(method=m, visc_mult=100.0)) for m in ("sph", "xsph")}
    dt = 1e-4
    before = sims["sph"].snapshot()
    after = {}
    for m, sim in sims.items():
        sim.params.dt_fixed = dt
        sim.step()
        after[m] = sim.snapshot()
    assert np.array_equal(after["sph"].v, after["xsph"].v)  # XSPH leaves the momentum equation alone
    v1, x0, rho = after["sph"].v.astype(float), before.x.astype(float), before.rho.astype(float)
    L = np.asarray(sc.box_hi)
    d = x0[:, None, :] - x0[None, :, :]
    d -= L * np.round(d / L)
    W = K.w_np(np.linalg.norm(d, axis=-1), sc.h, 2)
    np.fill_diagonal(W, 0.0)
    rho_ab = 0.5 * (rho[:, None] + rho[None, :])
    corr = ((sc.mass / rho_ab * W)[:, :, None] * (v1[None, :, :] - v1[:, None, :])).sum(1)
    dx_sph = after["sph"].x - x0
    dx_xsph = after["xsph"].x - x0
    for arr in (dx_sph, dx_xsph):
        arr -= L * np.round(arr / L)
    ulp = 4 * np.finfo(np.float32).eps * L.max()  # positions are f32: a few ulps of the box size
    assert np.allclose(dx_sph, dt * v1, atol=ulp)
    assert np.allclose(dx_xsph - dx_sph, dt * 0.5 * corr, atol=ulp)
    assert dt * 0.5 * np.abs(corr).max() > 50 * ulp


@pytest.mark.slow
def test_reused_velocity_gradient_matches_the_same_step_one():
    """The SPS stress of step n+1 uses grad v from v^{n+1} at r^n; check it against grad v at r^{n+1}."""
    sc = scene.dam_break(0.008)
    sim = Simulation(sc, Params(method="present"))
    sim.advance_to(0.15)
    stored = sim.snapshot().grad_v
    fresh = sim.fresh_velocity_gradient()
    f = sc.kind == FLUID
    num = np.linalg.norm((stored - fresh)[f], axis=(1, 2))
    den = np.linalg.norm(fresh[f], axis=(1, 2))
    assert np.sqrt((num**2).mean()) / np.sqrt((den**2).mean()) < 0.01


@pytest.mark.slow
def test_divergence_is_a_typed_error_and_keeps_the_last_good_state():
    sc = scene.dam_break(0.008)
    sim = Simulation(sc, Params(method="sph"))
    sim.step()
    sim.params.dt_fixed = 30 * sim.dt_cfl  # far beyond the acoustic limit
    with pytest.raises(DivergenceError) as err:
        for _ in range(500):
            t_before, step_before = sim.t, sim.step_count
            sim.step()
    e = err.value
    assert e.step == step_before + 1 and e.t > t_before
    assert "diverged at t =" in str(e) and e.quantity in ("lost particles", "max |rho/rho0 - 1|", "fluid state",
                                                          "max |a|", "max |v|", "dt")
    s = sim.snapshot()
    assert s.t == t_before and s.step == step_before
    assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(s.v))


def _box_with_a_shot(lost_fraction):
    x = lattice((0.0, 0.0), (8, 8), 0.01)
    v = np.zeros_like(x)
    v[5] = (0.0, 400.0)  # one particle shot upwards out of the box
    sc = Scene(name="box", dim=2, dx=0.01, h=0.013, x=x, v=v, rho=np.full(len(x), 1000.0),
               kind=np.zeros(len(x), np.int8), box_lo=(0.0, 0.0), box_hi=(0.08, 0.09), periodic=(False, False),
               body_force=(0.0, 0.0), c0=10.0)
    # 1e-5 s: the shot moves 0.4 dx a step (at 1e-4 s it crossed 4 dx in one step, and its neighbours' density
    # jumped by 0.8 of rho0 in that step: a divergence before it left the box)
    return Simulation(sc, Params(method="sph", dt_fixed=1e-5), max_lost_fraction=lost_fraction)


@pytest.mark.slow
def test_a_particle_leaving_the_domain_is_taken_out_with_its_last_state():
    """It leaves the neighbour search (the grid's lost bin), keeps its last state in the snapshot with kind
    LOST, is recorded with time and place, and its energy is booked as the audit's 'lost' work."""
    sim = _box_with_a_shot(0.05)
    sim.advance_to(0.01)
    lost = sim.lost_particles()
    assert [r["id"] for r in lost] == [5] and lost[0]["position"][1] >= 0.09 and lost[0]["t"] <= 0.01
    s = sim.snapshot()
    assert s.kind[5] == scene.LOST and (s.kind == FLUID).sum() == 63 and s.x[5, 1] == pytest.approx(
        lost[0]["position"][1])
    assert int(sim.fgrid.n_active[None]) == 63
    x_then = s.x[5].copy()
    sim.advance_to(0.02)
    s2 = sim.snapshot()
    np.testing.assert_array_equal(s2.x[5], x_then)  # parked: it no longer moves
    assert all(5 not in nb for nb in sim.neighbour_lists()[:5] + sim.neighbour_lists()[6:64])
    e = sim.energy()
    assert e["works"]["lost"] < -0.9 * 0.5 * sim.mass * 400.0**2  # its kinetic energy left with it
    assert abs(e["closure"]) < 1e-3 * abs(e["works"]["lost"])


@pytest.mark.slow
def test_more_lost_particles_than_the_limit_is_a_divergence():
    sim = _box_with_a_shot(1e-3)  # 1 of 64 is above 1e-3
    with pytest.raises(DivergenceError) as err:
        sim.advance_to(0.01)
    assert err.value.quantity == "lost particles" and "particle 5 at" in str(err.value)
    assert sim.t < 0.01 and not sim.lost_particles()  # the state before the failing step


def test_bad_parameters_are_rejected_by_name():
    with pytest.raises(ConfigError, match="method = 'lbm'"):
        Params(method="lbm")
    with pytest.raises(ConfigError, match="cs = -0.1"):
        Params(cs=-0.1)
    p = Params()
    p.visc_mult = 0.0
    with pytest.raises(ConfigError, match="visc_mult"):
        p.validate()
    with pytest.raises(ConfigError, match="periodic"):
        sc = scene.periodic_box((4, 10), dx=0.01)
        Simulation(sc, Params())


def test_delta_sph_diffuses_a_density_wave_at_delta_h_c0_k2():
    """physics.md 4.2: the Molteni-Colagrossi term tends to delta h c0 lap(rho), so a wave rho' = A sin(k x)
    at rest gets drho/dt = -delta h c0 k^2 rho'; with delta = 0 the rate is zero."""
    n, dx, A, delta = 40, 0.01, 1.0, 0.1
    sc = scene.periodic_box((n, 8), dx=dx)
    k = 2 * np.pi / (n * dx)
    wave = A * np.sin(k * sc.x[:, 0])
    sc.rho = sc.rho + wave
    sim = Simulation(sc, Params(method="sph", delta_sph=delta))
    expected = -delta * sc.h * sc.c0 * k**2 * wave
    rate = sim.density_rate()
    assert np.abs(rate - expected).max() < 0.03 * np.abs(expected).max()
    sim.params.delta_sph = 0.0  # a live parameter: off at the next evaluation
    assert np.abs(sim.density_rate()).max() < 1e-6 * np.abs(expected).max()


@pytest.mark.slow
def test_delta_sph_leaves_the_hydrostatic_density_alone():
    """physics.md 4.2 with Fourtakas et al. (2019)'s correction: the density of hydrostatic equilibrium,
    rho = rho0 + rho0 g.(r - r_s)/c0^2, is not diffused, even in the truncated kernel at the free surface.
    The same profile without gravity is diffused there (the correction is what cancels it)."""
    nx, ny, dx, g, c0 = 12, 16, 0.01, 9.81, 10.0

    def column(gravity):
        x = lattice((0.0, 0.0), (nx, ny), dx)
        rho = 1000.0 + 1000.0 * g * (ny * dx - x[:, 1]) / c0**2
        return Scene(name="column", dim=2, dx=dx, h=1.3 * dx, x=x, v=np.zeros_like(x), rho=rho,
                     kind=np.zeros(len(x), np.int8), box_lo=(0.0, -0.1), box_hi=(nx * dx, ny * dx + 0.1),
                     periodic=(True, False), body_force=(0.0, -g if gravity else 0.0), c0=c0)

    scale = 2 * 0.1 * 1.3 * dx * c0 * 1000.0 * g / c0**2 / dx  # coeff x the density step per spacing / dx
    with_g = Simulation(column(True), Params(method="sph", delta_sph=0.1)).density_rate()
    without_g = Simulation(column(False), Params(method="sph", delta_sph=0.1)).density_rate()
    assert np.abs(with_g).max() < 1e-3 * scale
    assert np.abs(without_g).max() > 0.1 * scale


@pytest.mark.slow
def test_a_switch_from_present_to_sph_sets_the_eddy_viscosity_back_to_zero():
    """The pre-pass skips the fluid when the SPS stress is off, once nu_t and T are 0 again: after present
    steps, the first sph step's dt must not see present's nu_t (physics.md 3.7), nor later snapshots."""
    sim = Simulation(shear_scene(), Params(method="present", cs=0.2))
    for _ in range(3):
        sim.step()
    assert sim.stats[NU_MAX] > 0.0 and sim.snapshot().nu_t.max() > 0.0  # NU_MAX: present has eddy viscosity
    sim.set_method("sph")
    for _ in range(3):
        sim.step()
        assert sim.stats[NU_MAX] == 0.0
    assert np.all(sim.snapshot().nu_t == 0.0)
    sim.set_method("present")
    sim.step()
    assert sim.stats[NU_MAX] > 0.0


@pytest.mark.slow
def test_light_loops_serial_or_parallel_give_the_same_run(monkeypatch):
    """Below SERIAL_LIGHT_MAX_FLUID fluid particles the gather, the pre-pass, the kick and the Verlet advance run
    serially (simulation.py): the same run as with parallel loops, to rounding, over symplectic steps (the kick)
    and then Verlet steps (the advance). The compiler may round a serial loop differently (f32 Verlet: the first
    difference, 5e-10 m in x, comes after about 50 steps; at 0.01 s v differs by 4e-6 of its maximum), so the
    bound is 1e-4 of the maximum, far below a term left out."""
    import solver.simulation as S
    out = []
    for limit in (S.SERIAL_LIGHT_MAX_FLUID, 0):
        monkeypatch.setattr(S, "SERIAL_LIGHT_MAX_FLUID", limit)
        sim = Simulation(scene.dam_break(0.0073), Params(method="present", integrator="symplectic"))
        assert sim.serial_light == (limit > 0)
        sim.advance_to(0.005)
        sim.params.integrator = "verlet"
        sim.advance_to(0.01)
        out.append(sim.snapshot())
    assert out[0].step == out[1].step
    for k in ("x", "v", "rho"):
        a, b = getattr(out[0], k), getattr(out[1], k)
        assert np.abs(a - b).max() <= 1e-4 * np.abs(a).max(), k


def test_a_process_at_taichis_limit_of_field_trees_gets_a_clear_error(monkeypatch):
    """Taichi 1.7 crashes past 512 field trees in a process; a Simulation (one tree) refuses to start before."""
    from solver import backend
    import taichi as ti
    made = ti.lang.impl.get_runtime().prog.get_snode_tree_size()
    monkeypatch.setattr(backend, "MAX_FIELD_TREES", made + 1)
    with pytest.raises(RuntimeError, match="field trees"):
        Simulation(scene.dam_break(dx=0.02), Params(method="sph"))
