"""Scenes as plain data, and builders for the benchmark set-ups (physics.md section 5).

A Scene holds numpy arrays and numbers only, so presets and tests build one
without touching Taichi. Particle kinds: FLUID, WALL (no-slip, Adami et al.
2012) and WALL_SLIP (free-slip: left out of the viscous sum, physics.md 3.6).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
# wall models (physics.md 3.6): dynamic boundary particles (Crespo et al. 2007), whose density follows the
# continuity equation, Adami et al. (2012), whose pressure is extrapolated from the fluid's, and summation walls,
# whose density is the kernel sum over their fluid and wall neighbours
from .schema import BEDS, WALL_MODELS  # noqa: F401  (one list each: solver/schema.py)

FLUID, WALL, WALL_SLIP = 0, 1, 2
LOST = 3  # a fluid particle taken out of the simulation after it left the domain (snapshots only)
GAMMA = 7.0  # Tait exponent, physics.md 3.2 (eq. 16)
RHO0_WATER = 1000.0  # kg/m^3, physics.md section 2
NU_WATER = 1.0e-6  # m^2/s, physics.md section 2
G = 9.81  # m/s^2


@dataclass
class Scene:
    """Initial particles, domain and physical constants.

    x, v: (N, dim) positions [m] and velocities [m/s]; rho: (N,) density [kg/m^3];
    kind: (N,) FLUID / WALL / WALL_SLIP. Particles carry mass rho0 dx^dim.
    box_lo, box_hi: the domain; a particle outside it on a non-periodic axis is a
    divergence. periodic: per axis. body_force: acceleration [m/s^2].
    c0: artificial speed of sound (physics.md 3.2). info: geometry that the
    metrics need (column width, tank length, ...).
    """

    name: str
    dim: int
    dx: float
    h: float
    x: np.ndarray
    v: np.ndarray
    rho: np.ndarray
    kind: np.ndarray
    box_lo: tuple
    box_hi: tuple
    periodic: tuple
    body_force: tuple
    c0: float
    rho0: float = RHO0_WATER
    nu: float = NU_WATER
    info: dict = field(default_factory=dict)
    walls: str = "dbc"  # the wall model, one of WALL_MODELS (physics.md 3.6)
    solids: tuple = ()  # the walls' solid regions as (lo, hi) boxes: a fluid particle inside one is in a wall
    # None, or the axis that the WALL_SLIP particles' plane wall is normal to: a smooth wall, whose pressure and
    # continuity terms take grad W's normal part only (terms.smooth_wall_gradient; physics.md 3.6)
    slip_plane_axis: int | None = None
    # None, or the box (lo, hi) that the walls' faces bound, +-inf where it is open: the fluid's side of every wall.
    # A pressure probe within dx/2 of one of its faces reads the load on that wall (solver/probes.py)
    interior: tuple | None = None

    @property
    def n(self) -> int:
        return len(self.kind)

    @property
    def n_fluid(self) -> int:
        return int(np.count_nonzero(self.kind == FLUID))

    @property
    def mass(self) -> float:
        return self.rho0 * self.dx**self.dim

    @property
    def B(self) -> float:
        """Tait stiffness B = rho0 c0^2 / gamma (physics.md 3.2)."""
        return self.rho0 * self.c0**2 / GAMMA

    def validate(self) -> None:
        d = self.dim
        if d not in (2, 3):
            raise ConfigError("scene.dim", d, "2 or 3")
        for key, val in (("scene.dx", self.dx), ("scene.h", self.h), ("scene.c0", self.c0),
                         ("scene.rho0", self.rho0)):
            if not (isinstance(val, (int, float)) and val > 0 and math.isfinite(val)):
                raise ConfigError(key, val, "a positive number")
        if self.nu < 0:
            raise ConfigError("scene.nu", self.nu, "a number >= 0")
        n = len(self.kind)
        if n == 0 or not np.any(self.kind == FLUID):
            raise ConfigError("scene.particles", n, "at least one fluid particle")
        for key, arr, shape in (("scene.x", self.x, (n, d)), ("scene.v", self.v, (n, d)),
                                ("scene.rho", self.rho, (n,))):
            if arr.shape != shape:
                raise ConfigError(key, arr.shape, f"an array of shape {shape}")
            if not np.all(np.isfinite(arr)):
                raise ConfigError(key, "non-finite values", "finite numbers")
        if self.walls not in WALL_MODELS:
            raise ConfigError("scene.walls", self.walls, f"one of {', '.join(WALL_MODELS)}")
        if self.slip_plane_axis is not None and self.slip_plane_axis not in range(d):
            raise ConfigError("scene.slip_plane_axis", self.slip_plane_axis, f"None or an axis 0 .. {d - 1}")
        if self.walls == "summation" and self.slip_plane_axis is not None and np.any(self.kind == WALL_SLIP):
            # the smooth planes' normal-only gradient is not the gradient of the summation sum: the pair force
            # loses its potential (the 3D dam break at 7.3 mm: the walls did +22 % of E0 of work; physics.md 3.6)
            raise ConfigError("scene.walls", self.walls, "dbc or adami where the scene's walls are smooth planes "
                              "(3D tanks with scene.across = walls, the channel's log-law bed)")
        if self.interior is not None and (len(self.interior) != 2 or any(len(b) != d for b in self.interior)):
            raise ConfigError("scene.interior", self.interior, f"None or a (lo, hi) pair of {d} entries each")
        if not set(np.unique(self.kind)) <= {FLUID, WALL, WALL_SLIP}:
            raise ConfigError("scene.kind", sorted(set(np.unique(self.kind))), "0 fluid, 1 wall, 2 slip wall")
        for key, tup in (("scene.box_lo", self.box_lo), ("scene.box_hi", self.box_hi),
                         ("scene.periodic", self.periodic), ("scene.body_force", self.body_force)):
            if len(tup) != d:
                raise ConfigError(key, tup, f"{d} entries, one per axis")
        lo, hi = np.asarray(self.box_lo, float), np.asarray(self.box_hi, float)
        if np.any(hi <= lo):
            raise ConfigError("scene.box", (tuple(lo), tuple(hi)), "box_hi > box_lo on every axis")
        for ax in range(d):
            if self.periodic[ax] and (hi[ax] - lo[ax]) < 3 * 2 * self.h:
                raise ConfigError(f"scene.periodic[{ax}]", hi[ax] - lo[ax],
                                  f"a periodic length of at least 3 x 2h = {6 * self.h:.4g} m "
                                  "(the minimum image needs three neighbour cells)")
        outside = np.any((self.x < lo) | (self.x >= hi), axis=1)
        if np.any(outside):
            i = int(np.argmax(outside))
            raise ConfigError("scene.x", tuple(self.x[i]), f"positions inside the box {tuple(lo)} .. {tuple(hi)}")


# ---------------------------------------------------------------- builders

def lattice(lo, counts, dx) -> np.ndarray:
    """Cell-centred lattice: lo + (i + 1/2) dx for i < counts on every axis."""
    axes = [lo[k] + (np.arange(counts[k]) + 0.5) * dx for k in range(len(counts))]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def wall_layers(h: float, dx: float) -> int:
    """Number of wall layers that cover the kernel support 2h (physics.md 3.6)."""
    return int(math.ceil(2.0 * h / dx - 1e-9))


def sound_speed(u_max: float, depth: float, g: float = G) -> float:
    """c0 = 10 max(U_max, sqrt(g H)): Mach 0.1 for flow and head (physics.md 3.2)."""
    return 10.0 * max(u_max, math.sqrt(g * depth))


def hydrostatic_density(y, depth_top, rho0, c0, g=G):
    """rho = rho0 (1 + rho0 g (H - y) / B)^(1/gamma): the Tait EOS inverted at the hydrostatic pressure."""
    B = rho0 * c0**2 / GAMMA
    p = rho0 * g * np.clip(depth_top - y, 0.0, None)
    return rho0 * (1.0 + p / B) ** (1.0 / GAMMA)


def _water_in_tank(fluid, wall_x, wkind, depth_top, rho0, c0, g):
    """The positions, kinds and densities of fluid and walls: the fluid at its hydrostatic density under a free
    surface at depth_top, the walls at rho0 here (the Simulation sets theirs, physics.md 3.6)."""
    x = np.concatenate([fluid, wall_x])
    kind = np.concatenate([np.zeros(len(fluid), np.int8), wkind])
    rho = np.full(len(x), rho0)
    rho[: len(fluid)] = hydrostatic_density(fluid[:, 1], depth_top, rho0, c0, g)
    return x, kind, rho


def _tank_solids(dim, pad, length, height, width, across):
    """The solid regions of the tank's walls (Scene.solids): left, right, bed, and in 3D the two side walls."""
    boxes = [((-pad, -pad), (0.0, height)), ((length, -pad), (length + pad, height)),
             ((-pad, -pad), (length + pad, 0.0))]
    if dim == 2:
        return tuple(boxes)
    z0, z1 = (-pad, width + pad) if across == "walls" else (-1e30, 1e30)
    out = [(lo + (z0,), hi + (z1,)) for lo, hi in boxes]
    if across == "walls":
        out += [((-pad, -pad, -pad), (length + pad, height, 0.0)),
                ((-pad, -pad, width), (length + pad, height, width + pad))]
    return tuple(out)


