"""app.metrics: front, column height, energies, density error (pure numpy, no Taichi)."""
from types import SimpleNamespace

import numpy as np
import pytest

from app.metrics import (METRIC_COLUMNS, column_height, frame_metrics, front_x, kinetic_energy,
                         max_density_error, potential_energy)

DX = 0.01
A = 0.1
NX, NY = 10, 20  # a / dx, 2a / dx


def block(nx=NX, ny=NY, dx=DX):
    """Cell-centred lattice [0, nx dx] x [0, ny dx], like solver.scene.lattice."""
    xs = (np.arange(nx) + 0.5) * dx
    ys = (np.arange(ny) + 0.5) * dx
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def test_front_of_block_is_right_edge():
    x = block()
    assert front_x(x, DX) == pytest.approx(x[:, 0].max() + 0.5 * DX, abs=1e-9)
    assert front_x(x, DX) == pytest.approx(A, abs=1e-9)


def test_front_ignores_stray_droplet():
    x = block()
    drop = np.array([[x[:, 0].max() + 10 * DX, 0.5 * DX]])
    assert front_x(np.concatenate([x, drop]), DX) == pytest.approx(A, abs=1e-9)
    high = np.array([[x[:, 0].max() + 10 * DX, 1.5 * A]])
    assert front_x(np.concatenate([x, drop, high]), DX) == pytest.approx(A, abs=1e-9)


def test_front_follows_thin_tongue():
    x = block()
    n_tongue = 15
    tongue = np.stack([x[:, 0].max() + DX * np.arange(1, n_tongue + 1), np.full(n_tongue, 0.5 * DX)], axis=1)
    xt = np.concatenate([x, tongue])
    assert front_x(xt, DX) == pytest.approx(A + n_tongue * DX, abs=1e-9)
    # a tongue whose particles drifted 1.8 dx apart is still connected; a droplet beyond is not
    spaced = np.stack([x[:, 0].max() + 1.8 * DX * np.arange(1, 6), np.full(5, 0.5 * DX)], axis=1)
    drop = np.array([[spaced[-1, 0] + 3 * DX, 0.5 * DX]])
    assert front_x(np.concatenate([x, spaced, drop]), DX) == pytest.approx(spaced[-1, 0] + 0.5 * DX, abs=1e-9)


def test_front_in_3d_and_order_independent():
    x2 = block()
    x3 = np.concatenate([np.column_stack([x2, np.full(len(x2), z)]) for z in (0.5 * DX, 1.5 * DX)])
    rng = np.random.default_rng(0)
    assert front_x(x3[rng.permutation(len(x3))], DX) == pytest.approx(A, abs=1e-9)


def test_column_height_of_block_and_droplet_above():
    x = block()
    assert column_height(x, DX) == pytest.approx(x[:, 1].max() + 0.5 * DX, abs=1e-9)
    assert column_height(x, DX) == pytest.approx(2 * A, abs=1e-9)
    drop = np.array([[0.5 * DX, 2 * A + 5 * DX]])
    assert column_height(np.concatenate([x, drop]), DX) == pytest.approx(2 * A, abs=1e-9)
    # fluid away from the wall does not count: a tall pile at x = 5 dx beside a low layer at the wall
    low = block(nx=3, ny=4)
    pile = block(nx=1, ny=30) + np.array([5 * DX, 0.0])
    assert column_height(np.concatenate([low, pile]), DX) == pytest.approx(4 * DX, abs=1e-9)


def test_column_height_dry_wall_and_no_fluid():
    drop_on_wall = np.array([[0.5 * DX, 10 * DX], [3 * DX, 0.5 * DX]])
    assert column_height(drop_on_wall, DX) == 0.0
    assert np.isnan(column_height(np.zeros((0, 2)), DX))
    assert np.isnan(front_x(np.zeros((0, 2)), DX))


def three_particles():
    x = np.array([[0.0, 1.0], [2.0, 0.5], [1.0, 3.0], [9.0, 9.0]])
    v = np.array([[1.0, 0.0], [3.0, 4.0], [0.0, -2.0], [100.0, 100.0]])
    rho = np.array([1000.0, 1010.0, 985.0, 2000.0])
    kind = np.array([0, 0, 0, 1], dtype=np.int8)  # the last one is a wall particle: never counted
    return SimpleNamespace(x=x, v=v, rho=rho, kind=kind, t=0.25, step=7, dt=1e-4)


def test_energies_by_hand():
    snap, m, g = three_particles(), 2.0, (0.0, -9.81)
    # 1/2 m (1 + 25 + 4) = 30; -m g.x = m 9.81 (1 + 0.5 + 3) = 88.29
    assert kinetic_energy(snap, m) == pytest.approx(30.0, rel=1e-12)
    assert potential_energy(snap, m, g) == pytest.approx(88.29, rel=1e-12)
    assert potential_energy(snap, m, (1.0, 0.0)) == pytest.approx(-2.0 * 3.0, rel=1e-12)
    assert max_density_error(snap, 1000.0) == pytest.approx(0.015, rel=1e-9)


def test_frame_metrics_keys_and_dambreak_only_fields():
    snap = three_particles()
    scene = SimpleNamespace(dim=2, dx=0.5, rho0=1000.0, body_force=(0.0, -9.81), info={"case": "dambreak"})
    row = frame_metrics(snap, scene)
    assert list(row) == METRIC_COLUMNS
    m = 1000.0 * 0.5**2
    assert row["kinetic_energy"] == pytest.approx(0.5 * m * 30.0)
    assert row["n_fluid"] == 3 and row["step"] == 7 and row["t"] == 0.25
    assert row["front_x"] is not None and row["column_height"] is not None
    scene.info = {"case": "tank"}
    row = frame_metrics(snap, scene)
    assert row["front_x"] is None and row["column_height"] is None


def test_frame_metrics_on_dam_break_scene():
    pytest.importorskip("taichi")  # solver/__init__ imports Taichi (without initialising it)
    from solver.scene import dam_break
    scene = dam_break(dx=0.0073)
    snap = SimpleNamespace(x=scene.x, v=scene.v, rho=scene.rho, kind=scene.kind, t=0.0, step=0, dt=0.0)
    row = frame_metrics(snap, scene)
    a = scene.info["column_width"]
    assert row["n_fluid"] == scene.n_fluid
    # the lattice is round(a / dx) cells wide: the edge convention gives that width
    assert row["front_x"] == pytest.approx(round(a / scene.dx) * scene.dx, abs=1e-9)
    assert row["column_height"] == pytest.approx(round(2 * a / scene.dx) * scene.dx, abs=1e-9)


def test_front_and_column_of_100k_particles():
    """100k points, a jittered 400 x 250 lattice of spacing 0.0025 (gaps below 2 dx), with detached droplets
    beyond and above it: the sort-and-walk (O(N log N), no pairwise gaps) finds the body's edge and height and
    ignores the droplets (its speed: the bench, not a timed test)."""
    rng = np.random.default_rng(1)
    i, j = np.meshgrid(np.arange(400), np.arange(250), indexing="ij")
    body = 0.0025 * (np.stack([i.ravel(), j.ravel()], axis=1) + 0.5 + rng.uniform(-0.2, 0.2, size=(100_000, 2)))
    x = np.vstack([body, [[1.5, 0.5], [0.001, 1.5]]])
    dx = 0.004
    assert front_x(x, dx) == pytest.approx(x[:100_000, 0].max() + dx / 2, abs=1e-15)
    assert column_height(x, dx) == pytest.approx(x[:100_000][x[:100_000, 0] < 2 * dx, 1].max() + dx / 2, abs=1e-15)
