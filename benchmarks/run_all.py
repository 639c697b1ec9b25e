"""Run every benchmark and print their tables: ``python -m benchmarks.run_all [--smoke]``.

Needs the optional peers for the comparisons: ``pip install -e ".[bench]"`` (scipy, rebound);
without them the particlesim rows are still measured.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from benchmarks import bench_field, bench_kepler, bench_nbody, bench_small, bench_startup

BENCHMARKS = [bench_small, bench_kepler, bench_nbody, bench_field, bench_startup]


def run(smoke: bool = False) -> str:
    import numba

    header = (
        f"particlesim benchmarks, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, numba {numba.__version__}\n"
    )
    print(header)
    return header + "\n".join(b.run(smoke) for b in BENCHMARKS)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--smoke", action="store_true", help="tiny sizes (what the tests run)")
    run(p.parse_args().smoke)
