"""Shared helpers: interleaved timing with medians, optional peers, table printing, the
streaming bandwidth.

:func:`interleaved` times CPU seconds of this process (``time.process_time``): the benchmark
machine is shared, and CPU time does not count the moments another process holds the core.
:func:`wall_interleaved` times wall seconds, for multi-threaded kernels (whose CPU time adds
the threads up). Variants of one comparison run in the same process, interleaved round by
round, and are compared by the ratio of their medians.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from collections.abc import Callable
from pathlib import Path


def have(module: str) -> bool:
    """Whether an optional peer (scipy, rebound) is installed."""
    return importlib.util.find_spec(module) is not None


def cpu_time(fn: Callable[[], object]) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def interleaved(variants: dict[str, Callable[[], object]], rounds: int) -> dict[str, float]:
    """Median CPU time of each variant over ``rounds`` rounds, the variants taking turns."""
    for fn in variants.values():  # warm-up (compilation, caches)
        fn()
    samples: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            samples[name].append(cpu_time(fn))
    return {name: statistics.median(ts) for name, ts in samples.items()}


def table(title: str, headers: list[str], rows: list[list[object]]) -> str:
    """A Markdown table (also readable in a terminal)."""

    def fmt(x: object) -> str:
        if isinstance(x, float):
            return f"{x:.3g}"
        return str(x)

    lines = [f"### {title}", "", "| " + " | ".join(headers) + " |"]
    lines.append("|" + "---|" * len(headers))
    lines += ["| " + " | ".join(fmt(x) for x in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def ratio(t: float, ref: float | None, missing: str = "n/a") -> str:
    """``t / ref`` to three decimals, or ``missing`` where the reference was not measured."""
    return f"{t / ref:.3f}" if ref else missing


def report(title: str, headers: list[str], rows: list[list[object]]) -> str:
    """Print :func:`table` and return it (what each benchmark's ``run`` returns)."""
    out = table(title, headers, rows)
    print(out)
    return out


def main(
    run: Callable[[bool], object],
    description: str | None,
    smoke_help: str = "tiny sizes (what the tests run)",
) -> None:
    """Command line of a benchmark script: ``[--smoke]`` -> ``run(smoke)``."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--smoke", action="store_true", help=smoke_help)
    run(p.parse_args().smoke)


def make_stepper(setup, t_end=None, h=None, *, compiled: bool, **options):  # type: ignore[no-untyped-def]
    """A stepper for ``setup`` (to ``t_end`` with step ``h``, by default the scene's) on the
    compiled engine or the numpy one, through the implementation chooser; ``options`` on top of
    the scene's solver options. A compiled stepper the chooser cannot make (numba missing, an
    effect without a compiled law) is an error, not a numpy row labelled compiled."""
    from particlesim.implementation import Engine
    from particlesim.implementation import make_stepper as choose

    st, impl = choose(
        setup.solver,
        setup.system,
        setup.state.y,
        setup.state.t,
        setup.state.t + setup.duration if t_end is None else t_end,
        setup.h if h is None else h,
        {**setup.solver_options, **options},
        engine=Engine.COMPILED if compiled else Engine.NUMPY,
        threads=setup.threads,
    )
    return expect_engine(st, impl, compiled)


def expect_engine(st, impl, compiled: bool):  # type: ignore[no-untyped-def]
    """``st`` when the chooser's ``impl`` ran the engine asked for; SystemExit otherwise."""
    from particlesim.implementation import Engine

    if compiled and impl.engine is not Engine.COMPILED:
        raise SystemExit(f"the compiled engine cannot run this benchmark here: {impl.note}")
    return st


ROOT = Path(__file__).resolve().parents[1]
STREAM_BYTES = 256 << 20  # arrays at least this large: no cache holds them


def wall_time(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def wall_interleaved(variants: dict[str, Callable[[], object]], rounds: int) -> dict[str, float]:
    """Median wall time of each variant over ``rounds`` rounds, the variants taking turns
    (multi-threaded kernels: their CPU time would add the threads up)."""
    for fn in variants.values():  # warm-up (compilation, caches, first touch)
        fn()
    samples: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            samples[name].append(wall_time(fn))
    return {name: statistics.median(ts) for name, ts in samples.items()}


def streaming_bandwidth(
    *, smoke: bool = False, rounds: int = 7, threads: int | None = None
) -> tuple[list[tuple[str, float]], float, int]:
    """The machine's streaming bandwidth, measured now: ([(variant, bytes/s)], the best, the
    threads of the compiled copy). Arrays of at least 256 MB each (8 MB with ``smoke``):
    a numpy copy (16 B moved per element), a numpy triad b = a + s c (two passes, 40 B) and a compiled
    parallel copy on ``threads`` threads (default: what the compiled engine uses), counting
    the bytes the operation names (no write-allocate traffic)."""
    import numba
    import numpy as np

    from particlesim.implementation import resolve_threads

    size = (8 << 20 if smoke else STREAM_BYTES) // 8
    a = np.random.default_rng(0).random(size)
    b = np.empty_like(a)
    c = np.random.default_rng(1).random(size)
    count = min(resolve_threads(threads), int(numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(count)

    @numba.njit(parallel=True, cache=False)
    def parallel_copy(src, dst):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
        for i in numba.prange(src.shape[0]):
            dst[i] = src[i]

    def triad() -> None:
        np.multiply(c, 1.5, out=b)
        np.add(b, a, out=b)

    med = wall_interleaved(
        {
            "numpy copy (1 thread)": lambda: np.copyto(b, a),
            "numpy triad (1 thread)": triad,
            f"compiled copy ({count} threads)": lambda: parallel_copy(a, b),
        },
        rounds,
    )
    # the numpy triad is two passes: b = s c (16 B), then b += a (24 B)
    moved = {"numpy copy (1 thread)": 16, "numpy triad (1 thread)": 40}
    rows = [
        (f"{k}, {size * 8 >> 20} MB arrays", moved.get(k, 16) * size / t) for k, t in med.items()
    ]
    return rows, max(r[1] for r in rows), count
