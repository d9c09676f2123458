"""Open-channel flow (physics.md 5.3): the scene, periodic faces, the statistics, short preset runs."""
import json
import math

import numpy as np
import pytest

from app import channel_stats, config
from solver import Params, Simulation, kernel, scene
from solver.errors import ConfigError
from solver.scene import FLUID, WALL

NU, G = 1.0e-6, 9.81


# ---------------------------------------------------------------- scene

def test_friction_law_and_slope():
    """u* solves the depth-averaged log law; S = u*^2/(g H); the initial profile is the wall law."""
    for H, U in ((0.229, 0.524), (0.0134, 1.49)):
        us = scene.friction_velocity(U, H, NU)
        assert abs(U / us - (math.log(H * us / NU) / 0.41 + 5.0 - 1 / 0.41)) < 1e-10
        sc = scene.open_channel(depth=H, bulk_velocity=U, fluctuation=0.0)
        assert sc.info["u_star"] == pytest.approx(us, rel=1e-12)
        assert sc.body_force[0] == pytest.approx(G * us**2 / (G * H), rel=1e-12)  # g S
        assert sc.body_force[1] == -G and sc.body_force[2] == 0.0
        assert sc.c0 == pytest.approx(10 * max(1.5 * U, math.sqrt(G * H)))
        f = sc.kind == FLUID
        y = sc.x[f, 1]
        assert np.allclose(sc.v[f, 0], us * scene.log_law_u_plus(y * us / NU))
        assert abs(sc.v[f, 0].mean() / U - 1) < 0.02  # the lattice average of the log law is close to U
    yc = scene.log_law_crossing()
    assert 10.5 < yc < 11.0 and abs(yc - (math.log(yc) / 0.41 + 5.0)) < 1e-12
    # the targets of physics.md 5.3
    sub, sup = config.build_scene(config.resolve("open_channel_sub")), config.build_scene(
        config.resolve("open_channel_super"))
    assert sub.info["re_target"] == pytest.approx(1.2e5, rel=0.01) and sub.info["fr_target"] == pytest.approx(0.35, abs=0.01)
    assert sup.info["re_target"] == pytest.approx(2.0e4, rel=0.01) and sup.info["fr_target"] == pytest.approx(4.1, abs=0.02)


def test_open_channel_geometry_and_seed():
    sc = scene.open_channel(dx=0.229 / 10, seed=3)
    sc.validate()
    assert sc.info["counts"] == (42, 10, 20) and sc.n_fluid == 8400
    nl = scene.wall_layers(sc.h, sc.dx)
    assert np.count_nonzero(sc.kind == WALL) == 42 * 20 * nl
    assert sc.periodic == (True, False, True)
    assert sc.box_hi[0] == pytest.approx(42 * sc.dx) and sc.box_hi[2] == pytest.approx(20 * sc.dx)
    assert sc.box_hi[1] >= 2.9 * sc.info["depth"]  # headroom for splashes
    assert np.all(sc.x[sc.kind == WALL, 1] < 0) and np.all(sc.x[sc.kind == FLUID, 1] > 0)
    # hydrostatic density
    f = sc.kind == FLUID
    assert np.allclose(sc.rho[f], scene.hydrostatic_density(sc.x[f, 1], sc.info["depth"], sc.rho0, sc.c0))
    # seeded fluctuations: same seed, same field; zero mean; the requested size
    again = scene.open_channel(dx=0.229 / 10, seed=3)
    other = scene.open_channel(dx=0.229 / 10, seed=4)
    calm = scene.open_channel(dx=0.229 / 10, fluctuation=0.0)
    assert np.array_equal(sc.v, again.v) and not np.array_equal(sc.v, other.v)
    d = sc.v[f] - calm.v[f]
    assert np.allclose(d.mean(0), 0, atol=1e-12)
    assert d.std() / sc.info["u_star"] == pytest.approx(0.1, rel=0.05)
    # 2D variant
    s2 = scene.open_channel(dx=0.229 / 8, dim=2)
    s2.validate()
    assert s2.periodic == (True, False) and s2.n_fluid == 34 * 8


