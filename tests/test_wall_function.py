"""The log-law bed (solver/wall_function.py, docs/channel.md): u* of the wall law, the force per unit bed area,
its work in the energy audit, a 2D channel held by the slope the law gives, and the no-slip bed unchanged."""
import math

import numpy as np
import pytest
import taichi as ti

from app import config
from solver import Params, Simulation, scene
from solver import wall_function as wf
from solver.errors import ConfigError
from solver.scene import FLUID, WALL, WALL_SLIP

NU, KAPPA, B = 1.0e-6, 0.41, 5.0
SUB = dict(depth=0.229, bulk_velocity=0.524)


def _u_plus(y_plus):
    """The smooth wall law: u+ = y+ below the crossing, ln(y+)/0.41 + 5.0 above."""
    return scene.log_law_u_plus(y_plus)


@ti.kernel
def _ti_friction_velocity(u_t: ti.types.ndarray(), y: ti.types.ndarray(), k_s: float, out: ti.types.ndarray()):
    for i in range(u_t.shape[0]):
        out[i] = wf.friction_velocity(u_t[i], y[i], NU, k_s)


def test_friction_velocity_solves_the_wall_law():
    """For given (u_t, y), u* satisfies u_t / u* = u+(y u*/nu): the log law above y+ = 10.8, u+ = y+ below it;
    the rough law u_t / u* = ln(y/k_s)/0.41 + 8.5. numpy to round-off, the Taichi function to f32."""
    u_t = np.array([1e-5, 1e-3, 0.02, 0.1, 0.524, 0.8, 1.49, 3.0])
    for y in (1e-4, 6.7e-4, 0.0115, 0.0344):
        us = wf.friction_velocity_np(u_t, np.full(len(u_t), y), NU)
        assert np.allclose(u_t / us, _u_plus(y * us / NU), rtol=1e-12, atol=0)
        # the log branch is the law of the issue, ln(y u*/nu)/0.41 + 5.0, wherever y+ is above the crossing
        log = y * us / NU > scene.log_law_crossing()
        assert np.allclose(u_t[log] / us[log], np.log(y * us[log] / NU) / KAPPA + B, rtol=1e-12)
        out = np.zeros(len(u_t), np.float32)
        _ti_friction_velocity(u_t.astype(np.float32), np.full(len(u_t), y, np.float32), 0.0, out)
        assert np.allclose(out, us, rtol=2e-5)
    assert np.any(1e-4 * wf.friction_velocity_np(u_t, 1e-4, NU) / NU < 10)  # both branches were tested
    # the two cases' first layers (y = dx/2) at their log-law velocity give their friction-law u*
    for H, U in ((0.229, 0.524), (0.0134, 1.49)):
        us0 = scene.friction_velocity(U, H, NU)
        y1 = H / 20
        assert wf.friction_velocity_np(us0 * _u_plus(y1 * us0 / NU), y1, NU) == pytest.approx(us0, rel=1e-12)
    # rough wall
    k_s, y = 0.002, np.array([0.003, 0.0115, 0.03])
    us = wf.friction_velocity_np(0.5, y, NU, k_s)
    assert np.allclose(0.5 / us, np.log(y / k_s) / KAPPA + 8.5, rtol=1e-12)
    out = np.zeros(3, np.float32)
    _ti_friction_velocity(np.full(3, 0.5, np.float32), y.astype(np.float32), k_s, out)
    assert np.allclose(out, us, rtol=2e-5)


def test_weight_integrates_to_one_on_the_lattice():
    """w(y) = (2/delta)(1 - y/delta): the layers at (k + 1/2) dx sum to dx sum_k w(y_k) = 1 for delta = n dx."""
    dx = 0.01
    for n in (1, 2, 3, 5):
        y = (np.arange(n + 3) + 0.5) * dx
        assert dx * wf.weight_np(y, n * dx).sum() == pytest.approx(1.0, rel=1e-12)
    assert wf.spread_layers(1.3, 1.0) == 2 and wf.spread_layers(2.0, 1.0) == 3 and wf.spread_layers(1.0, 1.0) == 1


