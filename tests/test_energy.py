"""The energy audit (physics.md 3.4.2): E = kinetic + potential + internal (+ the energy stored in dbc walls)
changes only by the works of the non-conservative terms, to the integrator's error."""
import numpy as np
import pytest
import taichi as ti

from solver import Params, Simulation, scene


def audit(sim, t_end, every):
    rows = []
    for k in range(1, int(round(t_end / every)) + 1):
        sim.advance_to(k * every)
        rows.append(sim.energy())
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("kernel_correction", [False, True])
def test_the_dam_break_budget_closes_within_half_a_percent(kernel_correction):
    """present at its defaults (delta-SPH 0.1, dbc walls), 7.3 mm, to 1 s: |E - E0 - sum W| < 0.5 % of E0 at
    every 0.05 s; the viscous work is never positive; the walls do no net work (within 0.5 % of E0); no
    fluid particle in a wall, none lost. With the kernel correction too: its part of the pressure force does
    work that continuity (grad W) does not balance, booked as the work 'kernel_correction' (physics.md 4.5)."""
    sim = Simulation(scene.dam_break(0.0073), Params(method="present", kernel_correction=kernel_correction))
    rows = audit(sim, 1.0, 0.05)
    E0 = rows[0]["total_0"]
    closure = np.array([r["closure"] for r in rows])
    visc = np.array([r["works"]["viscous"] for r in rows])
    assert np.abs(closure).max() < 0.005 * E0
    assert visc.max() <= 0.0 and visc[-1] < -0.01 * E0  # never positive, and not trivially zero
    assert max(r["works"]["walls"] for r in rows) < 0.005 * E0
    assert rows[-1]["total"] < E0 and sim.max_wall_depth == 0.0 and not sim.lost_particles()


@pytest.mark.slow
def test_a_spurious_force_is_caught_by_the_closure():
    """A force that no term books (a += 2 v, slipped in after the force pass) shows as a closure error."""
    @ti.kernel
    def push(acc: ti.template(), v: ti.template(), n: ti.i32):
        for i in range(n):
            acc[i] += 2.0 * v[i]

    def closure(mutate):
        sim = Simulation(scene.dam_break(0.0146), Params(method="present"))
        if mutate:
            honest = sim._forces_pass

            def forces_with_a_push(*args):
                honest(*args)
                push(sim.acc, sim.v, sim.nf)
            sim._forces_pass = forces_with_a_push
        rows = audit(sim, 0.2, 0.05)
        return max(abs(r["closure"]) for r in rows) / rows[0]["total_0"]

    assert closure(False) < 1e-3 < closure(True)


@pytest.mark.slow
@pytest.mark.parametrize("walls", ["dbc", "adami", "summation"])
def test_the_tank_at_rest_budget_closes(walls):
    """The tank at rest, 0.2 s: the budget closes to 1e-4 of E0 for every wall model; dbc and summation walls
    store energy in their density and return it (their work is 0 to the integrator's error)."""
    sim = Simulation(scene.tank_at_rest(0.008, walls=walls), Params(method="sph"))
    rows = audit(sim, 0.2, 0.05)
    E0 = rows[0]["total_0"]
    # summation walls: 1.4e-4 of E0 at 0.2 s (physics.md 3.6: their density follows the positions at once, and the
    # integrator's error on that stiff potential is not booked), the others 1e-6
    assert max(abs(r["closure"]) for r in rows) < (3e-4 if walls == "summation" else 1e-4) * E0
    if walls in ("dbc", "summation"):
        assert rows[-1]["walls_stored"] > 0 and abs(rows[-1]["works"]["walls"]) < 1e-4 * E0
    else:
        assert rows[-1]["walls_stored"] == 0.0


@pytest.mark.slow
def test_summation_walls_book_the_xsph_displacement_as_xsph_work():
    """xsph with summation walls, the dam break at 7.3 mm to 1 s: what the XSPH displacement does through the
    walls is XSPH's work (physics.md 3.4.2, 3.6), both the walls' stored energy that its part of the wall density
    rate causes and the faces' contact potential it moves the fluid into. The walls' work stays below 0.1 % of E0
    (measured +0.009 %; with the contact potential's share booked as the walls' it read +0.32 %, and with the
    stored energy split by the ratio of the rates, as for dbc, 2.7 %), XSPH's is positive (1.36 %), and moving
    work between the two leaves the closure as it is (-0.333 % of E0 either way)."""
    sim = Simulation(scene.dam_break(0.0073, walls="summation"), Params(method="xsph"))
    E0 = sim.energy()["total_0"]
    walls = []
    for k in range(1, 21):
        sim.advance_to(0.05 * k)
        walls.append(sim.energy()["works"]["walls"])
    assert max(walls) < 0.001 * E0
    assert sim.energy()["works"]["xsph"] > 0.0
    assert abs(sim.energy()["closure"]) < 0.005 * E0


def sph_dam_break_without_diffusion(integrator):
    """sph at the paper's settings without density diffusion, 7.3 mm, to 0.5 s (the impact and the run-up):
    the budget every 0.05 s."""
    sim = Simulation(scene.dam_break(0.0073), Params(method="sph", delta_sph=0.0, integrator=integrator))
    return audit(sim, 0.5, 0.05)


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["verlet", "symplectic"])
def test_the_dam_break_budget_closes_without_density_diffusion(integrator):
    """|closure| < 0.5 % of E0 at every 0.05 s, the walls' work never above +0.5 % of E0 (physics.md 3.4.2).
    Measured: verlet 0.19 %, symplectic 0.02 %, whose exchange error between fluid particles (+1.6 % of E0) is
    booked as the work 'integrator'. With the Verlet scheme's Euler step in forward Euler the closure read
    4.3 %; with the symplectic dbc walls' continuity at r^{n+1} their work read +0.63 % (physics.md 3.6, 3.7)."""
    rows = sph_dam_break_without_diffusion(integrator)
    E0 = rows[0]["total_0"]
    assert max(abs(r["closure"]) for r in rows) < 0.005 * E0
    assert max(r["works"]["walls"] for r in rows) < 0.005 * E0
    assert rows[-1]["works"]["viscous"] < -0.1 * E0  # the run dissipates: the budget is not trivially closed
    integ = rows[-1]["works"]["integrator"]
    assert (integ > 0.005 * E0) if integrator == "symplectic" else (integ == 0.0)


@pytest.mark.slow
def test_the_leapfrog_books_its_works_at_the_mean_of_its_chains(monkeypatch):
    """Under the leapfrog v^{n+1} = v^{n-1} + s a^n a term's work is s m a_k . (v^{n+1} + v^{n-1}) / 2 on its chain;
    booked with v^n instead, the same run's closure passes 0.5 % of E0 (1.3 %; 0.19 % as booked)."""
    import solver.audit
    honest = solver.audit.booked_work
    monkeypatch.setattr(solver.audit, "booked_work", lambda w, leapfrog, p, r, q: honest(w, leapfrog, p, p, q))
    rows = sph_dam_break_without_diffusion("verlet")
    assert max(abs(r["closure"]) for r in rows) > 0.005 * rows[0]["total_0"]