def test_periodic_lengths_are_checked():
    with pytest.raises(ConfigError, match="3 x 2h"):
        scene.open_channel(dx=0.229 / 4, width_over_depth=1.5)  # 6 particles < 7.8 dx
    with pytest.raises(ConfigError) as err:
        config.resolve("open_channel_sub", overrides=["scene.width_over_depth=0.5"])
    assert str(err.value).startswith("scene.width_over_depth") and "3 x 2h" in str(err.value)
    with pytest.raises(ConfigError, match="scene.dx"):
        config.resolve("open_channel_sub", overrides=["scene.dx=0.2"])


# ---------------------------------------------------------------- periodic faces

@pytest.mark.slow
def test_particles_crossing_periodic_faces_are_kept():
    """Fast flow plus a spanwise drift: many particles cross x = L and z = W (and z = 0); none is lost
    or duplicated, the count and the total mass are constant, every particle stays inside the box."""
    sc = scene.open_channel(dx=0.0134 / 5, depth=0.0134, bulk_velocity=1.49, seed=2)
    f = sc.kind == FLUID
    sc.v[f, 2] += np.where(sc.x[f, 2] < 0.5 * sc.box_hi[2], -1.0, 1.0)  # toward both spanwise faces
    sim = Simulation(sc, Params(method="present"))
    mass0 = float(sim.m.to_numpy().sum())
    L, W = sc.box_hi[0], sc.box_hi[2]
    prev = sim.snapshot().x
    crossed_x = crossed_z = 0
    for _ in range(8):
        for _ in range(25):
            sim.step()
        s = sim.snapshot()
        dxs = s.x[:, 0] - prev[:, 0]
        dzs = s.x[:, 2] - prev[:, 2]
        crossed_x += int(np.count_nonzero(dxs < -0.5 * L))
        crossed_z += int(np.count_nonzero(np.abs(dzs) > 0.5 * W))
        prev = s.x
        pid = sim.pid.to_numpy()
        assert np.array_equal(np.sort(pid), np.arange(sc.n))  # no particle lost or duplicated
        assert np.count_nonzero(s.kind == FLUID) == sc.n_fluid
        assert float(sim.m.to_numpy().sum()) == pytest.approx(mass0, rel=1e-6)
        xf = s.x[s.kind == FLUID]
        assert np.all((xf[:, 0] >= 0) & (xf[:, 0] < L) & (xf[:, 2] >= 0) & (xf[:, 2] < W))
        assert np.all(np.isfinite(s.x)) and np.allclose(s.x[s.kind == WALL], sc.x[sc.kind == WALL], atol=1e-7)
    assert crossed_x > 100 and crossed_z > 100  # the faces were crossed, many times


# ---------------------------------------------------------------- statistics on a synthetic field

def _geom(us, H, nx, ny, nz, nu=NU):
    dx = H / ny
    return {"dim": 3, "dx": dx, "depth": H, "length": nx * dx, "width": nz * dx, "nu": nu, "visc_mult": 1.0,
            "g": G, "slope": us**2 / (G * H), "u_star_target": us, "bulk_velocity_target": 1.0,
            "kappa": 0.41, "log_b": 5.0, "n_fluid": nx * ny * nz, "n_particles": nx * ny * nz, "wall_layers": 3,
            "method": "synthetic", "cs": 0.0, "flow_through_time": nx * dx / 1.0}


