"""The integrators (solver/integrator.py, physics.md 3.7): the standing sound wave's energy and its order, free
fall, live switches between the schemes, and the lagged delta-SPH under Verlet."""
import numpy as np
import pytest

from app.metrics import kinetic_energy
from solver import Params, Simulation, scene
from solver.eos import internal_energy
from solver.scene import Scene

from conftest import random_box


def standing_wave(integrator, steps_a_period=None, method="sph"):
    """A standing sound wave v = U sin(k x) in a periodic box (32 particles a wavelength, U = 0.01 m/s), at
    water's viscosity without density diffusion, at the adaptive dt or at a fixed one of a period /
    steps_a_period; returns the Simulation and the period."""
    n_wave, U = 32, 0.01
    k = 2 * np.pi / (n_wave * 0.01)
    sc = scene.periodic_box((n_wave, 8), dx=0.01, velocity=lambda x: np.stack([U * np.sin(k * x[:, 0]), 0 * x[:, 0]], 1))
    period = n_wave * sc.dx / sc.c0
    dt_fixed = None if steps_a_period is None else period / steps_a_period
    return Simulation(sc, Params(method=method, visc_mult=1.0, delta_sph=0.0, integrator=integrator,
                                 dt_fixed=dt_fixed)), period


@pytest.mark.slow
@pytest.mark.parametrize("method", ["sph", "xsph", "present"])
@pytest.mark.parametrize("integrator", ["symplectic", "verlet"])
def test_a_standing_sound_wave_conserves_energy(method, integrator):
    """v = U sin(k x) in a periodic box, without density diffusion: the energy swings between kinetic and Tait
    internal energy (3.2 - 3.4), and both schemes (3.7) bring the total back at whole periods. Measured at 32
    particles a wavelength, U = 0.01 m/s (100 steps a period): within a period the symplectic total swings by
    +-3 % (symplectic Euler's energy error), at t = 2T it is back within 1e-4 (sph 8e-6, present -1e-4: its
    -v div v is not a pair term). A force a += 0.5 v would add 6.6 % by 2T; a density rate scaled by 1.05
    moves the period. The Verlet scheme (3.7), with an Euler step every 40 steps and the
    steps shortened to land on the outputs, is off by -0.09 % at T, -0.12 % at 2T, -0.24 % at 4T (sph; +0.56,
    +0.58 and +1.2 % with its Euler step in forward Euler)."""
    sim, period = standing_wave(integrator, method=method)
    sc = sim.scene

    def energies():
        s = sim.snapshot()
        return kinetic_energy(s, sc.mass), sc.mass * internal_energy(s.rho.astype(np.float64), sc.rho0, sc.B).sum()

    e0 = sum(energies())
    kinetic = []
    for i in range(1, 41):
        sim.advance_to(i * period / 20)
        kinetic.append(energies()[0])
        if i % 20 == 0:
            assert abs(sum(energies()) / e0 - 1) < (1e-3 if integrator == "symplectic" else 2e-3)
    assert min(kinetic) < 0.01 * e0  # at quarter periods all of it is internal energy


@pytest.mark.slow
@pytest.mark.parametrize("integrator,order", [("symplectic", 1), ("verlet", 2)])
def test_the_integrators_energy_error_shrinks_at_their_order(integrator, order):
    """Over one period of the standing wave, the largest energy error E - E0 halves (symplectic Euler, first
    order) or falls fourfold (the Verlet scheme, second order) when dt halves (physics.md 3.4.2, 3.7). Symplectic
    Euler's error is its exchange between fluid particles, booked as the work 'integrator': the closure stays
    within 1e-4 of E0 while the error is 3 - 7 %. The Verlet scheme's stays in the closure. Measured at 50 and
    100 steps a period: symplectic 6.7e-2 / 3.2e-2, Verlet 1.6e-2 / 4.0e-3."""
    errors = []
    for steps in (50, 100):
        sim, _ = standing_wave(integrator, steps)
        worst, worst_closure = 0.0, 0.0
        for _ in range(steps):
            sim.step()
            e = sim.energy()
            worst = max(worst, abs(e["total"] - e["total_0"]))
            worst_closure = max(worst_closure, abs(e["closure"]))
            if integrator == "symplectic":
                assert abs(e["works"]["integrator"] - (e["total"] - e["total_0"])) < 1e-4 * e["total_0"]
        errors.append(worst / e["total_0"])
        assert worst_closure / e["total_0"] < (1e-4 if integrator == "symplectic" else 1.1 * errors[-1])
    assert 0.8 * 2 ** order < errors[0] / errors[1] < 1.25 * 2 ** order


