"""solver/backend.py: the fields a Simulation takes over from a collected one (Fields), and compile errors that
still name the file and line."""
import gc

import numpy as np
import pytest
import taichi as ti

from solver import Params, Simulation, backend, scene


def _run(sim, steps=5):
    for _ in range(steps):
        sim.step()
    s = sim.snapshot()
    return s.x.copy(), s.v.copy(), s.rho.copy(), sim.energy()["total"]


def _fields(sim):
    return [sim.x, sim.v, sim.rho, sim.red[0], sim.fgrid.cell_start]


@pytest.mark.slow
def test_a_collected_simulations_fields_serve_the_next_one_as_new_fields_would():
    """The second Simulation of a layout runs on the first one's fields once that is collected, and its run is
    the same, bit for bit, as on new fields: the fields it takes over are zeroed as Taichi allocates them."""
    gc.collect()  # earlier tests' collected Simulations of this layout would be taken over before the first's
    backend.Fields._free.clear()
    sc = scene.dam_break(0.0146)
    first = Simulation(sc, Params(method="present"))
    fresh_run = _run(first)
    ids = [id(f) for f in _fields(first)]
    del first
    gc.collect()
    again = Simulation(sc, Params(method="present"))
    assert [id(f) for f in _fields(again)] == ids
    for a, b in zip(_run(again), fresh_run):
        assert np.array_equal(a, b)


@pytest.mark.slow
def test_live_simulations_never_share_a_field_and_other_layouts_get_new_ones():
    sc = scene.dam_break(0.0146)
    a, b = Simulation(sc, Params()), Simulation(sc, Params())
    assert not {id(f) for f in _fields(a)} & {id(f) for f in _fields(b)}
    ids = {id(f) for f in _fields(a)}
    reference = _run(a, 2)
    del a
    gc.collect()
    other = Simulation(scene.dam_break(0.0073), Params())  # another particle count: another layout
    assert not {id(f) for f in _fields(other)} & ids
    _run(other, 1)
    # and b, alive throughout, runs on its own fields undisturbed: the same 2 steps as a, bit for bit
    for x, y in zip(_run(b, 2), reference):
        assert np.array_equal(x, y)


def test_a_compile_error_names_the_file_and_line():
    @ti.kernel
    def broken():
        undefined_name_here[None] = 1.0  # noqa: F821

    with pytest.raises(Exception) as e:
        broken()
    assert __file__ in str(e.value) and "line" in str(e.value)


REINIT = """
import gc
from solver import Params, Simulation, backend, scene
backend.init("cpu", "f32", 1)
sc = scene.dam_break(0.0146)
alive = Simulation(sc, Params())
old = id(alive.x)
backend.init("cpu", "f32", 2)  # Taichi again: alive's fields belong to the runtime before
del alive
gc.collect()
new = Simulation(sc, Params())
new.step()
assert id(new.x) != old
print("ok")
"""


@pytest.mark.slow
def test_fields_of_a_runtime_before_a_reinitialisation_are_never_handed_out():
    """A Simulation alive when Taichi is initialised again, collected after: its fields are gone with the old
    runtime, and a new Simulation must not take them (it crashed in a launch)."""
    import subprocess
    import sys
    from pathlib import Path
    r = subprocess.run([sys.executable, "-c", REINIT], cwd=Path(__file__).resolve().parents[1], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-2000:]


def test_taichi_reads_a_functions_source_once_and_gets_what_inspect_gives(monkeypatch):
    """backend._read_each_source_once: the compiler's source read is inspect's, made once per function, and its
    reformatting of the lines is textwrap's."""
    import inspect
    import textwrap

    from taichi.lang import _wrap_inspect, kernel_impl
    assert backend.is_initialised()  # backend.init installed it
    calls = []
    original = inspect.getsourcelines
    monkeypatch.setattr(_wrap_inspect.inspect, "getsourcelines", lambda f: calls.append(f) or original(f))

    def a_function_never_read_before(x):
        return x + 1

    first = kernel_impl.getsourcelines(a_function_never_read_before)
    first[0].append("changed by a caller\n")  # a caller's list is its own
    second = kernel_impl.getsourcelines(a_function_never_read_before)
    assert second == original(a_function_never_read_before)
    assert calls == [a_function_never_read_before]  # read once
    text = "    def f(x):\n\treturn x  \n"
    for _ in range(2):  # the reformatting, computed once, is textwrap's
        assert kernel_impl.textwrap.fill(text, tabsize=4, width=9999) == textwrap.fill(text, tabsize=4, width=9999)
        assert kernel_impl.textwrap.dedent(text) == textwrap.dedent(text)
    assert kernel_impl.textwrap.TextWrapper is textwrap.TextWrapper


def test_zero_fields_zeroes_every_entry_of_fields_of_every_shape_and_kind():
    """backend.zero_fields, which a Simulation taking over a collected one's fields runs on them: 0-D, 1-D and 2-D
    fields, scalars, vectors and matrices, and more than one group of 32 of a shape."""
    fields = [ti.field(ti.f32, ()), ti.field(ti.i32, 7), ti.Vector.field(2, ti.f32, 7),
              ti.Matrix.field(2, 2, ti.f32, 7), ti.field(ti.f32, (3, 5))] + [ti.field(ti.f32, 11) for _ in range(40)]
    for f in fields:
        f.fill(3)
    backend.zero_fields(fields)
    for f in fields:
        assert not np.any(f.to_numpy()), f.shape