def _far_face(length, dx):
    """x of the far wall's face: the wall lattice of _box_tank starts at the first lattice column past length,
    so the face lies at round(length / dx) dx, within dx/2 of length."""
    return float(round(length / dx)) * dx


def _tank_interior(dim, face, width, across):
    """Scene.interior of a tank: x in [0, face], y >= 0, in 3D z in [0, width] between side walls."""
    inf = math.inf
    if dim == 2:
        return ((0.0, 0.0), (face, inf))
    z0, z1 = (0.0, width) if across == "walls" else (-inf, inf)
    return ((0.0, 0.0, z0), (face, inf, z1))


# the 3D tanks' free-slip side walls (WALL_SLIP, _box_tank) are smooth planes normal to z for pressure and
# continuity (physics.md 3.6): the lattice's bumps push the fluid along nothing
SIDE_WALL_AXIS = 2


def _box_tank(dim, dx, nl, length, height, width, across):
    """Wall particles of an open-topped tank [0, length] x [0, height] (x [0, width] in 3D).

    across (3D only): 'walls' puts slip walls at z = 0 and z = width, 'periodic' none.
    """
    pad = nl * dx
    nx = int(round(length / dx)) + 2 * nl
    ny = int(round(height / dx)) + nl
    if dim == 2:
        pts = lattice((-pad, -pad), (nx, ny), dx)
        inside = (pts[:, 0] > 0) & (pts[:, 0] < length) & (pts[:, 1] > 0)
        return pts[~inside], np.full(np.count_nonzero(~inside), WALL, np.int8)
    nz_in = int(round(width / dx))
    zpad = pad if across == "walls" else 0.0
    nz = nz_in + (2 * nl if across == "walls" else 0)
    pts = lattice((-pad, -pad, -zpad), (nx, ny, nz), dx)
    in_xy = (pts[:, 0] > 0) & (pts[:, 0] < length) & (pts[:, 1] > 0)
    in_z = (pts[:, 2] > 0) & (pts[:, 2] < width)
    keep = ~(in_xy & in_z)
    pts, in_xy = pts[keep], in_xy[keep]
    kind = np.where(in_xy, WALL_SLIP, WALL).astype(np.int8)  # the side walls across are free-slip
    return pts, kind


