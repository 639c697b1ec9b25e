"""Batch sweeps: a grid of dotted-key overrides over a base scene, run in parallel.

``load_sweep(path)`` validates a sweep file and every member scene; ``open_executor(kind,
jobs, scheduler)`` gives a :class:`concurrent.futures.Executor` (local processes or Dask);
``run_sweep(sweep, executor, out)`` runs the members and writes summary.csv/json/md and
sweep.png.
"""

from particlesim.sweep.driver import SweepOutputExists, SweepResult, default_out_dir, run_sweep
from particlesim.sweep.executors import ExecutorUnavailable, default_jobs, open_executor
from particlesim.sweep.spec import Member, Sweep, load_sweep

__all__ = [
    "ExecutorUnavailable",
    "Member",
    "Sweep",
    "SweepOutputExists",
    "SweepResult",
    "default_jobs",
    "default_out_dir",
    "load_sweep",
    "open_executor",
    "run_sweep",
]
