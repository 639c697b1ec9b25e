"""Uniform gravitational field: F = m g, U = -m g . x."""

from __future__ import annotations

from typing import Literal

import numpy as np

from particlesim.forces._checks import vector
from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.state import FloatArray


class UniformGravity(Force):
    kind = "gravity"
    has_potential = True

    def __init__(self, g: FloatArray, m: FloatArray):
        self.g = g  # (d,) m/s^2
        self.mg = g[:, None] * m[None, :]  # (d, n) N: precomputed, masses never change

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        F += self.mg

    def potential(self, x: FloatArray) -> float:
        return -float(np.sum(self.mg * x))

    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, out: FloatArray
    ) -> None:
        """A uniform field does not depend on x or v: nothing to add."""


class GravityParams(ForceParams):
    """``{type: gravity, g: [0, -9.81]}``: uniform field g in m/s^2."""

    type: Literal["gravity"]
    g: list[float]

    def build(self, ctx: BuildContext) -> Force:
        return UniformGravity(vector(self.g, ctx.d, "g"), ctx.m)
