"""The wall models (physics.md 3.6, solver/walls.py): the wall pre-pass against brute-force evaluations."""
from dataclasses import replace

import numpy as np
import pytest

from solver import Params, Simulation, scene
from solver.kernel import dw_np, w_np
from solver.scene import FLUID


def _slide_over_approach(sim, along, towards, where):
    """max |drho/dt| over `where` with the fluid moving as a whole at 0.5 m/s along axis `along`, over that with
    it moving at 0.5 m/s towards the wall normal to `towards` (-0.5 along it), in sim's scene (sph; the fluid
    pairs give 0, the walls the rest). The velocities are loaded into sim's state at t = 0."""
    st = sim.state()
    fluid = st["kind"][: len(st["v"])] == FLUID
    rate = []
    for k, speed in ((along, 0.5), (towards, -0.5)):
        v = np.zeros_like(st["v"])
        v[fluid, k] = speed
        sim.load_state({**st, "v": v, "v_prev": v})
        rate.append(np.abs(sim.density_rate()[where]).max())
    return rate[0] / rate[1]


@pytest.mark.slow
def test_wall_pressure_equals_a_brute_force_adami_sum():
    """p_w = max([sum_f p_f W_wf + g . sum_f rho_f r_wf W_wf] / sum_f W_wf, 0) over the fluid within 2h, for
    every wall particle, and p_w = 0 where none is near. The walls' order is reversed, so that the first
    particle of each wall cell (the one the dryness test starts from) lies on the side away from the column:
    a test that looked only near it would leave the cell at the column's foot dry. The column is 18 dx wide:
    its edge then lies 1.5 h short of a wall cell, within 2h of that cell's near particles only."""
    sc = scene.dam_break(0.0073, column_width=18 * 0.0073, walls="adami")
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


def _solid_sites_beyond(sc, layers=4):
    """The lattice sites of the tank's solid that no particle holds: the wall lattice continued `layers` layers
    further out, outside Scene.interior, less the wall particles' own sites."""
    xw = sc.x[sc.kind != FLUID].astype(np.float64)
    lo = xw.min(axis=0) - (layers + 0.5) * sc.dx
    counts = np.round((xw.max(axis=0) - xw.min(axis=0)) / sc.dx).astype(int) + 1 + 2 * layers
    sites = scene.lattice(lo, counts, sc.dx)
    ilo, ihi = (np.asarray(b, float) for b in sc.interior)
    sites = sites[~np.all((sites > ilo) & (sites < ihi), axis=1)]
    taken = np.array([np.linalg.norm(xw - p, axis=1).min() < 1e-6 for p in sites])
    return sites[~taken]


def test_summation_wall_density_is_the_kernel_sum_over_fluid_walls_and_solid():
    """summation walls: rho_w = sum_b m W_wb over every fluid and wall particle within 2h (itself included) and
    over the solid's sites beyond the wall particles (outside the walls' interior), for every wall particle, and
    p_w = max(EOS(rho_w), 0); the fluid moved off the lattice first, so that the sum is not the lattice's. A wall
    with no fluid near has its solid's sum alone: the full lattice's, in every layer (physics.md 3.6)."""
    sc = scene.dam_break(0.0073, column_width=18 * 0.0073, walls="summation")
    rng = np.random.default_rng(7)
    f0 = sc.kind == FLUID
    sc.x[f0] += rng.uniform(-0.2, 0.2, (f0.sum(), 2)) * sc.dx
    sc.x[f0] = np.maximum(sc.x[f0], 0.05 * sc.dx)
    sim = Simulation(sc, Params(method="sph"))
    s = sim.snapshot()
    w = s.kind != FLUID
    x = s.x.astype(np.float64)
    beyond = _solid_sites_beyond(sc)
    ref = np.array([sc.mass * (w_np(np.linalg.norm(xa - x, axis=1), sc.h, 2).sum()
                               + w_np(np.linalg.norm(xa - beyond, axis=1), sc.h, 2).sum()) for xa in x[w]])
    assert np.abs(s.rho[w] - ref).max() <= 5e-6 * sc.rho0  # float32 sums
    p_ref = np.maximum(sc.B * ((ref / sc.rho0) ** 7 - 1.0), 0.0)
    assert np.abs(s.p[w] - p_ref).max() <= 1e-3 * p_ref.max()
    near = np.array([np.linalg.norm(xa - x[~w], axis=1).min() < 2 * sc.h for xa in x[w]])
    assert near.sum() > 100 and (~near).sum() > 100 and (p_ref[near] > 0).sum() > 20  # wet walls that push


