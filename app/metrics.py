"""Per-frame numbers of a snapshot (pure numpy, no Taichi).

Conventions shared by front_x and column_height: positions are particle
centres; a fluid edge is reported at the extreme centre plus half a particle
spacing (EDGE_OFFSET dx), i.e. the edge of that particle's cell. The dam-break
column (cell-centred lattice, solver.scene.lattice) then gives front_x = a and
column_height = 2 a exactly at t = 0, matching Z(0) = H(0) = 1 of the
experiment.

Isolated droplets: the fluid is projected on the axis of interest (x for the
front, y for the column height) and the sorted centres are walked from the
wall; the first gap of more than GAP_FACTOR dx between consecutive centres ends
the body of water, and whatever lies beyond (spray, droplets) is ignored.
"""
from __future__ import annotations

import math

import numpy as np

from solver.audit import WORKS

FLUID_KIND = 0  # solver.scene.FLUID (not imported: this module must not need the solver)
GAP_FACTOR = 2.0  # a gap > 2 dx (twice the rest spacing) between centres ends the water body
EDGE_OFFSET = 0.5  # edge = extreme centre + dx/2
STRIP_FACTOR = 2.0  # column height: centres with x < x_wall + 2 dx
X_AXIS, Y_AXIS = 0, 1  # y is the vertical axis in 2D and 3D scenes

# the energy audit (Simulation.energy(), physics.md 3.4.2): the energies [J], the cumulative works of the
# non-conservative ingredients [J] and the closure error E - E0 - sum W [J]
WORK_COLUMNS = [f"work_{k}" for k in WORKS]
ENERGY_COLUMNS = ["kinetic_energy", "potential_energy", "internal_energy", "walls_stored_energy", "total_energy",
                  *WORK_COLUMNS, "closure_error"]
# physics.pressure = dfsph (physics.md 3.10): the last step's density solve, its iterations and the mean
# compression it left [%], and the divergence solve's; empty under wcsph
SOLVER_COLUMNS = ["solver_iterations", "solver_density_error", "solver_iterations_divergence",
                  "solver_divergence_error"]
METRIC_COLUMNS = ["t", "step", "dt", "n_fluid", "front_x", "column_height", *ENERGY_COLUMNS,
                  "max_density_error", "n_lost", "n_in_wall", "max_wall_depth", *SOLVER_COLUMNS]


def _connected_extent(coord: np.ndarray, start: float, gap: float) -> float | None:
    """Largest value reachable from `start` through sorted coord with steps <= gap, or None.

    The walk is [start, c_0, c_1, ...] (c sorted); it stops before the first
    step c_{k+1} - c_k > gap. None when c_0 - start > gap already.
    """
    c = np.sort(coord)
    if c.size == 0 or c[0] - start > gap:
        return None
    jumps = np.flatnonzero(np.diff(c) > gap)
    return float(c[jumps[0]] if jumps.size else c[-1])


def front_x(x_fluid: np.ndarray, dx: float) -> float:
    """Surge-front position x_f [m] = max connected x_centre + dx/2; nan without fluid.

    The x centres of all fluid particles (the whole depth) are sorted and walked
    from the leftmost one (the wall side); the first gap > GAP_FACTOR dx ends the
    water body. Whole depth, not a near-bed strip: a droplet in the air above the
    body lies inside its x range and cannot move the front, and no height window
    has to be chosen that a thin or lifted tongue tip (or the run-up on the far
    wall) could leave. O(N log N) (one sort).
    """
    xs = np.asarray(x_fluid, dtype=float)
    xs = xs[:, X_AXIS] if xs.ndim == 2 else xs
    if xs.size == 0:
        return float("nan")
    top = _connected_extent(xs, float(xs.min()), GAP_FACTOR * dx)
    return top + EDGE_OFFSET * dx


