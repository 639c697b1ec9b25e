"""What an effect asks ``particlesim animate`` to draw: a small vocabulary of shapes.

Each force and collider declares its own picture (``drawing(ctx)`` on its parameter model, from
its validated keys and the scene's particles), in these terms; the run stores the list in the
trajectory file (``parameters/particlesim/drawables``, JSON), and the animation draws what the
file says, knowing nothing of forces or colliders. A new effect is drawn the moment it declares
its picture; a new kind of shape is one class here and its drawing in
:mod:`particlesim.output.animation.rendering`.

Coordinates are in metres, vectors have the scene's dimension d; particle indices are 0-based.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np


@dataclass(frozen=True)
class Links:
    """Lines between pairs of particles that move with them (springs). ``bonds``: when given,
    the pairs are also stored as the H5MD connectivity dataset ``/connectivity/<bonds>``."""

    shape: ClassVar[str] = "links"
    pairs: tuple[tuple[int, int], ...]
    bonds: str = ""


@dataclass(frozen=True)
class Tethers:
    """A fixed point (drawn as a ``+``) tied by thin lines to the particles it holds (anchors)."""

    shape: ClassVar[str] = "tethers"
    point: tuple[float, ...]
    particles: tuple[int, ...]


@dataclass(frozen=True)
class Wall:
    """An infinite plane (a line in 2-D, a point in 1-D) through ``point`` with unit ``normal``;
    ``solid``: the side behind the normal is shaded as solid (a one-sided wall)."""

    shape: ClassVar[str] = "wall"
    point: tuple[float, ...]
    normal: tuple[float, ...]
    solid: bool = True


@dataclass(frozen=True)
class Ball:
    """A sphere (a disc in 2-D, a segment in 1-D); ``inside``: a container drawn as an outline
    (particles live inside), else a solid obstacle."""

    shape: ClassVar[str] = "ball"
    center: tuple[float, ...]
    radius: float
    inside: bool = False


Drawable = Links | Tethers | Wall | Ball
SHAPES: dict[str, type[Drawable]] = {cls.shape: cls for cls in (Links, Tethers, Wall, Ball)}


def to_json(items: list[Drawable]) -> list[dict[str, Any]]:
    """Plain data for the file: ``{"shape": ..., fields...}`` per item."""
    return [{"shape": item.shape, **asdict(item)} for item in items]


def from_json(data: Any, n: int, d: int) -> list[Drawable]:
    """The drawables stored in a file, for ``n`` particles in ``d`` dimensions; entries of an
    unknown shape, or that do not fit (wrong dimension, index out of range), are skipped."""
    out: list[Drawable] = []
    for entry in data if isinstance(data, list) else []:
        if not isinstance(entry, dict) or entry.get("shape") not in SHAPES:
            continue
        try:
            item = _parse(entry, n, d)
        except (TypeError, ValueError, KeyError):
            continue
        if item is not None:
            out.append(item)
    return out


def _vec(value: Any, d: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (d,) or not np.all(np.isfinite(arr)):
        raise ValueError("not a finite vector of the scene's dimension")
    return tuple(float(c) for c in arr)


def _parse(entry: dict[str, Any], n: int, d: int) -> Drawable | None:
    shape = entry["shape"]
    if shape == "links":
        p = np.asarray(entry["pairs"], dtype=np.int64).reshape(-1, 2)
        p = p[np.all((p >= 0) & (p < n), axis=1)]
        return Links(tuple((int(i), int(j)) for i, j in p), str(entry.get("bonds", "")))
    if shape == "tethers":
        idx = np.asarray(entry["particles"], dtype=np.int64).reshape(-1)
        idx = idx[(idx >= 0) & (idx < n)]
        return Tethers(_vec(entry["point"], d), tuple(int(i) for i in idx))
    if shape == "wall":
        normal = np.asarray(_vec(entry["normal"], d))
        norm = float(np.linalg.norm(normal))
        if not norm > 0:
            return None
        return Wall(_vec(entry["point"], d), tuple(normal / norm), bool(entry.get("solid", True)))
    radius = float(entry["radius"])
    if not radius > 0:
        return None
    return Ball(_vec(entry["center"], d), radius, bool(entry.get("inside", False)))
