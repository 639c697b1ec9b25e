"""Newtonian gravity between all pairs, softened, in bounded-memory blocks.

F_i = sum_{j != i} G m_i m_j (x_j - x_i) / (|x_j - x_i|^2 + eps^2)^(3/2)
U   = -sum_{i<j} G m_i m_j / sqrt(|x_j - x_i|^2 + eps^2)

Rows are processed in blocks so that no temporary exceeds about ``_BLOCK_ELEMENTS`` pairs
(a few MB), whatever n is.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.state import FloatArray

_BLOCK_ELEMENTS = 1 << 16  # pairs per block: 3 * 65536 * 8 B = 1.5 MB per (d, B, n) temporary


class NBodyGravity(Force):
    kind = "nbody"
    has_potential = True

    def __init__(self, G: float, softening: float, m: FloatArray):
        self.G = G
        self.eps2 = softening * softening
        self.m = m

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        n = x.shape[1]
        step = max(1, _BLOCK_ELEMENTS // max(n, 1))
        Gm = self.G * self.m
        for start in range(0, n, step):
            stop = min(n, start + step)
            dx = x[:, None, :] - x[:, start:stop, None]  # (d, B, n): x_j - x_i
            r2 = np.einsum("dbn,dbn->bn", dx, dx) + self.eps2
            r2[np.arange(stop - start), np.arange(start, stop)] = np.inf  # no self-force
            inv3 = r2**-1.5
            inv3 *= Gm[None, :]
            F[:, start:stop] += self.m[start:stop] * np.einsum("dbn,bn->db", dx, inv3)

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """Analytic (dF/dx) dx: with r_ij = x_j - x_i, s^2 = |r_ij|^2 + eps^2, dr = dx_j - dx_i,

        dF_i = sum_j G m_i m_j [dr / s^3 - 3 r_ij (r_ij . dr) / s^5]   (no velocity dependence),
        in the same bounded-memory row blocks as :meth:`accumulate`.
        """
        n = x.shape[1]
        step = max(1, _BLOCK_ELEMENTS // max(n, 1))
        Gm = self.G * self.m
        for start in range(0, n, step):
            stop = min(n, start + step)
            r = x[:, None, :] - x[:, start:stop, None]  # (d, B, n)
            dr = dx[:, None, :] - dx[:, start:stop, None]
            r2 = np.einsum("dbn,dbn->bn", r, r) + self.eps2
            r2[np.arange(stop - start), np.arange(start, stop)] = np.inf  # no self-term
            inv3 = r2**-1.5
            inv5 = 3.0 * inv3 / r2
            inv5 *= np.einsum("dbn,dbn->bn", r, dr)
            term = np.einsum("dbn,bn->db", dr, inv3 * Gm[None, :])
            term -= np.einsum("dbn,bn->db", r, inv5 * Gm[None, :])
            out[:, start:stop] += self.m[start:stop] * term

    def potential(self, x: FloatArray) -> float:
        n = x.shape[1]
        step = max(1, _BLOCK_ELEMENTS // max(n, 1))
        total = 0.0
        for start in range(0, n, step):
            stop = min(n, start + step)
            dx = x[:, None, :] - x[:, start:stop, None]
            r2 = np.einsum("dbn,dbn->bn", dx, dx) + self.eps2
            rows = np.arange(stop - start)[:, None]
            cols = np.arange(n)[None, :]
            mask = cols > rows + start  # each pair once
            inv = np.where(mask, 1.0 / np.sqrt(np.where(mask, r2, 1.0)), 0.0)
            total -= float(self.G * np.einsum("b,bn,n->", self.m[start:stop], inv, self.m))
        return total


class NBodyParams(ForceParams):
    """``{type: nbody, G: 1.0, softening: 0.0}``: mutual gravity of all particles."""

    type: Literal["nbody"]
    G: float = Field(1.0, gt=0)
    softening: float = Field(0.0, ge=0)

    def build(self, ctx: BuildContext) -> Force:
        return NBodyGravity(self.G, self.softening, ctx.m)