def test_every_summation_wall_layer_under_water_at_rest_sums_to_the_full_lattice():
    """With the solid's sites beyond the wall particles (walls.solid_beyond_sum), every layer of the bed under the
    tank's lattice at rest sums to the full square lattice's 0.99995 rho0 (h = 1.3 dx), as the first layer alone
    did without them: the deeper layers then carry their part of the load (physics.md 3.6)."""
    from solver import walls as W
    sc = scene.tank_at_rest(0.008, walls="summation")
    x = sc.x.astype(np.float64)
    wall = sc.kind != FLUID
    beyond = W.solid_beyond_sum(x[wall], sc.dx, sc.h, sc.interior, sc.box_lo, sc.box_hi, sc.periodic)
    full = sc.mass * w_np(np.linalg.norm(scene.lattice((-3.5 * sc.dx,) * 2, (7, 7), sc.dx), axis=1), sc.h, 2).sum()
    assert full == pytest.approx(0.99995 * sc.rho0, abs=1e-5 * sc.rho0)
    xw = x[wall]
    bed = (xw[:, 1] < 0) & (xw[:, 0] > 3 * sc.dx) & (xw[:, 0] < sc.info["far_face"] - 3 * sc.dx)
    rho = np.array([sc.mass * (w_np(np.linalg.norm(p - x, axis=1), sc.h, 2).sum() + b)
                    for p, b in zip(xw[bed], beyond[bed])])
    layer = np.round(xw[bed][:, 1] / sc.dx - 0.5).astype(int)
    assert set(layer) == {-1, -2, -3}
    np.testing.assert_allclose(rho, full, rtol=1e-9)
    assert beyond[bed][layer == -1].max() == 0.0 and beyond[bed][layer == -3].min() > 0.0


@pytest.mark.slow
def test_dbc_wall_density_follows_the_continuity_sum():
    """dbc walls: over one step, rho_w changes by dt sum_f m (v_w - v_f) . grad_w W_wf with the fluid at the
    step's end, is kept >= rho0, and p_w = EOS(rho_w)."""
    sc = scene.dam_break(0.0073)
    rng = np.random.default_rng(4)
    f = sc.kind == FLUID
    sc.v[f] = 0.5 * rng.standard_normal((f.sum(), 2)) + np.array([-1.0, -1.0])  # towards the left wall and bed
    sim = Simulation(sc, Params(method="sph", dt_fixed=1e-4))
    s0 = sim.snapshot()
    sim.step()  # its walls advance over its dt with the fluid it leaves (positions and velocities of step 1)
    s1 = sim.snapshot()
    w = ~s1.fluid
    xf, vf = s1.x[s1.fluid].astype(np.float64), s1.v[s1.fluid].astype(np.float64)
    rho_before = s0.rho[w]
    rate = np.zeros(w.sum())
    for i, xw in enumerate(s1.x[w].astype(np.float64)):
        r = xw - xf
        d = np.linalg.norm(r, axis=1)
        near = (d > 0) & (d < 2 * sc.h)
        gW = (dw_np(d[near], sc.h, 2) / d[near])[:, None] * r[near]
        rate[i] = sc.mass * np.sum((0.0 - vf[near]) * gW)  # v_w = 0
    expected = np.maximum(rho_before + 1e-4 * rate, sc.rho0)
    got = s1.rho[w]
    moved = np.abs(expected - rho_before) > 1e-3
    assert moved.sum() > 20
    assert np.abs(got - expected).max() < 1e-3 * np.abs(expected - rho_before).max() + 2e-4
    assert np.all(got >= sc.rho0)
    np.testing.assert_allclose(s1.p[w], sc.B * ((got / sc.rho0) ** 7 - 1), rtol=1e-4, atol=1e-3 * sc.B * 1e-3)


