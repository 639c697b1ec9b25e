"""Run every benchmark and print their tables: ``python -m benchmarks.run_all [--smoke]``.

Needs the optional peers for the comparisons: ``pip install -e ".[bench]"`` (scipy, rebound);
without them the particlesim rows are still measured.
"""

from __future__ import annotations

import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import (
    bench_convergence_timing,
    bench_field,
    bench_kepler,
    bench_nbody,
    bench_small,
    bench_startup,
    effects_cost,
)
from benchmarks._common import main

BENCHMARKS = [
    bench_small,
    bench_kepler,
    bench_nbody,
    bench_field,
    effects_cost,
    bench_convergence_timing,
    bench_startup,
]
# scripts of other issues (rk45 against scipy; Kahan floor; animation cost), run as they are
OTHER_SCRIPTS = ["adaptive_vs_scipy.py", "compensated_floor.py", "animation.py"]


def run(smoke: bool = False) -> str:
    import numba

    header = (
        f"particlesim benchmarks, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, numba {numba.__version__}\n"
    )
    print(header)
    out = header + "\n".join(b.run(smoke) for b in BENCHMARKS)
    if not smoke:  # the other issues' benchmark scripts, each in its own process
        for name in OTHER_SCRIPTS:
            script = Path(__file__).with_name(name)
            done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
            text = f"### {name}\n\n```\n{done.stdout}{done.stderr}```\n"
            print(text)
            out += "\n" + text
    return out


if __name__ == "__main__":
    main(run, __doc__)
