"""The two-body Kepler problem in closed form (elliptic orbits, 0 <= e < 1).

Relative orbit r = x2 - x1 with mu = G (m1 + m2), semi-major axis a, starting at pericentre on
the +x axis moving towards +y. Kepler's equation M = E - e sin E is solved by Newton's method
safeguarded by bisection (robust up to e = 0.99 and beyond; Danby, *Fundamentals of Celestial
Mechanics*, 6.6, starting value E0 = M + 0.85 e sign(sin M)).
"""

from __future__ import annotations

import math

import numpy as np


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
