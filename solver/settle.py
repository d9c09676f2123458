"""Settling a scene before t = 0: damped dynamic relaxation of its lattice.

A square lattice under gravity is an unstable equilibrium of WCSPH: a tank at rest
holds it for about 0.3 s, then the particles rearrange into a denser packing in a
burst of motion (tests/test_tank_at_rest.py). With water's viscosity that energy
barely decays. settle() lets the burst happen before t = 0:

    run the scene with `sph` at its default 100 x viscosity (physics.md 2) for t_settle,
    keep the fluid's positions and densities, set every velocity to zero.

The walls, the domain and the constants are the scene's. This is the familiar
pre-processing step of an SPH tank (settle, then start), not a part of the
paper's method; the paper starts its column from the lattice.
"""
import dataclasses
import math

import numpy as np

from .errors import ConfigError
from .params import Params
from .scene import FLUID, Scene


def settle(scene: Scene, t_settle: float, params: "Params | None" = None, callback=None) -> Scene:
    """A copy of scene whose fluid has settled for t_settle seconds (sph, 100 x viscosity), at rest.

    callback(sim) is called after every settling step (a progress bar). Raises DivergenceError as a run would.
    """
    from .simulation import Simulation  # here, so that scenes stay importable without Taichi

    if not (isinstance(t_settle, (int, float)) and math.isfinite(t_settle) and t_settle > 0):
        raise ConfigError("scene.settle_time", t_settle, "a settling time > 0 in seconds")
    sim = Simulation(scene, params if params is not None else Params(method="sph"))
    sim.advance_to(float(t_settle), callback)
    snap = sim.snapshot()
    fluid = scene.kind == FLUID
    x, rho = scene.x.copy(), scene.rho.copy()
    x[fluid] = snap.x[fluid]
    rho[fluid] = snap.rho[fluid]
    info = {**scene.info, "settled_for": float(t_settle),
            "settled_rms_speed": float(np.sqrt((np.linalg.norm(snap.v[fluid], axis=1) ** 2).mean()))}
    return dataclasses.replace(scene, x=x, v=np.zeros_like(scene.v), rho=rho, info=info)
