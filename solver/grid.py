"""Uniform neighbour grid of cell size >= 2h, rebuilt every step by a counting sort.

Particles are binned into cells, counted, prefix-summed and scattered so that
the particles of cell c sit at [start[c], start[c+1]). Linear cell index runs
x-fastest, so on a non-periodic x axis the three cells x-1, x, x+1 of one row
are one contiguous range: a 2D neighbour search scans 3 ranges, 3D scans 9.
Cost is linear in N. On the CPU the scatter runs serially, which keeps the
order inside a cell stable (runs are bit-reproducible, resume equals an
uninterrupted run); on a GPU it uses atomics.

Periodic axes (physics.md 3.8): positions wrap into [lo, hi), the cell count
along the axis is floor(L / 2h) >= 3, and distances use the minimum image.
"""


import math

import taichi as ti

from .errors import ConfigError

MAX_CELLS = 1 << 26  # 64 M cells = 512 MB of i32 cell tables: more is a mistake in the domain


@ti.data_oriented
class NeighbourGrid:
    def __init__(self, dim: int, lo, hi, periodic, h: float, capacity: int, serial_scatter: bool = True):
        self.dim = dim
        self.lo = tuple(float(v) for v in lo)
        self.L = tuple(float(b - a) for a, b in zip(lo, hi))
        self.periodic = tuple(bool(p) for p in periodic)
        self.support = 2.0 * h
        n, size = [], []
        for k in range(dim):
            if self.periodic[k]:
                nk = int(math.floor(self.L[k] / self.support + 1e-9))
                if nk < 3:
                    raise ConfigError(f"scene.periodic[{k}]", self.L[k],
                                      f"a periodic length of at least 3 x 2h = {3 * self.support:.4g} m")
                n.append(nk)
                size.append(self.L[k] / nk)
            else:
                n.append(max(1, int(math.ceil(self.L[k] / self.support - 1e-9))))
                size.append(self.support)
        self.n_axis = tuple(n)
        self.cell_size = tuple(size)
        self.n_cells = int(math.prod(n))
        if self.n_cells > MAX_CELLS:
            raise ConfigError("scene.box", f"{self.n_cells} cells",
                              f"a domain of at most {MAX_CELLS} cells of size 2h (shrink the box or raise dx)")
        self.capacity = capacity
        self.serial_scatter = serial_scatter
        # x non-periodic: 3^(dim-1) row ranges of 3 cells; x periodic: 3^dim single cells
        self.n_segments = 3 ** (dim - 1) if not self.periodic[0] else 3**dim
        self.seg_first_axis = 0 if self.periodic[0] else 1  # axes enumerated per segment
        self.cell_start = ti.field(ti.i32, self.n_cells + 1)
        self.cell_count = ti.field(ti.i32, self.n_cells)
        self.cell_fill = ti.field(ti.i32, self.n_cells)
        self.cell_fluid = ti.field(ti.i32, self.n_cells)
        self.cell_of = ti.field(ti.i32, capacity)
        self.perm = ti.field(ti.i32, capacity)

    # ------------------------------------------------------------ functions
    @ti.func
    def cell_coord(self, x):
        c = ti.Vector.zero(ti.i32, self.dim)
        for k in ti.static(range(self.dim)):
            ck = ti.cast(ti.floor((x[k] - self.lo[k]) / self.cell_size[k]), ti.i32)
            c[k] = ti.min(ti.max(ck, 0), self.n_axis[k] - 1)
        return c

    @ti.func
    def linear(self, c):
        lin = c[self.dim - 1]
        for k in ti.static(range(self.dim - 2, -1, -1)):
            lin = lin * self.n_axis[k] + c[k]
        return lin

    @ti.func
    def segment(self, c, s):
        """Particle index range [b0, b1) of neighbour segment s of cell c."""
        cc = c
        ok = True
        rest = s
        for k in ti.static(range(self.seg_first_axis, self.dim)):
            ck = c[k] + rest % 3 - 1
            rest = rest // 3
            if ti.static(self.periodic[k]):
                ck = (ck + self.n_axis[k]) % self.n_axis[k]
            else:
                ok = ok and 0 <= ck < self.n_axis[k]
            cc[k] = ck
        b0, b1 = 0, 0
        if ok:
            if ti.static(self.periodic[0]):
                lin = self.linear(cc)
                b0, b1 = self.cell_start[lin], self.cell_start[lin + 1]
            else:
                cc[0] = ti.max(c[0] - 1, 0)
                l0 = self.linear(cc)
                cc[0] = ti.min(c[0] + 1, self.n_axis[0] - 1)
                l1 = self.linear(cc)
                b0, b1 = self.cell_start[l0], self.cell_start[l1 + 1]
        return b0, b1

    @ti.func
    def min_image(self, r):
        """Minimum-image separation on periodic axes (physics.md 3.8)."""
        for k in ti.static(range(self.dim)):
            if ti.static(self.periodic[k]):
                r[k] -= self.L[k] * ti.round(r[k] / self.L[k])
        return r

    @ti.func
    def wrap(self, x):
        """Wrap a position into [lo, hi) on periodic axes (physics.md 3.8)."""
        for k in ti.static(range(self.dim)):
            if ti.static(self.periodic[k]):
                x[k] -= self.L[k] * ti.floor((x[k] - self.lo[k]) / self.L[k])
        return x

    # ------------------------------------------------------------ kernels
    @ti.kernel
    def build(self, x: ti.template(), kind: ti.template(), n: ti.i32):
        """Bin, count, prefix-sum and scatter: perm[dst] = source index, sorted by cell."""
        for c in range(self.n_cells):
            self.cell_count[c] = 0
            self.cell_fill[c] = 0
            self.cell_fluid[c] = 0
        for i in range(n):
            c = self.linear(self.cell_coord(x[i]))
            self.cell_of[i] = c
            ti.atomic_add(self.cell_count[c], 1)
            if kind[i] == 0:
                ti.atomic_add(self.cell_fluid[c], 1)
        self.cell_start[0] = 0
        ti.loop_config(serialize=True)
        for c in range(self.n_cells):
            self.cell_start[c + 1] = self.cell_start[c] + self.cell_count[c]
        if ti.static(self.serial_scatter):
            ti.loop_config(serialize=True)
            for i in range(n):
                c = self.cell_of[i]
                self.perm[self.cell_start[c] + self.cell_fill[c]] = i
                self.cell_fill[c] += 1
        else:
            for i in range(n):
                c = self.cell_of[i]
                self.perm[self.cell_start[c] + ti.atomic_add(self.cell_fill[c], 1)] = i

    @ti.func
    def has_fluid_near(self, c) -> bool:
        """Whether any cell of the 3^dim block around c holds a fluid particle."""
        total = 0
        for s in range(3**self.dim):
            cc = c
            ok = True
            rest = s
            for k in ti.static(range(self.dim)):
                ck = c[k] + rest % 3 - 1
                rest = rest // 3
                if ti.static(self.periodic[k]):
                    ck = (ck + self.n_axis[k]) % self.n_axis[k]
                else:
                    ok = ok and 0 <= ck < self.n_axis[k]
                cc[k] = ck
            if ok:
                total += self.cell_fluid[self.linear(cc)]
        return total > 0
