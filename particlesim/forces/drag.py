"""Linear viscous drag: F = -k v (no potential; it dissipates energy)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.state import FloatArray


class LinearDrag(Force):
    kind = "drag"
    velocity_dependent = True

    def __init__(self, k: float):
        self.k = k  # kg/s

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        F -= self.k * v

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """dF = -k dv."""
        out -= self.k * dv

    def max_damping_rate(self, m: FloatArray) -> float:
        return float(self.k / np.min(m)) if len(m) else 0.0


class DragParams(ForceParams):
    """``{type: drag, k: 0.1}``: drag coefficient k in kg/s, acting on every particle."""

    type: Literal["drag"]
    k: float = Field(ge=0)

    def build(self, ctx: BuildContext) -> Force:
        return LinearDrag(self.k)
