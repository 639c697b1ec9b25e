"""Uniform gravitational field: F = m g, U = -m g . x (on every particle, or on those named)."""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.laws import PointLaw, pad3
from particlesim.selection import Selection, select, vector
from particlesim.state import FloatArray


def gravity_force(x0, x1, x2, v0, v1, v2, m, g0, g1, g2):
    """The law on one particle: F = m g (N); no non-conservative power."""
    return m * g0, m * g1, m * g2, 0.0


def gravity_potential(x0, x1, x2, m, g0, g1, g2):
    """U = -m g . x (J)."""
    return -(m * g0 * x0 + m * g1 * x1 + m * g2 * x2)


class UniformGravity(Force):
    kind = "gravity"
    has_potential = True
    linear_potential = True

    def __init__(self, g: FloatArray, m: FloatArray, idx: np.ndarray | None = None):
        self.g = g  # (d,) m/s^2
        self.idx = idx  # (p,) particles it acts on, or None for all
        mm = m if idx is None else m[idx]
        self.mg = g[:, None] * mm[None, :]  # (d, n or p) N: precomputed, masses never change

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        if self.idx is None:
            F += self.mg
        else:
            F[:, self.idx] += self.mg

    def potential(self, x: FloatArray) -> float:
        xs = x if self.idx is None else x[:, self.idx]
        return -float(np.sum(self.mg * xs))

    def law(self) -> PointLaw:
        return PointLaw(gravity_force, pad3(self.g), gravity_potential, self.idx)

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """A uniform field does not depend on x or v: nothing to add."""


class GravityParams(ForceParams):
    """``{type: gravity, g: [0, -9.81], particles: all}``: uniform field g in m/s^2."""

    type: Literal["gravity"]
    g: list[float]
    particles: Selection = None

    def build(self, ctx: BuildContext) -> Force:
        return UniformGravity(vector(self.g, ctx.d, "g"), ctx.m, select(self.particles, ctx))

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`g: [..]` (m/s²)",
        "law": "F = m g",
        "potential": "U = −m g·x",
        "velocity_dependent": "no",
    }
    example: ClassVar[dict[str, Any]] = {"type": "gravity", "g": [0.0, -9.81]}