def dam_break(dx: float = 0.004, h_factor: float = 1.3, dim: int = 2, column_width: float = 0.146,
              column_height: float = 0.292, tank_length: float = 0.584, tank_height: float = 1.46,
              width_particles: int = 4, across: str = "walls", c0: float | None = None,
              g: float = G, rho0: float = RHO0_WATER, nu: float = NU_WATER, walls: str = "dbc") -> Scene:
    """Collapsing water column (Koshizuka et al. 1995; physics.md 5.2).

    A column a = column_width wide and column_height high (2a in the paper) against
    the left wall of a tank (4a long in the paper), at hydrostatic density, released
    at t = 0. In 3D the column is width_particles across, between free-slip walls
    (across='walls') or periodic (across='periodic'). walls: the wall model (WALL_MODELS).
    """
    _check_builder(dx, h_factor, dim)
    _check_walls(walls)
    if across not in ("walls", "periodic"):
        raise ConfigError("scene.across", across, "'walls' or 'periodic'")
    if not 0 < column_width < tank_length:
        raise ConfigError("scene.column_width", column_width, f"> 0 and less than tank_length = {tank_length} m")
    if not 0 < column_height < tank_height:
        raise ConfigError("scene.column_height", column_height, f"> 0 and less than tank_height = {tank_height} m")
    h = h_factor * dx
    nl = wall_layers(h, dx)
    ncol = (int(round(column_width / dx)), int(round(column_height / dx)))
    if min(ncol) < 2:
        raise ConfigError("scene.dx", dx, f"at most {min(column_width, column_height) / 2:.4g} m "
                          "(the column needs 2 particles across)")
    width = width_particles * dx
    if dim == 2:
        fluid = lattice((0.0, 0.0), ncol, dx)
    else:
        fluid = lattice((0.0, 0.0, 0.0), (*ncol, width_particles), dx)
    wall_x, wkind = _box_tank(dim, dx, nl, tank_length, tank_height, width, across)
    H0 = ncol[1] * dx
    c0 = sound_speed(math.sqrt(2 * g * H0), H0, g) if c0 is None else c0  # U_max = sqrt(2 g H0), physics.md 3.2
    x, kind, rho = _water_in_tank(fluid, wall_x, wkind, H0, rho0, c0, g)
    pad = nl * dx
    face = _far_face(tank_length, dx)
    lo = [-pad - dx, -pad - dx]
    hi = [tank_length + pad + dx, tank_height + H0]  # headroom above the walls for splashes
    per = [False, False]
    body = [0.0, -g]
    if dim == 3:
        if across == "walls":
            lo.append(-pad - dx)
            hi.append(width + pad + dx)
            per.append(False)
        else:
            lo.append(0.0)
            hi.append(width)
            per.append(True)
        body.append(0.0)
    return Scene(name="dambreak" if dim == 2 else "dambreak3d", dim=dim, dx=dx, h=h, x=x,
                 v=np.zeros_like(x), rho=rho, kind=kind, box_lo=tuple(lo), box_hi=tuple(hi),
                 periodic=tuple(per), body_force=tuple(body), c0=c0, rho0=rho0, nu=nu, walls=walls,
                 solids=_tank_solids(dim, pad, face, tank_height, width, across),
                 slip_plane_axis=SIDE_WALL_AXIS if dim == 3 and across == "walls" else None,
                 interior=_tank_interior(dim, face, width, across),
                 info={"case": "dambreak", "column_width": ncol[0] * dx, "column_height": H0,
                       "tank_length": tank_length, "far_face": face, "tank_height": tank_height, "wall_top": tank_height, "g": g})


