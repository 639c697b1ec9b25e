"""Which particles an effect acts on, and the shape checks of its per-particle parameters.

Used by every force and collider builder: a scene's ``particles:`` key (an index list or a group
name) becomes an index array (or None for all particles), vectors and per-item values get the
scene's dimension and count. Errors are :class:`~particlesim.config.errors.ParamError` with the
key path, so the loader reports the file, line and key.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from particlesim.config.errors import ParamError
from particlesim.state import FloatArray


class SceneGroups(Protocol):
    """What :func:`select` needs of a build context: the particle count, the named groups and
    which particles are pinned (``None``: none)."""

    @property
    def n(self) -> int: ...

    @property
    def groups(self) -> Mapping[str, np.ndarray]: ...

    @property
    def fixed(self) -> np.ndarray | None: ...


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
    spec: Sequence[int] | str | None, ctx: SceneGroups, key: str = "particles"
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


def select_movable(
    spec: Sequence[int] | str | None, ctx: SceneGroups, key: str = "particles"
) -> np.ndarray | None:
    """:func:`select` without the pinned particles (``fixed: true``, the context's ``fixed``
    mask): an effect that moves particles itself, as a collider does, must never move a
    pinned one (the solvers hold them through their inverse mass 0, which a collider's
    position correction does not see)."""
    idx = select(spec, ctx, key)
    if ctx.fixed is None or not np.any(ctx.fixed):
        return idx
    base = np.arange(ctx.n) if idx is None else idx
    return base[~ctx.fixed[base]]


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
