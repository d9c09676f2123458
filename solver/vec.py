"""The vector algebra of the pair terms, on one particle or on a lane of particles.

A vector is either a ti.Vector of scalars (one particle: the passes over particles) or a tuple (or list) of
lane vectors, one per component (the lane passes, solver/lanes.py: element l of each is particle l of a
chunk). A tensor is a ti.Matrix, or a tuple (or list) of rows that are tuples (or lists) of lane vectors.
Scalars are numbers or lane vectors. Every function here is elementwise over the lanes, so terms.py writes
each formula once for both.
"""
import taichi as ti


def of_lanes(v) -> bool:
    """Whether v is a vector (or tensor) of lane vectors, a tuple or list of components (rows)."""
    return isinstance(v, (tuple, list))


@ti.func
def entry(T: ti.template(), i: ti.template(), j: ti.template()):
    """Entry (i, j) of tensor T."""
    if ti.static(of_lanes(T)):
        return T[i][j]
    else:
        return T[i, j]


@ti.func
def dot(a: ti.template(), b: ti.template()):
    """a . b"""
    s = a[0] * b[0]
    for k in ti.static(range(1, len(a))):
        s += a[k] * b[k]
    return s


@ti.func
def scale(c, v: ti.template()):
    """c v (c a scalar or a lane vector)"""
    if ti.static(of_lanes(v)):
        if ti.static(len(v) == 2):
            return c * v[0], c * v[1]
        else:
            return c * v[0], c * v[1], c * v[2]
    else:
        return c * v


@ti.func
def matvec(c, A: ti.template(), B: ti.template(), g: ti.template()):
    """c (A + B) . g, i.e. component i: c sum_j (A_ij + B_ij) g_j"""
    if ti.static(of_lanes(g)):
        if ti.static(len(g) == 2):
            return (c * ((entry(A, 0, 0) + entry(B, 0, 0)) * g[0] + (entry(A, 0, 1) + entry(B, 0, 1)) * g[1]),
                    c * ((entry(A, 1, 0) + entry(B, 1, 0)) * g[0] + (entry(A, 1, 1) + entry(B, 1, 1)) * g[1]))
        else:
            return (c * _row3(A, B, 0, g), c * _row3(A, B, 1, g), c * _row3(A, B, 2, g))
    else:
        return c * (A + B) @ g


@ti.func
def _row3(A: ti.template(), B: ti.template(), i: ti.template(), g: ti.template()):
    return ((entry(A, i, 0) + entry(B, i, 0)) * g[0] + (entry(A, i, 1) + entry(B, i, 1)) * g[1]
            + (entry(A, i, 2) + entry(B, i, 2)) * g[2])


@ti.func
def outer(c, a: ti.template(), b: ti.template()):
    """c a (x) b, entry (i, j): c a_i b_j"""
    if ti.static(of_lanes(a)):
        if ti.static(len(a) == 2):
            return ((c * a[0] * b[0], c * a[0] * b[1]), (c * a[1] * b[0], c * a[1] * b[1]))
        else:
            return ((c * a[0] * b[0], c * a[0] * b[1], c * a[0] * b[2]),
                    (c * a[1] * b[0], c * a[1] * b[1], c * a[1] * b[2]),
                    (c * a[2] * b[0], c * a[2] * b[1], c * a[2] * b[2]))
    else:
        return c * a.outer_product(b)


@ti.func
def along(v: ti.template(), axis: ti.template()):
    """(v . e_axis) e_axis: the component of v along a coordinate axis, the others zero"""
    if ti.static(of_lanes(v)):
        z = v[axis] * 0.0
        return [v[k] if ti.static(k == axis) else z for k in ti.static(range(len(v)))]
    else:
        out = v * 0.0
        out[axis] = v[axis]
        return out