def _synthetic(us, H, nx=16, ny=12, nz=8, times=(0.0, 0.5, 1.0, 1.5, 2.0), a=0.0, b=0.0, drift=0.0,
               profile=None, b_rate=0.0):
    """Lattice particles with u = the log law at their height (or profile(y)), translated in x with time;
    +-a on u (checkerboard in x) and +-b (1 + b_rate t) on v (checkerboard in z), zero-mean in every plane."""
    dx = H / ny
    x0 = scene.lattice((0.0, 0.0, 0.0), (nx, ny, nz), dx)
    ix, iz = np.rint(x0[:, 0] / dx - 0.5).astype(int), np.rint(x0[:, 2] / dx - 0.5).astype(int)
    s_u, s_v = np.where(ix % 2 == 0, 1.0, -1.0), np.where(iz % 2 == 0, 1.0, -1.0)
    u = us * (np.log(x0[:, 1] * us / NU) / 0.41 + 5.0) if profile is None else profile(x0[:, 1])
    snaps = []
    for t in times:
        x = x0.copy()
        x[:, 0] = np.mod(x[:, 0] + 7 * dx * t, nx * dx)  # carried downstream across the periodic face
        v = np.zeros_like(x)
        v[:, 0] = u + a * s_u + drift * t
        v[:, 1] = b * (1.0 + b_rate * t) * s_v
        snaps.append({"t": t, "x": x, "v": v, "kind": np.zeros(len(x), np.int8), "nu_t": np.zeros(len(x))})
    return snaps


def test_statistics_of_a_known_log_profile():
    us, H, ny = 0.03, 0.2, 12
    snaps = _synthetic(us, H, ny=ny, a=0.004, b=0.002)
    geom = _geom(us, H, 16, ny, 8)
    res = channel_stats.channel_statistics(snaps, geom)
    s, p = res["summary"], res["profile"]
    assert s["window"] == [1.0, 2.0] and s["window_snapshots"] == 3  # the last half by default
    assert s["u_star_slope"] == pytest.approx(us, rel=1e-12)
    assert s["u_star_bed"] == pytest.approx(us, rel=1e-9)  # steady: momentum balance = slope
    assert s["u_star_fit"] == pytest.approx(us, rel=1e-9)  # the Clauser fit recovers the law's u*
    assert s["depth"] == pytest.approx(H, rel=1e-12) and s["depth_from_mass"] == pytest.approx(H, rel=1e-12)
    assert s["surface_roughness"] == pytest.approx(0.0, abs=1e-12)
    y = (np.arange(ny) + 0.5) * H / ny
    exact = us * (np.log(y * us / NU) / 0.41 + 5.0)
    assert np.allclose(p["u"][:ny], exact, rtol=1e-12) and np.allclose(p["y_mean"][:ny], y, rtol=1e-12)
    assert np.allclose(p["u_plus"][:ny], p["u_plus_log"][:ny], rtol=1e-12)
    assert np.all(p["valid"][:ny] == 1)
    assert s["log_region"]["bins"] == 2 and s["loglaw_rms"] < 1e-9  # y+ >= 30 and y <= 0.2 H
    assert max(s["loglaw_rms_by_u_star"].values()) < 1e-8
    assert np.allclose(p["u_rms"][:ny], 0.004) and np.allclose(p["v_rms"][:ny], 0.002)
    assert np.allclose(p["w_rms"][:ny], 0.0) and np.allclose(p["uv"][:ny], 0.0, atol=1e-15)
    U_b = exact.mean()
    assert s["bulk_velocity"] == pytest.approx(U_b, rel=1e-12)
    assert s["Re"] == pytest.approx(U_b * H / NU, rel=1e-12) and s["Fr"] == pytest.approx(U_b / math.sqrt(G * H))
    assert s["steady"] and abs(s["drift"]) < 1e-12
    # the total stress of a log law is nu du/dy, small: the extrapolation is not u* here, only finite
    assert math.isfinite(s["u_star_stress"]) or math.isnan(s["u_star_stress"])
    # a chosen window
    res2 = channel_stats.channel_statistics(snaps, geom, t_from=0.0, t_to=0.6)
    assert res2["summary"]["window_snapshots"] == 2


