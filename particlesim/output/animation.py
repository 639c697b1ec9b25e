"""Animations of recorded runs, rendered off-screen from the trajectory file (never the engine).

``animate(path, out)`` reads an H5MD trajectory (finished, or the ``.partial`` file of a run that
was stopped or is still going), picks the frames to draw, and writes an animated GIF (Pillow) or an
MP4 (an ``ffmpeg`` binary on PATH, fed raw RGBA frames through a pipe).

What is drawn, per frame:

* particles as discs whose area grows like m^(2/3) (spheres of one density: diameter ∝ m^(1/3));
* optional fading trails: each particle's positions at the last ``trail`` *drawn* frames (in
  1-D runs the trail runs downward with age, so it draws x(t) like a seismogram);
* springs (``spring`` forces) as lines between their particles, anchors (``anchor`` forces) as a
  ``+`` at the anchor point with a thin line to each anchored particle;
* colliders (``colliders:`` in the resolved scene: ``{type: plane, point, normal}`` with the solid
  side shaded, ``{type: sphere, center, radius, inside}`` as a disc or, for ``inside`` containers,
  an outline);
* the simulated time, and fixed axes that contain the whole run.

3-D runs are projected orthographically: ``xy``, ``xz``, ``yz`` or the isometric view ``iso``
(the default), whose screen axes are r = (−1, 1, 0)/√2 and u = (−1, −1, 2)/√6, looking along
−(1, 1, 1)/√3 with z up (the standard isometric projection: the three axes at 120°). Particles
are drawn far to near.

Cost: the bounds are found by streaming the position dataset in chunks (about 4 MB at a time);
frames are then read one at a time with h5py slicing, so particle data in memory is one frame
(plus ``trail`` projected frames), never the run. Runs with more recorded frames than the frame
budget (``max_frames``, default 300) are subsampled evenly, so rendering time depends on the
budget, not on the run's length. The static parts of the picture (axes, colliders, title) are
drawn once; each frame restores that background and draws only the moving artists on Matplotlib's
Agg canvas, whose RGBA buffer goes to Pillow or ffmpeg.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from particlesim.state import FloatArray

VIEWS = ("xy", "xz", "yz", "iso")
DEFAULT_FPS = 25
DEFAULT_MAX_FRAMES = 300
DEFAULT_SIZE = (640, 480)
MIN_SIZE, MAX_SIZE = 64, 4096
MAX_GIF_FPS = 50  # GIF delays are whole hundredths of a second; viewers slow down faster ones
ANCHOR_LINES_MAX = 200  # anchored particles per anchor joined to it by a line
FINAL_HOLD_S = 1.0  # a GIF holds its last frame this long before it loops
_CHUNK_BYTES = 4 << 20
_DPI = 100

BACKGROUND = "#ffffff"
SOLID = "#b9b9b9"  # colliders
SPRING = "#555555"
ANCHOR = "#000000"


class AnimationError(ValueError):
    """The trajectory file cannot be animated (missing, not a trajectory, no frames)."""


class AnimationUsageError(ValueError):
    """The options asked for cannot be met (a view for another dimension, a missing ffmpeg...)."""


class EncoderError(RuntimeError):
    """The video encoder (ffmpeg) failed."""


# -- reading ----------------------------------------------------------------------------------
def resolve_trajectory(path: str | Path) -> Path:
    """``path`` itself, or ``<path>.partial`` when only the unfinished file exists."""
    p = Path(path)
    if p.exists():
        return p
    partial = p.with_name(p.name + ".partial")
    if partial.exists():
        return partial
    raise AnimationError(f"{p}: no such file")


class TrajectoryReader:
    """Frame-at-a-time access to an H5MD trajectory written by ``TrajectoryWriter``.

    Works on a finished file and on a ``.partial`` one that was closed (an interrupted or
    failed run): the usable frame count is the length common to ``position/value``,
    ``position/step`` and ``position/time``, which a run stopped between two of their resizes
    leaves unequal. A file that a live writer holds open, or that a killed process never
    closed, has HDF5's file-consistency flags set and cannot be opened (unless it was written
    in SWMR mode); the error says so and names ``h5clear -s``, which clears the flags.
    """

    def __init__(self, path: str | Path):
        self.path = resolve_trajectory(path)
        self.partial = self.path.name.endswith(".partial")
        self.file = _open_h5(self.path)
        try:
            self._load_metadata()
        except BaseException:
            self.file.close()
            raise

    def _load_metadata(self) -> None:
        f = self.file
        for key in ("particles/all/position/value", "particles/all/position/time"):
            if key not in f:
                raise AnimationError(f"{self.path}: not a particlesim trajectory (no {key})")
        pos = f["particles/all/position"]
        self.positions: h5py.Dataset = pos["value"]
        if self.positions.ndim != 3 or self.positions.shape[2] not in (1, 2, 3):
            raise AnimationError(
                f"{self.path}: particles/all/position/value has shape {self.positions.shape}, "
                "expected (frames, n, d) with d = 1, 2 or 3"
            )
        _, self.n, self.d = (int(s) for s in self.positions.shape)
        lengths = [self.positions.shape[0], pos["time"].shape[0]]
        if "step" in pos:
            lengths.append(pos["step"].shape[0])
        self.frames = int(min(lengths))
        self._time: h5py.Dataset = pos["time"]
        if "particles/all/mass" in f:
            self.mass: FloatArray = np.asarray(f["particles/all/mass"][()], dtype=np.float64)
        else:
            self.mass = np.ones(self.n)
        params = f["parameters/particlesim"].attrs if "parameters/particlesim" in f else {}
        self.name = str(_text(params.get("name", "")) or self.path.name.split(".")[0])
        self.status = str(_text(params.get("status", "unknown")))
        self.resolved_scene: dict[str, Any] = {}
        raw = params.get("resolved_scene")
        if raw is not None:
            try:
                scene = json.loads(_text(raw))
            except (TypeError, ValueError):
                scene = None
            if isinstance(scene, dict):
                self.resolved_scene = scene

    def times(self, indices: np.ndarray) -> FloatArray:
        """Recorded times [s] of the frames ``indices`` (increasing), shape (len(indices),)."""
        if len(indices) == 0:
            return np.zeros(0)
        idx = np.asarray(indices, dtype=np.int64)
        if len(idx) > 4096:  # long selections: one contiguous read beats point selection
            return np.asarray(self._time[: self.frames], dtype=np.float64)[idx]
        return np.asarray(self._time[idx], dtype=np.float64)

    def frame(self, i: int) -> FloatArray:
        """Positions of recorded frame ``i``, shape (n, d), in m."""
        return np.asarray(self.positions[int(i)], dtype=np.float64)

    def chunks(self, chunk_bytes: int = _CHUNK_BYTES) -> Iterator[FloatArray]:
        """All recorded positions, ``(k, n, d)`` blocks of about ``chunk_bytes`` each."""
        frame_bytes = max(1, self.n * self.d * 8)
        k = max(1, chunk_bytes // frame_bytes)
        stored = self.positions.chunks[0] if self.positions.chunks else 1
        if k > stored:
            k -= k % stored  # whole stored chunks per read
        for start in range(0, self.frames, k):
            yield np.asarray(self.positions[start : min(start + k, self.frames)], dtype=np.float64)

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> TrajectoryReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_h5(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        if not h5py.is_hdf5(path):
            raise AnimationError(f"{path}: not an HDF5 file") from None
        first = str(exc)
    try:  # a writer in SWMR mode lets readers in while it runs
        return h5py.File(path, "r", swmr=True)
    except OSError:
        pass
    if "lock" in first or "already open" in first:
        raise AnimationError(
            f"{path}: still open for writing, or its writer was killed without closing it "
            f"(HDF5 file-consistency flags are set; `h5clear -s {path}` clears them)"
        ) from None
    raise AnimationError(f"{path}: cannot open: {first}") from None


def _text(value: Any) -> Any:
    return value.decode() if isinstance(value, bytes) else value


# -- what to draw -----------------------------------------------------------------------------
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


@dataclass
class Sphere:
    center: FloatArray  # (d,) m
    radius: float  # m
    inside: bool  # particles live inside (a container) rather than outside (an obstacle)


@dataclass
class SceneGeometry:
    """The drawable structure of a scene, from its resolved form (unknown entries are skipped)."""

    pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))  # (P, 2)
    anchors: list[tuple[FloatArray, np.ndarray]] = field(default_factory=list)  # point, indices
    colliders: list[Plane | Sphere] = field(default_factory=list)


def _vector(value: Any, d: int) -> FloatArray | None:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return arr if arr.shape == (d,) and np.all(np.isfinite(arr)) else None


def _indices(value: Any, n: int, groups: Any) -> np.ndarray | None:
    """Particle indices from ``particles:`` (absent: all; a list; or a name under ``groups:``)."""
    if value is None:
        return np.arange(n)
    if isinstance(value, str):
        if isinstance(groups, dict) and value in groups:
            group = groups[value]
            if isinstance(group, dict):
                group = group.get("particles", group.get("indices"))
            return _indices(group, n, None) if group is not None else None
        return None
    try:
        idx = np.asarray(value, dtype=np.int64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return idx[(idx >= 0) & (idx < n)]


def scene_geometry(resolved: dict[str, Any], n: int, d: int) -> SceneGeometry:
    """Springs, anchors and colliders of a resolved scene (the ``resolved_scene`` attribute)."""
    geo = SceneGeometry()
    groups = resolved.get("groups")
    pairs: list[np.ndarray] = []
    for force in resolved.get("forces") or []:
        if not isinstance(force, dict):
            continue
        if force.get("type") == "spring":
            try:
                p = np.asarray(force.get("pairs") or [], dtype=np.int64).reshape(-1, 2)
            except (TypeError, ValueError):
                continue
            pairs.append(p[np.all((p >= 0) & (p < n), axis=1)])
        elif force.get("type") == "anchor":
            point = _vector(force.get("point"), d)
            idx = _indices(force.get("particles"), n, groups)
            if point is not None:
                geo.anchors.append((point, idx if idx is not None else np.zeros(0, np.int64)))
    if pairs:
        geo.pairs = np.concatenate(pairs)
    for c in resolved.get("colliders") or []:
        if not isinstance(c, dict):
            continue
        if c.get("type") == "plane":
            point, normal = _vector(c.get("point"), d), _vector(c.get("normal"), d)
            if point is not None and normal is not None and np.linalg.norm(normal) > 0:
                geo.colliders.append(Plane(point, normal / np.linalg.norm(normal)))
        elif c.get("type") == "sphere":
            center = _vector(c.get("center"), d)
            radius = c.get("radius")
            if center is not None and isinstance(radius, (int, float)) and radius > 0:
                inside = c.get("inside")
                if inside is None:
                    inside = c.get("side") == "inside"
                geo.colliders.append(Sphere(center, float(radius), bool(inside)))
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


def marker_diameters(mass: FloatArray, size_px: tuple[int, int]) -> FloatArray:
    """Marker diameters in pixels, (n,): ∝ m^(1/3), the heaviest one largest.

    The largest diameter is 5 % of the shorter image side for up to 4 particles and shrinks
    like n^(-1/4) beyond (so a crowd does not become a blot), but not below 3 px; no marker is
    drawn smaller than a quarter of the largest or 2 px.
    """
    n = len(mass)
    top = max(3.0, 0.05 * min(size_px) * min(1.0, 4.0 / max(n, 1)) ** 0.25)
    m = np.where(np.isfinite(mass) & (mass > 0), mass, 0.0)
    mmax = float(m.max()) if n and m.max() > 0 else 1.0
    diam = top * np.cbrt(m / mmax)
    return np.maximum(diam, max(2.0, 0.25 * top))


def particle_colors(mass: FloatArray) -> FloatArray:
    """RGBA per particle, (n, 4): Matplotlib's C0..C9 cycle for up to 10 particles; beyond that
    one colour (C0), or viridis by mass when the masses differ."""
    from matplotlib import colormaps
    from matplotlib.colors import to_rgba_array

    n = len(mass)
    if n <= 10:
        return to_rgba_array([f"C{i}" for i in range(n)])
    lo, hi = float(np.min(mass)), float(np.max(mass))
    if hi > lo:
        out: FloatArray = colormaps["viridis"]((mass - lo) / (hi - lo))
        return out
    return np.tile(to_rgba_array(["C0"]), (n, 1))


# -- drawing ----------------------------------------------------------------------------------
@dataclass
class Frame:
    """What ``Renderer.render`` produced: an RGBA image (H, W, 4) of uint8."""

    rgba: np.ndarray


class Renderer:
    """One Matplotlib figure on an Agg canvas, reused for every frame.

    ``lo``/``hi`` are the projected bounds (2,) of the whole run; the axes limits are set once
    (equal scale on both screen axes, except for 1-D runs) and never change.
    """

    def __init__(
        self,
        *,
        size: tuple[int, int],
        P: FloatArray,
        toward_viewer: FloatArray | None,
        lo: FloatArray,
        hi: FloatArray,
        raw_lo: FloatArray,
        raw_hi: FloatArray,
        mass: FloatArray,
        geometry: SceneGeometry,
        view: str,
        title: str,
        trail: int,
        time_digits: int,
    ):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure

        self.width, self.height = size
        self.P = P
        self.toward = toward_viewer
        self.d = P.shape[1]
        self.geometry = geometry
        self.trail = trail
        self.time_digits = time_digits
        self.n = len(mass)
        scale = min(self.width, self.height) / 480.0
        font = float(np.clip(9.0 * scale, 6.5, 18.0))

        fig = Figure(
            figsize=(self.width / _DPI, self.height / _DPI), dpi=_DPI, facecolor=BACKGROUND
        )
        self.fig = fig
        self.canvas = FigureCanvasAgg(fig)
        ticks = view in ("xy", "xz", "yz", "x")
        ax = fig.add_subplot()
        self.ax = ax
        ax.set_facecolor(BACKGROUND)
        ax.set_title(title, fontsize=font)
        ax.tick_params(labelsize=font * 0.9)
        if ticks:
            names = {"xy": ("x", "y"), "xz": ("x", "z"), "yz": ("y", "z"), "x": ("x", "")}[view]
            ax.set_xlabel(f"{names[0]} [m]", fontsize=font)
            if names[1]:
                ax.set_ylabel(f"{names[1]} [m]", fontsize=font)
        else:
            ax.set_xticks([])
            ax.set_yticks([])
        if view == "x":
            ax.set_yticks([])
            ax.axhline(0.0, color="#dddddd", lw=0.8, zorder=0)

        self.diam = marker_diameters(mass, size)
        # the margins fit the labels of these limits, and the limits fit the box the margins
        # leave: settle the two by alternating
        for _ in range(3):
            self._set_limits(lo, hi, float(self.diam.max()))
            fig.tight_layout(pad=0.4)
        self._set_limits(lo, hi, float(self.diam.max()))
        self._draw_colliders(raw_lo, raw_hi)
        if view == "iso":
            self._draw_triad(font)

        lw = float(np.clip(1.2 * scale, 0.6, 3.0))
        self.colors = particle_colors(mass)
        self.trail_lines: Any = LineCollection([], linewidths=lw, zorder=3, capstyle="round")
        self.spring_lines: Any = LineCollection([], colors=SPRING, linewidths=lw, zorder=2)
        self.anchor_lines: Any = LineCollection(
            [], colors=SPRING, linewidths=0.6 * lw, linestyles="dashed", zorder=2
        )
        for coll in (self.trail_lines, self.spring_lines, self.anchor_lines):
            ax.add_collection(coll, autolim=False)
        sizes = (self.diam * 72.0 / _DPI) ** 2  # marker area in points²
        self.sizes = sizes
        self.scatter: Any = ax.scatter(
            np.zeros(self.n),
            np.zeros(self.n),
            s=sizes,
            c=self.colors,
            # two line widths (both 0) keep Matplotlib off its one-marker fast path, which stamps
            # markers at whole pixels: positions stay sub-pixel, slow particles glide
            linewidths=[0.0, 0.0],
            zorder=4,
            snap=False,
        )
        anchor_pts = np.array([P @ a for a, _ in geometry.anchors]).reshape(-1, 2)
        self.anchor_marks = ax.scatter(
            anchor_pts[:, 0], anchor_pts[:, 1], s=(0.03 * min(size) * 72 / _DPI) ** 2,
            marker="+", c=ANCHOR, linewidths=lw, zorder=5,
        )  # fmt: skip
        self.anchor_pts = anchor_pts
        self.stamp = ax.text(
            0.015, 0.985, "", transform=ax.transAxes, ha="left", va="top", zorder=6,
            fontsize=font, family="monospace",
            bbox={"boxstyle": "round,pad=0.25", "fc": "white", "ec": "none", "alpha": 0.8},
        )  # fmt: skip
        self.moving = [  # drawn in this order: particles pass over the time stamp
            self.stamp,
            self.trail_lines,
            self.spring_lines,
            self.anchor_lines,
            self.scatter,
            self.anchor_marks,
        ]
        for a in self.moving:
            a.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(fig.bbox)
        self._history: list[FloatArray] = []  # projected positions of previous drawn frames

    def _set_limits(self, lo: FloatArray, hi: FloatArray, diam_px: float) -> None:
        ax = self.ax
        bbox = ax.get_window_extent()
        aw, ah = float(bbox.width), float(bbox.height)
        center = (lo + hi) / 2
        span = hi - lo
        if self.d == 1:
            sx = span[0] if span[0] > 0 else max(1.0, abs(center[0]))
            # pad by 5 % and by a marker radius (in data units) on each side
            half = sx / 2 * 1.05 / max(1e-9, 1 - (diam_px + 4) / aw)
            ax.set_xlim(center[0] - half, center[0] + half)
            ax.set_ylim(-1.0 if self.trail else -0.5, 0.25 if self.trail else 0.5)
            return
        scale = max(span[0] / aw, span[1] / ah)  # m per pixel
        if scale <= 0 or not np.isfinite(scale):
            scale = max(1.0, float(np.abs(center).max())) / min(aw, ah)
        scale = scale * 1.05 / max(1e-9, 1 - (diam_px + 4) / min(aw, ah))
        ax.set_xlim(center[0] - scale * aw / 2, center[0] + scale * aw / 2)
        ax.set_ylim(center[1] - scale * ah / 2, center[1] + scale * ah / 2)

    def _draw_colliders(self, raw_lo: FloatArray, raw_hi: FloatArray) -> None:
        from matplotlib.patches import Circle, Polygon

        ax = self.ax
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        for c in self.geometry.colliders:
            if isinstance(c, Plane):
                if self.d == 1:
                    p = float(c.point[0])
                    far = (x1 - x0) * 10
                    solid = (p - far, p) if c.normal[0] > 0 else (p, p + far)
                    ax.axvspan(*solid, color=SOLID, alpha=0.6, lw=0, zorder=1)
                    ax.axvline(p, color="#666666", lw=1.2, zorder=1)
                elif self.d == 2:
                    poly = _half_plane_in_rect(c.point, c.normal, (x0, x1, y0, y1))
                    if len(poly) >= 3:
                        ax.add_patch(
                            Polygon(poly, closed=True, fc=SOLID, ec="none", alpha=0.6, zorder=1)
                        )
                    t = np.array([-c.normal[1], c.normal[0]])
                    ax.axline(tuple(c.point), tuple(c.point + t), color="#666666", lw=1.2, zorder=1)
                else:
                    pad = 0.05 * np.maximum(raw_hi - raw_lo, 1e-9)
                    poly3 = _plane_in_box(c.point, c.normal, raw_lo - pad, raw_hi + pad)
                    if len(poly3) >= 3:
                        ax.add_patch(
                            Polygon(poly3 @ self.P.T, closed=True, fc=SOLID, ec="#666666",
                                    alpha=0.45, lw=1.0, zorder=1)
                        )  # fmt: skip
            else:
                if self.d == 1:
                    a, b = float(c.center[0] - c.radius), float(c.center[0] + c.radius)
                    if c.inside:
                        far = (x1 - x0) * 10
                        ax.axvspan(a - far, a, color=SOLID, alpha=0.6, lw=0, zorder=1)
                        ax.axvspan(b, b + far, color=SOLID, alpha=0.6, lw=0, zorder=1)
                    else:
                        ax.axvspan(a, b, color=SOLID, alpha=0.6, lw=0, zorder=1)
                    continue
                center = tuple(self.P @ c.center)
                if c.inside:
                    ax.add_patch(
                        Circle(center, c.radius, fc="none", ec="#666666", lw=1.6, zorder=1)
                    )
                else:
                    ax.add_patch(
                        Circle(
                            center, c.radius, fc=SOLID, ec="#666666", alpha=0.6, lw=1.0, zorder=1
                        )
                    )

    def _draw_triad(self, font: float) -> None:
        """Directions of x, y, z in the corner of an isometric view."""
        ax = self.ax
        origin = np.array([0.08, 0.1])
        for k, name in enumerate("xyz"):
            v = self.P[:, k] * 0.06
            ax.annotate(
                "", xy=tuple(origin + v), xytext=tuple(origin), xycoords="axes fraction",
                arrowprops={"arrowstyle": "->", "color": "#444444", "lw": 1.0},
            )  # fmt: skip
            lx, ly = origin + v * 1.45
            ax.text(float(lx), float(ly), name, transform=ax.transAxes, fontsize=font * 0.85,
                    ha="center", va="center", color="#444444")  # fmt: skip

    def data_to_pixel(self, xy: FloatArray) -> FloatArray:
        """Projected data coordinates (k, 2) -> image pixel coordinates (column, row from top)."""
        disp = self.ax.transData.transform(np.asarray(xy, dtype=float).reshape(-1, 2))
        return np.column_stack([disp[:, 0], self.height - disp[:, 1]])

    def pixel_to_data(self, colrow: FloatArray) -> FloatArray:
        """Image pixel coordinates (k, 2) (column, row from top) -> projected data coordinates."""
        cr = np.asarray(colrow, dtype=float).reshape(-1, 2)
        disp = np.column_stack([cr[:, 0], self.height - cr[:, 1]])
        out: FloatArray = self.ax.transData.inverted().transform(disp)
        return out

    def render(self, x: FloatArray, t: float) -> Frame:
        """Draw positions ``x`` (n, d) at time ``t`` [s]; returns the RGBA image."""
        pts = x @ self.P.T  # (n, 2)
        g = self.geometry
        if self.trail > 0:
            hist = self._history
            hist.append(pts)
            if len(hist) > self.trail + 1:
                hist.pop(0)
            if len(hist) >= 2:
                stack = np.stack(hist)  # (k, n, 2), oldest first
                k = len(hist) - 1
                if self.d == 1:  # a 1-D trail flows downward with age: x(t) as a seismogram
                    stack = stack.copy()
                    stack[..., 1] -= (np.arange(k, -1, -1) / self.trail)[:, None] * 0.9
                segs = np.stack([stack[:-1], stack[1:]], axis=2).reshape(-1, 2, 2)  # (k n, 2, 2)
                # segment j (0 oldest) fades in linearly toward the particle
                alpha = np.repeat((np.arange(k) + 1 + (self.trail - k)) / (self.trail + 1), self.n)
                rgba = np.tile(self.colors, (k, 1))
                rgba[:, 3] *= 0.8 * alpha
                self.trail_lines.set_segments(segs)
                self.trail_lines.set_color(rgba)
            else:
                self.trail_lines.set_segments(np.zeros((0, 2, 2)))
        if len(g.pairs):
            self.spring_lines.set_segments(
                np.stack([pts[g.pairs[:, 0]], pts[g.pairs[:, 1]]], axis=1)
            )
        if g.anchors:
            segs_a = [
                np.stack([np.broadcast_to(self.anchor_pts[a], (len(idx[:ANCHOR_LINES_MAX]), 2)),
                          pts[idx[:ANCHOR_LINES_MAX]]], axis=1)
                for a, (_, idx) in enumerate(g.anchors)
            ]  # fmt: skip
            self.anchor_lines.set_segments(np.concatenate(segs_a))
        if self.toward is not None:
            order = np.argsort(x @ self.toward, kind="stable")  # far to near
            self.scatter.set_offsets(pts[order])
            self.scatter.set_sizes(self.sizes[order])
            self.scatter.set_facecolor(self.colors[order])
        else:
            self.scatter.set_offsets(pts)
        self.stamp.set_text(f"t = {t:.{self.time_digits}f} s")
        self.canvas.restore_region(self.background)
        for a in self.moving:
            self.ax.draw_artist(a)
        rgba = np.asarray(self.canvas.buffer_rgba())
        return Frame(rgba)

    def close(self) -> None:
        self.fig.clear()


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


# -- writing ----------------------------------------------------------------------------------
def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); each side between 64 and 4096 pixels."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise AnimationUsageError(
            f"--size must be WxH in pixels, e.g. 640x480 (got {text!r})"
        ) from None
    if not (MIN_SIZE <= w <= MAX_SIZE and MIN_SIZE <= h <= MAX_SIZE):
        raise AnimationUsageError(
            f"--size {text}: each side must be {MIN_SIZE} to {MAX_SIZE} pixels"
        )
    return w, h


def output_format(out: Path) -> str:
    suffix = out.suffix.lower()
    if suffix == ".gif":
        return "gif"
    if suffix == ".mp4":
        return "mp4"
    raise AnimationUsageError(
        f"{out}: unsupported animation format {suffix or '(none)'!r}; use .gif or .mp4"
    )


def ffmpeg_path() -> str | None:
    return shutil.which("ffmpeg")


@dataclass
class AnimationInfo:
    """What ``animate`` wrote."""

    path: Path
    format: str
    frames: int  # frames drawn
    recorded_frames: int  # frames in the file
    frame_indices: np.ndarray  # (frames,) recorded frame index of each drawn frame
    times: FloatArray  # (frames,) simulated time of each drawn frame, s
    fps: float  # playback rate actually stored
    size: tuple[int, int]
    view: str
    source: Path
    wall_time_s: float
    xlim: tuple[float, float]
    ylim: tuple[float, float]
    axes_pixels: tuple[float, float, float, float]  # left, top, right, bottom in image pixels

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "format": self.format,
            "frames": self.frames,
            "recorded_frames": self.recorded_frames,
            "fps": self.fps,
            "size": list(self.size),
            "view": self.view,
            "source": str(self.source),
            "wall_time_s": self.wall_time_s,
        }


def _time_digits(times: FloatArray) -> int:
    """Decimals that tell consecutive drawn frames apart (at least 2, at most 9)."""
    gaps = np.diff(times)
    gaps = gaps[gaps > 0]
    if not len(gaps):
        return 2
    return int(np.clip(math.ceil(-math.log10(float(gaps.min()))) + 1, 2, 9))


def animate(
    path: str | Path,
    out: str | Path,
    *,
    fps: float = DEFAULT_FPS,
    every: int | None = None,
    max_frames: int = DEFAULT_MAX_FRAMES,
    trail: int = 0,
    size: tuple[int, int] = DEFAULT_SIZE,
    view: str | None = None,
    title: str | None = None,
) -> AnimationInfo:
    """Render the trajectory at ``path`` to ``out`` (``.gif`` or ``.mp4``).

    ``fps``: playback frames per second (GIF: at most 50, stored as whole hundredths of a
    second per frame; the final frame is held for ``FINAL_HOLD_S``). ``every``/``max_frames``:
    see ``select_frames``. ``trail``: fading trail over this many previous drawn frames
    (0 = none). ``size``: (width, height) in pixels. ``view``: ``xy``/``xz``/``yz``/``iso`` for
    3-D runs (default ``iso``); 2-D runs are drawn ``xy``. The output is written to a temporary
    name beside ``out`` and renamed when complete, so a failure leaves no half-written file.

    Raises ``AnimationError`` for an unusable trajectory file and ``AnimationUsageError`` for
    options that cannot be met (including ``.mp4`` without an ``ffmpeg`` on PATH).
    """
    t0 = time.perf_counter()
    out = Path(out)
    fmt = output_format(out)
    if not (fps > 0 and math.isfinite(fps)):
        raise AnimationUsageError(f"--fps must be positive (got {fps})")
    if fmt == "gif" and fps > MAX_GIF_FPS:
        raise AnimationUsageError(
            f"--fps {fps:g} is too fast for a GIF (at most {MAX_GIF_FPS}: GIF frame delays are "
            "whole hundredths of a second); write .mp4 for higher rates"
        )
    if trail < 0:
        raise AnimationUsageError(f"--trail must be 0 or more (got {trail})")
    if every is not None and every < 1:
        raise AnimationUsageError(f"--every must be at least 1 (got {every})")
    if max_frames < 2:
        raise AnimationUsageError(f"--max-frames must be at least 2 (got {max_frames})")
    width, height = size
    if not (MIN_SIZE <= width <= MAX_SIZE and MIN_SIZE <= height <= MAX_SIZE):
        raise AnimationUsageError(f"size must be {MIN_SIZE} to {MAX_SIZE} pixels per side")
    ffmpeg = None
    if fmt == "mp4":
        ffmpeg = ffmpeg_path()
        if ffmpeg is None:
            raise AnimationUsageError(
                f"{out}: writing MP4 needs the ffmpeg program, which is not on PATH; "
                "install ffmpeg or write a .gif"
            )

    with TrajectoryReader(path) as reader:
        if reader.frames == 0:
            raise AnimationError(f"{reader.path}: no frames recorded")
        view = view or default_view(reader.d)
        P, toward = projection(view, reader.d)
        indices = select_frames(reader.frames, every, max_frames)
        times = reader.times(indices)
        lo, hi, raw_lo, raw_hi = run_bounds(reader, P)
        geometry = scene_geometry(reader.resolved_scene, reader.n, reader.d)
        for point, _ in geometry.anchors:
            q = P @ point
            lo, hi = np.minimum(lo, q), np.maximum(hi, q)
        for c in geometry.colliders:
            if isinstance(c, Sphere) and c.inside:
                q = P @ c.center
                lo, hi = np.minimum(lo, q - c.radius), np.maximum(hi, q + c.radius)
        if title is None:
            title = reader.name
            if reader.status not in ("completed", "unknown"):
                title += f" ({reader.status})"
            if reader.partial:
                title += " [partial file]"
            if len(indices) < reader.frames:
                title += f" — {len(indices)} of {reader.frames} frames"
        renderer = Renderer(
            size=(width, height),
            P=P,
            toward_viewer=toward,
            lo=lo,
            hi=hi,
            raw_lo=raw_lo,
            raw_hi=raw_hi,
            mass=reader.mass,
            geometry=geometry,
            view=view,
            title=title,
            trail=trail,
            time_digits=_time_digits(times),
        )
        fb = renderer.canvas.get_width_height()
        if tuple(fb) != (width, height):  # pragma: no cover - guards Matplotlib's rounding
            raise AnimationError(f"internal: canvas is {fb[0]}x{fb[1]}, expected {width}x{height}")

        def frames() -> Iterator[np.ndarray]:
            for i, t in zip(indices, times, strict=True):
                yield renderer.render(reader.frame(int(i)), float(t)).rgba

        tmp = out.with_name(f".{out.name}.{os.getpid()}.partial")
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            if fmt == "gif":
                stored_fps = _write_gif(frames(), tmp, fps, len(indices), renderer.colors)
            else:
                assert ffmpeg is not None
                stored_fps = _write_mp4(frames(), tmp, fps, (width, height), ffmpeg)
            os.replace(tmp, out)
        finally:
            if tmp.exists():
                tmp.unlink()
        bbox = renderer.ax.get_window_extent()
        xlim = tuple(float(v) for v in renderer.ax.get_xlim())
        ylim = tuple(float(v) for v in renderer.ax.get_ylim())
        renderer.close()
        return AnimationInfo(
            path=out,
            format=fmt,
            frames=len(indices),
            recorded_frames=reader.frames,
            frame_indices=indices,
            times=times,
            fps=stored_fps,
            size=(width, height),
            view=view,
            source=reader.path,
            wall_time_s=time.perf_counter() - t0,
            xlim=(xlim[0], xlim[1]),
            ylim=(ylim[0], ylim[1]),
            axes_pixels=(bbox.x0, height - bbox.y1, bbox.x1, height - bbox.y0),
        )


def _palette_probe(first: np.ndarray, colors: FloatArray) -> np.ndarray:
    """The first frame (H, W, 3) with swatches of every particle colour blended over the
    background and over the collider grey at 16 opacities (trails fade through those)."""
    from matplotlib.colors import to_rgb

    uniq = np.unique(np.round(colors[:, :3], 3), axis=0)[:64]  # (c, 3)
    alphas = np.linspace(0.0625, 1.0, 16)[:, None, None]
    grounds = np.array([to_rgb(BACKGROUND), to_rgb(SOLID), to_rgb(SPRING)])[None, :, None, :]
    blend = alphas[..., None] * uniq[None, None] + (1 - alphas[..., None]) * grounds
    swatch = np.round(255 * blend.reshape(-1, 3)).astype(np.uint8)  # (16 * 3 * c, 3)
    cell = np.repeat(swatch, 16, axis=0)  # 16 pixels each, so they weigh in the palette
    w = first.shape[1]
    rows = -(-len(cell) // w)
    pad = np.zeros((rows * w - len(cell), 3), dtype=np.uint8) + 255
    strip = np.concatenate([cell, pad]).reshape(rows, w, 3)
    return np.concatenate([first, strip], axis=0)


def _write_gif(
    frames: Iterator[np.ndarray], path: Path, fps: float, count: int, colors: FloatArray
) -> float:
    """Save a looping GIF; returns the playback rate actually stored (100 / delay in 1/100 s).

    One 256-colour palette (median cut of the first frame plus colour swatches, see
    ``_palette_probe``) serves every frame, mapped without dithering: colours stay put from
    frame to frame, and unchanged pixels keep their indices so Pillow stores small delta frames.
    """
    from PIL import Image

    delay_cs = max(2, round(100.0 / fps))
    durations = [delay_cs * 10] * count
    durations[-1] = max(durations[-1], int(FINAL_HOLD_S * 1000))
    palette: list[Image.Image] = []

    def images() -> Iterator[Image.Image]:
        for rgba in frames:
            rgb = Image.fromarray(np.ascontiguousarray(rgba[..., :3]), "RGB")
            if not palette:
                probe = Image.fromarray(_palette_probe(np.asarray(rgb), colors), "RGB")
                palette.append(
                    probe.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
                )
            yield rgb.quantize(palette=palette[0], dither=Image.Dither.NONE)

    it = images()
    first = next(it)
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=it,
        duration=durations,
        loop=0,
        optimize=False,
        disposal=1,
    )
    return 100.0 / delay_cs


def _write_mp4(
    frames: Iterator[np.ndarray], path: Path, fps: float, size: tuple[int, int], ffmpeg: str
) -> float:
    """Pipe raw RGBA frames to ffmpeg (H.264, yuv420p, dimensions padded to even)."""
    width, height = size
    cmd = [
        ffmpeg, "-hide_banner", "-loglevel", "error", "-y",
        "-f", "rawvideo", "-pix_fmt", "rgba", "-s", f"{width}x{height}", "-r", f"{fps:g}",
        "-i", "-", "-an", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        "-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart",
        "-f", "mp4", str(path),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None
    broken = False
    try:
        for rgba in frames:
            try:
                proc.stdin.write(np.ascontiguousarray(rgba).tobytes())
            except BrokenPipeError:
                broken = True
                break
    finally:
        try:
            proc.stdin.close()
        except BrokenPipeError:
            broken = True
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        rc = proc.wait()
    if rc != 0 or broken:
        last = err.strip().splitlines()[-1] if err.strip() else f"exit status {rc}"
        raise EncoderError(f"ffmpeg failed writing {path.name}: {last}")
    return float(fps)


def describe(info: AnimationInfo) -> str:
    """One line for the CLI."""
    sub = (
        f"{info.frames} of {info.recorded_frames} recorded frames"
        if info.frames < info.recorded_frames
        else f"{info.frames} frames"
    )
    return (
        f"wrote {info.path} ({sub}, {info.fps:g} fps, {info.size[0]}x{info.size[1]}, "
        f"view {info.view}, {info.wall_time_s:.2f} s)"
    )


__all__: Sequence[str] = (
    "AnimationError",
    "AnimationInfo",
    "AnimationUsageError",
    "EncoderError",
    "TrajectoryReader",
    "animate",
    "parse_size",
    "scene_geometry",
    "select_frames",
)
