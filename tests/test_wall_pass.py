"""The walls' pass (solver/wall_pass.py, physics.md 3.6): it visits only the wall cells and particles the fluid can
reach, and the run equals, bit for bit, one over every wall cell and particle."""
import numpy as np
import pytest

from solver import Params, Simulation, scene


@pytest.mark.parametrize("walls", ["dbc", "adami"])
def test_the_walls_pass_visits_the_layers_near_the_fluid_only(walls):
    """The walls' pass visits the wall cells of the layers (along the body force) within reach of the fluid's
    box and of the last pass's, not the dry top of a tall tank: the state after the column has fallen (its box
    shrinking: Adami walls that dried are written dry) equals, bit for bit, that of passes over every cell."""
    def run(full):
        sim = Simulation(scene.dam_break(0.0146, walls=walls), Params(method="sph"))
        visited = []
        for _ in range(400):
            sim._walls_full = full
            sim.step()
            k0, k1 = sim.wall_range.to_numpy()
            visited.append(k1 - k0)
        return sim, visited

    sim, visited = run(False)
    ref, every = run(True)
    assert set(every) == {ref.n_wall_cells}
    # the tank is 10 columns of fluid high: most of its side walls lie above the reach of the fluid
    assert max(visited) < 0.5 * sim.n_wall_cells
    a, b = sim.snapshot(), ref.snapshot()
    for name in ("x", "v", "rho", "p"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert sim.t == ref.t


@pytest.mark.slow
@pytest.mark.parametrize("walls", ["dbc", "adami"])
def test_3d_walls_pass_skips_the_wall_particles_that_stay_dry(walls):
    """In 3D the walls' pass leaves alone a wall particle of a wet cell that was dry (no fluid within 2h) when
    last computed and cannot have become wet since (the fluid's largest displacement, step by step, is less
    than its clearance). It computes fewer wall particles than there are in the wet cells, and the run equals,
    bit for bit, one that computes them all, while the column falls and its front runs along the floor."""
    from solver.passes import N_WALLS_DONE

    def run(skip):
        sim = Simulation(scene.dam_break(0.0146, dim=3, width_particles=4, across="walls", walls=walls),
                         Params(method="xsph"))
        sim.wall_skip = skip
        done = 0.0
        while sim.t < 0.12:
            sim.step()
            done += float(sim.stats[N_WALLS_DONE])
        return sim, done

    sim, done = run(True)
    ref, done_all = run(False)
    assert done < 0.9 * done_all
    a, b = sim.snapshot(), ref.snapshot()
    for name in ("x", "v", "rho", "p"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert sim.t == ref.t and sim.step_count == ref.step_count