def test_wall_model_u_star_log_wake_and_shear_of_a_known_profile():
    """With scene.bed = log_law, channel-stats reports the wall model's u* from the snapshots: on a log-law field
    it is the law's u*. A Coles log-wake profile (Pi = 0.2) is 0 from the log-wake law; the shear measure
    u(0.9 H) - u(first bin) of a log law is ln(0.9 H / y_1) / kappa, of a plug 0."""
    us, H, ny = 0.03, 0.2, 12
    geom = {**_geom(us, H, 16, ny, 8), "bed": "log_law", "bed_roughness": 0.0, "h": 1.3 * H / ny}
    s = channel_stats.channel_statistics(_synthetic(us, H, ny=ny), geom)["summary"]
    assert s["u_star_wall_model"] == pytest.approx(us, rel=1e-9)
    y1 = 0.5 * H / ny
    assert s["shear_over_u_star"] == pytest.approx(math.log(0.9 * H / y1) / 0.41, rel=0.01)
    assert s["shear_log_law_over_u_star"] == pytest.approx(math.log(0.9 * H / y1) / 0.41, rel=1e-12)

    def wake(y):
        return us * (np.log(y * us / NU) / 0.41 + 5.0 + 2 * 0.2 / 0.41 * np.sin(0.5 * math.pi * y / H) ** 2)
    s = channel_stats.channel_statistics(_synthetic(us, H, ny=ny, profile=wake), geom)["summary"]
    assert s["log_wake"]["rms"] < 1e-9 and s["log_wake"]["bins"] == ny and s["loglaw_rms"] > 0.01
    s = channel_stats.channel_statistics(_synthetic(us, H, ny=ny, profile=lambda y: 0 * y + 20 * us), geom)["summary"]
    assert abs(s["shear_over_u_star"]) < 1e-9
    # four bins: the top one's centre, 0.875 H, lies below 0.9 H; the shear is taken there and says so
    geom4 = {**_geom(us, H, 16, 4, 8), "bed": "log_law", "bed_roughness": 0.0, "h": 1.3 * H / 4}
    s = channel_stats.channel_statistics(_synthetic(us, H, ny=4), geom4)["summary"]
    assert s["shear_top_over_H"] == pytest.approx(0.875, rel=1e-9)
    assert s["shear_over_u_star"] == pytest.approx(math.log(7.0) / 0.41, rel=0.01)
    assert s["shear_log_law_over_u_star"] == pytest.approx(math.log(7.0) / 0.41, rel=1e-12)
    # a no-slip run has no wall model
    assert math.isnan(channel_stats.channel_statistics(_synthetic(us, H, ny=ny), _geom(us, H, 16, ny, 8))["summary"][
        "u_star_wall_model"])


def test_bed_shear_from_the_momentum_balance_and_the_wall_gradient():
    """A bulk velocity changing at A m/s^2: u*_bed^2 = H (g S - A); a linear profile: u*_wall = u*."""
    us, H, A = 0.03, 0.2, -0.05
    snaps = _synthetic(us, H, drift=A, times=tuple(0.25 * k for k in range(9)))
    res = channel_stats.channel_statistics(snaps, _geom(us, H, 16, 12, 8))
    s = res["summary"]
    assert s["dUb_dt"] == pytest.approx(A, rel=1e-9)
    assert s["u_star_bed"] == pytest.approx(math.sqrt(H * (G * us**2 / (G * H) - A)), rel=1e-9)
    assert not s["steady"] and s["drift"] == pytest.approx(A * 1.0 / s["bulk_velocity"], rel=1e-9)
    # viscous sublayer everywhere: u = u*^2 y / nu, with a large viscosity so that y+ stays small
    nu = 1e-3
    snaps = _synthetic(us, H, profile=lambda y: us**2 * y / nu)
    res = channel_stats.channel_statistics(snaps, _geom(us, H, 16, 12, 8, nu=nu))
    assert res["summary"]["u_star_wall"] == pytest.approx(us, rel=1e-12)
    assert res["summary"]["first_bin_y_plus"] < 5


