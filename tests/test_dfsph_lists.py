"""solver/dfsph_lists.py: DFSPH's neighbour lists and factors (physics.md 3.10)."""
import numpy as np

from solver import Params, Simulation, scene
from solver import kernel as K


def _lists(sim):
    nf = sim.fgrid.n_active[None]
    return {k: f.to_numpy()[:nf] for k, f in (("nbn", sim.df_nbn), ("nb", sim.df_nb), ("g", sim.df_g),
                                               ("rho", sim.df_rho), ("alpha", sim.df_alpha))}


def test_the_lane_chunks_list_what_the_loop_over_particles_lists():
    """The two fluid loops of _df_factors_k on the same state of a dam break in motion: the same neighbours in the
    same order, the same V grad W and rho^ to the bit, alpha to rounding (fast math sums |G|^2 in its own way)."""
    sim = Simulation(scene.dam_break(0.00584, walls="summation"), Params(method="sph", pressure="dfsph"))
    assert sim.lanes  # 1,250 fluid particles: the pair passes run in lanes
    sim.advance_to(0.12)
    sim._df_factors_k(False)
    a = _lists(sim)
    sim._df_factors_k(True)
    b = _lists(sim)
    assert np.array_equal(a["nbn"], b["nbn"]) and a["nbn"].min() > 0
    n = a["nbn"]
    for i in range(len(n)):
        assert np.array_equal(a["nb"][i, :n[i]], b["nb"][i, :n[i]])
        assert np.array_equal(a["g"][i, :n[i]], b["g"][i, :n[i]])
    assert np.array_equal(a["rho"], b["rho"])
    assert np.allclose(a["alpha"], b["alpha"], rtol=1e-6, atol=0.0)


def test_a_lattice_at_rest_sums_to_one_and_lists_its_neighbours_within_2h():
    """rho^ = sum_b V W_ab of a particle inside the resting column's lattice is the full lattice's sum (0.99995 for
    h = 1.3 dx), its list holds the lattice's 21 neighbours within 2h = 2.6 dx, and alpha is 1 / (|sum V grad W|^2
    + sum V^2 |grad W|^2) = 1 / lattice_gradient_square there (the sum of grad W vanishes by symmetry)."""
    dx = 0.00584
    sim = Simulation(scene.dam_break(dx, walls="summation"), Params(method="sph", pressure="dfsph"))
    sim._df_prepare()  # the solver's fields and the walls' own sums, as a first DFSPH step makes them
    sim._df_factors()
    x = sim.x.to_numpy()[:sim.nf]
    inner = np.flatnonzero((x[:, 0] > 6 * dx) & (x[:, 0] < 0.146 - 6 * dx) & (x[:, 1] > 6 * dx)
                           & (x[:, 1] < 0.292 - 6 * dx))
    L = _lists(sim)
    assert len(inner) > 100
    assert np.all(L["nbn"][inner] == 20)  # the 21 lattice sites within 2.6 dx, less the particle itself
    assert np.allclose(L["rho"][inner], 0.99995, atol=5e-5)
    expect = 1.0 / K.lattice_gradient_square(2, dx, sim.h)
    assert np.allclose(L["alpha"][inner], expect, rtol=1e-4)
