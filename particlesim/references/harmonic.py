"""Harmonic and damped harmonic oscillator (``anchor`` with rest length 0), in closed form.

A particle under anchors of stiffness k_j, points p_j and damping c_j (rest length 0) obeys
m x'' = -K (x - p) - C x' with K = sum k_j, p = sum k_j p_j / K, C = sum c_j. With
gamma = C/(2m), omega0^2 = K/m and Omega^2 = omega0^2 - gamma^2, u = x - p:

    u(t) = e^{-gamma t} [u0 c(t) + (v0 + gamma u0) s(t)]
    v(t) = -gamma u(t) + e^{-gamma t} [-Omega^2 u0 s(t) + (v0 + gamma u0) c(t)]

where c = cos(Omega t), s = sin(Omega t)/Omega when under-damped (Omega^2 > 0),
c = cosh(kappa t), s = sinh(kappa t)/kappa with kappa^2 = -Omega^2 when over-damped, and
c = 1, s = t at critical damping. c and s are one analytic function of q = Omega^2 t^2, summed
as a Taylor series near q = 0, so every regime and the transitions between them are exact to
round-off (Landau & Lifshitz, *Mechanics*, 25). Particles under no anchor move freely.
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
from particlesim.references.params import HarmonicParams
from particlesim.state import FloatArray, pack_rows, position_rows, velocity_rows

_SERIES_BELOW = 0.25  # |q| below which the series is used
_TERMS = 20


def cs(q: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """c and s of the module docstring for q = Omega^2 t^2 (any sign) and t, same shape."""
    q = np.asarray(q, dtype=np.float64)
    small = np.abs(q) < _SERIES_BELOW
    qs = np.where(small, q, 0.0)
    c_ser = np.zeros_like(q)
    s_ser = np.zeros_like(q)
    term = np.ones_like(q)  # (-q)^k
    for k in range(_TERMS):
        c_ser += term / math.factorial(2 * k)
        s_ser += term / math.factorial(2 * k + 1)
        term = term * -qs
    root = np.sqrt(np.abs(np.where(small, 1.0, q)))
    under = q > 0
    c_big = np.where(under, np.cos(root), np.cosh(root))
    s_big = np.where(under, np.sin(root), np.sinh(root)) / root  # s / t
    return np.where(small, c_ser, c_big), t * np.where(small, s_ser, s_big)


class HarmonicReference(Reference):
    """Independent particles tied to fixed points by linear (rest length 0) damped springs."""

    type = "harmonic"
    params_model = HarmonicParams

    @classmethod
    def applicable(cls, problem: InitialValueProblem, params: ReferenceParams) -> list[Mismatch]:
        problems = super().applicable(problem, params)
        anchors = 0
        for i, f in enumerate(problem.forces):
            if f.type != "anchor":
                problems.append(
                    (
                        ("forces", i, "type"),
                        f"the harmonic reference allows only anchor forces, not {f.type}",
                    )
                )
            elif f.rest_length != 0:
                problems.append(
                    (
                        ("forces", i, "rest_length"),
                        "the harmonic reference needs anchors with rest_length 0 "
                        "(a linear spring to the point)",
                    )
                )
            else:
                anchors += 1
        if anchors == 0 and not problems:
            problems.append((("reference", "type"), "the harmonic reference needs an anchor force"))
        return problems

    def __init__(self, problem: InitialValueProblem, params: ReferenceParams):
        super().__init__(problem, params)
        n, d = problem.state.n, problem.state.d
        K = np.zeros(n)
        Kp = np.zeros((d, n))
        C = np.zeros(n)
        for force in problem.system.forces:  # anchors only (checked); idx resolves groups
            idx = getattr(force, "idx", None)
            sel = slice(None) if idx is None else idx
            k, c = float(getattr(force, "k")), float(getattr(force, "c"))  # noqa: B009
            K[sel] += k
            C[sel] += c
            point = np.asarray(getattr(force, "point"), dtype=np.float64)  # noqa: B009
            Kp[:, sel] += k * point.reshape(d, 1)
        m = problem.state.m
        self.point = np.where(K > 0, Kp / np.where(K > 0, K, 1.0), 0.0)  # (d, n)
        self.gamma = C / (2 * m)  # (n,) 1/s
        self.omega0_sq = K / m  # (n,) 1/s^2
        self.Omega_sq = self.omega0_sq - self.gamma**2
        self.u0 = position_rows(problem.state.y) - self.point  # (d, n)
        self.v0 = velocity_rows(problem.state.y).copy()

    def regimes(self) -> list[str]:
        """Per particle: under-damped, critically damped, over-damped or free."""
        out = []
        for w2, g, O2 in zip(self.omega0_sq, self.gamma, self.Omega_sq, strict=True):
            if w2 == 0 and g == 0:
                out.append("free")
            elif g == 0:
                out.append("undamped")
            elif O2 > 0:
                out.append("under-damped")
            elif O2 < 0:
                out.append("over-damped")
            else:
                out.append("critically damped")
        return out

    def states(self, times: FloatArray) -> FloatArray:
        ts = as_times(times) - self.t0
        t = ts[:, None] * np.ones_like(self.gamma)[None, :]  # (k, n)
        c, s = cs(self.Omega_sq[None, :] * t * t, t)
        decay = np.exp(-self.gamma[None, :] * t)[:, None, :]  # (k, 1, n)
        c = c[:, None, :]
        s = s[:, None, :]
        w = self.v0 + self.gamma * self.u0  # (d, n)
        u = decay * (self.u0[None] * c + w[None] * s)
        return pack_rows(
            self.point[None] + u,
            -self.gamma[None, None, :] * u
            + decay * (-self.Omega_sq[None, None, :] * self.u0[None] * s + w[None] * c),
        )

    def description(self) -> str:
        kinds = sorted(set(self.regimes()))
        w = float(np.max(np.sqrt(self.omega0_sq)))
        return f"analytic harmonic oscillator ({', '.join(kinds)}; omega0 = {w:.6g} rad/s)"
