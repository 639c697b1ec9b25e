"""Shared argument checks for force builders (raise ParamError with the key path)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from particlesim.config.errors import ParamError
from particlesim.state import FloatArray


def vector(value: Sequence[float], d: int, key: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (d,):
        raise ParamError(
            (key,), f"expected a vector of {d} numbers (the scene is {d}-D), got {len(value)}"
        )
    return arr


def particle_indices(idx: Sequence[int] | None, n: int, key: str) -> np.ndarray | None:
    """Validated particle indices, or None for 'all particles'."""
    if idx is None:
        return None
    arr = np.asarray(idx, dtype=np.int64)
    for i, p in enumerate(arr):
        if not 0 <= p < n:
            raise ParamError(
                (key, i), f"particle index {int(p)} out of range (scene has {n} particles)"
            )
    if len(set(arr.tolist())) != len(arr):
        raise ParamError((key,), "particle indices must be distinct")
    return arr


def per_item(value: float | Sequence[float] | None, count: int, key: str) -> FloatArray | None:
    """A scalar broadcast to ``count`` items, or a list of exactly ``count`` values."""
    if value is None:
        return None
    if isinstance(value, (int, float)):
        return np.full(count, float(value))
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (count,):
        raise ParamError(
            (key,), f"expected one value or {count} values (one per pair), got {len(arr)}"
        )
    return arr
