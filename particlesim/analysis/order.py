"""Observed order of convergence, fitted on the asymptotic range only.

Given errors e_i at step sizes h_i (largest first), the points are sorted into roles:

* **round-off floor**: the error is within a few ulps of the solution, ``ULP_FACTOR * eps *
  sqrt(steps) * scale`` (random-walk accumulation of rounding errors), or it has stopped falling (local slope below 0.5 from the previous
  point: halving h gains less than a factor 2^0.5) while it is already at the size round-off
  can explain, ``ROUNDOFF_FACTOR * eps * steps * scale`` (Higham, *Accuracy and Stability of
  Numerical Algorithms*, 3.1: rounding errors accumulate at most linearly in the number of
  operations). From that point on every finer point is on the floor, and so is any coarser point
  whose error is within ``FLOOR_MARGIN`` of the floor level (round-off still bends it).
* **reference-limited**: the error is within ``REFERENCE_MARGIN`` of the reference's own
  estimated error, so it measures the reference, not the solver.
* **asymptotic**: the longest run of consecutive halvings whose local slopes
  log(e_i / e_{i+1}) / log(h_i / h_{i+1}) all agree with their median to within
  0.1 + 0.05 |median| (ties: the tighter run, then the finer). Coarser points are **pre-asymptotic**, finer ones
  that do not follow the trend (but are above the floor) are **off-trend**.
* **diverged**: no finite error.

The observed order is the least-squares slope of log e against log h over the asymptotic points
(as in Roache, *Verification and Validation in Computational Science and Engineering*, 5.4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

EPS = float(np.finfo(np.float64).eps)
ROUNDOFF_FACTOR = 1.0e3
ULP_FACTOR = 10.0
FLAT_SLOPE = 0.5
FLOOR_MARGIN = 10.0
REFERENCE_MARGIN = 10.0

ASYMPTOTIC = "asymptotic"
PRE_ASYMPTOTIC = "pre-asymptotic"
OFF_TREND = "off-trend"
FLOOR = "round-off floor"
REFERENCE_LIMITED = "reference-limited"
DIVERGED = "diverged"


@dataclass
class OrderFit:
    """The fit and the role of every point (same order as the input)."""

    order: float | None
    roles: list[str]
    best_index: int | None  # the point of smallest error
    note: str = ""
    floor_level: float | None = None  # typical error on the floor, when one was found
    exact: bool = False  # every error is at round-off level
    fitted: list[int] = field(default_factory=list)  # indices used in the fit

    @property
    def fit_range(self) -> tuple[int, int] | None:
        return (self.fitted[0], self.fitted[-1]) if self.fitted else None


def slope(h1: float, e1: float, h2: float, e2: float) -> float:
    """Local order between two points: log(e1/e2) / log(h1/h2)."""
    return math.log(e1 / e2) / math.log(h1 / h2)


def _tolerance(median: float) -> float:
    return 0.1 + 0.05 * abs(median)


def _best_window(slopes: Sequence[float]) -> tuple[int, int]:
    """[start, stop) of the longest run of mutually consistent slopes.

    Ties go to the tighter run (smaller spread of its slopes), then to the finer one.
    """
    best = (len(slopes) - 1, len(slopes))
    best_key = (1, 0.0, len(slopes))
    for a in range(len(slopes)):
        for b in range(a + 1, len(slopes) + 1):
            window = slopes[a:b]
            med = float(np.median(window))
            if all(abs(s - med) <= _tolerance(med) for s in window):
                key = (b - a, -(max(window) - min(window)), b)
                if key > best_key:
                    best, best_key = (a, b), key
    return best


def fit_order(
    h: Sequence[float],
    error: Sequence[float | None],
    *,
    steps: Sequence[int] | None = None,
    scale: float = 1.0,
    reference_error: Sequence[float | None] | None = None,
) -> OrderFit:
    """Fit the observed order of ``error`` (>= 0, None/inf for a failed run) against ``h``.

    ``steps`` (per point) and ``scale`` (the size of the solution, in the error's unit) set the
    round-off threshold; ``reference_error`` (per point) is the reference's own error estimate.
    """
    n = len(h)
    hs = [float(x) for x in h]
    es = [float(x) if x is not None else math.inf for x in error]
    nsteps = list(steps) if steps is not None else [1] * n
    scale = scale if scale > 0 and math.isfinite(scale) else 1.0
    roles = ["" for _ in range(n)]
    valid = [i for i in range(n) if math.isfinite(es[i]) and es[i] >= 0]
    for i in range(n):
        if i not in valid:
            roles[i] = DIVERGED
    if not valid:
        return OrderFit(None, roles, None, "no step size gave a finite error")
    best = min(valid, key=lambda i: es[i])

    def roundoff(i: int) -> float:
        return ROUNDOFF_FACTOR * EPS * max(1, nsteps[i]) * scale

    # --- round-off floor -------------------------------------------------------------------
    if all(es[i] <= roundoff(i) for i in valid):
        for i in valid:
            roles[i] = FLOOR
        return OrderFit(
            None,
            roles,
            best,
            "every error is at round-off level: the method is exact for this problem, or the "
            "steps are too small to show its truncation error (try a larger --h0)",
            floor_level=float(np.median([es[i] for i in valid])),
            exact=True,
        )
    floor_start = None
    for pos, i in enumerate(valid):
        if es[i] <= ULP_FACTOR * EPS * math.sqrt(max(1, nsteps[i])) * scale:
            floor_start = pos
            break
    for prev, cur in zip(valid, valid[1:], strict=False):
        if floor_start is not None and valid.index(cur) >= floor_start:
            break
        if es[cur] == 0 or (
            es[cur] <= roundoff(cur)
            and (es[prev] == 0 or slope(hs[prev], es[prev], hs[cur], es[cur]) < FLAT_SLOPE)
        ):
            floor_start = valid.index(cur)
            break
    floor_level = None
    if floor_start is not None:
        on_floor = valid[floor_start:]
        floor_level = float(np.median([es[i] for i in on_floor]))
        for i in on_floor:
            roles[i] = FLOOR
        for i in valid[:floor_start]:
            if es[i] < FLOOR_MARGIN * floor_level:
                roles[i] = FLOOR
    # --- reference-limited -----------------------------------------------------------------
    if reference_error is not None:
        for i in valid:
            r = reference_error[i]
            if not roles[i] and r is not None and es[i] < REFERENCE_MARGIN * r:
                roles[i] = REFERENCE_LIMITED
    cand = [i for i in valid if not roles[i] and es[i] > 0]
    if len(cand) < 2:
        for i in cand:
            roles[i] = PRE_ASYMPTOTIC
        return OrderFit(
            None,
            roles,
            best,
            "fewer than two step sizes above the round-off floor / reference error: "
            "use larger steps or more levels",
            floor_level=floor_level,
        )
    slopes = [slope(hs[a], es[a], hs[b], es[b]) for a, b in zip(cand, cand[1:], strict=False)]
    a, b = _best_window(slopes)
    fitted = cand[a : b + 1]
    for i in cand:
        roles[i] = ASYMPTOTIC if i in fitted else (PRE_ASYMPTOTIC if i < fitted[0] else OFF_TREND)
    coef = np.polyfit(np.log([hs[i] for i in fitted]), np.log([es[i] for i in fitted]), 1)
    order = float(coef[0])
    notes = []
    if len(fitted) == 2 and len(cand) > 2:
        notes.append(
            "no two consecutive halvings agree: fitted on the two finest consistent points"
        )
    elif len(fitted) == 2:
        notes.append("only two points in the fit")
    if order < FLAT_SLOPE:
        notes.append(
            "the error does not fall as h shrinks (unstable or pre-asymptotic at every h?)"
        )
    if floor_start is not None:
        notes.append(f"round-off floor near {floor_level:.1e}")
    return OrderFit(order, roles, best, "; ".join(notes), floor_level=floor_level, fitted=fitted)
