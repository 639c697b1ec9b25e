"""Where things go on screen: which frames, which projection, the run's bounds, and the
shapes (half-planes, plane sections) colliders are drawn as. No drawing, no file access."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from particlesim.drawing import Ball, Drawable, Links, Tethers, Wall
from particlesim.output.animation.errors import AnimationUsageError
from particlesim.state import FloatArray

if TYPE_CHECKING:
    from particlesim.output.animation.reading import TrajectoryReader

VIEWS = ("xy", "xz", "yz", "iso")
DEFAULT_MAX_FRAMES = 300


def select_frames(
    total: int, every: int | None = None, max_frames: int = DEFAULT_MAX_FRAMES
) -> np.ndarray:
    """Indices of the recorded frames to draw, increasing, first and last always included.

    ``every``: every ``every``-th recorded frame (the budget does not apply). Without it the
    stride is the smallest that keeps the count within ``max_frames`` (≥ 2); when the last
    frame is not on the stride it replaces the final strided frame if the budget is full.
    """
    if total <= 0:
        return np.zeros(0, dtype=np.int64)
    if every is None:
        if max_frames < 2:
            raise ValueError("max_frames must be at least 2")
        every = 1 if total <= max_frames else math.ceil((total - 1) / (max_frames - 1))
        budget = max_frames
    else:
        if every < 1:
            raise ValueError("every must be at least 1")
        budget = None
    idx = np.arange(0, total, every, dtype=np.int64)
    if idx[-1] != total - 1:
        if budget is not None and len(idx) >= budget:
            idx[-1] = total - 1
        else:
            idx = np.append(idx, total - 1)
    return idx


def projection(view: str, d: int) -> tuple[FloatArray, FloatArray | None]:
    """Screen axes ``P`` (2, d) with orthonormal rows, and the unit vector toward the viewer.

    1-D runs are drawn along the screen's x axis; 2-D runs take ``xy`` only.
    """
    if d == 1:
        if view != "x":
            raise AnimationUsageError(f"--view {view} needs a 3-D run; this run is 1-D")
        return np.array([[1.0], [0.0]]), None
    if d == 2:
        if view != "xy":
            raise AnimationUsageError(f"--view {view} needs a 3-D run; this run is 2-D")
        return np.eye(2), None
    e = np.eye(3)
    if view == "xy":  # looking down from +z
        return e[[0, 1]], e[2]
    if view == "xz":  # looking along +y (right-handed: x to the right, z up)
        return e[[0, 2]], -e[1]
    if view == "yz":  # looking along -x
        return e[[1, 2]], e[0]
    if view == "iso":
        right = np.array([-1.0, 1.0, 0.0]) / math.sqrt(2.0)
        up = np.array([-1.0, -1.0, 2.0]) / math.sqrt(6.0)
        return np.stack([right, up]), np.ones(3) / math.sqrt(3.0)
    raise AnimationUsageError(f"unknown view {view!r}; choose one of {', '.join(VIEWS)}")


def default_view(d: int) -> str:
    return {1: "x", 2: "xy", 3: "iso"}[d]


@dataclass
class Plane:
    point: FloatArray  # (d,) m
    normal: FloatArray  # (d,) unit, pointing into the free side
    solid: bool = True  # shade the side behind the normal (a one-sided wall)


@dataclass
class Sphere:
    center: FloatArray  # (d,) m
    radius: float  # m
    inside: bool  # particles live inside (a container) rather than outside (an obstacle)


@dataclass
class SceneGeometry:
    """What is drawn besides the particles, from the effects' declared drawables."""

    pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))  # (P, 2)
    anchors: list[tuple[FloatArray, np.ndarray]] = field(default_factory=list)  # point, indices
    colliders: list[Plane | Sphere] = field(default_factory=list)


def scene_geometry(drawables: Sequence[Drawable]) -> SceneGeometry:
    """Links, tethers, walls and balls (:mod:`particlesim.drawing`, as the run's effects
    declared them) as arrays for the renderer."""
    geo = SceneGeometry()
    pairs = [np.asarray(item.pairs, dtype=np.int64).reshape(-1, 2) for item in drawables
             if isinstance(item, Links)]  # fmt: skip
    if pairs:
        geo.pairs = np.concatenate(pairs)
    for item in drawables:
        if isinstance(item, Tethers):
            geo.anchors.append((np.asarray(item.point), np.asarray(item.particles, np.int64)))
        elif isinstance(item, Wall):
            geo.colliders.append(Plane(np.asarray(item.point), np.asarray(item.normal), item.solid))
        elif isinstance(item, Ball):
            geo.colliders.append(Sphere(np.asarray(item.center), item.radius, item.inside))
    return geo


