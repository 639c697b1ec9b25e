"""Cost of the crash-safe trajectory writer (SWMR mode + a commit count after each flush).

Writes the same frames with ``TrajectoryWriter(crash_safe=True)`` (what ``particlesim run``
uses) and with ``crash_safe=False`` (plain HDF5 writing: a SIGKILLed file may not open), for
several particle counts and flush block sizes, and prints the best of a few repetitions of each,
in microseconds per frame, with their same-run ratio.

    python benchmarks/writer_crash_safety.py      # about half a minute
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from particlesim.output.h5md import TrajectoryWriter

REPEATS = 3


def write(folder: Path, n: int, frames: int, block: int | None, crash_safe: bool) -> float:
    """Seconds to record and close ``frames`` frames of n particles in 3-D."""
    y = np.random.default_rng(0).normal(size=(2, 3, n))
    path = folder / f"t{n}_{block}_{crash_safe}.h5"
    start = time.perf_counter()
    w = TrajectoryWriter(path, n=n, d=3, masses=np.ones(n), energy=lambda y: (0.0, 0.0),
                         parameters={"name": "bench"}, flush_frames=block,
                         crash_safe=crash_safe)  # fmt: skip
    for k in range(frames):
        w.record(k, 0.001 * k, y)
    w.close("completed")
    elapsed = time.perf_counter() - start
    path.unlink()
    return elapsed


def main() -> None:
    cases = [(1, 20000, None), (1, 20000, 64), (100, 10000, None), (100, 10000, 64),
             (10000, 400, None), (10000, 400, 16)]  # fmt: skip
    print(f"{'n':>6} {'frames':>7} {'block':>6} {'plain µs/frame':>15} {'safe µs/frame':>14} "
          f"{'safe/plain':>10}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for n, frames, block in cases:
            best = {True: float("inf"), False: float("inf")}
            for _ in range(REPEATS):
                for safe in (False, True):  # interleaved, so machine load hits both alike
                    best[safe] = min(best[safe], write(folder, n, frames, block, safe))
            plain, safe = (1e6 * best[m] / frames for m in (False, True))
            shown = block if block is not None else "auto"
            print(f"{n:>6} {frames:>7} {shown:>6} {plain:>15.2f} {safe:>14.2f} "
                  f"{safe / plain:>10.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
