"""Endings that cannot fail (issue #14, point 4): finalizing while a SWMR reader holds the
file, a full disk (one line, exit 1, the .partial kept with status error, no crash), and a
sweep's workers stopping when the sweep process dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from particlesim.cli.app import app
from particlesim.output.h5md import OutputWriteError, TrajectoryWriter, open_h5
from tests.conftest import CONFIGS, without_notices


def writer(path: Path, **kw) -> TrajectoryWriter:
    return TrajectoryWriter(
        path,
        n=2,
        d=1,
        masses=np.ones(2),
        energy=lambda y: (float(np.sum(y[1] ** 2)), 0.0),
        parameters={"name": "t"},
        flush_frames=2,
        **kw,
    )


def test_close_while_a_swmr_reader_holds_the_partial(tmp_path):
    w = writer(tmp_path / "trajectory.h5")
    for k in range(5):
        w.record(k, 0.1 * k, np.full((2, 1, 2), float(k)))
    code = (
        "import h5py, sys, time\n"
        f"f = h5py.File({str(w.partial)!r}, 'r', swmr=True)\n"
        "print('open', flush=True)\nsys.stdin.read()\n"
    )
    reader = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert reader.stdout is not None and reader.stdout.readline().strip() == "open"
        path = w.close("completed", {"steps": 4})
    finally:
        reader.communicate("", timeout=60)
    assert path == tmp_path / "trajectory.h5" and not w.partial.exists()
    with open_h5(path) as f:
        attrs = f["parameters/particlesim"].attrs
        assert attrs["status"] == "completed" and attrs["frames"] == 5
        assert f["particles/all/position/value"].shape == (5, 2, 1)
    assert not w.reserve.exists()


def _disk_full_after(calls: int, monkeypatch: pytest.MonkeyPatch) -> None:
    real = TrajectoryWriter._flush
    count = [0]

    def failing(self: TrajectoryWriter) -> None:
        count[0] += 1
        if count[0] > calls and self._buf_y:
            raise RuntimeError(
                "Unable to synchronously flush file (file write failed: time = now, filename = "
                "'x', file descriptor = 4, errno = 28, error message = 'No space left on "
                "device', buf = 0x0, total write size = 201905)"
            )
        real(self)

    monkeypatch.setattr(TrajectoryWriter, "_flush", failing)


def test_a_full_disk_is_one_line_exit_1_and_keeps_the_partial(tmp_path, monkeypatch, capsys):
    from particlesim.cli.common import run_reporting_errors

    _disk_full_after(3, monkeypatch)
    out = tmp_path / "o"
    args = ["run", str(CONFIGS / "harmonic.yaml"), "--out", str(out)]
    code = run_reporting_errors(app, [*args, "--set", "output.flush_frames=2"])
    err = capsys.readouterr().err
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0], err
    assert "kept the" in lines[0] and "(status error)" in lines[0]
    partial = out / "trajectory.h5.partial"
    assert partial.is_file() and not (out / "trajectory.h5").exists()
    assert not (out / "trajectory.h5.reserve").exists()
    with open_h5(partial) as f:
        attrs = f["parameters/particlesim"].attrs
        assert attrs["status"] == "error" and "No space left" in attrs["message"]
        assert int(f["parameters/particlesim/committed_frames"][()]) >= 2


def test_writer_failure_at_close_is_reported_not_renamed(tmp_path, monkeypatch):
    w = writer(tmp_path / "trajectory.h5")
    for k in range(3):
        w.record(k, 0.1 * k, np.zeros((2, 1, 2)))
    _disk_full_after(0, monkeypatch)
    with pytest.raises(OutputWriteError, match="No space left on device$"):
        w.record(3, 0.3, np.zeros((2, 1, 2)))  # the second block of 2 fails to write
    with pytest.raises(OutputWriteError, match="No space left on device; kept the 2 complete"):
        w.close("completed")
    with h5py.File(w.partial, "r") as f:
        assert f["parameters/particlesim"].attrs["status"] == "error"


def test_the_real_cli_survives_a_full_disk_without_crashing(tmp_path):
    """A subprocess whose writer fails with ENOSPC from inside h5py's flush: exit 1, no
    segfault (HDF5 must be able to close the file: the reserve)."""
    code = f"""
import sys
import particlesim.output.h5md as h5md
real = h5md.TrajectoryWriter._flush
n = [0]
def failing(self):
    n[0] += 1
    if n[0] > 2 and self._buf_y:
        raise OSError(28, "No space left on device")
    real(self)
h5md.TrajectoryWriter._flush = failing
sys.argv = ["particlesim", "run", {str(CONFIGS / "harmonic.yaml")!r}, "--out",
            {str(tmp_path / "o")!r}, "--no-plots", "--set", "output.flush_frames=2"]
from particlesim.cli.app import main
main()
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1, res.stderr
    err = without_notices(res.stderr)  # a first compile adds its one-time notice
    assert err.count("\n") == 1 and "No space left on device" in err, res.stderr


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(entry.name))
    return kids


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_sweep_workers_stop_when_the_sweep_process_dies(tmp_path):
    sweep = tmp_path / "s.yaml"
    sweep.write_text(
        f"scene: {CONFIGS / 'harmonic.yaml'}\nset: {{duration: 1.0e4, output.every: 100000}}\n"
        "grid: {h: [1.0e-3, 1.1e-3]}\n"
    )
    env = {**os.environ, "PARTICLESIM_ENGINE": "numpy"}
    cmd = [sys.executable, "-m", "particlesim", "sweep", str(sweep), "--out", str(tmp_path / "o")]
    parent = subprocess.Popen([*cmd, "-j", "2"], env=env, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not list((tmp_path / "o").glob("members/*/trajectory.h5.partial")):
            assert parent.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        workers = [
            k for k in _children(parent.pid) if "spawn" in Path(f"/proc/{k}/cmdline").read_text()
        ]
        assert workers
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
    deadline = time.monotonic() + 60
    while any(
        Path(f"/proc/{k}").exists() and "Z" not in Path(f"/proc/{k}/stat").read_text().split()[2]
        for k in workers
    ):
        assert time.monotonic() < deadline, "sweep workers outlived their parent"
        time.sleep(0.2)
    # the members stopped as run stops on SIGTERM: each file closed and renamed, data kept
    files = list((tmp_path / "o").glob("members/*/trajectory.h5"))
    assert files
    for f in files:
        with open_h5(f) as h:
            assert h["parameters/particlesim"].attrs["status"] == "interrupted"