def column_height(x_fluid: np.ndarray, dx: float, x_wall: float = 0.0, y_bed: float = 0.0,
                  strip: float = STRIP_FACTOR, gap: float = GAP_FACTOR) -> float:
    """Water height at the wall [m] = max connected y_centre + dx/2 in the strip x < x_wall + strip dx (2 dx).

    The y centres in the strip are walked upward from the bed y_bed; the first
    gap > gap dx (GAP_FACTOR; the bed counts as the first point) ends the water, so
    droplets above it, or a droplet on a dry wall, are ignored. 0.0 when the
    strip holds no water connected to the bed; nan without fluid.
    """
    xs = np.asarray(x_fluid, dtype=float)
    if xs.shape[0] == 0:
        return float("nan")
    ys = xs[xs[:, X_AXIS] < x_wall + strip * dx, Y_AXIS]
    top = _connected_extent(ys, y_bed, gap * dx)
    return 0.0 if top is None else top + EDGE_OFFSET * dx


def runup_height(x_fluid: np.ndarray, dx: float, face: float, strip: float = STRIP_FACTOR,
                 gap: float = GAP_FACTOR) -> float:
    """Run-up on a wall whose face is at x = face, the fluid on its low-x side [m]: column_height of the fluid
    mirrored through the face (max connected y_centre + dx/2 in the strip x > face - strip dx, walked up from
    the bed y = 0 with steps of at most gap dx). validate dambreak's run-up is this with the defaults (2 dx);
    the far wall's contact height of wall_gaps takes strip = gap = GAP_REACH."""
    xs = np.array(x_fluid, dtype=float, copy=True)
    if xs.shape[0] == 0:
        return float("nan")
    xs[:, X_AXIS] = face - xs[:, X_AXIS]
    return column_height(xs, dx, strip=strip, gap=gap)


# the wall gaps (wall_gaps): the fluid a layer looks at lies within GAP_REACH dx of the wall's face, and the 2h
# next to the corners are left out
GAP_REACH = 3.0
GAP_CORNER = 2.0  # in h


def _median_lowest(along: np.ndarray, across: np.ndarray, dx: float, lo: float, hi: float) -> float:
    """Median over the dx-wide bins [k dx, (k + 1) dx) of `along` that lie inside [lo, hi] and hold a particle
    with across < GAP_REACH dx, of that bin's smallest `across` / dx; nan without such a bin."""
    near = across < GAP_REACH * dx
    if not near.any():
        return float("nan")
    k = np.floor(along[near] / dx).astype(np.int64)
    a = across[near]
    inside = (k * dx >= lo - 1e-9 * dx) & ((k + 1) * dx <= hi + 1e-9 * dx)
    if not inside.any():
        return float("nan")
    k, a = k[inside], a[inside]
    order = np.lexsort((a, k))  # by bin, then by distance
    k, a = k[order], a[order]
    first = np.concatenate([[True], np.diff(k) > 0])
    return float(np.median(a[first]) / dx)


def wall_gaps(x_fluid: np.ndarray, dx: float, h: float, face: float, bed: float = 0.0) -> dict:
    """How far the fluid keeps off the bed and off the far wall of a tank [0, face] x [bed, ...], in dx.

    bed: the median, over the dx-wide columns [k dx, (k + 1) dx) within [2h, face - 2h] (GAP_CORNER h clear of
    the side walls) that hold fluid within GAP_REACH dx of the bed, of the column's lowest (y - bed) / dx.
    far: the median, over the dx-high rows [k dx, (k + 1) dx) within [bed + 2h, contact] that hold fluid within
    GAP_REACH dx of the face, of the row's (face - largest x) / dx; contact is the water's contact height on
    the far wall, runup_height in the gap's reach: the y centres of the fluid within GAP_REACH dx of the face
    walked up from the bed, the first step of more than GAP_REACH dx ending the water, plus dx/2. (The 2 dx of
    column_height would lose the water that keeps 1.5 dx off a wall.)
    On a lattice at rest (the cell-centred scene.lattice) both are 0.5. nan where no column (row) qualifies;
    contact_height [m] is returned too. x_fluid: (N, dim) fluid positions; y is axis 1."""
    xs = np.asarray(x_fluid, dtype=float)
    nan = float("nan")
    if xs.shape[0] == 0:
        return {"bed": nan, "far": nan, "contact_height": nan}
    x, y = xs[:, X_AXIS], xs[:, Y_AXIS] - bed
    corner = GAP_CORNER * h
    gap_bed = _median_lowest(x, y, dx, corner, face - corner)
    contact = runup_height(np.column_stack([x, y]), dx, face, strip=GAP_REACH, gap=GAP_REACH)
    gap_far = _median_lowest(y, face - x, dx, corner, contact) if contact > 0 else nan
    return {"bed": gap_bed, "far": gap_far, "contact_height": float(contact)}