def test_growing_fluctuations_are_not_steady():
    """U_b constant but v' growing 2 x over the window (1 .. 2 s): fluct_drift = slope * span / mean."""
    us, H = 0.03, 0.2
    snaps = _synthetic(us, H, b=0.002, b_rate=1.0)
    s = channel_stats.channel_statistics(snaps, _geom(us, H, 16, 12, 8))["summary"]
    assert abs(s["drift"]) < 1e-12
    # v_rms = 0.002 (1 + t) at t = 1, 1.5, 2: slope 0.002, mean 0.005, span 1 -> 0.4
    assert s["fluct_drift"] == pytest.approx(0.4, rel=1e-6) and not s["steady"]
    s = channel_stats.channel_statistics(_synthetic(us, H, b=0.002, b_rate=0.1), _geom(us, H, 16, 12, 8))["summary"]
    assert s["fluct_drift"] == pytest.approx(0.0002 / 0.00230, rel=1e-6) and s["steady"]


def test_surface_elevation_ignores_droplets():
    dx, L, W = 0.01, 0.16, 0.08
    x = scene.lattice((0.0, 0.0, 0.0), (16, 10, 8), dx)
    x = np.concatenate([x, [[0.05, 0.5, 0.05]]])  # a droplet far above the water
    eta = channel_stats.surface_elevation(x, dx, L, W)
    assert eta.shape == (8, 4) and np.allclose(eta, 0.1)


# ---------------------------------------------------------------- short coarse runs of the presets

@pytest.mark.slow
@pytest.mark.parametrize("name", ["open_channel_sub", "open_channel_super"])
@pytest.mark.parametrize("pressure", ["wcsph", "dfsph"])
def test_preset_short_coarse_run(name, pressure):
    """dx = H/5, 0.1 flow-through, either pressure solver: stable, flowing downstream at about the target bulk
    velocity, the density within 5 % of rho0 (DFSPH's, a kernel sum that the free surface's missing neighbours
    lower, compressed by at most 1 %)."""
    cfg0 = config.resolve(name)
    H = cfg0["scene"]["depth"]
    cfg = config.resolve(name, overrides=[(["scene", "dx"], H / 5), (["physics", "pressure"], pressure)])
    sc = config.build_scene(cfg)
    assert sc.n_fluid == 21 * 5 * 10
    sim = Simulation(sc, config.build_params(cfg))
    U, T = sc.info["bulk_velocity"], sc.info["length"] / sc.info["bulk_velocity"]
    s0 = sim.snapshot()
    x_sum = 0.0
    t_prev, ub_prev = 0.0, float(s0.v[s0.kind == FLUID, 0].mean())
    for k in range(1, 5):
        sim.advance_to(0.025 * k * T)
        s = sim.snapshot()
        ub = float(s.v[s.kind == FLUID, 0].mean())
        x_sum += 0.5 * (ub + ub_prev) * (sim.t - t_prev)
        t_prev, ub_prev = sim.t, ub
    f = s.kind == FLUID
    v = s.v[f]
    assert np.all(np.isfinite(s.x)) and np.all(np.isfinite(v))
    assert 0.8 * U < v[:, 0].mean() < 1.2 * U  # downstream, the right order of magnitude
    assert abs(v[:, 1].mean()) < 0.05 * U and abs(v[:, 2].mean()) < 0.05 * U
    assert x_sum == pytest.approx(U * sim.t, rel=0.2)  # the fluid moved about U t downstream
    if pressure == "wcsph":
        assert np.abs(s.rho[f] / sc.rho0 - 1).max() < 0.05
    else:
        assert (s.rho[f] / sc.rho0 - 1).max() < 0.01
    eta = channel_stats.surface_elevation(s.x[f], sc.dx, sc.info["length"], sc.info["width"])
    assert abs(np.nanmean(eta) / sc.info["depth"] - 1) < 0.1
    e = sim.energy()  # the slope's work across the periodic faces booked (physics.md 3.8)
    assert e["works"]["periodic"] > 0.0 and abs(e["closure"]) < 0.1 * e["works"]["periodic"]


