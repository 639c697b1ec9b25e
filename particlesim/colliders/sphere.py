"""A sphere (a circle in 2-D, an interval in 1-D) of ``radius`` about ``center``.

``inside: false`` (default): a solid obstacle, particles stay outside; the straight segment of
each step is tested against it, so a particle cannot pass through in one step even when both
ends are outside. ``inside: true``: a container, particles stay inside.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from particlesim.colliders.base import Collider, ColliderParams
from particlesim.forces.base import BuildContext
from particlesim.selection import select, vector
from particlesim.state import FloatArray


class Sphere(Collider):
    kind = "sphere"

    def __init__(
        self,
        center: FloatArray,
        radius: float,
        inside: bool,
        m: FloatArray,
        idx: np.ndarray | None,
        restitution: float,
        friction: float,
    ):
        super().__init__(m, idx, restitution, friction)
        self.c = center[:, None]  # (d, 1)
        self.r = radius
        self.inside = inside

    def distance(self, x: FloatArray, sel: np.ndarray | slice) -> FloatArray:
        rel = x - self.c
        dist = np.sqrt(np.einsum("dk,dk->k", rel, rel))
        out: FloatArray = self.r - dist if self.inside else dist - self.r
        return out

    def normal(self, x: FloatArray, sel: np.ndarray | slice) -> FloatArray:
        rel = x - self.c
        dist = np.sqrt(np.einsum("dk,dk->k", rel, rel))
        unit = np.zeros_like(rel)
        unit[0] = 1.0  # a point exactly at the centre: any direction
        ok = dist > 0
        unit[:, ok] = rel[:, ok] / dist[ok]
        out: FloatArray = -unit if self.inside else unit
        return out

    def passes_through(self, x0: FloatArray, x1: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self.inside:  # a segment between two points of a ball stays in it
            return super().passes_through(x0, x1)
        seg = x1 - x0
        len2 = np.einsum("dk,dk->k", seg, seg)
        lam = np.einsum("dk,dk->k", self.c - x0, seg) / np.where(len2 > 0, len2, 1.0)
        lam = np.clip(lam, 0.0, 1.0)
        closest = x0 + seg * lam
        rel = closest - self.c
        through = np.einsum("dk,dk->k", rel, rel) < self.r * self.r
        return through, lam

    def cost_class(self, n: int) -> str:
        return "O(n)"


class SphereParams(ColliderParams):
    """``{type: sphere, center: [0, 0], radius: 1, inside: false, restitution: 1, friction: 0}``."""

    type: Literal["sphere"]
    center: list[float]
    radius: float = Field(gt=0)
    inside: bool = False

    def build(self, ctx: BuildContext) -> Sphere:
        return Sphere(
            vector(self.center, ctx.d, "center"),
            self.radius,
            self.inside,
            ctx.m,
            select(self.particles, ctx),
            self.restitution,
            self.friction,
        )
