"""Kernel (physics.md 3.1): Taichi values equal the formula, normalisation and zero gradient on a lattice."""
import math

import numpy as np
import pytest
import taichi as ti

from solver import kernel as K
from solver.scene import lattice


def _ti_eval(r, h, dim):
    n = len(r)
    rf, wf, df = ti.field(float, n), ti.field(float, n), ti.field(float, n)
    rf.from_numpy(r.astype(np.float32))
    c = K.norm(dim, h)

    @ti.kernel
    def run():
        for i in range(n):
            q = rf[i] / h
            wf[i] = K.w(q, c)
            df[i] = K.dw(q, c / h)

    run()
    return wf.to_numpy().astype(float), df.to_numpy().astype(float)


@pytest.mark.parametrize("dim", [2, 3])
def test_taichi_kernel_matches_formula_and_support(dim):
    h = 0.013
    r = np.linspace(0.0, 2.5 * h, 501)
    w, dw = _ti_eval(r, h, dim)
    q = r / h
    f = np.where(q < 1, ((2 - q) ** 3 - 4 * (1 - q) ** 3) / 6, np.where(q < 2, (2 - q) ** 3 / 6, 0.0))
    ref = K.ALPHA[dim] / h**dim * 1.5 * f  # eq. 19 written out
    assert np.allclose(w, ref, rtol=1e-5, atol=1e-6 * ref.max())
    out = q > 2.0 + 1e-6  # f32 round-off at q = 2 exactly
    assert np.all(w[out] == 0.0) and np.all(dw[out] == 0.0)
    # dW/dr is the derivative of W
    num = np.gradient(ref, r)
    inner = (q > 0.05) & (q < 1.95)
    assert np.allclose(dw[inner], num[inner], rtol=2e-2, atol=1e-3 * np.abs(num).max())


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_integrates_to_one(dim):
    h = 1.0
    r = np.linspace(0, 2 * h, 20001)
    w = K.w_np(r, h, dim)
    shell = {1: 2.0, 2: 2 * math.pi * r, 3: 4 * math.pi * r**2}[dim]
    assert abs(np.trapezoid(w * shell, r) - 1.0) < 1e-6


# Shepard sum of the M4 spline on a cubic lattice: 2D h = 1.3 dx gives 0.99995; 3D h = 1.3 dx gives
# 0.99726 (a property of the spline at this h/dx, not round-off), so 3D at 1.3 dx is held to 3e-3 and
# the 1e-3 bound is shown at h = 2 dx, where the 3D sum is 1.00008.
@pytest.mark.parametrize("dim,h_factor,tol", [(2, 1.3, 1e-3), (3, 1.3, 3e-3), (2, 2.0, 1e-3), (3, 2.0, 1e-3)])
def test_lattice_moments(dim, h_factor, tol):
    """sum_b V_b W_ab = 1 and sum_b V_b grad W_ab = 0 inside a lattice (physics.md 3.1)."""
    dx = 0.01
    h = h_factor * dx
    n = 11
    pts = lattice((0.0,) * dim, (n,) * dim, dx)
    centre = pts[np.argmin(np.linalg.norm(pts - pts.mean(0), axis=1))]
    rab = centre - pts
    r = np.linalg.norm(rab, axis=1)
    w, dw = _ti_eval(r, h, dim)
    V = dx**dim
    assert abs(np.sum(V * w) - 1.0) < tol
    safe = np.where(r > 0, r, 1.0)
    grad = (V * dw / safe)[:, None] * rab
    assert np.linalg.norm(grad.sum(0)) * h < 1e-4
    # the other classic moment: sum V_b (r_b - r_a) x grad W = identity
    M = -np.einsum("bi,bj->ij", rab, grad)
    assert np.allclose(M, np.eye(dim), atol=2e-2)
