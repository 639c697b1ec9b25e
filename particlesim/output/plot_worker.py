"""Draw a run's plots in a helper process that imports matplotlib while the run starts.

Importing matplotlib (and drawing the first figure) costs about as much as loading the
compiled kernels; for a tiny run they are most of its time. :func:`start` forks a helper that
imports matplotlib right away, in parallel with the parent's set-up and integration, then waits
for the finished ``trajectory.h5`` and draws the plots from it (:func:`plots.plot_run`, the same
code as in the parent). The parent always gets the same files or the same exception: if the
helper cannot be used (no ``fork``, other threads alive, the helper died or failed), the parent
draws the plots itself.

Used by ``particlesim run`` only (a single-threaded CLI process; forking a process with other
threads can deadlock the child).
"""

from __future__ import annotations

import os
import pickle
import signal
import struct
import threading
from pathlib import Path
from typing import Any

_HEADER = struct.Struct("!I")


def _send(fd: int, obj: Any) -> None:
    data = pickle.dumps(obj)
    os.write(fd, _HEADER.pack(len(data)))
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _recv(fd: int) -> Any:
    def exactly(k: int) -> bytes:
        out = b""
        while len(out) < k:
            chunk = os.read(fd, k - len(out))
            if not chunk:
                raise EOFError
            out += chunk
        return out

    (size,) = _HEADER.unpack(exactly(_HEADER.size))
    return pickle.loads(exactly(size))


class PlotWorker:
    """A forked helper that draws one run's plots (see the module docstring)."""

    def __init__(self, pid: int, to_child: int, from_child: int):
        self.pid = pid
        self.to_child = to_child
        self.from_child = from_child

    def draw(self, h5_path: Path, out_dir: Path, title: str) -> list[Path]:
        """The plots of ``h5_path`` in ``out_dir``, drawn by the helper (or here if it fails)."""
        from particlesim.output.plots import plot_run

        try:
            _send(self.to_child, (str(h5_path), str(out_dir), title))
            status, value = _recv(self.from_child)
        except (OSError, EOFError, pickle.PickleError):
            status, value = "failed", None
        finally:
            self.close()
        if status == "ok":
            return [Path(p) for p in value]
        return plot_run(h5_path, out_dir, title)  # the same files, or the same exception

    def close(self) -> None:
        """Stop the helper (it exits when its pipe closes) and reap it."""
        for fd in (self.to_child, self.from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        self.to_child = self.from_child = -1
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass


def start() -> PlotWorker | None:
    """Fork the helper; None where it cannot be used (no fork, other threads running)."""
    if not hasattr(os, "fork") or threading.active_count() > 1:
        return None
    job_r, job_w = os.pipe()
    res_r, res_w = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        for fd in (job_r, job_w, res_r, res_w):
            os.close(fd)
        return None
    if pid == 0:  # the helper
        code = 0
        try:
            os.close(job_w)
            os.close(res_r)
            _serve(job_r, res_w)
        except BaseException:
            code = 1
        finally:
            os._exit(code)  # no atexit handlers, no flushing of the parent's buffers
    os.close(job_r)
    os.close(res_w)
    return PlotWorker(pid, job_w, res_r)


def _warm_up() -> None:
    """What the plots need before their data, done while the parent runs: matplotlib (the
    slow import), the trajectory reader and the energy statistics (which import the solver
    registry), and one throwaway figure (fonts, text layout, the PNG writer)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import particlesim.energy  # noqa: F401
    import particlesim.output.h5md  # noqa: F401

    fig, ax = plt.subplots(figsize=(2.0, 1.5), dpi=50)
    ax.plot([0.0, 1.0], [0.0, 1.0], label="x")
    ax.set_xlabel("t [s]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(io.BytesIO(), format="png")
    plt.close(fig)


def _serve(jobs: int, results: int) -> None:
    # Ctrl-C and SIGTERM are the parent's to handle: the helper just ends with its pipe
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _warm_up()
    from particlesim.output.plots import plot_run

    try:
        h5, out, title = _recv(jobs)
    except EOFError:  # the parent needs no plots after all
        return
    try:
        paths = plot_run(Path(h5), Path(out), title)
    except BaseException as exc:  # the parent draws (and raises) itself
        _send(results, ("error", repr(exc)))
        return
    _send(results, ("ok", [str(p) for p in paths]))