def _bed_acc(sim):
    """The wall stress's acceleration alone, by particle id (acc cleared, then the wall function)."""
    sim.acc.fill(0.0)
    sim.wall_fn.apply(sim)
    return sim._by_id(sim.acc)


def _reload(sim, x=None, v=None):
    """The same Simulation with the fluid moved to positions x or given velocities v (by particle id)."""
    st = sim.state()
    pid = st["pid"]
    if x is not None:
        st["x"] = np.asarray(x, np.float32)[pid]
    if v is not None:
        st["v"] = np.asarray(v, np.float32)[pid]
    sim.load_state(st)


@pytest.mark.parametrize("dim", [2, pytest.param(3, marks=pytest.mark.slow)])
def test_force_per_unit_bed_area_is_tau_w(dim):
    """A uniform near-bed layer (the lattice): with the log-law profile every layer gives the friction law's u*,
    and the force per unit bed area is tau_w = rho0 u*^2; held 0.8 dx off the bed, the one layer within delta
    gives its own tau_w; a plug gives sum_k dx w(y_k) rho0 u*(U, y_k)^2 against u_t. The particles beyond
    delta = 2 dx feel none."""
    sc = scene.open_channel(dim=dim, fluctuation=0.0, bed="log_law", **SUB)
    assert np.all(sc.kind[sc.kind != FLUID] == WALL_SLIP)
    sim = Simulation(sc, Params(method="present"))
    f = sc.kind == FLUID
    area = sc.info["length"] * (sc.info["width"] if dim == 3 else 1.0)
    a = _bed_acc(sim)[f]
    force = sim.mass * a.sum(axis=0) / area  # [Pa] (2D: per metre of span)
    us = sc.info["u_star"]
    assert -force[0] == pytest.approx(sc.rho0 * us**2, rel=1e-4)  # f32 sums
    assert np.allclose(force[1:], 0.0, atol=1e-12)
    assert sim.wall_fn.bed_force() / area == pytest.approx(force[0], rel=1e-4)
    y = sc.x[f, 1]
    assert np.all(a[y > 2 * sc.dx] == 0.0) and np.all(a[y < 2 * sc.dx, 0] < 0)
    assert sim.wall_fn.normalisation() == pytest.approx(1.0, rel=1e-4)  # S = 1 on the lattice (f32 sum)
    # the numpy form (channel-stats) gives the same accelerations, and the same u*
    assert np.allclose(wf.bed_accelerations_np(sc.x[f], sc.v[f], sc.dx, sc.h, sc.nu, area), a, rtol=1e-4, atol=1e-9)
    assert wf.bed_shear_velocity(sc.x[f], sc.v[f], sc.dx, sc.h, sc.nu, area, dim) == pytest.approx(us, rel=1e-6)
    # the same lattice held 0.8 dx off the bed (the gap of dynamic boundary particles): one layer within delta,
    # at y = 1.3 dx; S = dx w(1.3 dx) = 0.35 scales it up, and the force per unit area is that layer's tau_w
    x_up = sc.x.copy()
    x_up[f, 1] += 0.8 * sc.dx
    _reload(sim, x=x_up)
    a = _bed_acc(sim)[f]
    layer = np.abs(x_up[f, 1] - 1.3 * sc.dx) < 1e-6
    us1 = wf.friction_velocity_np(sc.v[f][layer, 0][0], 1.3 * sc.dx, NU)
    assert sim.wall_fn.normalisation() == pytest.approx(0.35, rel=1e-4)
    assert -sim.mass * a[:, 0].sum() / area == pytest.approx(sc.rho0 * us1**2, rel=1e-4)
    assert np.all(a[~layer] == 0.0)
    # a plug at U on the lattice, directed at 30 degrees in the bed's plane in 3D, plus a normal velocity that
    # the stress ignores: the stress opposes u_t
    U = SUB["bulk_velocity"]
    e = np.array([math.cos(math.pi / 6), 0.0, math.sin(math.pi / 6)]) if dim == 3 else np.array([1.0, 0.0])
    v = np.zeros_like(sc.v)
    v[f] = U * e + np.eye(dim)[1] * 0.05
    _reload(sim, x=sc.x, v=v)
    a = _bed_acc(sim)[f]
    yk = (np.arange(2) + 0.5) * sc.dx
    expected = sc.rho0 * sum(sc.dx * wf.weight_np(y, 2 * sc.dx) * wf.friction_velocity_np(U, y, NU) ** 2 for y in yk)
    force = sim.mass * a.sum(axis=0) / area
    assert np.linalg.norm(force) == pytest.approx(expected, rel=1e-4)
    assert np.allclose(force / np.linalg.norm(force), -e, atol=1e-6)


