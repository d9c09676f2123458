"""Divergence-free SPH (solver/dfsph.py, docs/physics.md 3.10): the solves reach their tolerances, the tank at
rest holds its hydrostatic pressure, the energy audit closes with the projection's work booked, a live switch
and a checkpoint carry the pressure over."""
import numpy as np
import pytest

from conftest import assert_same_on_1_and_2_threads
from solver import ConfigError, Params, Simulation, scene

G = 9.81


def _run(sc, t_end, **params):
    sim = Simulation(sc, Params(pressure="dfsph", **params))
    sim.advance_to(t_end)
    return sim


def test_the_density_solve_leaves_the_compression_within_its_tolerance():
    """After each step the new positions' summation density (computed afresh) is compressed, on the mean over
    the fluid and the wet walls, by no more than a few times the tolerance: the solve predicts it to first order in
    dt (the dam break's falling column at 7.3 mm, where the solve works hardest)."""
    sim = Simulation(scene.dam_break(dx=0.0073, walls="summation"), Params(method="sph", pressure="dfsph"))
    tol = 0.01 * sim.params.dfsph_density_error
    for _ in range(30):
        sim.step()
        st = sim.solver_stats
        assert st["iterations_density"] < sim.params.dfsph_max_iterations
        assert st["density_error"] <= sim.params.dfsph_density_error
        nf, wet = sim.nf, sim.df_wet.to_numpy()[: sim.df_n_wet[None]]
        rho = sim.df_rho.to_numpy()
        compression = np.concatenate([np.maximum(rho[:nf] - 1.0, 0.0), np.maximum(rho[wet] - 1.0, 0.0)])
        assert compression.mean() < 5 * tol
        assert compression.max() < 0.01  # no particle 1 % compressed


def test_the_divergence_solve_removes_an_imposed_compression():
    """A tank at rest given the velocity u = 1 m/s sin(2 pi x / L), which converges on the middle: the divergence
    solve brings the fluid's density change over dt, measured by the continuity pass of WCSPH (an independent
    code path, Simulation.density_rate), from over 5 times its tolerance to within it (the solve's own mean also
    counts the wet walls, about a tenth as many). Without the solve it stays where it was."""
    sc = scene.tank_at_rest(0.01, walls="summation")
    sim = Simulation(sc, Params(method="sph", pressure="dfsph"))
    sim._df_begin()
    nf, dt, tol = sim.nf, 2e-3, 0.01 * sim.params.dfsph_divergence_error
    v = np.zeros_like(sim.v.to_numpy())
    v[:nf, 0] = 1.0 * np.sin(2 * np.pi * sim.x.to_numpy()[:nf, 0] / sc.info["tank_length"])
    sim.v.from_numpy(v)

    def compression():
        rate = sim.density_rate()[sim.pid.to_numpy()[:nf]] / sim.rho0
        return np.mean(np.maximum(dt * rate, 0.0))

    assert compression() > 5 * tol
    iterations, _ = sim._df_solve(sim.v, dt, False)
    assert iterations < sim.params.dfsph_max_iterations
    assert compression() < 1.25 * tol


@pytest.mark.slow
@pytest.mark.parametrize("dx", [0.01, 0.008])
def test_a_tank_at_rest_keeps_its_hydrostatic_pressure_and_holds_still(dx):
    """The tank at rest (sph, 1 s, sampled every 10 ms): the read-out pressure at mid-depth and in the bottom
    layer, averaged over t >= 0.5 s, within 3.5 % of rho0 g (H - y) (measured: 0.991 and 0.979 at 10 mm, 0.974
    and 0.967 at 8 mm; at 10 mm the landing's shortened steps read 0.873 and 0.904 before they were even),
    nothing into the walls, and the strict rule: no growth of the RMS speed from 0.5 s to 1 s and below 2 % of
    sqrt(g H)."""
    sc = scene.tank_at_rest(dx, walls="summation")
    sim = Simulation(sc, Params(method="sph", pressure="dfsph"))
    H = sc.info["depth"]
    rms, mid, bottom = {}, [], []
    for k in range(1, 101):
        sim.advance_to(0.01 * k)
        s = sim.snapshot()
        f = s.fluid
        y = s.x[f, 1]
        speed = np.linalg.norm(s.v[f], axis=1)
        rms[k] = np.sqrt((speed ** 2).mean())
        if k >= 50:
            band = np.abs(y - H / 2) < dx
            mid.append(np.mean(s.p[f][band] / (1000.0 * G * (H - y[band]))))
            low = y < dx
            bottom.append(np.mean(s.p[f][low]) / (1000.0 * G * (H - dx / 2)))
    assert abs(np.mean(mid) - 1.0) < 0.035
    assert abs(np.mean(bottom) - 1.0) < 0.035
    assert sim.max_wall_depth == 0.0 and not sim.lost_particles()
    at_half = np.mean([rms[k] for k in range(45, 51)])
    at_one = np.mean([rms[k] for k in range(95, 101)])
    assert at_one <= at_half and at_one < 0.02 * np.sqrt(G * H)


