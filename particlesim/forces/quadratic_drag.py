"""Quadratic (form) drag: F = -c |v| v, c in kg/m (c = rho C_d A / 2 for a body of area A).

No potential; the power -c |v|^3 is always dissipated.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.laws import PointLaw
from particlesim.selection import Selection, select
from particlesim.state import FloatArray


def quadratic_drag_force(x0, x1, x2, v0, v1, v2, m, c):
    """The law on one particle: F = -c |v| v (N) and its power F . v (W)."""
    w = -c * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    f0, f1, f2 = v0 * w, v1 * w, v2 * w
    return f0, f1, f2, f0 * v0 + f1 * v1 + f2 * v2


class QuadraticDrag(Force):
    kind = "quadratic_drag"
    velocity_dependent = True

    def __init__(self, c: float, idx: np.ndarray | None = None):
        self.c = c  # kg/m
        self.idx = idx  # (p,) or None for all particles

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        vs = v if self.idx is None else v[:, self.idx]
        f = vs * (-self.c * np.sqrt(np.einsum("dn,dn->n", vs, vs)))
        if self.idx is None:
            F += f
        else:
            F[:, self.idx] += f

    def law(self) -> PointLaw:
        return PointLaw(quadratic_drag_force, (float(self.c),), None, self.idx)


class QuadraticDragParams(ForceParams):
    """``{type: quadratic_drag, c: 0.01, particles: all}``: F = -c |v| v with c in kg/m."""

    type: Literal["quadratic_drag"]
    c: float = Field(ge=0)
    particles: Selection = None

    def build(self, ctx: BuildContext) -> Force:
        return QuadraticDrag(self.c, select(self.particles, ctx))

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`c` (kg/m, ≥ 0; c = ρ C_d A / 2)",
        "law": "F = −c ‖v‖ v",
        "potential": "—",
        "velocity_dependent": "yes",
    }
    example: ClassVar[dict[str, Any]] = {"type": "quadratic_drag", "c": 0.1}