@pytest.mark.slow
def test_rough_bed_and_bad_input():
    sc = scene.open_channel(dim=2, fluctuation=0.0, bed="log_law", bed_roughness=0.001, **SUB)
    sim = Simulation(sc, Params(method="present"))
    f = sc.kind == FLUID
    a = _bed_acc(sim)[f]
    y, u = sc.x[f, 1], sc.v[f, 0]
    near = y < 2 * sc.dx
    us = u[near] / (np.log(y[near] / 0.001) / KAPPA + 8.5)
    assert np.allclose(-a[near, 0], us**2 * wf.weight_np(y[near], 2 * sc.dx), rtol=2e-5)
    with pytest.raises(ConfigError, match="scene.bed"):
        scene.open_channel(dim=2, bed="slip")
    with pytest.raises(ConfigError, match="scene.bed_roughness"):
        scene.open_channel(dim=2, bed="log_law", bed_roughness=1.0)
    with pytest.raises(ConfigError) as err:
        config.resolve("open_channel_sub", overrides=["scene.bed=wall_law"])
    assert str(err.value).startswith("scene.bed") and "no_slip, log_law" in str(err.value)


def test_the_presets_use_the_log_law_bed():
    for name in ("open_channel_sub", "open_channel_super"):
        cfg = config.resolve(name)
        assert cfg["scene"]["bed"] == "log_law" and cfg["scene"]["bed_roughness"] == 0.0
        sc = config.build_scene(cfg)
        assert sc.info["bed"] == "log_law" and np.all(sc.kind[sc.kind != FLUID] == WALL_SLIP)


def _channel_2d(**kw):
    return scene.open_channel(dim=2, seed=1, **{**SUB, **kw})


@pytest.mark.slow
def test_the_wall_stress_work_closes_the_energy_budget():
    """A 2D channel with no slope (so that nothing is gained when a particle wraps at x = L), decelerated by the
    log-law bed over 0.3 L/U: the wall stress's work is negative, and with it the budget closes to 2 % of that
    work; without booking it, the closure error would be the whole work."""
    sc = _channel_2d(bed="log_law")
    sc.body_force = (0.0, sc.body_force[1])
    sim = Simulation(sc, Params(method="present"))
    T = sc.info["length"] / sc.info["bulk_velocity"]
    sim.advance_to(0.3 * T)
    e = sim.energy()
    w = e["works"]["wall_stress"]
    assert w < 0 and abs(e["closure"]) < 0.02 * abs(w)