def run_bounds(
    reader: TrajectoryReader, P: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Streamed bounds of the whole run: projected (lo, hi) of shape (2,), raw (lo, hi) (d,).

    Non-finite coordinates are ignored; a run with none finite gives a unit box at 0.
    """
    lo2, hi2 = np.full(2, np.inf), np.full(2, -np.inf)
    lo, hi = np.full(reader.d, np.inf), np.full(reader.d, -np.inf)
    axis_aligned = bool(np.all(np.count_nonzero(P, axis=1) <= 1))  # xy, xz, yz, 1-D, 2-D
    for block in reader.chunks():  # (k, n, d)
        bmin, bmax = block.min(axis=(0, 1)), block.max(axis=(0, 1))
        pts: FloatArray = block
        if not (np.all(np.isfinite(bmin)) and np.all(np.isfinite(bmax))):  # rare: mask
            finite = np.all(np.isfinite(block), axis=2)
            if not finite.any():
                continue
            pts = block[finite][None]  # (1, m, d)
            bmin, bmax = pts.min(axis=(0, 1)), pts.max(axis=(0, 1))
        lo, hi = np.minimum(lo, bmin), np.maximum(hi, bmax)
        if axis_aligned:
            pmin, pmax = P @ bmin, P @ bmax
            pmin, pmax = np.minimum(pmin, pmax), np.maximum(pmin, pmax)
        else:
            proj = pts @ P.T  # (k, n, 2)
            pmin, pmax = proj.min(axis=(0, 1)), proj.max(axis=(0, 1))
        lo2, hi2 = np.minimum(lo2, pmin), np.maximum(hi2, pmax)
    if not np.all(np.isfinite(lo2)):
        lo2, hi2 = np.full(2, -0.5), np.full(2, 0.5)
        lo, hi = np.full(reader.d, -0.5), np.full(reader.d, 0.5)
    return lo2, hi2, lo, hi


def _half_plane_in_rect(
    point: FloatArray, normal: FloatArray, rect: tuple[float, float, float, float]
) -> np.ndarray:
    """Polygon (k, 2) of the rectangle (x0, x1, y0, y1), enlarged 3×, on the solid side
    (x − p)·n ≤ 0 of a line (Sutherland–Hodgman clipping against one edge)."""
    x0, x1, y0, y1 = rect
    cx, cy, wx, wy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) * 1.5, (y1 - y0) * 1.5
    corners = np.array(
        [[cx - wx, cy - wy], [cx + wx, cy - wy], [cx + wx, cy + wy], [cx - wx, cy + wy]]
    )
    dist = (corners - point) @ normal
    out: list[np.ndarray] = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        da, db = dist[k], dist[(k + 1) % 4]
        if da <= 0:
            out.append(a)
        if (da < 0 < db) or (db < 0 < da):
            out.append(a + (b - a) * (da / (da - db)))
    return np.array(out).reshape(-1, 2)


def _plane_in_box(
    point: FloatArray, normal: FloatArray, lo: FloatArray, hi: FloatArray
) -> np.ndarray:
    """Polygon (k, 3) where a plane cuts the box [lo, hi], vertices in order around it."""
    corners = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                         lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])  # fmt: skip
    dist = (corners - point) @ normal
    pts: list[np.ndarray] = []
    for i in range(8):
        for bit in (1, 2, 4):
            j = i | bit
            if j == i:
                continue
            di, dj = dist[i], dist[j]
            if di == 0:
                pts.append(corners[i])
            elif di * dj < 0:
                pts.append(corners[i] + (corners[j] - corners[i]) * (di / (di - dj)))
    if dist[7] == 0:
        pts.append(corners[7])
    if len(pts) < 3:
        return np.zeros((0, 3))
    arr = np.unique(np.round(np.array(pts), 12), axis=0)
    c = arr.mean(axis=0)
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    ang = np.arctan2((arr - c) @ w, (arr - c) @ u)
    out: np.ndarray = arr[np.argsort(ang)]
    return out
