"""Honest timing in a convergence study: one implementation for every row, and halving h
costs about twice the time at every level that runs longer than a few milliseconds.

Runs ``particlesim convergence configs/kepler_orbit.yaml`` (rk4 and verlet, 10 levels: 256 to
131072 steps) through the library and prints, per level, the engine, the wall and CPU time of
the stepping and their ratio to the level before. Target: every ratio of a level above 5 ms
within 1.6-2.5 (CPU time; the wall time also counts other processes' time slices on a shared
machine). ``python -m benchmarks.bench_convergence_timing [--smoke]``.
"""

from __future__ import annotations

from typing import Any

from benchmarks._common import ROOT, main, report
from particlesim.analysis.convergence import measure
from particlesim.build import load

LONG_S = 5e-3


def run(smoke: bool = False) -> str:
    setup = load(str(ROOT / "configs" / "kepler_orbit.yaml"))
    result = measure(
        setup, ["rk4", "verlet"], levels=4 if smoke else 10, repeats=1 if smoke else None
    )
    rows: list[list[Any]] = []
    verdicts = []
    for s in result.solvers:
        prev = None
        for r in s.rows:
            cpu = r.cpu_time_s or 0.0
            wall_ratio = cpu_ratio = ""
            ok = ""
            if prev is not None:
                wall_ratio = f"{r.wall_time_s / prev.wall_time_s:.2f}"
                cpu_ratio = f"{cpu / (prev.cpu_time_s or cpu):.2f}"
                if (prev.cpu_time_s or 0.0) >= LONG_S:
                    good = 1.6 <= cpu / (prev.cpu_time_s or cpu) <= 2.5
                    verdicts.append(good)
                    ok = "yes" if good else "NO"
            engine = r.engine if r.engine != "compiled" else f"compiled, {r.threads} threads"
            rows.append([s.solver, r.steps, engine, r.wall_time_s * 1e3, cpu * 1e3,
                         wall_ratio, cpu_ratio, ok])  # fmt: skip
            prev = r
    engines = {(r.engine, r.threads) for s in result.solvers for r in s.rows}
    title = (
        "Convergence study timing, kepler_orbit: "
        f"{len(engines)} implementation(s) across all rows ({sorted(engines)}); "
        f"levels above {LONG_S * 1e3:g} ms within 1.6-2.5x: "
        + ("all" if verdicts and all(verdicts) else f"{sum(verdicts)} of {len(verdicts)}")
    )
    return report(
        title,
        ["solver", "steps", "engine", "wall ms", "cpu ms", "wall ×", "cpu ×", "≈ 2×"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