@pytest.mark.slow
def test_a_2d_channel_holds_its_bulk_velocity_under_the_law_s_slope():
    """A 2D periodic channel at dx = H/10 slides as a plug (docs/channel.md), so the slope that the wall law
    gives for a flow at bulk velocity U is that of a plug: g S H = sum_k dx w(y_k) u*(U, y_k)^2. Started as a plug
    at U under that slope, the channel holds U_b within 2 % over 5 L/U."""
    sc = _channel_2d(bed="log_law", fluctuation=0.0)
    U, H = SUB["bulk_velocity"], sc.info["depth"]
    f = sc.kind == FLUID
    sc.v[f] = 0.0
    sc.v[f, 0] = U
    yk = (np.arange(wf.spread_layers(sc.h, sc.dx)) + 0.5) * sc.dx
    g_s = sum(sc.dx * wf.weight_np(y, len(yk) * sc.dx) * wf.friction_velocity_np(U, y, NU) ** 2 for y in yk) / H
    sc.body_force = (g_s, sc.body_force[1])
    sim = Simulation(sc, Params(method="present"))
    T = sc.info["length"] / U
    ub = []
    for k in range(1, 11):
        sim.advance_to(0.5 * k * T)
        s = sim.snapshot()
        ub.append(float(s.v[s.kind == FLUID, 0].mean()))
    t = 0.5 * T * np.arange(1, 11)
    drift = np.polyfit(t, ub, 1)[0] * 5 * T / np.mean(ub)
    assert abs(drift) < 0.02 and abs(np.mean(ub) / U - 1) < 0.02
    assert not sim.lost_particles() and sim.max_wall_depth == 0.0


@pytest.mark.slow
def test_no_slip_bed_drags_without_a_wall_function():
    """scene.bed = no_slip (the builder's default): no-slip bed particles, no wall function, no wall-stress work,
    and the 2D sub channel (present, delta-SPH 0.1, Verlet) decelerates under the no-slip bed's drag, which at
    H/10 is stronger than the slope's driving (docs/channel.md): U_b after 0.5 L/U lies below the start's
    (measured 0.99262 U), but within 2 % of it, as a drag over 0.5 L/U can take."""
    sc = _channel_2d()
    assert sc.info["bed"] == "no_slip" and np.all(sc.kind[sc.kind != FLUID] == WALL)
    again = _channel_2d(bed="no_slip")
    assert np.array_equal(sc.x, again.x) and np.array_equal(sc.kind, again.kind) and np.array_equal(sc.v, again.v)
    sim = Simulation(sc, Params(method="present", delta_sph=0.1))
    assert sim.wall_fn is None
    sim.advance_to(0.5 * sc.info["length"] / sc.info["bulk_velocity"])
    s = sim.snapshot()
    u0 = float(sc.v[sc.kind == FLUID, 0].mean())
    ub = float(s.v[s.kind == FLUID, 0].mean())
    assert 0.98 * u0 < ub < 0.999 * u0
    assert sim.energy()["works"]["wall_stress"] == 0.0 and sim.energy()["works"]["viscous"] < 0.0


@pytest.mark.slow
@pytest.mark.parametrize("walls", ["dbc", "adami"])
def test_the_bed_drags_the_flow_by_the_wall_model_alone(walls):
    """The 2D sub preset (present, log-law bed), 1 L/U: the fluid's streamwise momentum changes by the driving
    less the wall model's impulse, M dU_b = M g S T - int F_wm dt, within 10 % of the wall model's impulse (the
    rest is the -v div v term, which is not a pair force, and the SPS stress beside the bed). The bed is a smooth
    plane for pressure and continuity (physics.md 3.6). Measured: +0.016 (dbc) and -0.008 (adami) of the wall
    model's impulse; with the full grad W (slip_plane_axis None) the bed particles' pressure dragged the flow by
    another 1.20 (dbc) and 0.41 (adami) of it, and the flow decayed (12 L/U: U_b -13 % with dbc, -4.8 % with adami)."""
    cfg = config.resolve("open_channel_sub", None, ["scene.dim=2", f"scene.walls={walls}"])
    sc = config.build_scene(cfg)
    sim = Simulation(sc, config.build_params(cfg))
    f = sc.kind == FLUID
    M, T = sim.mass * f.sum(), sc.info["length"] / sc.info["bulk_velocity"]
    ub0 = float(sim.snapshot().v[f, 0].mean())
    impulse_wm = 0.0
    while sim.t < T:
        t0 = sim.t
        sim.step()
        impulse_wm += sim.wall_fn.bed_force() * (sim.t - t0)
    s = sim.snapshot()
    other = M * (float(s.v[f, 0].mean()) - ub0) - M * sc.body_force[0] * sim.t - impulse_wm
    assert impulse_wm < 0.0
    assert abs(other) < 0.1 * abs(impulse_wm)