def time_mean(t, v, window) -> float:
    """The mean of the finite samples v(t) with t in [window[0], window[1]] (ends included); nan without any."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    keep = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9) & np.isfinite(v)
    return float(np.mean(v[keep])) if keep.any() else float("nan")


def kinetic_energy(snap, mass: float) -> float:
    """E_k = 1/2 m sum_fluid |v|^2 [J] (per metre of span in 2D)."""
    v = snap.v[snap.kind == FLUID_KIND]
    return 0.5 * mass * float(np.sum(v * v))


def potential_energy(snap, mass: float, body_force) -> float:
    """E_p = -m sum_fluid g . x [J], relative to the origin (y = 0 for gravity along -y)."""
    x = snap.x[snap.kind == FLUID_KIND]
    g = np.asarray(body_force, dtype=float)
    return -mass * float(np.sum(x @ g))


def max_density_error(snap, rho0: float) -> float:
    """max_fluid |rho / rho0 - 1|; 0.0 without fluid."""
    rho = snap.rho[snap.kind == FLUID_KIND]
    return float(np.max(np.abs(rho / rho0 - 1.0))) if rho.size else 0.0


def energy_columns(energy: dict) -> dict:
    """The ENERGY_COLUMNS of Simulation.energy()'s budget."""
    return {"kinetic_energy": energy["kinetic"], "potential_energy": energy["potential"],
            "internal_energy": energy["internal"], "walls_stored_energy": energy["walls_stored"],
            "total_energy": energy["total"], **{f"work_{k}": energy["works"][k] for k in
                                                 (c[len("work_"):] for c in WORK_COLUMNS)},
            "closure_error": energy["closure"]}


def frame_metrics(snap, scene, energy: dict | None = None, walls: dict | None = None,
                  solver: dict | None = None) -> dict:
    """The METRIC_COLUMNS of one snapshot, SI units; front_x / column_height only for the dam break.

    energy: Simulation.energy() at the snapshot's time (without it the energies are the snapshot's kinetic and
    potential energy and the audit's columns are empty); walls: {"n_lost", "n_in_wall", "max_wall_depth"};
    solver: Simulation.solver_stats of a DFSPH run (the SOLVER_COLUMNS; their max_density_error is the largest
    compression, since a splash's summation density is low by its missing neighbours)."""
    fluid = snap.kind == FLUID_KIND
    mass = scene.rho0 * scene.dx ** scene.dim
    dambreak = scene.info.get("case") == "dambreak"
    xf = snap.x[fluid]
    row = {
        "t": float(snap.t),
        "step": int(snap.step),
        "dt": float(snap.dt),
        "n_fluid": int(np.count_nonzero(fluid)),
        "front_x": front_x(xf, scene.dx) if dambreak else None,
        "column_height": column_height(xf, scene.dx) if dambreak else None,
        **{c: None for c in ENERGY_COLUMNS},
        "kinetic_energy": kinetic_energy(snap, mass),
        "potential_energy": potential_energy(snap, mass, scene.body_force),
        "max_density_error": max_density_error(snap, scene.rho0),
        "n_lost": None, "n_in_wall": None, "max_wall_depth": None,
        **{c: None for c in SOLVER_COLUMNS},
    }
    if energy is not None:
        row.update(energy_columns(energy))
    if walls is not None:
        row.update({k: walls[k] for k in ("n_lost", "n_in_wall", "max_wall_depth")})
    if solver is not None:
        row.update(zip(SOLVER_COLUMNS, (solver["iterations_density"], solver["density_error"],
                                        solver["iterations_divergence"], solver["divergence_error"])))
        rho = snap.rho[fluid]
        row["max_density_error"] = float(max(np.max(rho) / scene.rho0 - 1.0, 0.0)) if rho.size else 0.0
    return row


def closure_of(row: dict) -> float:
    """|closure_error| of a metrics row [J], 0 where it holds no finite number."""
    c = row.get("closure_error")
    return abs(float(c)) if isinstance(c, (int, float)) and math.isfinite(c) else 0.0
