"""Linear viscous drag: F = -k v (no potential; it dissipates energy)."""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.laws import PointLaw
from particlesim.selection import Selection, select
from particlesim.state import FloatArray


def drag_force(x0, x1, x2, v0, v1, v2, m, k):
    """The law on one particle: F = -k v (N) and its power -k |v|^2 (W)."""
    return -k * v0, -k * v1, -k * v2, -k * (v0 * v0 + v1 * v1 + v2 * v2)


class LinearDrag(Force):
    kind = "drag"
    velocity_dependent = True

    def __init__(self, k: float, idx: np.ndarray | None = None):
        self.k = k  # kg/s
        self.idx = idx  # (p,) or None for all particles

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        if self.idx is None:
            F -= self.k * v
        else:
            F[:, self.idx] -= self.k * v[:, self.idx]

    def accumulate_power(self, x: FloatArray, v: FloatArray, F: FloatArray) -> float:
        self.accumulate(x, v, F)
        vs = v if self.idx is None else v[:, self.idx]
        return -self.k * float(np.einsum("dn,dn->", vs, vs))

    def law(self) -> PointLaw:
        return PointLaw(drag_force, (float(self.k),), None, self.idx)

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """dF = -k dv."""
        out -= self.k * dv

    def max_damping_rate(self, m: FloatArray) -> float:
        return float(self.k / np.min(m)) if len(m) else 0.0


class DragParams(ForceParams):
    """``{type: drag, k: 0.1, particles: all}``: drag coefficient k in kg/s."""

    type: Literal["drag"]
    k: float = Field(ge=0)
    particles: Selection = None

    def build(self, ctx: BuildContext) -> Force:
        return LinearDrag(self.k, select(self.particles, ctx))

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`k` (kg/s, ≥ 0)",
        "law": "F = −k v",
        "potential": "—",
        "velocity_dependent": "yes",
    }
    example: ClassVar[dict[str, Any]] = {"type": "drag", "k": 0.5}