@pytest.mark.slow
def test_channel_stats_command_runs_and_writes(tmp_path):
    """sph-app channel-stats RUN_DIR --run: a tiny run, then CSV, JSON, plots and the figure-7 images."""
    from app.cli import main
    out = tmp_path / "run"
    rc = main(["channel-stats", str(out), "--run", "--preset", "open_channel_super", "--dx", str(0.0134 / 5),
               "--t-end", "0.004", "--set", "time.snapshot_interval=0.001", "--set", "time.frame_interval=0.002",
               "--quiet"])
    assert rc == 0
    st = out / "channel_stats"
    for name in ("stats.json", "profile.csv", "series.csv", "profile_plus.png", "intensities.png", "surface.png",
                 "figure7.png", "figure7_t0.png"):
        assert (st / name).is_file(), name
    s = json.loads((st / "stats.json").read_text())
    assert s["window_snapshots"] == 3 and s["run"]["status"] == "completed"
    assert 0.5 < s["bulk_velocity"] / 1.49 < 1.5 and s["Fr"] > 2 and s["n_fluid"] == 1050
    # the same statistics from the finished folder, with a chosen window and u*
    rc = main(["channel-stats", str(out), "--from", "0", "--ustar", "fit", "--no-images", "--quiet",
               "--out", str(tmp_path / "again")])
    assert rc == 0
    s2 = json.loads((tmp_path / "again" / "stats.json").read_text())
    assert s2["window_snapshots"] == 5 and s2["u_star_used"] == "fit"
    assert main(["channel-stats", str(tmp_path / "missing"), "--quiet"]) == 2


@pytest.mark.slow
def test_the_kernel_correction_keeps_the_channel_sheared():
    """The 2D sub channel at dx = H/10 (log-law bed) from its log-law start, 1 L/U: with grad W the particle
    lattice carries the bed's stress like a solid and the profile flattens into a plug (measured
    u(0.9 H) - u(first layer) = 0.3 u*, the log law's 6.9 at the start); with the corrected gradient it stays
    sheared (6.2 u* measured) and keeps its bulk velocity (1.003 U). physics.md 4.5, docs/channel.md."""
    shear, ub = {}, {}
    for kc in (False, True):
        sc = scene.open_channel(dim=2, seed=1, depth=0.229, bulk_velocity=0.524, bed="log_law")
        sim = Simulation(sc, Params(method="present", kernel_correction=kc))
        U, us, dx = sc.info["bulk_velocity"], sc.info["u_star"], sc.dx
        sim.advance_to(sc.info["length"] / U)
        s = sim.snapshot()
        f = s.kind == FLUID
        y, u = s.x[f, 1], s.v[f, 0]
        shear[kc] = (u[(y > 8 * dx) & (y < 9 * dx)].mean() - u[y < dx].mean()) / us
        ub[kc] = u.mean() / U
        assert not sim.lost_particles() and sim.max_wall_depth == 0.0
    assert shear[False] < 1.5 and shear[True] > 5.0
    assert abs(ub[True] - 1.0) < 0.02


def _summation_to_evolved_density(sim, sc):
    """mean(sum_b m W_ab) / mean(rho_a) over the fluid particles whose support lies inside the fluid
    (3 dx above the bed, 4 dx below the surface; x periodic): 1 where the evolved density measures the packing."""
    s = sim.snapshot()
    f = s.kind == FLUID
    x, rho, dx, L = s.x[f], s.rho[f], sc.dx, sc.info["length"]
    inner = (x[:, 1] > 3 * dx) & (x[:, 1] < sc.info["depth"] - 4 * dx)
    d = x[inner][:, None, :] - x[None, :, :]
    d[..., 0] -= L * np.round(d[..., 0] / L)
    rho_sum = (sim.mass * kernel.w_np(np.sqrt((d**2).sum(-1)), sim.h, 2)).sum(1)
    return rho_sum.mean() / rho[inner].mean()