def test_the_energy_budget_closes_with_the_projection_booked():
    """Dam break at 7.3 mm to 0.4 s (the impact included): the closure within 1e-4 of E0, and the pressure
    solves' work dissipates (an incompressible impact loses energy; a solve that put energy in would show)."""
    sim = _run(scene.dam_break(dx=0.0073, walls="summation"), 0.4, method="present")
    e = sim.energy()
    assert abs(e["closure"]) < 1e-4 * e["total_0"]
    assert e["works"]["projection"] < 0.0
    assert e["internal"] == 0.0 and e["walls_stored"] == 0.0  # an incompressible fluid stores none


def test_a_live_switch_carries_the_pressure_over_and_the_budget_closes():
    """WCSPH -> DFSPH -> WCSPH on the dam break: the audit's reference moves by the internal energies one scheme
    stores, so the closure stays small; the first DFSPH step starts from WCSPH's pressure (no jolt: the kinetic
    energy changes by less than its gravity share), and WCSPH's density returns from DFSPH's pressure."""
    sim = Simulation(scene.dam_break(dx=0.0073, walls="summation"), Params(method="sph"))
    sim.advance_to(0.1)
    ke0 = sim.energy()["kinetic"]
    sim.params.pressure = "dfsph"
    sim.step()
    assert abs(sim.energy()["kinetic"] - ke0) < 0.05 * ke0
    sim.advance_to(0.2)
    s = sim.snapshot()
    p_df, ke1 = s.p[s.fluid].mean(), sim.energy()["kinetic"]
    sim.params.pressure = "wcsph"
    sim.step()
    s = sim.snapshot()
    assert abs(s.p[s.fluid].mean() - p_df) < 0.1 * p_df
    assert abs(sim.energy()["kinetic"] - ke1) < 0.05 * ke1
    sim.advance_to(0.25)
    e = sim.energy()
    assert abs(e["closure"]) < 5e-3 * e["total_0"]


def test_a_resumed_run_continues_bit_identically():
    """state() / load_state() carry the pressure sums, so the warm start of a resumed run is the same."""
    sc = scene.dam_break(dx=0.0073, walls="summation")
    a = _run(sc, 0.06, method="present")
    st = a.state()
    a.advance_to(0.09)
    b = Simulation(sc, Params(method="present", pressure="dfsph"))
    b.load_state(st)
    b.advance_to(0.09)
    sa, sb = a.snapshot(), b.snapshot()
    assert np.array_equal(sa.x, sb.x) and np.array_equal(sa.v, sb.v)


@pytest.mark.slow
def test_a_3d_tank_holds():
    """The 3D tank at rest (16 mm, dbc walls, whose sums DFSPH takes as the walls' own; the free-slip side walls
    smooth planes): 0.2 s without a leak, the bottom
    pressure within 5 % of hydrostatic."""
    sc = scene.tank_at_rest(0.016, dim=3, walls="dbc")
    sim = _run(sc, 0.2, method="sph")
    s = sim.snapshot()
    f = s.fluid
    low = s.x[f, 1] < 0.016
    H = sc.info["depth"]
    assert abs(np.mean(s.p[f][low]) / (1000.0 * G * (H - 0.008)) - 1.0) < 0.05
    assert sim.max_wall_depth == 0.0 and not sim.lost_particles()


def test_bad_solver_settings_are_refused():
    with pytest.raises(ConfigError, match="pressure"):
        Params(pressure="iisph")
    with pytest.raises(ConfigError, match="dfsph_density_error"):
        Params(dfsph_density_error=0.0)