def test_the_3d_tanks_side_walls_are_smooth_planes():
    """The free-slip side walls across the 3D tanks (WALL_SLIP, normal z) are smooth planes for pressure and
    continuity (scene.SIDE_WALL_AXIS, physics.md 3.6). A jittered fluid moving as a whole along x: the fluid
    pairs give no density rate, so where the tank's other walls are out of reach only the side walls do. A smooth
    plane senses no slide (measured 0); the full grad W (slip_plane_axis None) does (7.9e-3 of the rate of the
    same speed towards the side wall)."""
    rng = np.random.default_rng(5)
    sc = scene.tank_at_rest(dx=0.02, dim=3, depth=0.2, length=0.3, width_particles=4)
    assert sc.slip_plane_axis == scene.SIDE_WALL_AXIS == 2
    assert scene.dam_break(0.0073, dim=3).slip_plane_axis == 2
    assert scene.dam_break(0.0073, dim=3, width_particles=8, across="periodic").slip_plane_axis is None
    f = sc.kind == FLUID
    sc.x[f] += 0.15 * sc.dx * rng.uniform(-1, 1, (int(f.sum()), 3))
    reach = 2.0 * sc.h + sc.dx  # beyond the reach of the bottom, left and right walls
    far = f & (sc.x[:, 0] > reach) & (sc.x[:, 0] < 0.3 - reach) & (sc.x[:, 1] > reach)
    assert far.sum() > 10
    # along the side walls (x), towards one (z)
    for axis, bound in ((2, 1e-5), (None, 1e-3)):
        sim = Simulation(replace(sc, slip_plane_axis=axis), Params(method="sph"))
        slide = _slide_over_approach(sim, 0, 2, far)
        assert slide < bound if axis == 2 else slide > bound


def test_a_smooth_plane_bed_pushes_the_fluid_normally_only():
    """The log-law bed is a smooth plane for pressure and continuity (slip_plane_axis = 1, physics.md 3.6): on a
    jittered fluid lattice sliding over it, the bed particles' pressure force on the fluid has no streamwise
    part, and the fluid's continuity sees the bed only through its normal motion. sph (no -v div v term) with
    the bed free-slip for the viscous terms: the fluid's total force less its weight is the bed's pressure
    force. Measured |F_x| / |F_y| = 7e-10 (float32 rounding), and the density rate of a slide along the bed
    against that of the same speed towards it 0; with the full grad W (slip_plane_axis None) 1.05e-3 and 0.012.
    dbc walls (a fresh scene's dbc walls hold the Adami extrapolation, so the two models agree here)."""
    rng = np.random.default_rng(3)
    fx, slide = {}, {}
    for axis in (1, None):
        sc = scene.open_channel(dim=2, seed=1, depth=0.229, bulk_velocity=0.524, bed="log_law", fluctuation=0.0)
        assert sc.slip_plane_axis == 1
        f = sc.kind == FLUID
        sc.x[f] += 0.15 * sc.dx * rng.uniform(-1, 1, (int(f.sum()), 2))
        sc.x[f, 1] = np.maximum(sc.x[f, 1], 0.2 * sc.dx)
        sim = Simulation(replace(sc, slip_plane_axis=axis), Params(method="sph"))
        a = sim.evaluate_acceleration()[f] - np.array(sc.body_force)
        F = sim.mass * a.sum(axis=0)  # fluid pairs cancel: the bed's force
        fx[axis] = abs(F[0]) / abs(F[1])
        slide[axis] = _slide_over_approach(sim, 0, 1, f)  # continuity: the smooth bed senses the approach only
    assert fx[1] < 1e-6 and slide[1] < 1e-5
    assert fx[None] > 1e-4 and slide[None] > 1e-3


def _contact_np(sc, x, k, skin):
    """walls.contact_acceleration summed over sc.solids at the positions x (numpy): each region's depth d_in
    (negative outside) and the outward normal of its nearest face."""
    acc = np.zeros_like(x)
    for lo, hi in sc.solids:
        lo, hi = np.asarray(lo), np.asarray(hi)
        faces = np.concatenate([x - lo, hi - x], axis=1)  # depth past each face: lo faces, then hi faces
        j = faces.argmin(axis=1)
        n_out = np.zeros_like(x)
        n_out[np.arange(len(x)), j % sc.dim] = np.where(j < sc.dim, -1.0, 1.0)
        acc += k * np.maximum(faces.min(axis=1) + skin, 0.0)[:, None] * n_out
    return acc