def free_particles(n=3, g=-9.81):
    """Particles far apart (no neighbours) in a large box: each falls freely under g."""
    x = np.array([[0.1 + 0.2 * i, 0.9] for i in range(n)])
    v = np.tile([0.3, 0.5], (n, 1))
    return Scene(name="free", dim=2, dx=0.01, h=0.013, x=x, v=v, rho=np.full(n, 1000.0), kind=np.zeros(n, np.int8),
                 box_lo=(0.0, 0.0), box_hi=(1.0, 1.0), periodic=(False, False), body_force=(0.0, g), c0=10.0)


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["symplectic", "verlet"])
def test_integrators_on_free_fall(integrator):
    """physics.md 3.7 on a constant acceleration g from v0: Verlet (Euler first step) gives v = v0 + g t and
    r = r0 + v0 t + g t^2 / 2 exactly; symplectic Euler gives the same v and r displaced by g dt t / 2."""
    dt, n, g = 1e-3, 100, -9.81
    sc = free_particles(g=g)
    sim = Simulation(sc, Params(method="sph", integrator=integrator, dt_fixed=dt))
    for _ in range(n):
        sim.step()
    t = n * dt
    s = sim.snapshot()
    np.testing.assert_allclose(s.v[:, 1], 0.5 + g * t, rtol=1e-5)
    y_exact = 0.9 + 0.5 * t + 0.5 * g * t * t
    offset = 0.0 if integrator == "verlet" else 0.5 * g * dt * t
    np.testing.assert_allclose(s.x[:, 1], y_exact + offset, atol=2e-6)
    np.testing.assert_allclose(s.x[:, 0], sc.x[:, 0] + 0.3 * t, atol=2e-6)


@pytest.mark.slow
def test_verlet_can_be_switched_on_between_steps():
    """A live switch: symplectic steps, then Verlet (which restarts with an Euler step), still exact in v."""
    dt, g = 1e-3, -9.81
    sim = Simulation(free_particles(g=g), Params(method="sph", dt_fixed=dt, integrator="symplectic"))
    for _ in range(10):
        sim.step()
    sim.params.integrator = "verlet"
    for _ in range(50):
        sim.step()
    np.testing.assert_allclose(sim.snapshot().v[:, 1], 0.5 + g * 60 * dt, rtol=1e-5)
    assert sim.verlet_steps == 50 % 40  # Euler at its first step and again 40 steps later


@pytest.mark.slow
def test_verlet_switch_to_present_uses_a_fresh_gradient():
    """Verlet steps of sph skip grad v; the first present step after a switch recomputes it, so it equals a
    step taken from the same state with grad v computed independently, and differs from one with the stale grad v."""
    p = dict(method="sph", visc_mult=100.0, integrator="verlet")
    a = Simulation(random_box(), Params(**p))
    for _ in range(5):
        a.step()
    assert not a.grad_valid
    st = a.state()
    v0 = np.empty_like(st["v"])
    v0[st["pid"]] = st["v"]  # by id
    a.set_method("present")
    a.params.cs = 0.5  # a strong SPS stress, so a stale gradient shows
    a.step()
    q = {**p, "method": "present", "cs": 0.5}

    sim = Simulation(random_box(), Params(**q))  # steps from st, loaded anew each time

    def present_step(grad_internal):
        sim.load_state({**st, "grad_v": grad_internal, "grad_valid": True})
        sim.step()
        return sim.snapshot().v - v0  # the velocity change of the step, by id

    sim.load_state(st)
    fresh = sim.fresh_velocity_gradient()[st["pid"]]  # by id -> the state's internal order
    v_fresh, v_stale = present_step(fresh), present_step(st["grad_v"])
    v_a = a.snapshot().v - v0
    np.testing.assert_allclose(v_a, v_fresh, rtol=1e-4, atol=1e-6 * np.abs(v_a).max())
    assert np.abs(v_a - v_stale).max() > 1e-2 * np.abs(v_a).max()