@pytest.mark.slow
def test_the_corrected_channel_keeps_its_packing_in_its_density():
    """The 2D sub channel with the kernel correction, 2 L/U: continuity keeps grad W (physics.md 4.5), so the
    evolved density follows the kernel sum of the packing, and the shear-driven repacking raises the pressure
    that resists it. With the corrected gradient in continuity too, the density stayed while the packing
    compacted: the kernel sum rose 1.35 % against it in 2 L/U (4.5 % in 6 L/U, with the surface 6.6 % lower);
    with grad W it moved -0.02 %. Bound: 0.4 %."""
    sc = scene.open_channel(dim=2, seed=1, depth=0.229, bulk_velocity=0.524, bed="log_law")
    sim = Simulation(sc, Params(method="present", kernel_correction=True))
    start = _summation_to_evolved_density(sim, sc)
    sim.advance_to(2.0 * sc.info["length"] / sc.info["bulk_velocity"])
    assert abs(_summation_to_evolved_density(sim, sc) / start - 1.0) < 0.004
    assert sim.energy()["works"]["kernel_correction"] != 0.0  # its work is booked (physics.md 4.5)


@pytest.mark.slow
def test_the_supercritical_bed_keeps_the_flow_on_it():
    """The supercritical preset in 2D (dx = H/10, log-law bed, its Adami walls), 1.25 L/U: the lowest tenth of
    the fluid stays within 0.8 dx of the bed face on average (0.50 dx at the start, 0.58 measured). With dbc
    walls the bed particles, compressed by the start's impacts and held at or above rho0 by their floor
    (physics.md 3.6), keep a pressure the fluid's weight cannot hold down: the flow lifted off the bed to
    2.03 dx (3D: 1.57 dx after 1.3 L/U, the whole 20 L/U run at 1.57 dx)."""
    cfg = config.resolve("open_channel_super", None, ["scene.dim=2"])
    sc = config.build_scene(cfg)
    sim = Simulation(sc, config.build_params(cfg))
    sim.advance_to(1.25 * sc.info["length"] / sc.info["bulk_velocity"])
    s = sim.snapshot()
    y = np.sort(s.x[s.kind == FLUID, 1])
    assert y[: len(y) // 10].mean() < 0.8 * sc.dx
    # Adami's bed may let a particle past its face, and pushes it back (measured: none past it here; 3D: 0.42 dx)
    assert not sim.lost_particles() and sim.max_wall_depth < 0.1 * sc.dx


@pytest.mark.slow
@pytest.mark.parametrize("integrator,pressure", [("verlet", "wcsph"), ("symplectic", "wcsph")])
def test_the_slopes_work_across_the_periodic_face_is_booked(integrator, pressure):
    """The 2D subcritical channel (dx = H/8, log-law bed), 0.2 L/U: the slope's driving work that the wrapped
    positions' potential drops at the periodic face is booked as `periodic`, m_fluid g S times the fluid's mean
    displacement within 10 %, and the budget closes to a tenth of it (without the booking the closure error
    was that work: physics.md 3.8). Verlet's advance and the lanes' symplectic update each wrap; DFSPH's drift
    wraps as the advance does, and the 3D presets' short runs check it."""
    cfg = config.resolve("open_channel_sub", None, ["scene.dim=2", "scene.dx=0.0286",
                                                    f"physics.integrator={integrator}", f"physics.pressure={pressure}"])
    sc = config.build_scene(cfg)
    sim = Simulation(sc, config.build_params(cfg))
    T = sc.info["length"] / sc.info["bulk_velocity"]
    drive = sc.n_fluid * sc.rho0 * sc.dx ** 2 * sc.body_force[0]  # m_fluid g S [N/m]
    x_sum, t_prev = 0.0, 0.0
    ub_prev = float(sc.v[sc.kind == FLUID, 0].mean())
    for k in range(1, 5):
        sim.advance_to(0.05 * k * T)
        s = sim.snapshot()
        ub = float(s.v[s.fluid, 0].mean())
        x_sum += 0.5 * (ub + ub_prev) * (sim.t - t_prev)
        t_prev, ub_prev = sim.t, ub
    e = sim.energy()
    assert e["works"]["periodic"] == pytest.approx(drive * x_sum, rel=0.1)
    assert abs(e["closure"]) < 0.1 * e["works"]["periodic"]
