"""Wind: drag toward a wind velocity w, F = -k (v - w) - c |v - w| (v - w).

The relative velocity v - w is what the air sees: k (kg/s) is the linear (Stokes) part and c
(kg/m) the quadratic (form-drag) part. No potential: the wind can feed energy into the
particles (negative dissipated energy) as well as take it.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.laws import PointLaw, pad3
from particlesim.selection import Selection, select, vector
from particlesim.state import FloatArray


def wind_force(x0, x1, x2, v0, v1, v2, m, w0, w1, w2, k, c):
    """The law on one particle: F = -(k + c |v - w|) (v - w) (N) and its power F . v (W)."""
    r0, r1, r2 = v0 - w0, v1 - w1, v2 - w2
    coeff = k
    if c != 0.0:
        coeff = k + c * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    f0, f1, f2 = r0 * -coeff, r1 * -coeff, r2 * -coeff
    return f0, f1, f2, f0 * v0 + f1 * v1 + f2 * v2


class Wind(Force):
    kind = "wind"
    velocity_dependent = True

    def __init__(self, w: FloatArray, k: float, c: float, idx: np.ndarray | None = None):
        self.w = w[:, None]  # (d, 1) m/s
        self.k, self.c = k, c
        self.idx = idx  # (p,) or None for all particles

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        rel = (v if self.idx is None else v[:, self.idx]) - self.w
        coeff = self.k
        if self.c:
            coeff = self.k + self.c * np.sqrt(np.einsum("dn,dn->n", rel, rel))
        f = rel * -coeff
        if self.idx is None:
            F += f
        else:
            F[:, self.idx] += f

    def law(self) -> PointLaw:
        w = pad3(self.w[:, 0])
        return PointLaw(wind_force, (*w, float(self.k), float(self.c)), None, self.idx)


class WindParams(ForceParams):
    """``{type: wind, velocity: [5, 0], k: 0.1, c: 0.0, particles: all}``."""

    type: Literal["wind"]
    velocity: list[float]
    k: float = Field(0.0, ge=0)
    c: float = Field(0.0, ge=0)
    particles: Selection = None

    @model_validator(mode="after")
    def _some_coupling(self) -> WindParams:
        if self.k == 0 and self.c == 0:
            raise ValueError("give k (linear, kg/s) or c (quadratic, kg/m), or both")
        return self

    def build(self, ctx: BuildContext) -> Force:
        return Wind(
            vector(self.velocity, ctx.d, "velocity"), self.k, self.c, select(self.particles, ctx)
        )

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`velocity: [..]` w (m/s), `k` (kg/s), `c` (kg/m), at least one > 0",
        "law": "F = −k (v − w) − c ‖v − w‖ (v − w)",
        "potential": "—",
        "velocity_dependent": "yes",
    }
    example: ClassVar[dict[str, Any]] = {
        "type": "wind",
        "velocity": [1.0, 0.0],
        "k": 0.2,
        "c": 0.05,
    }
