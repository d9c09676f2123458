"""The pair terms' declarations (solver/scheme.py): each evaluates one function of terms.py and a section of
physics.md, feeds a sum both pass families keep, and is switched by its bits as the passes expect. That both
families sum them alike is tests/test_lanes.py's."""
import inspect
import re
from pathlib import Path

import pytest

from solver import scheme, terms
from solver.passes import (ONE_PASS, ONLY_INVISCID, ONLY_VISCOUS, WITH_DELTA, WITH_FORCES, WITH_GRAD, WITH_KGC,
                           WITH_SPS, WITH_STEP_CONTINUITY, WITH_XSPH)

ROOT = Path(__file__).resolve().parents[1]
SECTIONS = set(re.findall(r"^#{2,3} (\d+(?:\.\d+)*)", (ROOT / "docs" / "physics.md").read_text(), re.M))
# the sums the families keep: ParticlePasses._pair_sums' `sums`, and LanePasses._lane_add's targets
SUMS = {"force", "viscous", "D", "D_diff", "G", "xs", "A", "ak"}


@pytest.mark.parametrize("term", scheme.TERMS, ids=lambda t: t.name)
def test_each_term_names_its_formula_its_section_and_a_sum(term):
    formulas = re.findall(r"terms\.(\w+)\(", inspect.getsource(term.value.func.func))
    assert len(formulas) == 1 and callable(getattr(terms, formulas[0], None))  # one formula of terms.py
    for section in term.section.split(", "):
        assert section in SECTIONS, f"{term.name}: physics.md has no section {section}"
    assert term.into in SUMS
    assert term.neighbours in ("fluid", "no-slip", "walls", "all")
    assert len({t.name for t in scheme.TERMS}) == len(scheme.TERMS)


def test_the_force_pass_and_the_update_sum_the_terms_their_bits_choose():
    """The update pass (no WITH_FORCES) sums continuity and, by their bits, grad v, XSPH and delta-SPH; the
    symplectic force pass the forces and continuity; the lane force pass's two loops split the terms into
    inviscid and viscous ones without overlap; XSPH and delta-SPH act on fluid pairs only."""
    def summed(bits, fluid=True):
        return {t.name for t in scheme.TERMS if t.on(bits, fluid)}

    assert summed(WITH_GRAD | WITH_XSPH | WITH_DELTA) == {"continuity", "velocity_gradient", "xsph",
                                                           "density_diffusion"}
    assert summed(WITH_FORCES) == {"pressure", "continuity", "laminar"}
    assert summed(WITH_FORCES | WITH_SPS) == {"pressure", "continuity", "laminar", "sps_stress"}
    assert summed(WITH_FORCES | WITH_KGC) == {"pressure", "pressure_correction", "kernel_moment", "continuity",
                                              "laminar"}
    everything = WITH_FORCES | ONE_PASS | WITH_GRAD | WITH_XSPH | WITH_DELTA | WITH_SPS
    inviscid, viscous = summed(everything | ONLY_INVISCID), summed(everything | ONLY_VISCOUS)
    assert inviscid.isdisjoint(viscous) and inviscid | viscous == summed(everything)
    assert viscous == {"laminar", "sps_stress", "velocity_gradient"}
    assert summed(everything, fluid=False) == summed(everything) - {"xsph", "density_diffusion"}
    # the symplectic update: wall pairs take continuity over the step's displacement instead (physics.md 3.7)
    step = WITH_GRAD | WITH_STEP_CONTINUITY
    assert summed(step) == {"continuity", "velocity_gradient"}
    assert summed(step, fluid=False) == {"continuity_over_step", "velocity_gradient"}
    assert "continuity_over_step" not in summed(everything, fluid=False)
