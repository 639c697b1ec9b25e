"""Error measures between a state and its reference, and the one-step (local) error."""

from __future__ import annotations

import math

import numpy as np

from particlesim.state import FloatArray, position_rows, velocity_rows


def state_error(y: FloatArray, y_ref: FloatArray) -> tuple[float, float]:
    """Largest position error (m) and largest velocity error (m/s) over particles.

    ``y`` and ``y_ref`` are (..., 2, d, n) state buffers; the error of a particle is the
    Euclidean norm of its position (velocity) difference. Non-finite states give inf.
    """
    diff = np.asarray(y, float) - np.asarray(y_ref, float)
    with np.errstate(over="ignore", invalid="ignore"):
        pos = np.sqrt(np.sum(position_rows(diff) ** 2, axis=-2))  # (..., n)
        vel = np.sqrt(np.sum(velocity_rows(diff) ** 2, axis=-2))
    p, v = float(np.max(pos)), float(np.max(vel))
    return (p if math.isfinite(p) else math.inf, v if math.isfinite(v) else math.inf)


def series_error(y: FloatArray, y_ref: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per-sample largest position / velocity errors (k,) of (k, 2, d, n) state series."""
    diff = np.asarray(y, float) - np.asarray(y_ref, float)
    with np.errstate(over="ignore", invalid="ignore"):
        pos = np.sqrt(np.sum(position_rows(diff) ** 2, axis=1)).max(axis=1)
        vel = np.sqrt(np.sum(velocity_rows(diff) ** 2, axis=1)).max(axis=1)
    return pos, vel


def solution_scale(states: FloatArray) -> float:
    """Size (m) of a solution: the largest particle distance from the origin in ``states``
    (..., 2, d, n); 1 when that is zero. Sets the round-off threshold of the order fit."""
    x = position_rows(np.asarray(states))
    r = float(np.max(np.sqrt(np.sum(x * x, axis=-2)))) if x.size else 0.0
    return r if r > 0 and math.isfinite(r) else 1.0
