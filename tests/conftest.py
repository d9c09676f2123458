import csv
import gc
import io
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# pytest-xdist's workers ignore SIGINT, and a child process inherits an ignored signal, so the Ctrl-C tests'
# runs would never see theirs: give the worker Python's own handler again (a child starts with the default)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread
        pass

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Taichi's offline cache for the suite's processes (the workers and the runs they start): a folder of its own, of
# up to 1 GiB. The suite compiles some 150 MB of kernels, and Taichi's default cache holds 100 MB and drops the
# least recently used quarter whenever it is fuller: there the suite evicted its own kernels run after run (and
# any other sph-app process on the machine evicts them from the shared folder). Set either variable to override.
os.environ.setdefault("TI_OFFLINE_CACHE_FILE_PATH",
                      os.path.join(os.path.expanduser("~"), ".cache", "taichi", "ticache-sph-app-tests"))
os.environ.setdefault("TI_OFFLINE_CACHE_MAX_SIZE_OF_FILES", str(1 << 30))


def _init_taichi():
    from solver import backend
    # under pytest-xdist (-n N) each worker is a process of its own: one thread each, so N workers share the cores
    backend.init("cpu", "f32", threads=1 if os.environ.get("PYTEST_XDIST_WORKER") else None)


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    """The Taichi runtime of the suite; a fresh one at the start of each group of tests (pytest_runtest_setup)."""
    _init_taichi()
    yield


# ---------------------------------------------------------------- groups of tests, each on a fresh runtime
#
# Taichi's offline cache keys a compiled kernel on the ids of the fields it touches, and a process numbers its
# fields in the order it makes them: a test finds its kernels in the cache only where the same tests ran before
# it in the same order. pytest-xdist's default scheduling hands the tests out by timing, so from run to run a
# test's kernels mostly missed the cache and were compiled anew (some 850 of the suite's 1,600 worker seconds).
# So the tests run in groups (GROUP_BY_FUNCTION: a test function with its parametrisations; elsewhere: a
# module), a group on one worker in its file order (the scheduler below), each group on a runtime of its own
# (Taichi initialised again, which numbers the fields from the start): a group's kernels are those of the run
# before. The longest groups start first (LONG_GROUPS), so that no worker is left with one at the end.
# Nothing a test checks changes: only which worker runs it, when, and on a runtime made for its group.

# modules whose test functions make groups of their own (long tests; no module-scoped Taichi fixture, which a
# fresh runtime would invalidate)
GROUP_BY_FUNCTION = ("test_tank_at_rest.py", "test_lanes.py")
# the groups that start first, longest first (the others follow in file order)
LONG_GROUPS = (  # measured with the cache warm, 2 workers on 2 cores: 53 .. 9 worker seconds (test_dfsph.py 45)
    "test_robustness.py", "test_dfsph.py", "test_tank_at_rest.py::test_tank_at_rest_holds", "test_energy.py",
    "test_tank_at_rest.py::test_the_kernel_correction_keeps_the_tank_at_rest", "test_compare.py", "test_channel.py",
    "test_tank_at_rest.py::test_settled_tank_at_rest", "test_wall_function.py",
    "test_tank_at_rest.py::test_the_symplectic_scheme_keeps_the_tank_at_rest", "test_cli.py", "test_simulation.py",
    "test_gui.py", "test_bench.py", "test_wall_pass.py", "test_integrator.py", "test_probes.py", "test_walls.py",
    "test_grid.py", "test_particles.py", "test_terms.py", "test_validate.py",
    "test_lanes.py::test_lane_passes_are_bit_identical_on_1_and_2_threads", "test_backend.py",
)


def group_of(nodeid: str) -> str:
    """The group of a test: its module, or in GROUP_BY_FUNCTION its function (parametrisations together)."""
    path, _, rest = nodeid.partition("::")
    if path.rsplit("/", 1)[-1] in GROUP_BY_FUNCTION and rest:
        return f"{path}::{rest.split('::')[0].split('[')[0]}"
    return path


def pytest_collection_modifyitems(session, config, items):
    """The long groups first (LONG_GROUPS), the rest in file order; a group's tests together, in file order."""
    rank = {g: k for k, g in enumerate(LONG_GROUPS)}
    first = {}
    for k, item in enumerate(items):
        first.setdefault(group_of(item.nodeid), k)
    items.sort(key=lambda it: (rank.get(group_of(it.nodeid).split("/")[-1], len(rank)),
                               first[group_of(it.nodeid)]))


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """Under -n with the default --dist load: whole groups to a worker, in the collection's order."""
    if config.getvalue("dist") != "load":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class GroupScheduling(LoadScopeScheduling):
        def _split_scope(self, nodeid):
            return group_of(nodeid)

    config.option.loadscopereorder = False  # the collection's order (LONG_GROUPS first), not the largest count
    return GroupScheduling(config, log)


_group = {"current": None}


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """A fresh Taichi runtime where a group starts, unless something of the runtime before is still alive (a
    Simulation of a module-scoped fixture): then the group goes on on that runtime."""
    group = group_of(item.nodeid)
    if group == _group["current"]:
        return
    first = _group["current"] is None
    _group["current"] = group
    if first:
        return  # the session fixture initialises Taichi
    from solver import backend
    if not backend.is_initialised():
        return
    gc.collect()
    if not backend.Fields._live:
        _init_taichi()


# ---------------------------------------------------------------- helpers the test files share

def assert_same_metrics(a: Path, b: Path) -> None:
    """Two metrics.csv files: the same rows, every column bit for bit but the energy audit's (ENERGY_COLUMNS),
    which agree to 1e-6 of the initial energy."""
    from app.metrics import ENERGY_COLUMNS
    ra = list(csv.DictReader(io.StringIO((a / "metrics.csv").read_text())))
    rb = list(csv.DictReader(io.StringIO((b / "metrics.csv").read_text())))
    assert len(ra) == len(rb) and ra and list(ra[0]) == list(rb[0])
    scale = abs(float(ra[0]["total_energy"]))
    for x, y in zip(ra, rb):
        assert {k: v for k, v in x.items() if k not in ENERGY_COLUMNS} == \
            {k: v for k, v in y.items() if k not in ENERGY_COLUMNS}
        for k in ENERGY_COLUMNS:
            assert abs(float(x[k]) - float(y[k])) <= 1e-6 * scale, (x["t"], k, x[k], y[k])


def assert_same_on_1_and_2_threads(script: str, tmp_path) -> None:
    """Run script (argv: threads, an .npz to write) in a process of its own on 1 and on 2 threads: the same
    arrays, bit for bit."""
    root = Path(__file__).resolve().parents[1]
    out = []
    for threads in (1, 2):
        f = tmp_path / f"t{threads}.npz"
        subprocess.run([sys.executable, "-c", script, str(threads), str(f)], cwd=root, check=True, timeout=300)
        out.append(np.load(f))
    for k in out[0].files:
        assert np.array_equal(out[0][k], out[1][k]), k


def random_box(seed=3, n=(16, 14), u=0.1):
    """A jittered periodic box of water with random velocities of about u."""
    from solver import scene
    rng = np.random.default_rng(seed)
    return scene.periodic_box(n, dx=0.01, jitter=0.1, seed=seed,
                              velocity=lambda x: u * rng.standard_normal(x.shape))
