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


def median_times(
    run_once: Callable[[], tuple[float, float]],
    *,
    first: tuple[float, float] | None = None,
    repeats: int | None = None,
    min_total_s: float = MIN_TOTAL_S,
    max_repeats: int = MAX_REPEATS,
) -> tuple[float, float, int]:
    """Like :func:`median_time` for runs that report (wall, cpu) seconds: the median wall time,
    the median CPU time of this process, and the number of runs (repeated by wall time).

    The CPU time is what the stepping cost the processor: on a shared machine a run longer than
    a scheduler time slice (a few ms) also waits for other processes, which its wall time counts
    and its CPU time does not (with several threads, the CPU time adds theirs up)."""
    pairs: list[tuple[float, float]] = [] if first is None else [first]

    def once() -> float:
        pairs.append(run_once())
        return pairs[-1][0]

    _, count = median_time(
        once,
        first=None if first is None else first[0],
        repeats=repeats,
        min_total_s=min_total_s,
        max_repeats=max_repeats,
    )
    return (
        statistics.median(p[0] for p in pairs),
        statistics.median(p[1] for p in pairs),
        count,
    )
