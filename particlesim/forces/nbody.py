"""Newtonian gravity between particles, softened, in bounded-memory blocks.

F_i = sum_{j in S, j != i} G m_i m_j (x_j - x_i) / (|x_j - x_i|^2 + eps^2)^(3/2)   for i in P
U   = -sum_{pairs {i, j}: i in P, j in S} G m_i m_j / sqrt(|x_j - x_i|^2 + eps^2)

``particles`` (P, who feels the field) and ``sources`` (S, who attracts) default to every
particle: mutual gravity of all pairs, O(n^2). With ``sources`` only the listed particles
attract: test particles feel gravity but exert none, at a cost O(n |S|). Then Newton's third law
holds only among the sources, and kinetic + potential energy is conserved only in the limit of
massless test particles (the restricted problem). See :mod:`particlesim.forces._pairwise`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.forces._pairwise import BLOCK_ELEMENTS, InverseSquarePairs
from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.laws import PairLaw
from particlesim.selection import Selection, select
from particlesim.state import FloatArray

_BLOCK_ELEMENTS = BLOCK_ELEMENTS  # pairs per block (kept under this name for other kernels)


class NBodyGravity(Force):
    kind = "nbody"
    has_potential = True

    def __init__(
        self,
        G: float,
        softening: float,
        m: FloatArray,
        particles: np.ndarray | None = None,
        sources: np.ndarray | None = None,
    ):
        self.G = G
        self.eps2 = softening * softening
        self.m = m
        self.kernel = InverseSquarePairs(G, m, softening, particles, sources)

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        self.kernel.accumulate(x, F)

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """Analytic (dF/dx) dx: with r_ij = x_j - x_i, s^2 = |r_ij|^2 + eps^2, dr = dx_j - dx_i,

        dF_i = sum_{j in S} G m_i m_j [dr / s^3 - 3 r_ij (r_ij . dr) / s^5]   for i in P
        (no velocity dependence), over the receivers and sources of :meth:`accumulate`, in the
        same bounded-memory row blocks (:meth:`InverseSquarePairs.jvp`).
        """
        self.kernel.jvp(x, dx, out)

    def potential(self, x: FloatArray) -> float:
        return self.kernel.potential(x)

    def law(self) -> PairLaw:
        return self.kernel.law()

    def cost_class(self, n: int) -> str:
        return self.kernel.cost_class()


class NBodyParams(ForceParams):
    """``{type: nbody, G: 1.0, softening: 0.0, particles: all, sources: all}``.

    Mutual gravity of all particles by default; ``sources`` (an index list or group name) makes
    only those attract, ``particles`` restricts who feels it.
    """

    type: Literal["nbody"]
    G: float = Field(1.0, gt=0)
    softening: float = Field(0.0, ge=0)
    particles: Selection = None
    sources: Selection = None

    def build(self, ctx: BuildContext) -> Force:
        return NBodyGravity(
            self.G,
            self.softening,
            ctx.m,
            select(self.particles, ctx, "particles"),
            select(self.sources, ctx, "sources"),
        )

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`G` (default 1), `softening` ε (default 0), `particles` (who feels it, default all), `sources` (who attracts, default all)",
        "law": "F_i = Σ_{j∈sources} G m_i m_j (x_j − x_i) / (‖x_j − x_i‖² + ε²)^{3/2}",
        "potential": "−Σ_{pairs with a source} G m_i m_j / √(r² + ε²)",
        "velocity_dependent": "no",
    }
    example: ClassVar[dict[str, Any]] = {"type": "nbody", "G": 1.0, "softening": 0.01}

    def acts_on(self, who: Callable[[Selection], str], ctx: BuildContext) -> str:
        sources = "" if self.sources is None else f"; sources {who(self.sources)}"
        return who(self.particles) + sources
