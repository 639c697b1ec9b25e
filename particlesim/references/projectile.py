"""Projectile in uniform gravity, with or without linear drag, in closed form.

Each particle moves independently: m v' = m g - k v. With gamma = k/m (1/s),

    v(t) = v0 e^{-gamma t} + g (1 - e^{-gamma t}) / gamma
    x(t) = x0 + v0 phi1(t) + g phi2(t),
    phi1 = (1 - e^{-gamma t}) / gamma,  phi2 = (gamma t - 1 + e^{-gamma t}) / gamma^2,

which tend to t and t^2/2 as gamma -> 0 (no drag: x = x0 + v0 t + g t^2/2). phi1 and phi2 are
evaluated by their Taylor series for small gamma t, so there is no cancellation
(Taylor & Thornton, *Classical Mechanics*, 2.4).
"""

from __future__ import annotations

import math

import numpy as np

from particlesim.references.base import (
    InitialValueProblem,
    Mismatch,
    Reference,
    ReferenceParams,
    as_times,
)
from particlesim.references.params import ProjectileParams
from particlesim.state import FloatArray, pack_rows, position_rows, velocity_rows

_SERIES_BELOW = 0.5  # |gamma t| below which the Taylor series is used
_TERMS = 30


def phi(z: FloatArray) -> tuple[FloatArray, FloatArray]:
    """phi1/t = (1 - e^-z)/z and phi2/t^2 = (z - 1 + e^-z)/z^2 for z = gamma t (any shape)."""
    z = np.asarray(z, dtype=np.float64)
    small = np.abs(z) < _SERIES_BELOW
    zs = np.where(small, z, 0.0)
    # (1 - e^-z)/z = sum_k (-z)^k / (k+1)!, (z - 1 + e^-z)/z^2 = sum_k (-z)^k / (k+2)!
    s1 = np.zeros_like(z)
    s2 = np.zeros_like(z)
    term = np.ones_like(z)  # (-z)^k
    for k in range(_TERMS):
        s1 += term / math.factorial(k + 1)
        s2 += term / math.factorial(k + 2)
        term = term * -zs
    zb = np.where(small, 1.0, z)
    em = np.exp(-zb)
    b1 = -np.expm1(-zb) / zb
    b2 = (zb - 1 + em) / (zb * zb)
    return np.where(small, s1, b1), np.where(small, s2, b2)


class ProjectileReference(Reference):
    """Independent particles in uniform gravity g with linear drag k, each summed per particle
    over the gravity (drag) forces that act on it."""

    type = "projectile"
    params_model = ProjectileParams

    @classmethod
    def applicable(cls, problem: InitialValueProblem, params: ReferenceParams) -> list[Mismatch]:
        problems = super().applicable(problem, params)
        for i, f in enumerate(problem.forces):
            if f.type not in ("gravity", "drag"):
                problems.append(
                    (
                        ("forces", i, "type"),
                        f"the projectile reference allows only gravity and drag forces, not {f.type}",
                    )
                )
        if not any(f.type == "gravity" for f in problem.forces):
            problems.append(
                (("reference", "type"), "the projectile reference needs a gravity force")
            )
        return problems

    def __init__(self, problem: InitialValueProblem, params: ReferenceParams):
        super().__init__(problem, params)
        n, d = problem.state.n, problem.state.d
        g = np.zeros((d, n))  # per particle: forces may act on a selection only
        k = np.zeros(n)
        for force in problem.system.forces:
            idx = getattr(force, "idx", None)
            sel = slice(None) if idx is None else idx
            if force.kind == "gravity":
                gvec = np.asarray(getattr(force, "g"), dtype=np.float64)  # noqa: B009
                g[:, sel] += gvec[:, None]
            elif force.kind == "drag":
                k[sel] += float(getattr(force, "k"))  # noqa: B009
        self.g = g  # (d, n) m/s^2
        self.k = k  # (n,) kg/s
        self.gamma = k / problem.state.m  # (n,) 1/s
        self.x0 = position_rows(problem.state.y).copy()  # (d, n)
        self.v0 = velocity_rows(problem.state.y).copy()

    def states(self, times: FloatArray) -> FloatArray:
        ts = as_times(times) - self.t0  # (k,)
        z = ts[:, None] * self.gamma[None, :]  # (k, n)
        p1, p2 = phi(z)
        t = ts[:, None]
        phi1 = (p1 * t)[:, None, :]  # (k, 1, n)
        phi2 = (p2 * t * t)[:, None, :]
        decay = np.exp(-z)[:, None, :]
        g = self.g[None]  # (1, d, n)
        return pack_rows(
            self.x0[None] + self.v0[None] * phi1 + g * phi2, self.v0[None] * decay + g * phi1
        )

    def description(self) -> str:
        gs = {tuple(col) for col in self.g.T.tolist()}
        ks = sorted(set(self.k.tolist()))
        g = f"g = {list(gs.pop())} m/s^2" if len(gs) == 1 else "g per particle"
        if ks == [0.0]:
            drag = ", no drag"
        elif len(ks) == 1:
            drag = f", linear drag k = {ks[0]:g} kg/s"
        else:
            drag = ", linear drag per particle"
        return f"analytic projectile ({g}{drag})"