@pytest.mark.slow
def test_verlet_with_delta_sph_damps_density_noise_like_symplectic():
    """integrator.py: leapfrogging the delta-SPH diffusion is unstable (this box diverged at step 754); lagged,
    it damps 1e-3 density noise in a periodic box at rest as the symplectic scheme does (both 1.9e-4 after
    250 steps, 2.6e-5 after 2,000)."""
    err = {}
    for integrator in ("symplectic", "verlet"):
        sc = scene.periodic_box((40, 40), dx=0.01)
        sc.rho[:] = 1000.0 * (1 + 1e-3 * np.random.default_rng(0).standard_normal(len(sc.rho)))
        sim = Simulation(sc, Params(method="sph", visc_mult=1.0, delta_sph=0.1, integrator=integrator))
        for _ in range(1000):
            sim.step()
        err[integrator] = np.abs(sim.snapshot().rho / 1000.0 - 1).max()
    assert err["verlet"] < 2e-4 and err["symplectic"] < 2e-4
    assert abs(err["verlet"] / err["symplectic"] - 1) < 0.2


def _drop_on_the_bed(dt_fixed, t_end):
    """One fluid particle of the tank at rest (7.3 mm, summation walls, sph at water's viscosity, symplectic),
    dropped from 6.5 dx onto the bed; its (y, v_y, rho) every 1.2 ms and the run."""
    import dataclasses
    dx = 0.0073
    sc = scene.tank_at_rest(dx, walls="summation")
    f, w = np.where(sc.kind == 0)[0], np.where(sc.kind != 0)[0]
    a = f[np.argmin(np.abs(sc.x[f, 0] - sc.info["tank_length"] / 2) + np.abs(sc.x[f, 1] - 6.5 * dx))]
    keep = np.concatenate([[a], w])
    sc = dataclasses.replace(sc, x=sc.x[keep].copy(), v=np.zeros_like(sc.x[keep]), rho=np.full(len(keep), sc.rho0),
                             kind=sc.kind[keep])
    sim = Simulation(sc, Params(method="sph", visc_mult=1.0, integrator="symplectic", dt_fixed=dt_fixed))
    rows = []
    for k in range(1, int(round(t_end / 0.0012)) + 1):
        sim.advance_to(0.0012 * k)
        s = sim.snapshot()
        rows.append((s.x[s.fluid][0, 1] / dx, s.v[s.fluid][0, 1], s.rho[s.fluid][0] / sc.rho0))
    return np.array(rows), sim


@pytest.mark.slow
def test_a_particle_bouncing_on_a_wall_keeps_its_density_and_energy_under_symplectic_euler():
    """The symplectic update takes a wall pair's continuity as the kernel's change over the step's displacement
    (physics.md 3.7). With m v_ab . grad W at r^n instead, the particle's density fell at every bounce (0.9979,
    0.9959, 0.9937, 0.9916 rho0 at the first four apexes, first order in dt) and the run lost energy, booked as
    the walls' work (-14 % of E0 in 2 s). Measured now: rho0 at every apex, the apex at 6.50 dx, the walls' work
    -2e-5 of E0."""
    rows, sim = _drop_on_the_bed(1.2e-4, 0.8)
    y, vy, rho = rows.T
    apex = np.where((vy[:-1] > 0) & (vy[1:] <= 0))[0]
    assert len(apex) >= 3  # it bounced
    assert np.abs(rho[apex] - 1.0).max() < 5e-4
    assert np.abs(y[apex] - 6.5).max() < 0.05
    e = sim.energy()
    assert abs(e["works"]["walls"]) < 1e-3 * abs(e["total_0"])
    assert abs(e["total"] - e["total_0"]) < 2e-3 * abs(e["total_0"])
    assert abs(e["closure"]) < 1e-3 * abs(e["total_0"])


def test_divergence_free_dt_takes_the_tightest_of_its_limits():
    """physics.md 3.10: dt = min(dfsph_cfl h / (v_max + dt_last a_max), 0.25 sqrt(h / a_max), 0.125 h^2 / nu_max,
    dt_longest); no sound speed enters."""
    from solver.integrator import divergence_free_dt
    h = 0.01
    assert divergence_free_dt(h, 0.4, 2.0, 0.0, 0.0, 1e-3, 1.0) == pytest.approx(0.4 * h / 2.0)
    assert divergence_free_dt(h, 0.4, 2.0, 100.0, 0.0, 1e-2, 1.0) == pytest.approx(0.4 * h / 3.0)  # v + dt_last a
    assert divergence_free_dt(h, 0.4, 0.0, 1e6, 0.0, 0.0, 1.0) == pytest.approx(0.25 * (h / 1e6) ** 0.5)
    assert divergence_free_dt(h, 0.4, 0.0, 0.0, 1.0, 0.0, 1.0) == pytest.approx(0.125 * h * h)
    assert divergence_free_dt(h, 0.4, 0.0, 0.0, 0.0, 0.0, 2e-3) == 2e-3  # at rest: the longest step
