"""A uniform push toward a fixed point's direction: F = m a (a test plug-in force).

Everything particlesim needs to know about the force is in this file: its law, its potential,
its scene keys, what the README, ``explain`` and ``animate`` say of it, and an example entry.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from particlesim.drawing import Drawable, Tethers
from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.selection import Selection, select, vector
from particlesim.state import FloatArray


class Push(Force):
    kind = "push"
    has_potential = True

    def __init__(self, a: FloatArray, m: FloatArray, idx: np.ndarray | None):
        self.a = a  # (d,) m/s^2
        self.w = m if idx is None else np.where(np.isin(np.arange(len(m)), idx), m, 0.0)

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        F += self.a[:, None] * self.w

    def potential(self, x: FloatArray) -> float:
        return float(-np.einsum("d,dn,n->", self.a, x, self.w))

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """A uniform field: dF = 0."""


class PushParams(ForceParams):
    """``{type: push, a: [1, 0], particles: all}``: a uniform acceleration a in m/s^2."""

    type: Literal["push"]
    a: list[float]
    particles: Selection = None

    def build(self, ctx: BuildContext) -> Force:
        return Push(vector(self.a, ctx.d, "a"), ctx.m, select(self.particles, ctx))

    readme: ClassVar[dict[str, str]] = {
        "keys": "`a: [..]` (m/s²), `particles` (default all)",
        "law": "F = m a",
        "potential": "U = −m a·x",
        "velocity_dependent": "no",
    }
    example: ClassVar[dict[str, Any]] = {"type": "push", "a": [1.0, 0.5], "particles": "pair"}

    def drawing(self, ctx: BuildContext) -> list[Drawable]:
        idx = select(self.particles, ctx)
        pushed = range(ctx.n) if idx is None else idx.tolist()
        return [Tethers(tuple(0.0 for _ in range(ctx.d)), tuple(int(i) for i in pushed))]
