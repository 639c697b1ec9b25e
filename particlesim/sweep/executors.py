"""Executors for sweep members, all behind :class:`concurrent.futures.Executor`.

* ``local``: a :class:`~concurrent.futures.ProcessPoolExecutor` with ``jobs`` worker processes
  (``spawn`` start method, so workers never inherit threads or open files from the parent).
* ``dask``: a Dask distributed client's executor (``Client.get_executor``), connected to the
  scheduler at ``scheduler`` or to a :class:`distributed.LocalCluster` of ``jobs`` single-threaded
  workers started (and torn down) here. Workers write into the sweep's output folder, so on a
  real cluster that folder must be on a file system every worker sees.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import ExitStack, contextmanager

EXECUTORS = ("local", "dask")


class ExecutorUnavailable(RuntimeError):
    """The requested executor cannot be used here (missing extra, unreachable scheduler)."""


PARENT_POLL_S = 0.5  # how often a worker checks that the sweep process is still there
PARENT_GRACE_S = 10.0  # after asking the member run to stop, leave anyway after this long


def watch_parent(parent: int) -> None:
    """Worker initializer: stop when the sweep process dies (SIGKILL, a crash), instead of
    running on as an orphan. A daemon thread polls the parent; when it is gone the worker gets
    SIGTERM (a running member stops between steps and keeps its data, as ``run`` does), and
    leaves at the latest :data:`PARENT_GRACE_S` seconds later."""
    import signal
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(PARENT_GRACE_S)
        os._exit(143)

    threading.Thread(target=watch, name="particlesim-parent-watch", daemon=True).start()


def default_jobs() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@contextmanager
def open_executor(
    kind: str = "local",
    jobs: int | None = None,
    scheduler: str | None = None,
    *,
    processes: bool = True,
) -> Iterator[Executor]:
    """Yield a ready executor; everything it started is shut down on exit.

    ``processes=False`` (dask local cluster only) runs the workers as threads of this process,
    which starts in well under a second; used by the tests.
    """
    n = jobs or default_jobs()
    if kind == "local":
        with ProcessPoolExecutor(
            max_workers=n,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=watch_parent,
            initargs=(os.getpid(),),
        ) as pool:
            yield pool
        return
    if kind != "dask":
        raise ExecutorUnavailable(f"unknown executor {kind!r} (known: {', '.join(EXECUTORS)})")
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ExecutorUnavailable(
            "the dask executor needs the optional extra: pip install 'particlesim[dask]'"
        ) from None
    with ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(Client(scheduler, timeout="10s"))
            except (OSError, TimeoutError, ValueError) as exc:
                raise ExecutorUnavailable(
                    f"cannot reach the Dask scheduler at {scheduler}: {exc}"
                ) from None
        else:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=processes,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            )
            client = stack.enter_context(Client(cluster))
        executor = client.get_executor(pure=False)
        try:
            yield executor
        finally:
            executor.shutdown(wait=True)