def tank_at_rest(dx: float = 0.004, h_factor: float = 1.3, dim: int = 2, depth: float = 0.292,
                 length: float = 0.584, width_particles: int = 4, c0: float | None = None,
                 g: float = G, rho0: float = RHO0_WATER, nu: float = NU_WATER, walls: str = "dbc") -> Scene:
    """Water at rest in the dam-break tank (physics.md 5.1): hydrostatic p = rho0 g (H - y)."""
    _check_builder(dx, h_factor, dim)
    _check_walls(walls)
    h = h_factor * dx
    nl = wall_layers(h, dx)
    n = (int(round(length / dx)), int(round(depth / dx)))
    width = width_particles * dx
    fluid = lattice((0.0, 0.0), n, dx) if dim == 2 else lattice((0.0, 0.0, 0.0), (*n, width_particles), dx)
    height = 1.5 * depth
    wall_x, wkind = _box_tank(dim, dx, nl, length, height, width, "walls")
    c0 = sound_speed(0.0, depth, g) if c0 is None else c0
    x, kind, rho = _water_in_tank(fluid, wall_x, wkind, depth, rho0, c0, g)
    pad = nl * dx
    face = _far_face(length, dx)
    lo, hi = [-pad - dx, -pad - dx], [length + pad + dx, height + depth]
    body = [0.0, -g]
    if dim == 3:
        lo.append(-pad - dx)
        hi.append(width + pad + dx)
        body.append(0.0)
    return Scene(name="tank_at_rest", dim=dim, dx=dx, h=h, x=x, v=np.zeros_like(x), rho=rho,
                 kind=kind, box_lo=tuple(lo), box_hi=tuple(hi), periodic=(False,) * dim,
                 body_force=tuple(body), c0=c0, rho0=rho0, nu=nu, walls=walls,
                 solids=_tank_solids(dim, pad, face, height, width, "walls"),
                 slip_plane_axis=SIDE_WALL_AXIS if dim == 3 else None,
                 interior=_tank_interior(dim, face, width, "walls"),
                 info={"case": "tank_at_rest", "depth": depth, "tank_length": length, "far_face": face, "wall_top": height, "g": g})


