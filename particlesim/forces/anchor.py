"""Damped spring from particles to a fixed point.

F = -k (|l| - r) l/|l| - c v with l = x - p; the default rest length r = 0 gives the linear
oscillator F = -k (x - p) - c v (the harmonic reference of the convergence tests).
U = k/2 (|l| - r)^2.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.drawing import Drawable, Tethers
from particlesim.forces.base import BuildContext, Force, ForceParams, LinearizedForce
from particlesim.laws import PointLaw, pad3
from particlesim.selection import Selection, select, vector
from particlesim.state import FloatArray


def _anchor_stretch(x0, x1, x2, p0, p1, p2, r):
    """l = x - p, scaled by (|l| - r)/|l| (r = 0: l itself)."""
    l0, l1, l2 = x0 - p0, x1 - p1, x2 - p2
    if r == 0.0:
        return l0, l1, l2
    dist = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
    q = (dist - r) / (dist if dist > 0 else 1.0)
    return l0 * q, l1 * q, l2 * q


def anchor_force(x0, x1, x2, v0, v1, v2, m, p0, p1, p2, k, c, r):
    """The law on one particle: F = -k (|l| - r) l/|l| - c v (N); power of the damping
    -c |v|^2 (W)."""
    s0, s1, s2 = _anchor_stretch(x0, x1, x2, p0, p1, p2, r)
    f0, f1, f2 = -k * s0, -k * s1, -k * s2
    if c != 0.0:
        return f0 - c * v0, f1 - c * v1, f2 - c * v2, -c * (v0 * v0 + v1 * v1 + v2 * v2)
    return f0, f1, f2, 0.0


def anchor_potential(x0, x1, x2, m, p0, p1, p2, k, c, r):
    """U = k/2 (|l| - r)^2 (J)."""
    s0, s1, s2 = _anchor_stretch(x0, x1, x2, p0, p1, p2, r)
    return 0.5 * k * (s0 * s0 + s1 * s1 + s2 * s2)


class Anchor(LinearizedForce):
    kind = "anchor"
    has_potential = True

    def __init__(self, idx: np.ndarray | None, point: FloatArray, k: float, c: float, r: float):
        self.idx = idx  # (p,) or None for all particles
        self.sel: slice | np.ndarray = slice(None) if idx is None else idx
        self.point = point[:, None]  # (d, 1)
        self.k, self.c, self.r = k, c, r
        self.velocity_dependent = c != 0  # type: ignore[misc]

    def _stretch(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        l = x[:, self.sel] - self.point
        if self.r == 0:
            return l, l
        dist = np.sqrt(np.sum(l * l, axis=0))
        safe = np.where(dist > 0, dist, 1.0)
        return l, l * ((dist - self.r) / safe)

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        _, s = self._stretch(x)
        f = -self.k * s
        if self.c:
            f -= self.c * v[:, self.sel]
        if self.idx is None:
            F += f
        else:
            F[:, self.idx] += f

    def law(self) -> PointLaw:
        params = (*pad3(self.point[:, 0]), float(self.k), float(self.c), float(self.r))
        return PointLaw(anchor_force, params, anchor_potential, self.idx)

    def _jvp(
        self,
        x: FloatArray,
        v: FloatArray,
        dx: FloatArray,
        dv: FloatArray,
        out: FloatArray,
        definite: bool,
    ) -> None:
        """dF = -k [(1 - r/|l|) dx + (r/|l|) l^ (l^ . dx)] - c dv, l^ = l/|l| (r = 0: -k dx - c dv).

        ``definite`` (:meth:`Force.definite_jvp`): the transverse stiffness 1 - r/|l| clamped
        at 0.
        """
        ddx = dx[:, self.sel]
        if self.r == 0:
            df = -self.k * ddx
        else:
            l = x[:, self.sel] - self.point
            dist = np.sqrt(np.sum(l * l, axis=0))
            safe = np.where(dist > 0, dist, 1.0)
            u = l / safe
            transverse = 1 - self.r / safe
            if definite:
                transverse = np.maximum(transverse, 0.0)
            df = -self.k * (transverse * ddx + (1 - transverse) * u * np.sum(u * ddx, axis=0))
        if self.c:
            df -= self.c * dv[:, self.sel]
        if self.idx is None:
            out += df
        else:
            out[:, self.idx] += df

    def accumulate_power(self, x: FloatArray, v: FloatArray, F: FloatArray) -> float:
        self.accumulate(x, v, F)
        if not self.c:
            return 0.0
        vs = v[:, self.sel]
        return -self.c * float(np.einsum("dn,dn->", vs, vs))  # the damping part, -c |v|^2

    def potential(self, x: FloatArray) -> float:
        _, s = self._stretch(x)
        return float(0.5 * self.k * np.sum(s * s))

    def max_frequency(self, m: FloatArray) -> float:
        mm = m[self.sel]
        return float(np.sqrt(self.k / np.min(mm))) if mm.size else 0.0

    def max_damping_rate(self, m: FloatArray) -> float:
        mm = m[self.sel]
        return float(self.c / np.min(mm)) if mm.size else 0.0


class AnchorParams(ForceParams):
    """``{type: anchor, particles: [0], point: [0, 0], k: 4.0, damping: 0.0, rest_length: 0}``.

    ``particles`` (an index list or a group name) defaults to every particle.
    """

    type: Literal["anchor"]
    particles: Selection = None
    point: list[float]
    k: float = Field(ge=0)
    damping: float = Field(0.0, ge=0)
    rest_length: float = Field(0.0, ge=0)

    def build(self, ctx: BuildContext) -> Force:
        idx = select(self.particles, ctx)
        return Anchor(
            idx, vector(self.point, ctx.d, "point"), self.k, self.damping, self.rest_length
        )

    # -- what this force tells the README, `explain`, `animate` and the tests --------------
    readme: ClassVar[dict[str, str]] = {
        "keys": "`point: [..]`, `k`, `particles` (default all), `damping` (default 0), `rest_length` (default 0)",
        "law": "damped spring to a fixed point: F = −k(‖l‖ − r) l/‖l‖ − c v, l = x − p (r = 0: F = −k(x − p) − c v)",
        "potential": "k/2 (‖l‖ − r)²",
        "velocity_dependent": "when `damping` ≠ 0",
    }
    example: ClassVar[dict[str, Any]] = {
        "type": "anchor",
        "point": [0.0, 0.0],
        "k": 5.0,
        "damping": 0.2,
        "particles": [1, 2],
    }

    def drawing(self, ctx: BuildContext) -> list[Drawable]:
        idx = select(self.particles, ctx)
        held = range(ctx.n) if idx is None else idx.tolist()
        return [Tethers(tuple(self.point), tuple(int(i) for i in held))]
