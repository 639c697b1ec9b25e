"""Target 5: start-up. Wall time (and CPU time, robust on a shared machine) of fresh processes: ``particlesim --help`` (< 0.5 s) and
``particlesim run`` on the tiny bundled scene configs/projectile.yaml (≤ 1.5 s end to end once
compiled code is cached), on the numpy engine and on the
compiled engine (``PARTICLESIM_ENGINE=compiled``), with Python's bytecode cache on (as a user
runs: ``PYTHONDONTWRITEBYTECODE`` is removed from the children's environment), with its
``--json`` setup_time_s (loading,
building, loading or compiling kernels) and wall_time_s (integration). The first-run compile
time is measured with an empty numba cache (``NUMBA_CACHE_DIR`` pointed at a new folder), so
the real cache is left alone. ``python -m benchmarks.bench_startup [--smoke]``.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._common import main, report

ROOT = Path(__file__).resolve().parents[1]


def wall(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """(wall seconds, CPU seconds (user + system) of the child, its stdout)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=ROOT)
    t = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return t, cpu, proc.stdout


def run(smoke: bool = False) -> str:
    rounds = 1 if smoke else 5
    rows = []
    # as a user's Python runs: with its bytecode cache (a sandbox may set
    # PYTHONDONTWRITEBYTECODE, which makes every start compile every module it imports); one
    # unmeasured start writes the cache
    base_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryDirectory() as tmp:
        help_cmd = [sys.executable, "-m", "particlesim", "--help"]
        wall(help_cmd, base_env)
        runs = [wall(help_cmd, base_env) for _ in range(rounds)]
        rows.append(
            [
                "particlesim --help",
                statistics.median(r[0] for r in runs),
                statistics.median(r[1] for r in runs),
                "",
                "",
                "< 0.5 s",
            ]
        )
        scene = str(ROOT / "configs" / "projectile.yaml")
        cases = [("compiled", {"PARTICLESIM_ENGINE": "compiled"}, rounds)]
        if not smoke:
            cases.insert(0, ("numpy", {"PARTICLESIM_ENGINE": "numpy"}, rounds))
            fresh = str(Path(tmp) / "numba-cache")
            cases.append(
                (
                    "compiled, first run (empty cache)",
                    {"PARTICLESIM_ENGINE": "compiled", "NUMBA_CACHE_DIR": fresh},
                    1,
                )
            )
        for label, extra, n in cases:
            env = {**base_env, **extra}
            samples = []
            for _ in range(n):
                cmd = [sys.executable, "-m", "particlesim", "run", scene, "--json", "--force"]
                cmd += ["--out", str(Path(tmp) / "out")]
                t, cpu, out = wall(cmd, env)
                summary = json.loads(out.splitlines()[-1])
                samples.append((t, cpu, summary["setup_time_s"], summary["wall_time_s"]))
            med = [statistics.median(s[k] for s in samples) for k in range(4)]
            goal = "≤ 1.5 s" if "first" not in label else "≤ 10 s (one-off)"
            rows.append([f"particlesim run projectile.yaml, {label}", *med, goal])
    return report(
        "Target 5: start-up (wall seconds of a fresh process; medians)",
        ["command", "end to end (s)", "CPU (s)", "setup_time_s", "wall_time_s", "target"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__, smoke_help="one round, no cold compile")