def test_the_metrics_and_the_progress_line_show_the_solves():
    """metrics.csv's solver columns and the progress line carry the last step's solves, and the frames' label
    says DFSPH; empty (the usual label) under WCSPH."""
    from app import metrics
    from app.progress import solver_text
    sc = scene.dam_break(dx=0.0146, walls="summation")
    sim = _run(sc, 0.05, method="sph")
    row = metrics.frame_metrics(sim.snapshot(), sc, sim.energy(), sim.wall_report(), sim.solver_stats)
    assert row["solver_iterations"] == sim.solver_stats["iterations_density"] >= 2
    assert 0.0 <= row["solver_density_error"] <= sim.params.dfsph_density_error
    assert row["max_density_error"] >= 0.0 and row["internal_energy"] == 0.0
    assert solver_text(sim).startswith("  dfsph ") and "it," in solver_text(sim)
    assert sim.snapshot().params["density_diffusion"] == "DFSPH, div v = 0"  # the frames' label
    sim.params.pressure = "wcsph"
    assert solver_text(sim) == "" and sim.params.diffusion_label() == "no density diffusion"
    assert metrics.frame_metrics(sim.snapshot(), sc)["solver_iterations"] is None


BACKEND_RUN = """
import json, sys
import numpy as np
from solver import ConfigError, Params, Simulation, backend, scene
try:
    backend.init(sys.argv[1], "f32")
except ConfigError:
    sys.exit(77)  # no such back-end here
sim = Simulation(scene.dam_break(dx=0.0146, walls="summation"), Params(method="present", pressure="dfsph"))
p = []
for k in range(1, 41):  # samples every 5 ms; the fluid's mean pressure over the last 20
    sim.advance_to(0.005 * k)
    s = sim.snapshot()
    p.append(float(s.p[s.fluid].mean()))
e = sim.energy()
print(json.dumps({"steps": sim.step_count, "x": float(s.x[s.fluid, 0].mean()), "p": float(np.mean(p[20:])),
                  "closure": e["closure"] / e["total_0"]}))
"""


def _backend_run(arch: str) -> dict | None:
    import json
    import subprocess
    import sys
    from pathlib import Path
    r = subprocess.run([sys.executable, "-c", BACKEND_RUN, arch], cwd=Path(__file__).resolve().parents[1],
                       capture_output=True, text=True, timeout=600)
    if r.returncode == 77:
        return None
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_gpu_back_end_agrees_with_the_cpu_run():
    """The dam break (14.6 mm, present) to 0.2 s on Vulkan (Mesa's lavapipe where no GPU is; skipped without
    Vulkan) and on the CPU: the same steps, the fluid's mean x at 0.2 s within 0.3 % and its mean pressure over
    0.105 - 0.2 s within 2 %, and the energy budget closed on both (a kernel that wrote only some slots of a numpy
    argument left the others with another launch's values there: the closure read -21 E0). The bars are above
    the realisation's spread: CPU runs with grad v scaled by 1 +- 1e-7 and 1 + 1e-6 every step differ by up to
    0.08 % in x and 0.9 % in that mean pressure (one sample's, by 12 %: where each solve stops moves K), and
    lavapipe lay within both (measured: 0.03 % and 0.8 % from the unperturbed CPU run)."""
    gpu = _backend_run("vulkan")
    if gpu is None:
        pytest.skip("no Vulkan back-end (apt-get install mesa-vulkan-drivers)")
    cpu = _backend_run("cpu")
    assert gpu["steps"] == cpu["steps"]
    assert gpu["x"] == pytest.approx(cpu["x"], rel=3e-3)
    assert gpu["p"] == pytest.approx(cpu["p"], rel=2e-2)
    assert abs(gpu["closure"]) < 1e-4 and abs(cpu["closure"]) < 1e-4


@pytest.mark.slow
def test_a_3d_column_follows_the_2d_one():
    """The column (14.6 mm, sph, dbc walls) in 3D, 4 particles across between walls, and in 2D: the front and
    the height at 0.1 and 0.2 s within 5 % of the 2D run's (measured: the front 2.7 and 3.0 % ahead, the height
    within 1.6 %), with nothing lost and the budget closed."""
    marks = {}
    for dim in (2, 3):
        kw = {"dim": 3, "width_particles": 4} if dim == 3 else {}
        sim = Simulation(scene.dam_break(dx=0.0146, walls="dbc", **kw), Params(method="sph", pressure="dfsph"))
        for t in (0.1, 0.2):
            sim.advance_to(t)
            s = sim.snapshot()
            marks[dim, t] = (s.x[s.fluid, 0].max(), s.x[s.fluid, 1].max())
        e = sim.energy()
        assert not sim.lost_particles() and abs(e["closure"]) < 1e-4 * e["total_0"]
    for t in (0.1, 0.2):
        assert marks[3, t] == pytest.approx(marks[2, t], rel=0.05)


