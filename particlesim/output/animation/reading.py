"""Frame-at-a-time reading of a trajectory, through :mod:`particlesim.output.h5md`'s reader.

The file is opened by :func:`~particlesim.output.h5md.open_h5` (which also opens a ``.partial``
file a killed writer left) and its usable frame count is
:func:`~particlesim.output.h5md.committed_frames`, the same as every other reader of the file
(plots, ``inspect``, ``run --from``): frames that were never committed are never drawn.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from particlesim.drawing import Drawable, from_json
from particlesim.output.animation.errors import AnimationError
from particlesim.output.h5md import (
    TrajectoryFileError,
    committed_frames,
    open_h5,
    read_parameters,
)
from particlesim.state import FloatArray

_CHUNK_BYTES = 4 << 20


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

    Works on a finished file and on a ``.partial`` one (an interrupted, failed or killed run,
    or one still being written): the usable frame count ``frames`` is
    :func:`~particlesim.output.h5md.committed_frames`, the frames the writer declared complete
    (capped by every dataset's length). Errors opening the file are :class:`AnimationError`
    with :func:`~particlesim.output.h5md.open_h5`'s message.
    """

    def __init__(self, path: str | Path):
        self.path = resolve_trajectory(path)
        self.partial = self.path.name.endswith(".partial")
        self._stack = ExitStack()
        try:
            self.file: h5py.File = self._stack.enter_context(open_h5(self.path))
            self._load_metadata()
        except TrajectoryFileError as exc:
            self._stack.close()
            raise AnimationError(str(exc)) from None
        except BaseException:
            self._stack.close()
            raise

    def _load_metadata(self) -> None:
        f = self.file
        pos = f["particles/all/position"]
        self.positions: h5py.Dataset = pos["value"]
        if self.positions.ndim != 3 or self.positions.shape[2] not in (1, 2, 3):
            raise AnimationError(
                f"{self.path}: particles/all/position/value has shape {self.positions.shape}, "
                "expected (frames, n, d) with d = 1, 2 or 3"
            )
        _, self.n, self.d = (int(s) for s in self.positions.shape)
        self.frames = committed_frames(f)
        self._time: h5py.Dataset = pos["time"]
        if "particles/all/mass" in f:
            self.mass: FloatArray = np.asarray(f["particles/all/mass"][()], dtype=np.float64)
        else:
            self.mass = np.ones(self.n)
        params = read_parameters(f)
        self.parameters: dict[str, Any] = params
        self.name = str(params.get("name", "") or self.path.name.split(".")[0])
        self.status = str(params.get("status", "unknown"))
        # what the run's effects asked to be drawn (particlesim.drawing); unknown shapes and
        # entries that do not fit this file are skipped
        raw = params.get("drawables")
        try:
            stored = json.loads(raw) if isinstance(raw, str) else None
        except ValueError:
            stored = None
        self.drawables: list[Drawable] = from_json(stored, self.n, self.d)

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

    def chunks(self, chunk_bytes: int | None = None) -> Iterator[FloatArray]:
        """All committed positions, ``(k, n, d)`` blocks of about ``chunk_bytes`` each
        (default :data:`_CHUNK_BYTES`)."""
        frame_bytes = max(1, self.n * self.d * 8)
        k = max(1, (chunk_bytes or _CHUNK_BYTES) // frame_bytes)
        stored = self.positions.chunks[0] if self.positions.chunks else 1
        if k > stored:
            k -= k % stored  # whole stored chunks per read
        for start in range(0, self.frames, k):
            yield np.asarray(self.positions[start : min(start + k, self.frames)], dtype=np.float64)

    def close(self) -> None:
        self._stack.close()

    def __enter__(self) -> TrajectoryReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
