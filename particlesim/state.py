"""Particle state and its one flat layout.

The state of n particles in d dimensions is stored in a single contiguous buffer ``y`` of
shape ``(2, d, n)``: ``y[0]`` holds positions and ``y[1]`` velocities, *coordinate-major*
(one row per coordinate). Solvers see ``y`` as one flat vector (``y.reshape(-1)``, a view);
forces see the ``(d, n)`` rows, which keeps the inner loops long and contiguous (numpy's fast
path, and what a compiled SIMD kernel wants). Users see the familiar ``(n, d)`` arrays through
:attr:`State.x` and :attr:`State.v`, which are transposed views, not copies.

This module is the only place that knows the packed layout: everything else converts between
``(x, v)`` and the buffer with :func:`pack` / :func:`pack_rows` and takes its parts with
:func:`positions` / :func:`velocities` (``(n, d)``) or :func:`position_rows` /
:func:`velocity_rows` (``(d, n)``), or both at once with :func:`split_rows`; each accepts a
leading batch axis (a series of states). Per-particle reductions over every component go through
:func:`components` (``(2 d, n)``) and :func:`finite_particles`. A series of states is named
``ys`` (``(k, 2, d, n)``); ``ys[0]`` is its first state, not its positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def pack(x: FloatArray, v: FloatArray) -> FloatArray:
    """Build the ``(2, d, n)`` buffer from positions and velocities of shape ``(n, d)``."""
    x = np.asarray(x, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if x.ndim != 2 or x.shape != v.shape:
        raise ValueError(f"positions {x.shape} and velocities {v.shape} must both be (n, d)")
    y = np.empty((2, x.shape[1], x.shape[0]), dtype=np.float64)
    y[0] = x.T
    y[1] = v.T
    return y


def pack_rows(x_rows: FloatArray, v_rows: FloatArray) -> FloatArray:
    """Build the ``(..., 2, d, n)`` buffer(s) from coordinate-major rows ``(..., d, n)`` (a
    copy; a leading batch axis stays in front)."""
    x_rows, v_rows = np.broadcast_arrays(
        np.asarray(x_rows, np.float64), np.asarray(v_rows, np.float64)
    )
    return np.stack([x_rows, v_rows], axis=-3)


def position_rows(y: FloatArray) -> FloatArray:
    """Positions, coordinate-major ``(..., d, n)`` (a view) of ``(..., 2, d, n)`` buffers: what
    forces take."""
    return y[..., 0, :, :]


def velocity_rows(y: FloatArray) -> FloatArray:
    """Velocities, coordinate-major ``(..., d, n)`` (a view) of ``(..., 2, d, n)`` buffers."""
    return y[..., 1, :, :]


def split_rows(y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(position_rows(y), velocity_rows(y))``: both coordinate-major ``(..., d, n)`` views
    (writing into them writes ``y``)."""
    return y[..., 0, :, :], y[..., 1, :, :]


def rowdot(a: FloatArray, b: FloatArray) -> np.ndarray:
    """Column-wise dot products (K,) of a (d, K) with b (d, K) or (d,), added in coordinate order
    (as the per-particle law does: numpy's einsum changes its order with K, so it would make the
    reference's round-off depend on how many particles are candidates)."""
    bb = b if b.ndim == 2 else b[:, None]
    out = a[0] * bb[0]
    for c in range(1, a.shape[0]):
        out = out + a[c] * bb[c]
    return np.asarray(out)


def shape_of(y: FloatArray) -> tuple[int, int]:
    """``(d, n)``: dimension and particle count of a ``(..., 2, d, n)`` buffer."""
    return int(y.shape[-2]), int(y.shape[-1])


def components(y: FloatArray) -> FloatArray:
    """Every component of each particle as one column: ``(2 d, n)`` (a view of a contiguous
    ``(2, d, n)`` buffer), so that ``reduce(axis=0)`` gives one value per particle."""
    return y.reshape(-1, y.shape[-1])


def finite_particles(y: FloatArray) -> NDArray[np.bool_]:
    """``(n,)``: True where every position and velocity component of the particle is finite."""
    return np.asarray(np.isfinite(components(y)).all(axis=0))


def positions(y: FloatArray) -> FloatArray:
    """Positions ``(..., n, d)`` (a view) of ``(..., 2, d, n)`` buffers: what users and files
    see."""
    return np.swapaxes(y[..., 0, :, :], -1, -2)


def velocities(y: FloatArray) -> FloatArray:
    """Velocities ``(..., n, d)`` (a view) of ``(..., 2, d, n)`` buffers."""
    return np.swapaxes(y[..., 1, :, :], -1, -2)


@dataclass
class State:
    """Positions and velocities (n, d), masses (n,), time t (s).

    ``y`` is the packed ``(2, d, n)`` buffer; ``x`` and ``v`` are views into it.
    """

    y: FloatArray
    m: FloatArray
    t: float = 0.0

    @classmethod
    def from_arrays(cls, x: FloatArray, v: FloatArray, m: FloatArray, t: float = 0.0) -> State:
        m = np.ascontiguousarray(m, dtype=np.float64)
        y = pack(x, v)
        if m.shape != (y.shape[2],):
            raise ValueError(f"masses {m.shape} do not match {y.shape[2]} particles")
        return cls(y=y, m=m, t=float(t))

    @property
    def n(self) -> int:
        return int(self.y.shape[2])

    @property
    def d(self) -> int:
        return int(self.y.shape[1])

    @property
    def x(self) -> FloatArray:
        return positions(self.y)

    @property
    def v(self) -> FloatArray:
        return velocities(self.y)

    def copy(self) -> State:
        return State(y=self.y.copy(), m=self.m.copy(), t=self.t)
