"""Vortex: a swirling force about an axis, regular on the axis and falling off with distance.

With r the part of x - center perpendicular to the unit axis a (in 2-D the axis is out of the
plane) and rho = |r|:

    F = strength * core^p * (a x r) / (rho^2 + core^2)^((p + 1) / 2)

so |F| = strength * rho / core near the axis (solid-body swirl, no singularity), strength *
2^(-(p+1)/2) at rho = core, and strength * (core / rho)^p far out (p = 0: constant, p = 1: the
1/rho of a line vortex, ...). A negative strength swirls the other way. The field has a curl, so
no potential: its work is recorded in the dissipated energy (negative while it speeds particles
up). It does not depend on velocity.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.config.errors import ParamError
from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.laws import PointLaw, pad3
from particlesim.selection import Selection, select, vector
from particlesim.state import FloatArray


def vortex_force(x0, x1, x2, v0, v1, v2, m, c0, c1, c2, a0, a1, a2, pre, core2, expo):
    """The law on one particle: F = pre (a x r) (rho^2 + core^2)^expo with r the part of
    x - center perpendicular to the unit axis a, pre = strength core^p, expo = -(p + 1)/2;
    all of it is non-conservative (power F . v)."""
    r0, r1, r2 = x0 - c0, x1 - c1, x2 - c2
    ar = a0 * r0 + a1 * r1 + a2 * r2
    r0, r1, r2 = r0 - a0 * ar, r1 - a1 * ar, r2 - a2 * ar
    s0, s1, s2 = a1 * r2 - a2 * r1, a2 * r0 - a0 * r2, a0 * r1 - a1 * r0
    scale = pre * math.pow(r0 * r0 + r1 * r1 + r2 * r2 + core2, expo)
    f0, f1, f2 = s0 * scale, s1 * scale, s2 * scale
    return f0, f1, f2, f0 * v0 + f1 * v1 + f2 * v2


class Vortex(Force):
    kind = "vortex"

    def __init__(
        self,
        center: FloatArray,
        axis: FloatArray | None,
        strength: float,
        core: float,
        falloff: float,
        idx: np.ndarray | None = None,
    ):
        self.center = center[:, None]  # (d, 1)
        self.axis = None if axis is None else (axis / np.linalg.norm(axis))[:, None]  # (3, 1)
        self.strength, self.core, self.p = strength, core, falloff
        self.idx = idx

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        r = (x if self.idx is None else x[:, self.idx]) - self.center
        if self.axis is None:  # 2-D: a x r with a = e_z
            swirl = np.stack([-r[1], r[0]])
        else:
            a = self.axis
            r = r - a * np.einsum("dn,dn->n", a, r)[None, :]
            swirl = np.cross(a, r, axis=0)
        rho2 = np.einsum("dn,dn->n", r, r)
        scale = self.strength * self.core**self.p * (rho2 + self.core**2) ** (-(self.p + 1) / 2)
        f = swirl * scale
        if self.idx is None:
            F += f
        else:
            F[:, self.idx] += f

    def law(self) -> PointLaw:
        axis = (0.0, 0.0, 1.0) if self.axis is None else pad3(self.axis[:, 0])
        params = (
            *pad3(self.center[:, 0]),
            *axis,
            float(self.strength * self.core**self.p),
            float(self.core**2),
            float(-(self.p + 1) / 2),
        )
        return PointLaw(vortex_force, params, None, self.idx)


class VortexParams(ForceParams):
    """``{type: vortex, center: [0, 0], strength: 1.0, core: 0.1, falloff: 1, axis: [0, 0, 1]}``.

    ``axis`` is for 3-D scenes only (default z); in 2-D the swirl is about ``center``.
    """

    type: Literal["vortex"]
    center: list[float]
    axis: list[float] | None = None
    strength: float
    core: float = Field(gt=0)
    falloff: float = Field(1.0, ge=0)
    particles: Selection = None

    def build(self, ctx: BuildContext) -> Force:
        if ctx.d == 1:
            raise ParamError(("type",), "a vortex needs a 2-D or 3-D scene")
        axis = None
        if ctx.d == 2 and self.axis is not None:
            raise ParamError(("axis",), "axis is for 3-D scenes; a 2-D vortex turns in the plane")
        if ctx.d == 3:
            axis = vector(self.axis or [0.0, 0.0, 1.0], 3, "axis")
            if not np.linalg.norm(axis) > 0:
                raise ParamError(("axis",), "the axis must not be the zero vector")
        return Vortex(
            vector(self.center, ctx.d, "center"),
            axis,
            self.strength,
            self.core,
            self.falloff,
            select(self.particles, ctx),
        )

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`center: [..]`, `strength` s (N, sign = sense), `core` a (m, > 0), `falloff` p (≥ 0, default 1), `axis` (3-D only, default z)",
        "law": "F = s a^p (â × r⊥) / (‖r⊥‖² + a²)^{(p+1)/2}, r⊥ the part of x − center normal to the axis: solid-body swirl inside the core, ∝ ‖r⊥‖^{−p} outside",
        "potential": "— (it has a curl)",
        "velocity_dependent": "no",
    }
    example: ClassVar[dict[str, Any]] = {
        "type": "vortex",
        "center": [0.5, 0.5],
        "strength": 1.0,
        "core": 0.2,
    }