def periodic_box(counts, dx: float = 0.01, h_factor: float = 1.3, velocity=None, c0: float = 10.0,
                 rho0: float = RHO0_WATER, nu: float = NU_WATER, jitter: float = 0.0, seed: int = 0) -> Scene:
    """A fully periodic lattice of fluid without body force (tests: momentum, periodic wrap).

    velocity: None (rest), an (N, dim) array, or a callable x -> (N, dim).
    jitter: random displacement as a fraction of dx.
    """
    dim = len(counts)
    _check_builder(dx, h_factor, dim)
    x = lattice((0.0,) * dim, counts, dx)
    L = np.asarray(counts, float) * dx
    if jitter:
        x = x + np.random.default_rng(seed).uniform(-jitter, jitter, x.shape) * dx
        x = np.mod(x, L)
    v = np.zeros_like(x) if velocity is None else np.asarray(velocity(x) if callable(velocity) else velocity, float)
    return Scene(name="periodic_box", dim=dim, dx=dx, h=h_factor * dx, x=x, v=v,
                 rho=np.full(len(x), rho0), kind=np.zeros(len(x), np.int8),
                 box_lo=(0.0,) * dim, box_hi=tuple(L), periodic=(True,) * dim,
                 body_force=(0.0,) * dim, c0=c0, rho0=rho0, nu=nu, info={"case": "periodic_box"})


KAPPA = 0.41  # von Karman constant of the log law (physics.md 5.3)
LOG_B = 5.0  # additive constant of the log law u+ = ln(y+)/kappa + B
B_ROUGH = 8.5  # additive constant of the rough-wall log law u+ = ln(y/k_s)/kappa + 8.5 (Nikuradse 1933)
Y_MIN = 0.25  # the wall law's distance is at least Y_MIN dx (solver/wall_function.py)


def check_roughness(k_s, dx: float) -> float:
    """k_s >= 0, small enough that the rough law's ln(y/k_s)/kappa + 8.5 > 0 at y = Y_MIN dx."""
    top = Y_MIN * dx * math.exp(KAPPA * B_ROUGH)
    if isinstance(k_s, bool) or not isinstance(k_s, (int, float)) or not (0.0 <= k_s < top):
        raise ConfigError("scene.bed_roughness", k_s, f"a roughness k_s from 0 (smooth) to below {top:.4g} m "
                          f"(the rough law needs y > k_s exp(-0.41 x 8.5) at y = {Y_MIN:g} dx)")
    return float(k_s)


def log_law_crossing(kappa: float = KAPPA, b: float = LOG_B) -> float:
    """y+ where the linear sublayer u+ = y+ meets the log law u+ = ln(y+)/kappa + B (10.8 for 0.41, 5.0)."""
    y = 11.0
    for _ in range(50):  # Newton on f(y) = y - ln(y)/kappa - b
        y -= (y - math.log(y) / kappa - b) / (1.0 - 1.0 / (kappa * y))
    return y


