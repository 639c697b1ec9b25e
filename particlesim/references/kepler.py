"""The two-body Kepler problem in closed form (elliptic orbits, 0 <= e < 1).

Relative orbit r = x2 - x1 with mu = G (m1 + m2), semi-major axis a. :func:`relative_orbit` and
:func:`two_body` start at pericentre on the +x axis moving towards +y; :func:`propagate` and
:class:`KeplerReference` start from any bound state (2-D or 3-D, any orientation, centre of
mass moving uniformly). Kepler's equation M = E - e sin E is solved by Newton's method
safeguarded by bisection (robust up to e = 0.99 and beyond; Danby, *Fundamentals of Celestial
Mechanics*, 6.6, starting value E0 = M + 0.85 e sign(sin M)). The state at time t follows from
the initial one by the Lagrange f and g functions in the eccentric-anomaly difference
(Danby 6.8; Vallado, *Fundamentals of Astrodynamics and Applications*, algorithm 8).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from particlesim.references.base import (
    InitialValueProblem,
    Mismatch,
    Reference,
    ReferenceParams,
    as_times,
)
from particlesim.references.params import KeplerParams
from particlesim.state import FloatArray, pack_rows


def solve_kepler(M: float, e: float, tol: float = 1e-15) -> float:
    """Eccentric anomaly E with E - e sin E = M (any real M)."""
    if not 0 <= e < 1:
        raise ValueError("elliptic orbits need 0 <= e < 1")
    twopi = 2 * math.pi
    k = math.floor(M / twopi)
    m = M - k * twopi  # in [0, 2 pi)
    lo, hi = 0.0, twopi  # f(E) = E - e sin E - m is increasing; f(0) <= 0 <= f(2 pi)
    E = m + 0.85 * e * (1.0 if math.sin(m) >= 0 else -1.0)
    E = min(max(E, lo), hi)
    for _ in range(100):
        f = E - e * math.sin(E) - m
        if f > 0:
            hi = E
        else:
            lo = E
        fp = 1 - e * math.cos(E)
        step = f / fp
        E_new = E - step
        if not lo < E_new < hi:  # Newton left the bracket: bisect instead
            E_new = 0.5 * (lo + hi)
        if abs(E_new - E) <= tol * max(1.0, abs(E)):
            E = E_new
            break
        E = E_new
    return E + k * twopi


def relative_orbit(
    t: np.ndarray | float, a: float, e: float, mu: float
) -> tuple[np.ndarray, np.ndarray]:
    """Relative position and velocity (..., 2) at times t (pericentre at t = 0)."""
    ts = np.atleast_1d(np.asarray(t, dtype=float))
    n = math.sqrt(mu / a**3)
    b = a * math.sqrt(1 - e * e)
    E = np.array([solve_kepler(n * ti, e) for ti in ts])
    cosE, sinE = np.cos(E), np.sin(E)
    Edot = n / (1 - e * cosE)
    r = np.stack([a * (cosE - e), b * sinE], axis=-1)
    v = np.stack([-a * sinE * Edot, b * cosE * Edot], axis=-1)
    if np.ndim(t) == 0:
        return r[0], v[0]
    return r, v


def two_body(
    t: np.ndarray | float, a: float, e: float, G: float, m1: float, m2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (..., 2, 2) of both bodies, centre of mass at rest at the origin."""
    M = m1 + m2
    r, v = relative_orbit(t, a, e, G * M)
    x = np.stack([-m2 / M * r, m1 / M * r], axis=-2)
    u = np.stack([-m2 / M * v, m1 / M * v], axis=-2)
    return x, u


