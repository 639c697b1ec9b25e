"""Coulomb's law between charged particles, softened, in bounded-memory blocks.

F_i = k q_i sum_{j != i} q_j (x_i - x_j) / (|x_i - x_j|^2 + eps^2)^(3/2)
U   = k sum_{i<j} q_i q_j / sqrt(|x_i - x_j|^2 + eps^2)

over the charged particles among ``particles`` (default all): neutral particles neither feel
nor exert the force and cost nothing. Charges come from the particles' ``charge`` key (coulombs,
default 0). ``k`` defaults to 1 (natural units, like ``nbody``'s G); SI is 8.9875517923e9
N m^2/C^2 (CODATA 2018, 1/(4 pi eps0)). Shares its kernel with ``nbody``
(:mod:`particlesim.forces._pairwise`, with c = -k and strengths q).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.forces._pairwise import InverseSquarePairs
from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.laws import PairLaw
from particlesim.selection import Selection, select
from particlesim.state import FloatArray


class Coulomb(Force):
    kind = "coulomb"
    has_potential = True

    def __init__(self, k: float, softening: float, q: FloatArray, idx: np.ndarray | None):
        self.k = k
        self.q = q
        n = len(q)
        members = np.arange(n) if idx is None else idx
        charged = members[q[members] != 0]
        self.idx: np.ndarray | None = None if len(charged) == n else charged
        self.kernel = InverseSquarePairs(-k, q, softening, self.idx, self.idx)

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        self.kernel.accumulate(x, F)

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """Analytic (dF/dx) dx of the shared pair kernel (as nbody's), no velocity dependence."""
        self.kernel.jvp(x, dx, out)

    def potential(self, x: FloatArray) -> float:
        return self.kernel.potential(x)

    def law(self) -> PairLaw:
        return self.kernel.law()

    def cost_class(self, n: int) -> str:
        q = self.kernel.n_recv
        return f"O(charged²) = {q}²"


class CoulombParams(ForceParams):
    """``{type: coulomb, k: 1.0, softening: 0.0, particles: all}``; charges from ``charge``."""

    type: Literal["coulomb"]
    k: float = Field(1.0, gt=0)
    softening: float = Field(0.0, ge=0)
    particles: Selection = None

    def build(self, ctx: BuildContext) -> Force:
        return Coulomb(self.k, self.softening, ctx.charges(), select(self.particles, ctx))

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`k` (default 1; SI 8.9875517923e9 N m²/C²), `softening` ε (default 0); charges from each particle's `charge`",
        "law": "F_i = k q_i Σ_j q_j (x_i − x_j) / (‖x_i − x_j‖² + ε²)^{3/2}",
        "potential": "k Σ_{i<j} q_i q_j / √(r² + ε²)",
        "velocity_dependent": "no",
    }
    example: ClassVar[dict[str, Any]] = {"type": "coulomb", "k": 1.0, "softening": 0.01}

    def acts_on(self, who: Callable[[Selection], str], ctx: BuildContext) -> str:
        idx = select(self.particles, ctx)
        q = ctx.charges() if idx is None else ctx.charges()[idx]
        return f"{who(self.particles)}; {int(np.count_nonzero(q))} charged"
