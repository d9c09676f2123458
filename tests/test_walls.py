"""Adami walls (physics.md 3.6, solver/walls.py): the wall pre-pass against a brute-force evaluation."""
import numpy as np

from solver import Simulation, scene
from solver.kernel import w_np
from solver.scene import FLUID


def test_wall_pressure_equals_a_brute_force_adami_sum():
    """p_w = max([sum_f p_f W_wf + g . sum_f rho_f r_wf W_wf] / sum_f W_wf, 0) over the fluid within 2h, for
    every wall particle, and p_w = 0 where none is near. The walls' order is reversed, so that the first
    particle of each wall cell (the one the dryness test starts from) lies on the side away from the column:
    a test that looked only near it would leave the cell at the column's foot dry. The column is 18 dx wide:
    its edge then lies 1.5 h short of a wall cell, within 2h of that cell's near particles only."""
    sc = scene.dam_break(0.0073, column_width=18 * 0.0073)
    walls = np.flatnonzero(sc.kind != FLUID)
    order = np.concatenate([np.flatnonzero(sc.kind == FLUID), walls[::-1]])
    for name in ("x", "v", "rho", "kind"):
        setattr(sc, name, getattr(sc, name)[order])
    sim = Simulation(sc)
    s = sim.snapshot()
    f, w = s.kind == FLUID, s.kind != FLUID
    xf, pf, rhof = s.x[f].astype(np.float64), s.p[f].astype(np.float64), s.rho[f].astype(np.float64)
    g = np.array(sc.body_force)
    ref = np.zeros(w.sum())
    for i, xa in enumerate(s.x[w].astype(np.float64)):
        r = xa - xf
        W = w_np(np.linalg.norm(r, axis=1), sc.h, 2)
        if W.sum() > 0:
            ref[i] = max((pf @ W + g @ (rhof[:, None] * r * W[:, None]).sum(0)) / W.sum(), 0.0)
    got = s.p[w]
    assert np.abs(got - ref).max() <= 1e-4 * ref.max()
    assert (ref > 0).sum() > 100 and (ref == 0).sum() > 100  # wet and dry walls both
