"""Softened inverse-square pair interactions between receivers and sources, in bounded memory.

For receivers i in P and sources j in S (both default to every particle), with strengths s (n,)
and a coupling constant c:

    F_i = c s_i sum_{j in S, j != i} s_j (x_j - x_i) / (|x_j - x_i|^2 + eps^2)^(3/2)
    U   = -c sum_{pairs {i, j}: i in P, j in S} s_i s_j / sqrt(|x_j - x_i|^2 + eps^2)

(each unordered pair counted once). Newtonian gravity is c = G, s = m (attractive); Coulomb's
law is c = -k_e, s = q (like charges repel). Receiver rows are processed in blocks so no
temporary exceeds about ``BLOCK_ELEMENTS`` pairs, whatever n is; the cost of one evaluation is
O(|P| |S|), so a few sources among many test particles cost O(n |S|), not O(n^2).
"""

from __future__ import annotations

import math

import numpy as np

from particlesim.laws import PairLaw
from particlesim.state import FloatArray

BLOCK_ELEMENTS = 1 << 16  # pairs per block: 3 * 65536 * 8 B = 1.5 MB per (d, B, S) temporary


def pair_row(xi0, xi1, xi2, sx0, sx1, sx2, ss, lo, hi, eps2):
    """The law for one receiver at (xi0, xi1, xi2), summed over the sources lo .. hi-1 (rows
    sx0, sx1, sx2 of their positions, strengths ss), in order:

    a   = sum_j ss_j (x_j - x_i) / (|x_j - x_i|^2 + eps2)^(3/2)
    phi = sum_j ss_j / (|x_j - x_i|^2 + eps2)^(1/2)

    Branch-free, so the compiled loop is a SIMD reduction over j.
    """
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    phi = 0.0
    for j in range(lo, hi):
        dx = sx0[j] - xi0
        dy = sx1[j] - xi1
        dz = sx2[j] - xi2
        r2 = dx * dx + dy * dy + dz * dz + eps2
        w = ss[j] / (r2 * math.sqrt(r2))
        a0 += w * dx
        a1 += w * dy
        a2 += w * dz
        phi += w * r2
    return a0, a1, a2, phi


def pair_sym_row(xi0, xi1, xi2, si, sx0, sx1, sx2, ss, acc0, acc1, acc2, accp, lo, hi, eps2):
    """:func:`pair_row` for receiver i (strength si) over the sources lo .. hi-1, and Newton's
    third law for each pair: the reaction on source j is subtracted from acc0..2[j] (its
    acceleration sum), and si / r_ij added to accp[j] (its potential sum). Each unordered pair
    is visited once, half the work of two rows. Returns receiver i's (a0, a1, a2, phi).

    The loop runs over views that start at lo: indices from 0 are known not to be negative,
    so the compiler drops the negative-index wraparound and vectorizes the stores.
    """
    t0 = sx0[lo:hi]
    t1 = sx1[lo:hi]
    t2 = sx2[lo:hi]
    ts = ss[lo:hi]
    b0 = acc0[lo:hi]
    b1 = acc1[lo:hi]
    b2 = acc2[lo:hi]
    bp = accp[lo:hi]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    phi = 0.0
    for j in range(t0.shape[0]):
        dx = t0[j] - xi0
        dy = t1[j] - xi1
        dz = t2[j] - xi2
        r2 = dx * dx + dy * dy + dz * dz + eps2
        q = 1.0 / (r2 * math.sqrt(r2))
        w = ts[j] * q
        a0 += w * dx
        a1 += w * dy
        a2 += w * dz
        phi += w * r2
        wi = si * q
        b0[j] -= wi * dx
        b1[j] -= wi * dy
        b2[j] -= wi * dz
        bp[j] += wi * r2
    return a0, a1, a2, phi


def pair_potential_row(xi0, xi1, xi2, sx0, sx1, sx2, ss, ws, lo, hi, eps2):
    """sum_j ws_j ss_j / (|x_j - x_i|^2 + eps2)^(1/2) over the sources lo .. hi-1 (per-source
    weights ws: 1/2 for a pair counted from both ends)."""
    phi = 0.0
    for j in range(lo, hi):
        dx = sx0[j] - xi0
        dy = sx1[j] - xi1
        dz = sx2[j] - xi2
        phi += ws[j] * ss[j] / math.sqrt(dx * dx + dy * dy + dz * dz + eps2)
    return phi