SAME_DFSPH = """
import sys, numpy as np
from solver import backend, Params, Simulation, scene
backend.init("cpu", "f32", int(sys.argv[1]))
sim = Simulation(scene.dam_break(0.0073), Params(method="present", pressure="dfsph"))
for _ in range(40):
    sim.step()
assert sim.df_serial and sim.df_serial_lists == (int(sys.argv[1]) == 1)  # the lists' fluid loop: parallel on 2
s = sim.snapshot()
np.savez(sys.argv[2], x=s.x, v=s.v, rho=s.rho, p=s.p, grad_v=s.grad_v)
"""


@pytest.mark.slow
def test_the_neighbour_lists_in_parallel_give_the_serial_run(tmp_path):
    """_df_factors' fluid loop runs in parallel on 2 threads and serially on 1: the same state, bit for bit
    (each particle writes only its own rows of the lists)."""
    assert_same_on_1_and_2_threads(SAME_DFSPH, tmp_path)


def test_presents_grad_v_from_the_lists_is_the_grid_pass_s():
    """_df_grad_v (present's grad v of the state a DFSPH step leaves, summed over its neighbour lists) against the
    update pass over the grid at dt = 0 (readouts._refresh_grad) on the same state, walls' ghost velocity included:
    within 1e-5 of the largest |grad v| (measured: 2.9e-7, float32 sums in another order)."""
    sim = Simulation(scene.dam_break(0.0146, walls="summation"), Params(method="present", pressure="dfsph"))
    sim.advance_to(0.15)
    assert sim.grad_valid
    lists = sim.grad_v.to_numpy()[:sim.nf].copy()
    sim._refresh_grad()
    grid = sim.grad_v.to_numpy()[:sim.nf]
    assert np.abs(lists - grid).max() < 1e-5 * np.abs(grid).max()


@pytest.mark.parametrize("method", ["sph", "present"])
def test_the_force_pass_sums_no_pressure_under_dfsph(method):
    """physics.md 3.10: DFSPH's force pass sums the viscous terms alone (ONLY_VISCOUS), the pressure being its solves'.
    Its acceleration does not change when every particle's p / rho^2 is set to a pressure of the equation of state's
    size, where the WCSPH force pass's does; its viscous acceleration is the WCSPH pass's on the same state (present:
    its one viscous loop, not the two loops of WCSPH's lanes)."""
    sim = Simulation(scene.dam_break(0.0146, walls="summation"), Params(method=method, pressure="dfsph"))
    sim.advance_to(0.05)
    c = sim._df_coefficients(sim._coefficients())

    def acc_with(p_r2):
        sim.p_r2.from_numpy(p_r2)
        sim._forces_phase(c)
        return sim.acc.to_numpy()[:sim.nf].copy()

    zero = np.zeros(sim.p_r2.shape[0], sim.p_r2.to_numpy().dtype)
    loaded = zero + np.random.default_rng(1).uniform(0.5, 1.5, zero.shape).astype(zero.dtype) * 9.81 * 0.146 / 1000.0
    assert np.array_equal(acc_with(zero), acc_with(loaded))
    a_visc = sim.a_visc.to_numpy()[:sim.nf].copy()
    wcsph = sim._coefficients()  # the same state through WCSPH's force pass
    sim.p_r2.from_numpy(zero)
    sim._forces_phase(wcsph)  # its viscous terms are DFSPH's: the same laminar (and SPS) sum, not zero
    ref = sim.a_visc.to_numpy()[:sim.nf]
    assert np.abs(ref).max() > 0.1 and np.abs(a_visc - ref).max() < 1e-4 * np.abs(ref).max()
    # the pressure moves WCSPH's acceleration
    sim.p_r2.from_numpy(loaded)
    sim._forces_phase(wcsph)
    assert np.abs(sim.acc.to_numpy()[:sim.nf] - acc_with(zero)).max() > 1.0
