"""A sphere (a circle in 2-D, an interval in 1-D) of ``radius`` about ``center``.

``inside: false`` (default): a solid obstacle, particles stay outside; the straight segment of
each step is tested against it, so a particle cannot pass through in one step even when both
ends are outside. ``inside: true``: a container, particles stay inside.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.colliders.base import Collider, ColliderParams
from particlesim.colliders.law import specialize
from particlesim.drawing import Ball, Drawable
from particlesim.forces.base import BuildContext
from particlesim.laws import PostLaw, pad3
from particlesim.selection import select_movable, vector
from particlesim.state import FloatArray, rowdot

# -- the geometry in the per-particle form of particlesim.colliders.law --------------------------
# geo = (c0, c1, c2, radius, inside): the centre, the radius, 1.0 for a container and 0.0 for
# an obstacle.


def sphere_distance(x0, x1, x2, geo):
    r0, r1, r2 = x0 - geo[0], x1 - geo[1], x2 - geo[2]
    dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    return geo[3] - dist if geo[4] else dist - geo[3]


def sphere_normal(x0, x1, x2, geo):
    r0, r1, r2 = x0 - geo[0], x1 - geo[1], x2 - geo[2]
    dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    sign = -1.0 if geo[4] else 1.0
    if dist > 0:
        return sign * (r0 / dist), sign * (r1 / dist), sign * (r2 / dist)
    return sign, 0.0, 0.0  # a point exactly at the centre: any direction


def sphere_crossing(a0, a1, a2, b0, b1, b2, geo):
    if geo[4]:  # a segment between two points of a ball stays in it
        return -1.0
    s0, s1, s2 = b0 - a0, b1 - a1, b2 - a2
    len2 = s0 * s0 + s1 * s1 + s2 * s2
    lam = ((geo[0] - a0) * s0 + (geo[1] - a1) * s1 + (geo[2] - a2) * s2) / (
        len2 if len2 > 0 else 1.0
    )
    if lam < 0.0:
        lam = 0.0
    elif lam > 1.0:
        lam = 1.0
    r0 = (a0 + s0 * lam) - geo[0]
    r1 = (a1 + s1 * lam) - geo[1]
    r2 = (a2 + s2 * lam) - geo[2]
    return lam if r0 * r0 + r1 * r1 + r2 * r2 < geo[3] * geo[3] else -1.0


# the shared algorithm (particlesim.colliders.law) with this geometry bound in
_candidate, _respond = specialize(sphere_distance, sphere_normal, sphere_crossing)


def candidate(a0, a1, a2, b0, b1, b2, c0, c1, c2, radius, inside, e, mu):
    """PostLaw.candidate: the step ends behind the surface, or passes through an obstacle."""
    return _candidate((c0, c1, c2, radius, inside), a0, a1, a2, b0, b1, b2)


def respond(
    x00, x01, x02, v00, v01, v02, x10, x11, x12, v10, v11, v12, h, m, c0, c1, c2, radius, inside, e, mu
):  # fmt: skip
    """PostLaw.respond: the collider's response to one candidate particle."""
    return _respond(
        (c0, c1, c2, radius, inside), e, mu,
        x00, x01, x02, v00, v01, v02, x10, x11, x12, v10, v11, v12, h, m,
    )  # fmt: skip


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
        dist = np.sqrt(rowdot(rel, rel))
        out: FloatArray = self.r - dist if self.inside else dist - self.r
        return out

    def normal(self, x: FloatArray, sel: np.ndarray | slice) -> FloatArray:
        rel = x - self.c
        dist = np.sqrt(rowdot(rel, rel))
        unit = np.zeros_like(rel)
        unit[0] = 1.0  # a point exactly at the centre: any direction
        ok = dist > 0
        unit[:, ok] = rel[:, ok] / dist[ok]
        out: FloatArray = -unit if self.inside else unit
        return out

    def passes_through(self, x0: FloatArray, x1: FloatArray) -> tuple[np.ndarray, FloatArray]:
        if self.inside:  # a segment between two points of a ball stays in it
            return super().passes_through(x0, x1)
        seg = x1 - x0
        len2 = rowdot(seg, seg)
        lam = rowdot(self.c - x0, seg) / np.where(len2 > 0, len2, 1.0)
        lam = np.clip(lam, 0.0, 1.0)
        closest = x0 + seg * lam
        rel = closest - self.c
        through = rowdot(rel, rel) < self.r * self.r
        return through, lam

    def law(self) -> PostLaw:
        """The compiled form: :func:`candidate` and :func:`respond` with this sphere's numbers."""
        geo = (*pad3(self.c[:, 0]), self.r, 1.0 if self.inside else 0.0)
        return PostLaw(candidate, respond, (*geo, self.e, self.mu), particles=self.idx)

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
            select_movable(self.particles, ctx),
            self.restitution,
            self.friction,
        )

    # -- what this collider tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`center`, `radius`, `inside` (default false)",
        "surface": "`inside: false`: a solid obstacle; `inside: true`: a container",
    }
    example: ClassVar[dict[str, Any]] = {
        "type": "sphere",
        "center": [0.3, 0.3],
        "radius": 5.0,
        "inside": True,
        "friction": 0.1,
    }

    def drawing(self, ctx: BuildContext) -> list[Drawable]:
        return [Ball(tuple(self.center), self.radius, self.inside)]
