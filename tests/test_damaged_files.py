"""Damaged or foreign files (issue #14, point 3): a truncated or corrupt trajectory is one
exit 3 at once for inspect, animate and run --from (no endless SWMR retry: that is only for a
file whose writer is active or was killed); ``inspect X.h5`` points at ``X.h5.partial``."""

from __future__ import annotations

import subprocess
import sys

import pytest
from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.output.h5md import TrajectoryFileError, open_h5
from tests.conftest import CONFIGS

runner = CliRunner()


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    res = invoke("run", CONFIGS / "harmonic.yaml", "--out", out / "r", "--no-plots")
    assert res.exit_code == 0, res.output
    return out / "r" / "trajectory.h5"


def commands(path, tmp_path):
    return [
        ("inspect", path),
        ("animate", path, "--out", tmp_path / "a.gif"),
        ("run", "--from", path, "--out", tmp_path / "o", "--no-plots"),
    ]


@pytest.mark.parametrize("size", [0, 8, 1024, 4096, -100])
def test_a_truncated_trajectory_is_exit_3_for_every_reader(good, tmp_path, size):
    data = good.read_bytes()
    bad = tmp_path / "t.h5"
    bad.write_bytes(data[:size] if size >= 0 else data[:size])
    for args in commands(bad, tmp_path):
        res = invoke(*args)
        assert res.exit_code == 3, (args, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {bad}"), res.stderr
    assert not (tmp_path / "o").exists() and not (tmp_path / "a.gif").exists()


def test_a_truncated_killed_partial_is_not_retried_forever(good, tmp_path):
    # the file a SIGKILLed writer leaves carries the "open for write" flags; truncated, the
    # plain open reports the truncation, which is final. Run in a process with a deadline so a
    # hang fails the test instead of blocking the suite.
    code = (
        "import h5py, sys\n"
        f"f = h5py.File({str(tmp_path / 'p.h5')!r}, 'w', libver='latest')\n"
        "f.create_dataset('x', data=[1.0] * 1000, maxshape=(None,), chunks=(100,))\n"
        "f.swmr_mode = True\nf.flush()\nimport os\nos._exit(0)\n"  # killed: never closed
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    data = (tmp_path / "p.h5").read_bytes()
    (tmp_path / "p.h5").write_bytes(data[: len(data) // 3])
    probe = (
        "from particlesim.output.h5md import open_h5, TrajectoryFileError\n"
        f"try:\n    open_h5({str(tmp_path / 'p.h5')!r}).__enter__()\n"
        "except TrajectoryFileError as e:\n    print('refused', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.stdout.startswith("refused") and "truncated" in out.stdout, out


def test_corrupt_bytes_inside_are_exit_0_or_3_never_a_crash(good, tmp_path):
    data = bytearray(good.read_bytes())
    for k, at in enumerate(range(0, len(data), max(1, len(data) // 12))):
        bad = tmp_path / f"c{k}.h5"
        damaged = bytearray(data)
        damaged[at : at + 64] = b"\xff" * len(damaged[at : at + 64])
        bad.write_bytes(bytes(damaged))
        res = invoke("inspect", bad)
        assert res.exit_code in (0, 3), (at, res.output)
        assert "Traceback" not in res.output and "internal error" not in res.output


def test_foreign_files(tmp_path):
    (tmp_path / "text.h5").write_text("hello")
    (tmp_path / "folder.h5").mkdir()
    import h5py

    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = [1, 2, 3]
    for name, words in (
        ("text.h5", "not a readable HDF5 file"),
        ("folder.h5", "is a folder"),
        ("other.h5", "not a particlesim trajectory"),
    ):
        res = invoke("inspect", tmp_path / name)
        assert res.exit_code == 3 and words in res.stderr, res.output


def test_inspect_points_at_the_partial(tmp_path, good):
    (tmp_path / "x.h5.partial").write_bytes(good.read_bytes())
    res = invoke("inspect", tmp_path / "x.h5")
    assert res.exit_code == 3 and f"{tmp_path / 'x.h5.partial'} exists" in res.stderr
    with pytest.raises(TrajectoryFileError, match="partial"):
        with open_h5(tmp_path / "x.h5"):
            pass


def test_a_damaged_dataset_read_inside_the_block_is_a_trajectory_error(good, tmp_path):
    import h5py

    bad = tmp_path / "d.h5"
    bad.write_bytes(good.read_bytes())
    with h5py.File(bad, "r+") as f:
        del f["observables/total_energy"]
    res = invoke("inspect", bad)
    assert res.exit_code in (0, 3) and "Traceback" not in res.output
    with pytest.raises(TrajectoryFileError, match="damaged"):
        with open_h5(bad) as f:
            f["observables/total_energy/value"][()]
