"""``animate``: read, lay out, render and encode a recorded run (see the package docstring)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from particlesim.output.animation.encoding import (
    MAX_GIF_FPS,
    MAX_SIZE,
    MIN_SIZE,
    _write_gif,
    _write_mp4,
    ffmpeg_path,
    output_format,
)
from particlesim.output.animation.errors import AnimationError, AnimationUsageError
from particlesim.output.animation.geometry import (
    DEFAULT_MAX_FRAMES,
    Sphere,
    default_view,
    projection,
    run_bounds,
    scene_geometry,
    select_frames,
)
from particlesim.output.animation.reading import TrajectoryReader
from particlesim.output.animation.rendering import Renderer
from particlesim.state import FloatArray

DEFAULT_FPS = 25
DEFAULT_SIZE = (640, 480)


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
                'install ffmpeg or particlesim\'s video extra (pip install "particlesim[video]"), '
                "or write a .gif"
            )

    with TrajectoryReader(path) as reader:
        if reader.frames == 0:
            raise AnimationError(f"{reader.path}: no frames recorded")
        view = view or default_view(reader.d)
        P, toward = projection(view, reader.d)
        indices = select_frames(reader.frames, every, max_frames)
        times = reader.times(indices)
        lo, hi, raw_lo, raw_hi = run_bounds(reader, P)
        geometry = scene_geometry(reader.drawables)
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
