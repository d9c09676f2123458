"""DFSPH's neighbour lists and factors (physics.md 3.10), built once a step at the current positions: each fluid
and wall particle's neighbours within 2h with V grad W to them, which the solves' iterations read instead of
searching the grid, rho^ = sum_b V W_ab and the Jacobi factor alpha. The fluid's loop runs over particles, or over
the lane chunks (lanes.py) where the step's pair passes do.
"""
import taichi as ti

from . import kernel as K
from . import parallel, terms, vec
from .lanes import LANES
from .scene import WALL_SLIP


@ti.data_oriented
class NeighbourLists:
    """Mixin of Simulation (through DivergenceFree): the lists and factors of a DFSPH step."""

    def _df_factors(self):
        """rho^, alpha and the lists at the current positions (_df_factors_k), over the lanes where self.lanes."""
        self._df_factors_k(bool(self.lanes))

    @ti.func
    def _df_gradient(self, gi: ti.template(), b, gW):
        """grad W of a pair, a smooth plane wall's normal part only (physics.md 3.6)."""
        g = gW
        if ti.static(gi == 1 and self.slip_axis >= 0):
            if self.kind[b] == WALL_SLIP:
                g = terms.smooth_wall_gradient(gW, ti.static(self.slip_axis))
        return g

    @ti.func
    def _df_pair(self, gi: ti.template(), b, r_ab, r2):
        """(q = r / h, V grad_a W_ab with a smooth plane's normal part only) of a neighbour b within 2h, r2 > 0."""
        q, F, _ = self._kernel_factor(r2)
        return q, ti.static(self.mass / self.rho0) * self._df_gradient(gi, b, F * r_ab)

    @ti.func
    def _df_push(self, i, k, j, g):
        """Neighbour j with V grad_i W_ij into row i's slot k where the list holds it; returns k + 1."""
        if k < ti.static(self.df_max_nb):
            self.df_nb[i, k], self.df_g[i, k] = j, g
        return k + 1

    @ti.func
    def _df_close_list(self, i, k):
        """Row i's length from its k neighbours; more than the list holds stops the run (_df_check_lists)."""
        self.df_nbn[i] = ti.min(k, ti.static(self.df_max_nb))
        if k > ti.static(self.df_max_nb):
            self.df_overflow[None] = 1

    @ti.kernel
    def _df_factors_k(self, lanes: ti.template()):
        """rho^, alpha and the neighbour lists (j, V grad_i W_ij) at the current positions (3.10): the fluid's
        rho^_a = sum_b V W_ab (self included) with alpha_a = 1 / (|sum_b V grad W_ab|^2 + sum_f V^2 |grad W_af|^2);
        a wall's rho^_w = (its own sum over the walls and the solid beyond, wall_sum) / rho0 + sum_f V W_wf with
        alpha_w = 1 / sum_f V^2 |grad W_wf|^2, listed where fluid is near. The fluid's rho and 1/rho into the
        pair factors, p / rho^2 = 0 for every particle (DFSPH's pressure is in its solves). The fluid's loop over
        particles, or with lanes over the lane chunks (_lane_factors)."""
        V = ti.static(self.mass / self.rho0)
        support2, tiny2 = ti.static((K.SUPPORT * self.h) ** 2), ti.static(1e-12 * self.h * self.h)
        self.df_overflow[None] = 0
        if ti.static(lanes):
            self._lane_factors(V, support2, tiny2)
        else:
            ti.loop_config(serialize=self.df_serial_lists)  # parallel on 2+ threads (performance.md)
            for a in range(self.fgrid.n_active[None]):
                xa = self.x[a]
                rho_hat = V * K.w(0.0, ti.static(self.w_norm))
                G = ti.Vector.zero(float, self.dim)
                sq = 0.0
                k = 0  # the list's length, kept in a register (stored once, below)
                for gi, grid in ti.static(self.grids):
                    c = grid.cell_coord(xa)
                    for s in range(grid.n_segments):
                        b0, b1 = grid.segment(c, s)
                        for b in range(b0, b1):
                            # the distance test first: the kernel only for the candidates within 2h (performance.md)
                            r_ab = grid.min_image(xa - self.x[b])
                            r2 = r_ab.norm_sqr()
                            if tiny2 < r2 < support2:
                                q, g = self._df_pair(gi, b, r_ab, r2)
                                rho_hat += V * K.w(q, ti.static(self.w_norm))
                                k = self._df_push(a, k, b, g)
                                G += g
                                if ti.static(gi == 0):
                                    sq += g.norm_sqr()
                self._df_fluid_factors(a, k, G.norm_sqr() + sq, rho_hat)
        self.df_n_wet[None] = 0
        ti.loop_config(serialize=self.df_serial)
        for w in range(self.nf, self.n):
            self.p_r2[w] = 0.0
            xw = self.x[w]
            sw, sq, k = 0.0, 0.0, 0
            c = self.fgrid.cell_coord(xw)
            for s in range(self.fgrid.n_segments):
                b0, b1 = self.fgrid.segment(c, s)
                for f in range(b0, b1):
                    r_wf, r2, q, F, _ = self._pair_geometry(self.fgrid, xw, f)
                    if tiny2 < r2 < support2:
                        g = -V * self._df_gradient(1, w, -F * r_wf)  # V grad_w W_wf, a smooth plane's normal part
                        k = self._df_push(w, k, f, g)
                        sw += V * K.w(q, ti.static(self.w_norm))
                        sq += g.norm_sqr()
            self._df_close_list(w, k)
            self.df_rho[w] = self.wall_sum[w - self.nf] / self.rho0 + sw
            # a wall that the fluid reaches with the kernel's tail only: its exact Jacobi step, 1 / sq, would push
            # its few neighbours as hard as it can and the solve would swing; it steps as a half space at most
            self.df_alpha[w] = 1.0 / ti.max(sq, ti.static(self.df_sq_half)) if sq > 0.0 else 0.0
            if sq > 0.0:
                self.df_wet[ti.atomic_add(self.df_n_wet[None], 1)] = w
            else:
                self.df_kd[w], self.df_kv[w], self.df_k[w] = 0.0, 0.0, 0.0

    @ti.func
    def _df_fluid_factors(self, a, k, grad_sq, rho_hat):
        """Fluid particle a's list length k, alpha_a, rho^_a and its pair factors (p / rho^2 = 0). A particle with
        few neighbours (spray) steps as a half space at most, as the walls do: its exact step would fling its few
        neighbours, and itself, at the speed of its density error over dt."""
        self._df_close_list(a, k)
        self.df_alpha[a] = 1.0 / ti.max(grad_sq, ti.static(self.df_sq_half))
        self.df_rho[a] = rho_hat
        rho = self.rho0 * rho_hat
        self.rho[a] = rho
        self.inv_rho[a] = 1.0 / rho
        self.p_r2[a] = 0.0

    @ti.func
    def _lane_factors(self, V: ti.template(), support2: ti.template(), tiny2: ti.template()):
        """_df_factors_k's fluid loop over the lane chunks (lanes.py): each chunk's LANES particles test a
        neighbour b at once, and each lane lists b where it is within 2h. Within a segment the candidates come in
        the order of b, as in the loop over particles, so the lists, rho^ and grad W are the same to the bit."""
        dim = ti.static(self.dim)
        LN = ti.static(LANES)
        n_it, _blocks, per = parallel.spread(self.fgrid.n_chunks[None], ti.static(self.spread_threads))
        ti.loop_config(serialize=self.df_serial_lists)
        for it in range(n_it):
            t = parallel.contiguous(it, per, self.fgrid.n_chunks[None])
            if t < 0:
                continue
            a0, a1, cc, span = self._lane_chunk(t)
            xa, own = self._lane_load_vec(a0, self.x), self._lane_own(a0, a1)
            rho_hat = ti.Vector([V * K.w(0.0, ti.static(self.w_norm)) for _ in ti.static(range(LN))])
            G, sq, kk = self._sum_zero(dim), ti.Vector.zero(float, LN), ti.Vector.zero(ti.i32, LN)
            for gi, grid in ti.static(self.grids):
                gc, gspan = self._chunk_cells(gi, cc, span)
                for s in range(grid.n_segments):
                    b0, b1 = grid.segment_span(gc, gspan, s)
                    for b in range(b0, b1):
                        d, r2, q, F, _ = self._lane_pair(grid, xa, b)
                        near = (r2 > tiny2) & (r2 < support2) & own
                        gP = self._lane_pressure_gradient(gi, [F * d[k] for k in ti.static(range(dim))], b)
                        g = [V * gP[k] for k in ti.static(range(dim))]  # V grad_a W_ab, a smooth plane's normal part
                        rho_hat += ti.select(near, V * K.w(q, ti.static(self.w_norm)), 0.0)
                        for k in ti.static(range(dim)):
                            G[k] += ti.select(near, g[k], 0.0)
                        if ti.static(gi == 0):
                            sq += ti.select(near, vec.dot(g, g), 0.0)
                        for l in ti.static(range(LN)):
                            if near[l]:
                                gl = ti.Vector([g[k][l] for k in ti.static(range(dim))])
                                kk[l] = self._df_push(a0 + l, kk[l], b, gl)
            for l in ti.static(range(LN)):
                if own[l]:
                    Gl = ti.Vector([G[k][l] for k in ti.static(range(dim))])
                    self._df_fluid_factors(a0 + l, kk[l], Gl.norm_sqr() + sq[l], rho_hat[l])
