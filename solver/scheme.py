"""The pair terms of the three methods, declared once: which neighbours each acts on, the sum it feeds, and the
compile-time bits (passes.py) that switch it on. Both pass families sum this one table in their neighbour loops
(ParticlePasses._pair_sums, LanePasses._lane_sums), in its order, each with its own form of a pair: a
ti.Vector (the passes over particles) or lists of lane vectors (lanes.py). The formulas are in terms.py.

A pair is a dict of the quantities of particle a and neighbour b that the terms read (the family builds it):

    m, m_ns, V_ns     m_b; m_b where b is fluid or a no-slip wall (else 0: lanes) and m_ns / rho_b
    pa_r2, pb_r2      p / rho^2 of a and b             inv_rho_sum   1/rho_a + 1/rho_b
    g_pressure        grad W of the pressure term      g_continuity  grad W of continuity (3.6: a smooth plane's
                      (4.5: corrected for fluid pairs)               slip walls: the normal part)
    gW, r_ab, W       grad_a W_ab, r_a - r_b, W_ab     r_dot_gW, inv_r2e   r_ab . gW = F r^2, 1/(r^2 + eta^2)
    dv                v_a - v_b (a wall: its own v)    v_visc        v_a - v_b (a no-slip wall: its ghost velocity)
    T_a, T_b          T / rho^2 of the SPS stress      nu, dc        nu m; 2 delta h c0 of delta-SPH
    rho_a, rho_b      densities                        rho_h         rho0 g . r_ab / c0^2 (Fourtakas et al. 2019)
    V_b, g_kgc_part   m_b / rho_b; the corrected gradient less grad W (fluid pairs with the kernel correction)
    v_ba              v_b - v_a of a fluid pair (XSPH)
    dt, W_step        the step (the update pass; 0 elsewhere) and, of a wall pair with WITH_STEP_CONTINUITY,
                      W(r_ab + dt v_ab), with v_ab's normal part for a smooth plane's slip wall (3.6)

Neighbours: "fluid" (fluid pairs only), "no-slip" (fluid pairs and no-slip walls: the ghost velocity, 3.6), "walls"
(wall pairs only), "all".
A term is `viscous` where the lane force pass sums it in its second loop (ONLY_VISCOUS, lanes.py).
"""
from dataclasses import dataclass

import taichi as ti

from . import terms
from .passes import (ONLY_INVISCID, ONLY_VISCOUS, WITH_DELTA, WITH_FORCES, WITH_GRAD, WITH_KGC, WITH_SPS,
                     WITH_STEP_CONTINUITY, WITH_XSPH)


@ti.func
def _pressure(p: ti.template()):
    return terms.pressure(p["m"], p["pa_r2"], p["pb_r2"], p["g_pressure"])


@ti.func
def _pressure_correction(p: ti.template()):
    return terms.pressure(p["m"], p["pa_r2"], p["pb_r2"], p["g_kgc_part"])


@ti.func
def _kernel_moment(p: ti.template()):
    return terms.kernel_moment(p["V_b"], p["r_ab"], p["gW"])


@ti.func
def _continuity(p: ti.template()):
    return terms.continuity(p["m"], p["dv"], p["g_continuity"])


@ti.func
def _continuity_over_step(p: ti.template()):
    return terms.continuity_over_step(p["m"], p["W_step"], p["W"], p["dv"], p["g_continuity"], p["dt"])


@ti.func
def _laminar(p: ti.template()):
    return terms.laminar(p["m_ns"], p["nu"], p["inv_rho_sum"], p["r_dot_gW"], p["inv_r2e"], p["v_visc"])


@ti.func
def _sps_stress(p: ti.template()):
    return terms.sps_stress(p["m"], p["T_a"], p["T_b"], p["gW"])


@ti.func
def _velocity_gradient(p: ti.template()):
    return terms.velocity_gradient(p["V_ns"], p["v_visc"], p["gW"])


@ti.func
def _xsph(p: ti.template()):
    return terms.xsph(p["m"], p["rho_a"], p["rho_b"], p["W"], p["v_ba"])


@ti.func
def _density_diffusion(p: ti.template()):
    return terms.density_diffusion(p["V_b"], p["rho_a"] - p["rho_b"], p["rho_h"], p["r_dot_gW"], p["inv_r2e"],
                                   p["dc"])


@dataclass(frozen=True)
class PairTerm:
    name: str  # the function of terms.py
    neighbours: str  # "fluid", "no-slip" or "all" (above)
    into: str  # the sum it feeds: "force" (pressure), "viscous", "ak", "A", "D", "G", "xs", "D_diff"
    bits: int  # summed where the pass's option bits include all of these (0: always)
    viscous: bool  # the lane force pass's second loop
    value: object  # the ti.func that evaluates it on a pair (above)
    section: str  # physics.md
    walls_off: int = 0  # left out of the wall pairs where the pass's bits include any of these

    def on(self, bits: int, fluid: bool) -> bool:
        """Whether a pass with option bits `bits` sums this term over fluid (or wall) neighbours; ONLY_INVISCID
        and ONLY_VISCOUS (the lane force pass's two loops) leave out the viscous or the inviscid terms."""
        left_out = ONLY_INVISCID if self.viscous else ONLY_VISCOUS
        if (bits & self.bits) != self.bits or bits & left_out:
            return False
        if fluid:
            return self.neighbours != "walls"
        return self.neighbours != "fluid" and not bits & self.walls_off


TERMS = (
    PairTerm("pressure", "all", "force", WITH_FORCES, False, _pressure, "3.4"),
    PairTerm("pressure_correction", "fluid", "ak", WITH_FORCES | WITH_KGC, False, _pressure_correction, "4.5"),
    PairTerm("kernel_moment", "all", "A", WITH_FORCES | WITH_KGC, False, _kernel_moment, "4.5"),
    PairTerm("continuity", "all", "D", 0, False, _continuity, "3.3", walls_off=WITH_STEP_CONTINUITY),
    PairTerm("continuity_over_step", "walls", "D", WITH_STEP_CONTINUITY, False, _continuity_over_step, "3.7"),
    PairTerm("laminar", "no-slip", "viscous", WITH_FORCES, True, _laminar, "3.4"),
    PairTerm("sps_stress", "all", "viscous", WITH_FORCES | WITH_SPS, True, _sps_stress, "3.4, 3.5"),
    PairTerm("velocity_gradient", "no-slip", "G", WITH_GRAD, True, _velocity_gradient, "3.5"),
    PairTerm("xsph", "fluid", "xs", WITH_XSPH, False, _xsph, "2"),
    PairTerm("density_diffusion", "fluid", "D_diff", WITH_DELTA, False, _density_diffusion, "4.2"),
)