class InverseSquarePairs:
    """The blocked kernel shared by ``nbody`` and ``coulomb``."""

    def __init__(
        self,
        c: float,
        s: FloatArray,
        softening: float,
        receivers: np.ndarray | None,
        sources: np.ndarray | None,
    ):
        n = len(s)
        self.c = c
        self.s = s
        self.eps2 = softening * softening
        self.receivers = receivers  # (P,) or None: all
        self.sources = sources  # (S,) or None: all
        self.n_recv = n if receivers is None else len(receivers)
        self.n_src = n if sources is None else len(sources)
        self.s_src = s if sources is None else s[sources]
        # Column (position in S) of each receiver's own particle, -1 if it is not a source.
        recv = np.arange(n) if receivers is None else receivers
        col = np.full(n, -1, dtype=np.int64)
        col[np.arange(n) if sources is None else sources] = np.arange(self.n_src)
        self.self_col = col[recv]
        self.step = max(1, BLOCK_ELEMENTS // max(self.n_src, 1))
        self.blocks = []  # (row slice in P, rows with a self pair, their columns)
        for start in range(0, self.n_recv, self.step):
            stop = min(self.n_recv, start + self.step)
            local = np.flatnonzero(self.self_col[start:stop] >= 0)
            self.blocks.append((start, stop, local, self.self_col[start:stop][local]))

    def law(self) -> PairLaw:
        return PairLaw(
            pair_row,
            float(self.c),
            np.ascontiguousarray(self.s, np.float64),
            float(self.eps2),
            self.receivers,
            self.sources,
            pair_potential_row,
            pair_sym_row,
        )

    def _rows(self, start: int, stop: int) -> slice | np.ndarray:
        return slice(start, stop) if self.receivers is None else self.receivers[start:stop]

    def accumulate(self, x: FloatArray, F: FloatArray) -> None:
        if self.n_src == 0:
            return
        xs = x if self.sources is None else x[:, self.sources]  # (d, S)
        for start, stop, local, cols in self.blocks:
            rows = self._rows(start, stop)
            dx = xs[:, None, :] - x[:, rows, None]  # (d, B, S): x_j - x_i
            r2 = np.einsum("dbs,dbs->bs", dx, dx) + self.eps2
            r2[local, cols] = np.inf  # no self-force
            inv3 = r2**-1.5
            inv3 *= self.s_src[None, :]
            F[:, rows] += (self.c * self.s[rows]) * np.einsum("dbs,bs->db", dx, inv3)

    def jvp(self, x: FloatArray, dx: FloatArray, out: FloatArray) -> None:
        """Add (dF/dx) dx (d, n) into ``out``: with r = x_j - x_i, q^2 = |r|^2 + eps^2 and
        dr = dx_j - dx_i, for receivers i and sources j (the pairs :meth:`accumulate` sums),

            dF_i = c s_i sum_{j in S, j != i} s_j [dr / q^3 - 3 r (r . dr) / q^5]

        (a source that does not receive feels nothing, so its row stays 0)."""
        if self.n_src == 0:
            return
        xs = x if self.sources is None else x[:, self.sources]  # (d, S)
        dxs = dx if self.sources is None else dx[:, self.sources]
        for start, stop, local, cols in self.blocks:
            rows = self._rows(start, stop)
            r = xs[:, None, :] - x[:, rows, None]  # (d, B, S): x_j - x_i
            dr = dxs[:, None, :] - dx[:, rows, None]
            r2 = np.einsum("dbs,dbs->bs", r, r) + self.eps2
            r2[local, cols] = np.inf  # no self-term
            inv3 = r2**-1.5
            inv5 = 3.0 * inv3 / r2
            inv5 *= np.einsum("dbs,dbs->bs", r, dr)
            inv3 *= self.s_src[None, :]
            inv5 *= self.s_src[None, :]
            term = np.einsum("dbs,bs->db", dr, inv3)
            term -= np.einsum("dbs,bs->db", r, inv5)
            out[:, rows] += (self.c * self.s[rows]) * term

    def potential(self, x: FloatArray) -> float:
        if self.n_src == 0:
            return 0.0
        n = len(self.s)
        xs = x if self.sources is None else x[:, self.sources]
        in_src = np.zeros(n, dtype=bool)
        in_src[slice(None) if self.sources is None else self.sources] = True
        in_recv = np.zeros(n, dtype=bool)
        in_recv[slice(None) if self.receivers is None else self.receivers] = True
        # a pair of two particles that are both receivers and sources appears twice: weight 1/2
        col_recv = in_recv if self.sources is None else in_recv[self.sources]
        total = 0.0
        for start, stop, local, cols in self.blocks:
            rows = self._rows(start, stop)
            dx = xs[:, None, :] - x[:, rows, None]
            r2 = np.einsum("dbs,dbs->bs", dx, dx) + self.eps2
            r2[local, cols] = np.inf
            weight = 1.0 - 0.5 * np.outer(in_src[rows], col_recv)
            inv = weight / np.sqrt(r2)
            total -= self.c * float(np.einsum("b,bs,s->", self.s[rows], inv, self.s_src))
        return total

    def cost_class(self) -> str:
        if self.receivers is None and self.sources is None:
            return f"O(n²) = {self.n_recv}²"
        return f"O(n·sources) = {self.n_recv}×{self.n_src}"
