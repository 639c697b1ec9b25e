"""The compiled form of an effect: which plain-Python law functions, with which parameters.

An effect (a force in :mod:`particlesim.forces`, a collider in :mod:`particlesim.colliders`)
states its law once, as plain Python functions at module level in its own file: scalar
arithmetic and loops, ``math`` only, no numba. Its ``law()`` method returns one of the records
below, and :mod:`particlesim.fast` compiles and fuses the laws of a scene into one generated
kernel (see /work/coord/KERNELS.md and :mod:`particlesim.fast.generate`). The same functions run
as Python when called directly (the debugging path); the numpy ``accumulate`` / ``apply``
methods stay the readable reference that ``--engine numpy`` runs and the tests compare against.

Vectors always have three components in a law (``x0, x1, x2``): lower-dimensional scenes pass
0.0 for the missing ones (:func:`pad3` for parameters).

Nothing here imports numba or :mod:`particlesim.fast`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from particlesim.state import FloatArray

IntArray = np.ndarray
# A law parameter: a float, or an (n,) float64 array that the kernel reads at the particle.
Param = Any


def pad3(vec: Sequence[float] | FloatArray) -> tuple[float, float, float]:
    """A vector of 1 to 3 components as three floats, padded with 0.0."""
    vals = [float(c) for c in np.asarray(vec, dtype=np.float64).reshape(-1)]
    if not 1 <= len(vals) <= 3:
        raise ValueError(f"a law vector has 1 to 3 components, got {len(vals)}")
    return (vals + [0.0, 0.0])[:3]  # type: ignore[return-value]


@dataclass(frozen=True)
class PointLaw:
    """A force acting on each particle alone (fields, drags, wind, vortex, anchors).

    ``force(x0, x1, x2, v0, v1, v2, m, *params) -> (f0, f1, f2, pnc)``: the force (N) on one
    particle and the power (W) of its non-conservative part. ``potential(x0, x1, x2, m,
    *params) -> U`` (J) where the force has one. ``particles``: the selection (None: all).
    """

    force: Callable[..., tuple[float, float, float, float]]
    params: tuple[Param, ...]
    potential: Callable[..., float] | None = None
    particles: IntArray | None = None


@dataclass(frozen=True)
class PairLaw:
    """Softened central pairs between receivers and sources (nbody, coulomb).

    ``row(xi0, xi1, xi2, sx0, sx1, sx2, ss, lo, hi, eps2) -> (a0, a1, a2, phi)`` sums over the
    sources lo .. hi-1 (their positions sx*, strengths ss, contiguous): a = sum_j ss_j g(r_ij)
    (x_j - x_i), phi = sum_j ss_j phi(r_ij). The force on receiver i is c s_i a_i; the pairs'
    potential is -c sum over unordered pairs of s_i s_j phi(r_ij).
    """

    row: Callable[..., tuple[float, float, float, float]]
    c: float
    s: FloatArray  # (n,) strengths (masses, charges)
    eps2: float
    receivers: IntArray | None = None
    sources: IntArray | None = None
    potential_row: Callable[..., float] | None = None  # row with per-source weights (energy)
    # ``sym_row(xi0, xi1, xi2, si, sx0, sx1, sx2, ss, acc0, acc1, acc2, accp, lo, hi, eps2)``:
    # ``row`` plus each pair's reaction on its source (Newton's third law) added into the
    # source's sums acc*[j]; lets all-pairs scenes visit each unordered pair once
    sym_row: Callable[..., tuple[float, float, float, float]] | None = None


@dataclass(frozen=True)
class ArrayLaw:
    """Any other coupled law (springs), on whole (d, n) stage arrays.

    ``force(x, v, out, *params) -> pnc`` ADDS the forces (N) into out (d, n) and returns the
    non-conservative power (W); ``potential(x, *params) -> U`` (J).
    """

    force: Callable[..., float]
    params: tuple[Param, ...]
    potential: Callable[..., float] | None = None


@dataclass(frozen=True)
class PostLaw:
    """A post-step effect per particle (a collider), applied after every accepted step.

    ``candidate(a0, a1, a2, b0, b1, b2, *params) -> bool``: cheap test on the step's start (a)
    and end (b) positions. ``respond(x00, x01, x02, v00, v01, v02, x10, x11, x12, v10, v11, v12,
    h, m, *params) -> (x10, x11, x12, v10, v11, v12, hits, dissipated)``: the corrected end
    state of a candidate, its impacts (0/1) and the mechanical energy removed (J).
    """

    candidate: Callable[..., bool]
    respond: Callable[..., tuple[float, float, float, float, float, float, int, float]]
    params: tuple[Param, ...]
    particles: IntArray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


Law = PointLaw | PairLaw | ArrayLaw
