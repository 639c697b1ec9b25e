"""An infinite plane through ``point`` with normal ``normal``.

One-sided (default): the allowed side is the one the normal points to; a particle found behind
is put back on the plane. ``two_sided: true``: a thin sheet, each particle stays on the side it
starts on (a particle starting exactly on it counts as on the normal's side).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import numpy as np

from particlesim.colliders.base import Collider, ColliderParams
from particlesim.colliders.law import never_crosses, specialize
from particlesim.config.errors import ParamError
from particlesim.drawing import Drawable, Wall
from particlesim.forces.base import BuildContext
from particlesim.laws import PostLaw, pad3
from particlesim.selection import select_movable, vector
from particlesim.state import FloatArray, rowdot

# -- the geometry in the per-particle form of particlesim.colliders.law --------------------------
# geo = (n0, n1, n2, offset, side): the unit normal, n . point, and the particle's side (+1 / -1
# for a two-sided plane, 1.0 for a one-sided one).


def plane_distance(x0, x1, x2, geo):
    return (x0 * geo[0] + x1 * geo[1] + x2 * geo[2] - geo[3]) * geo[4]


def plane_normal(x0, x1, x2, geo):
    return geo[0] * geo[4], geo[1] * geo[4], geo[2] * geo[4]


# the shared algorithm (particlesim.colliders.law) with this geometry bound in
_candidate, _respond = specialize(plane_distance, plane_normal, never_crosses)


def candidate(a0, a1, a2, b0, b1, b2, n0, n1, n2, offset, side, e, mu):
    """PostLaw.candidate: the step ends behind the plane."""
    return _candidate((n0, n1, n2, offset, side), a0, a1, a2, b0, b1, b2)


def respond(
    x00, x01, x02, v00, v01, v02, x10, x11, x12, v10, v11, v12, h, m, n0, n1, n2, offset, side, e, mu
):  # fmt: skip
    """PostLaw.respond: the collider's response to one candidate particle."""
    return _respond(
        (n0, n1, n2, offset, side), e, mu,
        x00, x01, x02, v00, v01, v02, x10, x11, x12, v10, v11, v12, h, m,
    )  # fmt: skip


class Plane(Collider):
    kind = "plane"

    def __init__(
        self,
        point: FloatArray,
        normal: FloatArray,
        m: FloatArray,
        idx: np.ndarray | None,
        restitution: float,
        friction: float,
        side: FloatArray | None = None,
    ):
        super().__init__(m, idx, restitution, friction)
        self.n = (normal / np.linalg.norm(normal))[:, None]  # (d, 1) unit
        self.offset = float(self.n[:, 0] @ point)
        self.side = side  # (p,) +1 / -1 per particle (two-sided), or None: all +1

    def _sign(self, sel: np.ndarray | slice) -> FloatArray | float:
        return 1.0 if self.side is None else self.side[sel]

    def distance(self, x: FloatArray, sel: np.ndarray | slice) -> FloatArray:
        s: FloatArray = (rowdot(x, self.n[:, 0]) - self.offset) * self._sign(sel)
        return s

    def normal(self, x: FloatArray, sel: np.ndarray | slice) -> FloatArray:
        out: FloatArray = np.broadcast_to(self.n, x.shape) * self._sign(sel)
        return np.array(out)

    def law(self) -> PostLaw:
        """The compiled form: :func:`candidate` and :func:`respond` with this plane's numbers."""
        n = pad3(self.n[:, 0])
        side: float | FloatArray = 1.0
        if self.side is not None:
            side = np.ones(len(self.m_all))
            side[self.idx if self.idx is not None else slice(None)] = self.side
        return PostLaw(
            candidate, respond, (*n, self.offset, side, self.e, self.mu), particles=self.idx
        )

    def cost_class(self, n: int) -> str:
        return "O(n)"


class PlaneParams(ColliderParams):
    """``{type: plane, point: [0, 0], normal: [0, 1], restitution: 0.8, friction: 0.1}``."""

    type: Literal["plane"]
    point: list[float]
    normal: list[float]
    two_sided: bool = False

    def build(self, ctx: BuildContext) -> Plane:
        point = vector(self.point, ctx.d, "point")
        normal = vector(self.normal, ctx.d, "normal")
        if not np.linalg.norm(normal) > 0:
            raise ParamError(("normal",), "the normal must not be the zero vector")
        idx = select_movable(self.particles, ctx)
        m = ctx.m
        side = None
        if self.two_sided:
            x0 = ctx.x0 if idx is None else ctx.x0[:, idx]
            s = (normal / np.linalg.norm(normal)) @ (x0 - point[:, None])
            side = np.where(s < 0, -1.0, 1.0)
        return Plane(point, normal, m, idx, self.restitution, self.friction, side)

    # -- what this collider tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`point`, `normal`, `two_sided` (default false)",
        "surface": "one-sided: the allowed side is where the normal points (a particle found behind is put on the plane); `two_sided: true`: a thin sheet, each particle stays on the side it starts on",
    }
    example: ClassVar[dict[str, Any]] = {
        "type": "plane",
        "point": [0.0, -1.0],
        "normal": [0.0, 1.0],
        "restitution": 0.8,
    }

    def drawing(self, ctx: BuildContext) -> list[Drawable]:
        return [Wall(tuple(self.point), tuple(self.normal), solid=not self.two_sided)]
