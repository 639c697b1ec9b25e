"""Wall-time measurement: the median of repeats, with enough repeats for short runs."""

from __future__ import annotations

import statistics
from collections.abc import Callable

MIN_TOTAL_S = 0.5  # repeat short runs until their total reaches this ...
MAX_REPEATS = 25  # ... but never more often than this


def median_time(
    run_once: Callable[[], float],
    *,
    first: float | None = None,
    repeats: int | None = None,
    min_total_s: float = MIN_TOTAL_S,
    max_repeats: int = MAX_REPEATS,
) -> tuple[float, int]:
    """Median of the times ``run_once()`` reports (s), and how many runs it took.

    ``first`` is a time already measured (it counts as a run). With ``repeats`` given, exactly
    that many runs; otherwise runs are repeated until they add up to ``min_total_s`` (so a
    1 ms run is timed 25 times and a 2 s run once), at most ``max_repeats`` times.
    """
    times = [] if first is None else [first]
    if repeats is not None:
        while len(times) < max(1, repeats):
            times.append(run_once())
    else:
        if not times:
            times.append(run_once())
        while len(times) < max_repeats and sum(times) < min_total_s:
            times.append(run_once())
    return statistics.median(times), len(times)
