"""Animations of recorded runs, rendered off-screen from the trajectory file (never the engine).

``animate(path, out)`` reads an H5MD trajectory (finished, or the ``.partial`` file of a run that
was stopped or is still going), picks the frames to draw, and writes an animated GIF (Pillow) or an
MP4 (an ``ffmpeg`` binary on PATH, fed raw RGBA frames through a pipe).

What is drawn, per frame:

* particles as discs whose area grows like m^(2/3) (spheres of one density: diameter ∝ m^(1/3));
* optional fading trails: each particle's positions at the last ``trail`` *drawn* frames (in
  1-D runs the trail runs downward with age, so it draws x(t) like a seismogram);
* what the run's forces and colliders declared (:mod:`particlesim.drawing`, stored in the file
  as ``parameters/particlesim/drawables``): links between particles (springs), a ``+`` at a
  fixed point with a thin line to each particle it holds (anchors), walls with their solid side
  shaded (planes; a two-sided one as a plain line or sheet), balls as a disc or, for containers,
  an outline (spheres);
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

Modules, one job each: :mod:`.reading` (frames from the file, through the one trajectory
reader of :mod:`particlesim.output.h5md`), :mod:`.geometry` (frames to draw, projection, bounds,
shapes), :mod:`.rendering` (Matplotlib, one frame at a time), :mod:`.encoding` (GIF, MP4) and
:mod:`.pipeline` (``animate``, which runs them in that order).
"""

from __future__ import annotations

from particlesim.output.animation.encoding import parse_size
from particlesim.output.animation.errors import AnimationError, AnimationUsageError, EncoderError
from particlesim.output.animation.geometry import scene_geometry, select_frames
from particlesim.output.animation.pipeline import (
    DEFAULT_FPS,
    DEFAULT_MAX_FRAMES,
    DEFAULT_SIZE,
    AnimationInfo,
    animate,
    describe,
)
from particlesim.output.animation.reading import TrajectoryReader

__all__ = [
    "DEFAULT_FPS",
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_SIZE",
    "AnimationError",
    "AnimationInfo",
    "AnimationUsageError",
    "EncoderError",
    "TrajectoryReader",
    "animate",
    "describe",
    "parse_size",
    "scene_geometry",
    "select_frames",
]
