"""Wind: drag toward a wind velocity w, F = -k (v - w) - c |v - w| (v - w).

The relative velocity v - w is what the air sees: k (kg/s) is the linear (Stokes) part and c
(kg/m) the quadratic (form-drag) part. No potential: the wind can feed energy into the
particles (negative dissipated energy) as well as take it.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.selection import Selection, select, vector
from particlesim.state import FloatArray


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
