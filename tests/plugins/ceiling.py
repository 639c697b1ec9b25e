"""A ceiling: particles stay below the height ``y`` (a test plug-in collider).

The geometry is a plane's (the last coordinate is the height); the collider states only its
keys, how it is built, and what the README, ``explain`` and ``animate`` say of it.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from particlesim.colliders.base import ColliderParams
from particlesim.colliders.plane import Plane
from particlesim.drawing import Drawable, Wall
from particlesim.forces.base import BuildContext
from particlesim.selection import select_movable


class CeilingParams(ColliderParams):
    """``{type: ceiling, y: 2.0}``: the allowed side is below height y (m)."""

    type: Literal["ceiling"]
    y: float

    def _geometry(self, d: int) -> tuple[np.ndarray, np.ndarray]:
        point, normal = np.zeros(d), np.zeros(d)
        point[-1], normal[-1] = self.y, -1.0
        return point, normal

    def build(self, ctx: BuildContext) -> Plane:
        point, normal = self._geometry(ctx.d)
        idx = select_movable(self.particles, ctx)
        return Plane(point, normal, ctx.m, idx, self.restitution, self.friction)

    readme: ClassVar[dict[str, str]] = {
        "keys": "`y` (m)",
        "surface": "a horizontal plane at height y; particles stay below it",
    }
    example: ClassVar[dict[str, Any]] = {"type": "ceiling", "y": 2.0, "restitution": 0.5}

    def drawing(self, ctx: BuildContext) -> list[Drawable]:
        point, normal = self._geometry(ctx.d)
        return [Wall(tuple(point.tolist()), tuple(normal.tolist()))]