def log_law_u_plus(y_plus, kappa: float = KAPPA, b: float = LOG_B):
    """u+ of the wall law: y+ below the crossing (about 11), ln(y+)/kappa + B above it; continuous."""
    yp = np.asarray(y_plus, dtype=float)
    yc = log_law_crossing(kappa, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        log = np.log(np.maximum(yp, 1e-300)) / kappa + b
    return np.where(yp < yc, np.maximum(yp, 0.0), log)


def friction_velocity(bulk_velocity: float, depth: float, nu: float, kappa: float = KAPPA,
                      b: float = LOG_B) -> float:
    """u* of the depth-averaged log law: U/u* = ln(H u*/nu)/kappa + B - 1/kappa (physics.md 5.3).

    (1/H) int_0^H [ln(y u*/nu)/kappa + B] dy = ln(H u*/nu)/kappa + B - 1/kappa: the bulk velocity
    of a log profile over the whole depth (the thin sublayer's correction is O(nu/(H u*)), below
    1e-3 for both of the paper's cases). Solved by Newton's method on
    f(u*) = u* [ln(H u*/nu)/kappa + B - 1/kappa] - U, f' = ln(H u*/nu)/kappa + B;
    from u* = U/20 it converges in 4 to 6 iterations to round-off.
    """
    U, H = float(bulk_velocity), float(depth)
    if not (U > 0 and H > 0 and nu > 0):
        raise ConfigError("scene.bulk_velocity", U, "a bulk velocity > 0 with a depth > 0 and nu > 0")
    us = U / 20.0
    for _ in range(100):
        lg = math.log(H * us / nu) / kappa + b
        f = us * (lg - 1.0 / kappa) - U
        step = f / lg
        us_new = us - step
        us = us_new if us_new > 0 else 0.5 * us
        if abs(step) < 1e-14 * us:
            break
    if H * us / nu < math.e * log_law_crossing(kappa, b):
        raise ConfigError("scene.bulk_velocity", U, f"a flow with H u*/nu well above the sublayer "
                          f"(here {H * us / nu:.3g}: the log law does not describe it)")
    return us


def log_law_profile(y, u_star: float, nu: float, kappa: float = KAPPA, b: float = LOG_B):
    """u(y) = u* u+(y u*/nu): linear below y+ of about 11, log law above (the initial open-channel flow)."""
    return u_star * log_law_u_plus(np.asarray(y, float) * u_star / nu, kappa, b)


def open_channel(dx: float | None = None, h_factor: float = 1.3, dim: int = 3, depth: float = 0.229,
                 bulk_velocity: float = 0.524, length_over_depth: float = 4.2, width_over_depth: float = 2.0,
                 headroom: float = 2.0, fluctuation: float = 0.1, seed: int = 0, c0: float | None = None,
                 kappa: float = KAPPA, log_b: float = LOG_B, g: float = G, rho0: float = RHO0_WATER,
                 nu: float = NU_WATER, walls: str = "dbc", bed: str = "no_slip", bed_roughness: float = 0.0) -> Scene:
    """Open-channel flow over a flat bed, periodic in x and z (physics.md 5.3, paper figure 7).

    Axes: x streamwise (periodic, length_over_depth H), y vertical (bed at y = 0, wall layers below,
    free surface at y = H), z spanwise (periodic, width_over_depth H; 3D only). dx defaults to H/10.
    The lattice counts are round(L/dx), round(H/dx), round(W/dx); H, L and W are then those counts
    times dx, so the periodic lengths hold whole lattices.

    Driving: body force (g S, -g, 0) with S = u*^2 / (g H) and u* from the depth-averaged log law
    for the target bulk velocity U (friction_velocity), so that a flow with the log-law friction
    at bulk velocity U is in equilibrium (bed shear rho u*^2 = rho g H S).
    Initial state: hydrostatic density; u = the wall law (log law, linear below y+ of about 11) plus
    Gaussian fluctuations of standard deviation fluctuation * u* on every component
    (numpy default_rng(seed); their mean over the fluid is removed, so the bulk velocity is the
    profile's). c0 = 10 max(1.5 U, sqrt(g H)) (physics.md 3.2). The box reaches headroom * H above
    the surface so that splashes stay inside it.
    bed: 'no_slip' (the bed's particles are no-slip walls, WALL) or 'log_law' (free-slip for the viscous
    terms, WALL_SLIP, and the log-law wall stress of solver/wall_function.py, smooth or, with bed_roughness
    k_s > 0 [m], rough; and a smooth plane for pressure and continuity, slip_plane_axis = 1, so that the
    wall model's stress is the bed's only tangential force). The bed face is y = 0.
    """
    _check_builder(dx if dx is not None else 1.0, h_factor, dim)
    _check_walls(walls)
    if bed not in BEDS:
        raise ConfigError("scene.bed", bed, f"one of {', '.join(BEDS)}")
    for key, val in (("scene.depth", depth), ("scene.bulk_velocity", bulk_velocity),
                     ("scene.length_over_depth", length_over_depth), ("scene.width_over_depth", width_over_depth),
                     ("scene.headroom", headroom)):
        if not (isinstance(val, (int, float)) and val > 0 and math.isfinite(val)):
            raise ConfigError(key, val, "a positive number")
    if not (isinstance(fluctuation, (int, float)) and fluctuation >= 0):
        raise ConfigError("scene.fluctuation", fluctuation, "a number >= 0 (a fraction of u*)")
    dx = depth / 10.0 if dx is None else float(dx)
    if bed == "log_law":
        bed_roughness = check_roughness(bed_roughness, dx)
    h = h_factor * dx
    nl = wall_layers(h, dx)
    ny = int(round(depth / dx))
    nx = int(round(length_over_depth * depth / dx))
    nz = int(round(width_over_depth * depth / dx))
    if ny < 2:
        raise ConfigError("scene.dx", dx, f"at most {depth / 2:.4g} m (two particles across the depth)")
    H, L, W = ny * dx, nx * dx, nz * dx
    for ax, (name, length) in enumerate((("length", L), ("width", W))[: dim - 1]):
        if length < 6.0 * h:
            raise ConfigError(f"scene.{name}_over_depth", length_over_depth if ax == 0 else width_over_depth,
                              f"a periodic {name} of at least 3 x 2h = {6 * h:.4g} m (here {length:.4g} m)")
    u_star = friction_velocity(bulk_velocity, H, nu, kappa, log_b)
    slope = u_star**2 / (g * H)
    c0 = sound_speed(1.5 * bulk_velocity, H, g) if c0 is None else c0  # U_max = 1.5 U (physics.md 3.2)
    if dim == 2:
        fluid = lattice((0.0, 0.0), (nx, ny), dx)
        bed_x = lattice((0.0, -nl * dx), (nx, nl), dx)
    else:
        fluid = lattice((0.0, 0.0, 0.0), (nx, ny, nz), dx)
        bed_x = lattice((0.0, -nl * dx, 0.0), (nx, nl, nz), dx)
    nf = len(fluid)
    x = np.concatenate([fluid, bed_x])
    bed_kind = WALL_SLIP if bed == "log_law" else WALL  # log law: free-slip for the viscous terms (3.6)
    kind = np.concatenate([np.zeros(nf, np.int8), np.full(len(bed_x), bed_kind, np.int8)])
    v = np.zeros_like(x)
    v[:nf, 0] = log_law_profile(fluid[:, 1], u_star, nu, kappa, log_b)
    if fluctuation > 0:
        noise = np.random.default_rng(seed).standard_normal((nf, dim)) * (fluctuation * u_star)
        v[:nf] += noise - noise.mean(axis=0)
    rho = np.full(len(x), rho0)
    rho[:nf] = hydrostatic_density(fluid[:, 1], H, rho0, c0, g)
    lo = [0.0, -nl * dx - dx]
    hi = [L, H * (1.0 + headroom)]
    per = [True, False]
    body = [g * slope, -g]
    if dim == 3:
        lo.append(0.0)
        hi.append(W)
        per.append(True)
        body.append(0.0)
    bed_solid = ((-1e30, -nl * dx) + ((-1e30,) if dim == 3 else ()), (1e30, 0.0) + ((1e30,) if dim == 3 else ()))
    return Scene(name="open_channel", dim=dim, dx=dx, h=h, x=x, v=v, rho=rho, kind=kind, box_lo=tuple(lo),
                 box_hi=tuple(hi), periodic=tuple(per), body_force=tuple(body), c0=c0, rho0=rho0, nu=nu,
                 walls=walls, solids=(bed_solid,), slip_plane_axis=1 if bed == "log_law" else None,
                 interior=((-math.inf, 0.0) + ((-math.inf,) if dim == 3 else ()),
                           (math.inf,) * dim),
                 info={"case": "open_channel", "wall_top": 0.0, "depth": H, "length": L, "width": W if dim == 3 else None,
                       "bulk_velocity": float(bulk_velocity), "u_star": u_star, "slope": slope, "g": g,
                       "kappa": kappa, "log_b": log_b, "fluctuation": float(fluctuation), "seed": int(seed),
                       "wall_layers": nl, "counts": (nx, ny, nz) if dim == 3 else (nx, ny),
                       "bed": bed, "bed_roughness": float(bed_roughness),
                       "re_target": float(bulk_velocity) * H / nu,
                       "fr_target": float(bulk_velocity) / math.sqrt(g * H),
                       "initial_bulk_velocity": float(v[:nf, 0].mean())})


def _check_walls(walls):
    if walls not in WALL_MODELS:
        raise ConfigError("scene.walls", walls, f"one of {', '.join(WALL_MODELS)}")


def _check_builder(dx, h_factor, dim):
    if dim not in (2, 3):
        raise ConfigError("scene.dim", dim, "2 or 3")
    if not (isinstance(dx, (int, float)) and dx > 0):
        raise ConfigError("scene.dx", dx, "a positive number of metres")
    if not (isinstance(h_factor, (int, float)) and 1.0 <= h_factor <= 2.5):
        raise ConfigError("scene.h_factor", h_factor, "a number from 1.0 to 2.5 (physics.md 3.1: 1.3)")
