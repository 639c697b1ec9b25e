"""numba's thread count for the compiled kernels: one place that clamps and sets it."""

from __future__ import annotations


def use_threads(count: int) -> int:
    """Let numba's parallel kernels use ``count`` threads (at most what numba has, at least
    one); returns the number set."""
    import numba

    used = max(1, min(int(count), int(numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    numba.set_num_threads(used)
    return used
