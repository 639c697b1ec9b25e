"""The plot helper of `particlesim run`: the same plots as drawing them in the process, and
the process draws them itself whenever the helper cannot."""

from __future__ import annotations

import os
import signal

import pytest

from particlesim.output import plot_worker
from particlesim.output.plots import plot_run
from tests.conftest import CONFIGS


@pytest.fixture(scope="module")
def trajectory(tmp_path_factory):
    from particlesim.build import load
    from particlesim.runner import run

    out = tmp_path_factory.mktemp("run") / "o"
    summary = run(load(str(CONFIGS / "projectile.yaml")), out, plots=False)
    return out, summary.output


def needs_fork():
    if not hasattr(os, "fork"):
        pytest.skip("no fork on this platform: the helper is never used there")


def test_the_helper_draws_the_same_files(trajectory, tmp_path, monkeypatch):
    needs_fork()
    out, h5 = trajectory
    monkeypatch.setattr("threading.active_count", lambda: 1)  # (pytest may run threads)
    worker = plot_worker.start()
    assert worker is not None
    got = worker.draw(h5, tmp_path, "projectile")
    assert [p.name for p in got] == ["trajectory.png", "energy.png"]
    want = plot_run(h5, out, "projectile")
    for a, b in zip(got, want, strict=True):
        assert a.read_bytes() == b.read_bytes()
    with pytest.raises(ChildProcessError):
        os.waitpid(worker.pid, os.WNOHANG)  # reaped


def test_a_dead_helper_means_the_process_draws(trajectory, tmp_path, monkeypatch):
    needs_fork()
    _, h5 = trajectory
    monkeypatch.setattr("threading.active_count", lambda: 1)
    worker = plot_worker.start()
    assert worker is not None
    os.kill(worker.pid, signal.SIGKILL)
    got = worker.draw(h5, tmp_path, "projectile")
    assert all(p.exists() and p.stat().st_size > 0 for p in got)


def test_a_failing_plot_raises_in_the_process(tmp_path, monkeypatch):
    """The helper's failure is not swallowed: the process draws and raises the same error."""
    needs_fork()
    monkeypatch.setattr("threading.active_count", lambda: 1)
    worker = plot_worker.start()
    assert worker is not None
    with pytest.raises(Exception, match="file not found"):
        worker.draw(tmp_path / "missing.h5", tmp_path, "x")


def test_no_helper_while_other_threads_run(monkeypatch):
    monkeypatch.setattr("threading.active_count", lambda: 2)
    assert plot_worker.start() is None
