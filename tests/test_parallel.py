"""solver/parallel.py: the blocks of a parallel loop hold every item once, an equal share each, and enough blocks
for all threads."""
import numpy as np
import pytest
import taichi as ti

from conftest import assert_same_on_1_and_2_threads
from solver import parallel

CAP = 64 * parallel.CPU_BLOCK


def _layout(n, threads, kind):
    """(nb, item of each iteration) of parallel.spread and contiguous / strided, as a kernel computes them."""
    item = ti.field(ti.i32, shape=CAP)
    meta = ti.field(ti.i32, shape=3)

    @ti.kernel
    def lay(n: ti.i32, threads: ti.template(), strided: ti.template()):
        n_it, nb, per = parallel.spread(n, threads)
        meta[0], meta[1], meta[2] = n_it, nb, per
        for it in range(n_it):
            if ti.static(strided):
                item[it] = parallel.strided(it, nb, n)
            else:
                item[it] = parallel.contiguous(it, per, n)

    lay(n, threads, kind == "strided")
    n_it, nb, per = (int(v) for v in meta.to_numpy())
    assert n_it == nb * parallel.CPU_BLOCK <= CAP
    return nb, item.to_numpy()[:n_it].reshape(nb, parallel.CPU_BLOCK)


@pytest.mark.parametrize("kind", ["contiguous", "strided"])
@pytest.mark.parametrize("threads", [1, 2, 4])
@pytest.mark.parametrize("n", [1, 7, 100, 511, 512, 557, 1023, 5000, 20011])
def test_every_item_once_in_equal_shares(n, threads, kind):
    nb, items = _layout(n, threads, kind)
    got = items[items >= 0]
    assert np.array_equal(np.sort(got), np.arange(n))  # each item in exactly one iteration
    # blocks: the fewest of CPU_BLOCK items on one thread, at least BLOCKS_PER_THREAD a thread on more
    fewest = -(-n // parallel.CPU_BLOCK)
    assert nb == (fewest if threads == 1 else max(fewest, parallel.BLOCKS_PER_THREAD * threads))
    # no block holds more than an equal share, rounded up
    share = (items >= 0).sum(axis=1)
    assert share.max() == -(-n // nb) <= parallel.CPU_BLOCK
    if kind == "strided":
        assert share.max() - share.min() <= 1
    else:  # a block's items are consecutive, and the blocks in order: the plain loop's order
        assert np.array_equal(got, np.arange(n))


SAME_3D = """
import sys, numpy as np
from solver import backend, Params, Simulation, scene
backend.init("cpu", "f32", int(sys.argv[1]))
sim = Simulation(scene.dam_break(0.0073, dim=3), Params(method="sph"))
assert sim.pair_passes == "particles" and sim.spread_threads == int(sys.argv[1])
for _ in range(10):
    sim.step()
s = sim.snapshot()
np.savez(sys.argv[2], x=s.x, v=s.v, rho=s.rho, p=s.p)
"""


@pytest.mark.slow
def test_3d_passes_are_bit_identical_on_1_and_2_threads(tmp_path):
    """The 3D dam break (3,200 fluid particles: the passes over particles and the walls' pass share their items
    among the threads): the same state on 1 and on 2 threads, walls' pressure included."""
    assert_same_on_1_and_2_threads(SAME_3D, tmp_path)
