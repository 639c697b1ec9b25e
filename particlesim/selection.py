"""Shared argument checks for force builders (raise ParamError with the key path)."""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from particlesim.config.errors import ParamError
from particlesim.state import FloatArray

if TYPE_CHECKING:
    from particlesim.forces.base import BuildContext

# Scene type of a ``particles:`` key: an index list, or the name of a group under ``groups:``.
Selection = list[int] | str | None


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
                (key, i),
                f"particle index {int(p)} out of range (scene has {n} particle{'s' if n != 1 else ''})",
            )
    if len(set(arr.tolist())) != len(arr):
        raise ParamError((key,), "particle indices must be distinct")
    return arr


def select(
    spec: Sequence[int] | str | None, ctx: BuildContext, key: str = "particles"
) -> np.ndarray | None:
    """The particles an effect names: an index list or a group name; None means all of them.

    A selection that is every particle in order also gives None, so the effect keeps its
    all-particles fast path (whole-array operations, no fancy indexing).
    """
    if spec is None:
        return None
    if isinstance(spec, str):
        if spec not in ctx.groups:
            known = ", ".join(sorted(ctx.groups)) or "none declared"
            close = difflib.get_close_matches(spec, list(ctx.groups), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ParamError((key,), f"unknown group {spec!r} (groups: {known}){hint}")
        idx = np.asarray(ctx.groups[spec], dtype=np.int64)
    else:
        listed = particle_indices(spec, ctx.n, key)
        assert listed is not None
        idx = listed
    if len(idx) == ctx.n and np.array_equal(idx, np.arange(ctx.n)):
        return None
    return idx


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