def initial_conditions(
    a: float, e: float, G: float, m1: float, m2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (2, 2) at pericentre."""
    return two_body(0.0, a, e, G, m1, m2)


def elements(r0: FloatArray, v0: FloatArray, mu: float) -> tuple[float, float, float]:
    """Semi-major axis a, eccentricity e and initial eccentric anomaly E0 of a relative state.

    ``r0``, ``v0`` (d,) in m and m/s, ``mu`` = G (m1 + m2) in m^3/s^2. Raises ValueError for
    an unbound (energy >= 0) or radial (zero angular momentum) orbit.
    """
    r = float(np.linalg.norm(r0))
    energy = 0.5 * float(v0 @ v0) - mu / r
    if not energy < 0:
        raise ValueError(f"the orbit is not bound (specific energy {energy:.6g} >= 0, so e >= 1)")
    a = -mu / (2 * energy)
    ecos = 1 - r / a
    esin = float(r0 @ v0) / math.sqrt(mu * a)
    e = math.hypot(ecos, esin)
    if not e < 1 - 1e-12:
        raise ValueError(f"the orbit is radial (e = {e:.12g}); Kepler's equation needs e < 1")
    return a, e, math.atan2(esin, ecos)


def propagate(
    r0: FloatArray, v0: FloatArray, mu: float, t: FloatArray | float
) -> tuple[FloatArray, FloatArray]:
    """Relative position and velocity (k, d) at times ``t`` (k,) after the state (r0, v0).

    Lagrange coefficients with dE = E(t) - E0: f = 1 - a/r0 (1 - cos dE),
    g = t - (dE - sin dE)/n, f' = -sqrt(mu a) sin dE / (r r0), g' = 1 - a/r (1 - cos dE).
    """
    ts = as_times(t)
    r0 = np.asarray(r0, float)
    v0 = np.asarray(v0, float)
    a, e, E0 = elements(r0, v0, mu)
    n = math.sqrt(mu / a**3)
    M0 = E0 - e * math.sin(E0)
    r0n = float(np.linalg.norm(r0))
    dE = np.array([solve_kepler(M0 + n * ti, e) for ti in ts]) - E0
    cos_d, sin_d = np.cos(dE), np.sin(dE)
    E = E0 + dE
    rn = a * (1 - e * np.cos(E))
    f = 1 - a / r0n * (1 - cos_d)
    g = ts - (dE - sin_d) / n
    fd = -math.sqrt(mu * a) * sin_d / (rn * r0n)
    gd = 1 - a / rn * (1 - cos_d)
    r = f[:, None] * r0 + g[:, None] * v0
    v = fd[:, None] * r0 + gd[:, None] * v0
    return r, v


class KeplerReference(Reference):
    """Two bodies on a bound Kepler orbit (0 <= e < 1); any orientation, 2-D or 3-D."""

    type = "kepler"
    params_model = KeplerParams

    @classmethod
    def applicable(cls, problem: InitialValueProblem, params: ReferenceParams) -> list[Mismatch]:
        problems = super().applicable(problem, params)
        where = ("reference", "type")
        if problem.state.n != 2:
            problems.append(
                (
                    where,
                    f"the kepler reference needs exactly 2 particles, the scene has {problem.state.n}",
                )
            )
        if problem.state.d < 2:
            problems.append(
                (where, "the kepler reference needs a 2-D or 3-D scene (1-D is a radial fall)")
            )
        forces = problem.forces
        if len(forces) != 1 or forces[0].type != "nbody":
            kinds = ", ".join(f.type for f in forces) or "none"
            problems.append(
                (
                    where,
                    f"the kepler reference needs exactly one force of type nbody, the scene has: {kinds}",
                )
            )
        else:
            if getattr(forces[0], "softening", 0.0) != 0:
                problems.append(
                    (
                        ("forces", 0, "softening"),
                        "the kepler reference needs unsoftened gravity (softening: 0)",
                    )
                )
            for key in ("particles", "sources"):
                sel = getattr(forces[0], key, None)
                if sel is not None and not (isinstance(sel, list) and sorted(sel) == [0, 1]):
                    problems.append(
                        (
                            ("forces", 0, key),
                            "the kepler reference needs both bodies to attract each other "
                            f"(no {key} selection)",
                        )
                    )
        if not problems:
            r0, v0, mu = cls._relative(problem)
            try:
                elements(r0, v0, mu)
            except ValueError as exc:
                problems.append((where, f"the kepler reference needs an elliptic orbit: {exc}"))
        return problems

    @staticmethod
    def _relative(problem: InitialValueProblem) -> tuple[FloatArray, FloatArray, float]:
        x, v = problem.state.x, problem.state.v  # (n, d)
        G = float(problem.forces[0].G)
        m = problem.state.m
        return x[1] - x[0], v[1] - v[0], G * float(m[0] + m[1])

    def __init__(self, problem: InitialValueProblem, params: ReferenceParams):
        super().__init__(problem, params)
        self.r0, self.v0, self.mu = self._relative(problem)
        self.a, self.e, _ = elements(self.r0, self.v0, self.mu)
        m = problem.state.m
        self.m1, self.m2 = float(m[0]), float(m[1])
        M = self.m1 + self.m2
        x, v = problem.state.x, problem.state.v
        self.xcm = (self.m1 * x[0] + self.m2 * x[1]) / M
        self.vcm = (self.m1 * v[0] + self.m2 * v[1]) / M

    def states(self, times: FloatArray) -> FloatArray:
        ts = as_times(times) - self.t0
        r, u = propagate(self.r0, self.v0, self.mu, ts)  # (k, d)
        M = self.m1 + self.m2
        cm = self.xcm[None, :] + ts[:, None] * self.vcm[None, :]
        x_rows = np.stack([cm - self.m2 / M * r, cm + self.m1 / M * r], axis=-1)  # (k, d, 2)
        v_rows = np.stack([self.vcm - self.m2 / M * u, self.vcm + self.m1 / M * u], axis=-1)
        return pack_rows(x_rows, v_rows)

    def description(self) -> str:
        period = 2 * math.pi * math.sqrt(self.a**3 / self.mu)
        return (
            f"analytic two-body Kepler orbit (a = {self.a:.6g} m, e = {self.e:.6g}, "
            f"period {period:.6g} s)"
        )

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out.update(a=self.a, e=self.e, period=2 * math.pi * math.sqrt(self.a**3 / self.mu))
        return out