@pytest.mark.parametrize("column_cells", [20, 12])  # 800 fluid particles: the lanes; 480: the passes over particles
def test_summation_walls_push_the_fluid_within_the_skin_by_the_contact_potential(column_cells, monkeypatch):
    """The faces' contact potential of summation walls (walls.contact_acceleration, physics.md 3.6): a column
    moved 0.35 dx towards the left wall and the bed, so that its first column and row lie 0.15 dx off the faces,
    0.1 dx inside the skin of dx/4. Its acceleration less that of the same scene with the potential off is
    k (d_in + s) n_out, k = (c0/h)^2, on those particles only (both at the corner), and 0 elsewhere."""
    from solver import walls as W
    sc = scene.dam_break(0.0073, column_width=column_cells * 0.0073, walls="summation")
    f = sc.kind == FLUID
    sc.x[f] -= 0.35 * sc.dx
    sim = Simulation(sc, Params(method="sph"))
    assert sim.lanes == (column_cells == 20)
    assert sim.contact_k == pytest.approx((W.CONTACT_FREQUENCY * sc.c0 / sc.h) ** 2)
    a = sim.evaluate_acceleration()[f]
    monkeypatch.setattr(W, "CONTACT_FREQUENCY", 0.0)
    off = Simulation(sc, Params(method="sph"))
    assert off.contact_k == 0.0
    expected = _contact_np(sc, sc.x[f], sim.contact_k, W.CONTACT_SKIN * sc.dx)
    pushed = np.abs(expected).max(axis=1) > 0
    assert pushed.sum() == 40 + column_cells - 1  # the first column and the first row
    np.testing.assert_allclose(expected[pushed].max(), sim.contact_k * 0.1 * sc.dx, rtol=1e-3)
    np.testing.assert_allclose(a - off.evaluate_acceleration()[f], expected, atol=2e-4 * np.abs(expected).max())


@pytest.mark.slow
def test_summation_walls_keep_the_films_of_the_impact_out_of_the_walls(monkeypatch):
    """The contact potential's purpose (physics.md 3.6): on the Koshizuka dam break at 7.3 mm (sph, no density
    diffusion, summation walls) to 0.4 s, past the impact on the far wall at about 0.26 s, no fluid particle
    enters a wall's solid region at any step, and the walls create no energy (their work at most +0.5 % of E0).
    Without the potential the films that run up the far wall go into it: 0.12 dx deep by 0.4 s in this run, 0.38 dx
    when sampled every 0.01 s (the first at 0.29 s)."""
    from solver import walls as W

    def run():
        sim = Simulation(scene.dam_break(0.0073, walls="summation"), Params(method="sph"))
        sim.advance_to(0.4)
        return sim

    sim = run()
    e = sim.energy()
    assert sim.max_wall_depth == 0.0 and not sim.lost_particles()
    assert e["works"]["walls"] < 0.005 * e["total_0"]
    assert abs(e["closure"]) < 0.01 * e["total_0"]
    monkeypatch.setattr(W, "CONTACT_FREQUENCY", 0.0)
    assert run().max_wall_depth > 0.05 * 0.0073


def test_summation_walls_are_refused_where_the_walls_are_smooth_planes():
    """A smooth plane takes grad W's normal part only (physics.md 3.6), which is not the gradient of the summation
    wall's sum: the pair force would lose its potential (the 3D dam break at 7.3 mm, 1 s: the walls did +22 % of
    E0 of work with sph, +18.6 % with present). The scene refuses the pair in one line naming the key; a 3D tank
    without side walls (across: periodic) takes summation walls."""
    from solver.errors import ConfigError
    with pytest.raises(ConfigError, match="scene.walls.*dbc or adami"):
        scene.dam_break(0.0073, dim=3, walls="summation").validate()
    with pytest.raises(ConfigError, match="scene.walls"):
        scene.tank_at_rest(0.008, dim=3, walls="summation").validate()
    sc = scene.dam_break(0.0073, dim=3, walls="summation", across="periodic", width_particles=8)
    sc.validate()
