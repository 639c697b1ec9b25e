"""inspect, run --from, reproducibility, the size limits and the top-level error handler."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.cli.common import run_reporting_errors
from particlesim.output.h5md import TrajectoryWriter, read_trajectory
from particlesim.size_limits import estimate_output_bytes
from tests.conftest import CONFIGS

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def run_json(*args):
    res = invoke("run", *args, "--json", "--no-plots")
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


# -- inspect ------------------------------------------------------------------------------------
def test_inspect_a_finished_file(tmp_path):
    s = run_json(CONFIGS / "kepler.yaml", "--duration", "3", "--out", tmp_path / "k")
    res = invoke("inspect", s["output"], "--json")
    assert res.exit_code == 0, res.output
    r = json.loads(res.stdout)
    assert r["status"] == "completed" and not r["partial"]
    assert r["name"] == "kepler" and r["scene_file"] == str(CONFIGS / "kepler.yaml")
    assert r["solver"] == s["solver"] and r["h"] == s["h"] and r["duration"] == 3.0
    assert r["frames"] == r["frames_on_disk"] == s["frames"]
    assert r["last_step"] == s["steps"] and r["last_time"] == pytest.approx(3.0, rel=1e-12)
    assert r["progress"] == pytest.approx(1.0)
    assert r["particles"] == 2 and r["dimension"] == 2
    assert r["max_relative_energy_error"] == pytest.approx(
        s["max_relative_energy_error"], rel=1e-12
    )
    assert r["energy_final"] == pytest.approx(s["energy_final"], rel=1e-15)
    text = invoke("inspect", s["output"]).stdout
    assert "status     completed" in text and f"frames     {s['frames']}" in text
    assert "recovered" not in text


def test_inspect_a_partial_file_reports_what_was_recovered(tmp_path):
    path = tmp_path / "trajectory.h5"
    w = TrajectoryWriter(path, n=1, d=1, masses=np.ones(1), energy=lambda y: (1.0, 0.0),
                         parameters={"name": "p", "duration": 10.0, "solver": "rk4", "h": 0.1,
                                     "every": 1}, flush_frames=4)  # fmt: skip
    for k in range(10):
        w.record(k, 0.1 * k, np.full((2, 1, 1), float(k)))
    # 8 frames flushed, 2 still buffered: a killed writer would lose those two
    w.abort()
    partial = tmp_path / "trajectory.h5.partial"
    res = invoke("inspect", partial, "--json")
    assert res.exit_code == 0, res.output
    r = json.loads(res.stdout)
    assert r["partial"] and r["status"] == "incomplete"
    assert r["frames"] == 8 and r["last_step"] == 7 and r["last_time"] == pytest.approx(0.7)
    assert r["progress"] == pytest.approx(0.07)
    data = read_trajectory(partial)
    np.testing.assert_array_equal(data["position"][:, 0, 0], np.arange(8.0))
    assert "recovered  8 complete frames" in invoke("inspect", partial).stdout


@pytest.mark.parametrize(
    ("content", "fragment"),
    [(None, "file not found"), ("not hdf5", "not a readable HDF5 file")],
)
def test_inspect_bad_file_is_one_line_exit_3(tmp_path, content, fragment):
    p = tmp_path / "x.h5"
    if content is not None:
        p.write_text(content)
    res = invoke("inspect", p)
    assert res.exit_code == 3
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {p}: ") and fragment in lines[0]


def test_inspect_an_hdf5_file_that_is_not_a_trajectory(tmp_path):
    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as f:
        f["x"] = 1
    res = invoke("inspect", p)
    assert res.exit_code == 3 and "not a particlesim trajectory file" in res.stderr


# -- run --from and reproducibility ------------------------------------------------------------
def _datasets(path):
    with h5py.File(path, "r") as f:
        return {k: f[f"particles/all/{k}/value"][()] for k in ("position", "velocity")}


def test_same_scene_gives_bit_identical_datasets(tmp_path):
    # generated particles (seeded), n-body forces, verlet
    args = (CONFIGS / "cluster.yaml", "--duration", "0.05")
    a = run_json(*args, "--out", tmp_path / "a")
    b = run_json(*args, "--out", tmp_path / "b")
    da, db = _datasets(a["output"]), _datasets(b["output"])
    for key in ("position", "velocity"):
        assert da[key].tobytes() == db[key].tobytes()
    # and a changed scene (another h) does change them: the comparison can fail
    c = run_json(CONFIGS / "cluster.yaml", "--duration", "0.05", "--h", "0.0004", "--out",
                 tmp_path / "c")  # fmt: skip
    assert _datasets(c["output"])["position"].tobytes() != da["position"].tobytes()


def test_run_from_reruns_exactly_the_stored_scene(tmp_path):
    # the first run uses overrides: --from must re-run them too
    first = run_json(CONFIGS / "spring_pendulum.yaml", "--h", "0.002", "--duration", "0.5",
                     "--out", tmp_path / "a")  # fmt: skip
    again = run_json("--from", first["output"], "--out", tmp_path / "b")
    assert again["name"] == first["name"] == "spring_pendulum"
    assert again["h"] == 0.002 and again["steps"] == first["steps"] == 250
    da, db = _datasets(first["output"]), _datasets(again["output"])
    for key in ("position", "velocity"):
        assert da[key].tobytes() == db[key].tobytes()
    pa = read_trajectory(first["output"])["parameters"]
    pb = read_trajectory(again["output"])["parameters"]
    assert pb["scene_text"] == pa["scene_text"] == (CONFIGS / "spring_pendulum.yaml").read_text()
    assert json.loads(pb["resolved_scene"]) == json.loads(pa["resolved_scene"])
    # overrides on top of the stored scene
    third = run_json("--from", first["output"], "--duration", "0.1", "--out", tmp_path / "c")
    assert third["steps"] == 50 and third["h"] == 0.002


def test_run_from_default_folder_needs_force(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s = run_json(CONFIGS / "harmonic.yaml", "--duration", "0.1")
    assert s["output"] == os.path.join("results", "harmonic", "trajectory.h5")
    res = invoke("run", "--from", s["output"], "--no-plots")
    assert res.exit_code == 2 and "--force" in res.stderr


def test_run_from_a_killed_runs_partial_file(tmp_path):
    setup = load(str(CONFIGS / "harmonic.yaml"))
    w = TrajectoryWriter(tmp_path / "t.h5", n=1, d=1, masses=np.ones(1), energy=lambda y: (0.0, 0.0),
                         parameters={"name": "harmonic", "scene_file": setup.source.file,
                                     "scene_text": setup.source.text,
                                     "resolved_scene": setup.scene.model_dump(mode="json")})  # fmt: skip
    w.abort()
    s = run_json("--from", tmp_path / "t.h5.partial", "--duration", "0.1", "--out", tmp_path / "o")
    assert s["status"] == "completed" and s["name"] == "harmonic"


def test_run_from_needs_a_trajectory_and_not_both(tmp_path):
    res = invoke("run", "--from", tmp_path / "nope.h5")
    assert (
        res.exit_code == 3
        and res.stderr.strip() == f"error: {tmp_path / 'nope.h5'}: file not found"
    )
    res = invoke("run", CONFIGS / "harmonic.yaml", "--from", tmp_path / "nope.h5")
    assert res.exit_code == 2 and "exactly one" in res.stderr
    assert invoke("run").exit_code == 2


# -- size limits --------------------------------------------------------------------------------
def test_step_limit_refuses_before_writing_and_max_steps_raises_it(tmp_path):
    out = tmp_path / "o"
    scene = CONFIGS / "harmonic.yaml"
    res = invoke("run", scene, "--h", "0.01", "--duration", "1", "--max-steps", "99", "--out", out)
    assert res.exit_code == 3
    assert res.stderr.strip().splitlines() == [
        "error: --h 0.01: h: 100 steps (duration 1 s / h 0.01 s) exceed the limit of 99; "
        "to run it anyway pass --max-steps 100, or use a larger h or a shorter duration"
    ]
    assert not out.exists()
    s = run_json(scene, "--h", "0.01", "--duration", "1", "--max-steps", "100", "--out", out)
    assert s["steps"] == 100


def test_default_step_limit_is_1e8(tmp_path):
    res = invoke("run", CONFIGS / "harmonic.yaml", "--h", "1e-8", "--out", tmp_path / "o")
    assert res.exit_code == 3 and "exceed the limit of 1e+08" in res.stderr
    assert "--max-steps 314159266" in res.stderr


def test_output_larger_than_free_disk_is_refused(tmp_path, monkeypatch):
    free = {"bytes": 4_000_000}
    monkeypatch.setattr("particlesim.size_limits.free_bytes", lambda path: free["bytes"])
    out = tmp_path / "o"
    scene = CONFIGS / "cluster.yaml"  # 64 particles in 3-D, every 20
    res = invoke("run", scene, "--h", "1e-4", "--out", out)  # 20000 steps: 1002 frames
    assert res.exit_code == 3
    assert res.stderr.strip().splitlines() == [
        f"error: {scene}:16:3: output.every: the output is estimated at 5.38 MB (1e+03 frames "
        f"of 64 particles in 3-D, every = 20) but only 4 MB are free under {out}; record fewer "
        "frames (output.every = 40 or more would fit) or write elsewhere with --out DIR"
    ]
    assert not out.exists()
    free["bytes"] = 1_000_000  # not even the smallest file fits
    res = invoke("run", scene, "--out", out)
    assert res.exit_code == 3 and "write elsewhere with --out DIR or free some space" in res.stderr
    free["bytes"] = 4_000_000  # 2000 steps, 102 frames: fits
    assert invoke("run", scene, "--duration", "0.1", "--no-plots", "--out", out).exit_code == 0


def test_output_estimate_is_close_to_the_real_size(tmp_path):
    from particlesim.size_limits import PLOTS_ALLOWANCE_BYTES

    for h, duration, n_steps in (("1e-3", "0.2", 200), ("1e-4", "0.3", 3000)):
        s = run_json(CONFIGS / "cluster.yaml", "--duration", duration, "--h", h, "--out",
                     tmp_path / h)  # fmt: skip
        assert s["steps"] == n_steps
        setup = load(str(CONFIGS / "cluster.yaml"), overrides={"h": float(h)})
        est = (
            estimate_output_bytes(setup.trajectory_layout, s["steps"], setup.every)
            - PLOTS_ALLOWANCE_BYTES
        )
        real = os.path.getsize(s["output"])
        assert 0.9 * real <= est <= 1.1 * real, (h, est, real)


@pytest.mark.parametrize(
    "scene,solver",
    [("stiff_chain.yaml", "backward_euler"), ("stiff_chain.yaml", "implicit_midpoint"),
     ("harmonic_floor.yaml", "rk4")],
)  # fmt: skip
def test_the_layout_lists_what_the_file_records(tmp_path, scene, solver):
    """The size estimate's per-frame observables are the ones the run writes (backward Euler
    also records numerical_dissipation; a collider, collisions)."""
    s = run_json(CONFIGS / scene, "--solver", solver, "--duration", "0.05", "--out", tmp_path)
    setup = load(str(CONFIGS / scene), overrides={"solver": solver})
    with h5py.File(s["output"], "r") as f:
        written = sorted(set(f["observables"]) - {"kinetic_energy", "potential_energy",
                                                   "total_energy"})  # fmt: skip
    assert written == sorted(setup.trajectory_layout.observables)
    assert ("numerical_dissipation" in written) == (solver == "backward_euler")


# -- top-level error handler ------------------------------------------------------------------------
def _failing_app(exc: BaseException) -> typer.Typer:
    a = typer.Typer()

    @a.command()
    def boom() -> None:
        raise exc

    @a.command()
    def ok() -> None:
        pass

    return a


def test_unexpected_error_is_one_line_without_traceback(capsys, monkeypatch):
    monkeypatch.delenv("PARTICLESIM_DEBUG", raising=False)
    code = run_reporting_errors(_failing_app(RuntimeError("kaput")), ["boom"])
    err = capsys.readouterr().err
    assert code == 1
    assert err.strip() == (
        "error: internal error (RuntimeError: kaput); this is a bug in particlesim, please report "
        "it with the command and scene file (set PARTICLESIM_DEBUG=1 to see the traceback)"
    )
    monkeypatch.setenv("PARTICLESIM_DEBUG", "1")
    with pytest.raises(RuntimeError, match="kaput"):
        run_reporting_errors(_failing_app(RuntimeError("kaput")), ["boom"])


def test_os_error_and_interrupt_outside_a_run(capsys, tmp_path, monkeypatch):
    monkeypatch.delenv("PARTICLESIM_DEBUG", raising=False)
    blocker = tmp_path / "file"
    blocker.write_text("")
    code = run_reporting_errors(
        app, ["run", str(CONFIGS / "harmonic.yaml"), "--out", str(blocker / "sub")]
    )
    err = capsys.readouterr().err
    assert (
        code == 1 and err.startswith("error: [Errno 20] Not a directory") and err.count("\n") == 1
    )
    assert run_reporting_errors(_failing_app(KeyboardInterrupt()), ["boom"]) == 130
    assert "Traceback" not in capsys.readouterr().err
    assert run_reporting_errors(_failing_app(KeyboardInterrupt()), ["ok"]) == 0
    assert run_reporting_errors(app, ["run", "--nope"]) == 2


def test_disk_full_mid_run_keeps_the_committed_frames(tmp_path, capsys, monkeypatch):
    """An I/O error while writing: one line, exit 1, and the frames written so far stay readable."""
    monkeypatch.delenv("PARTICLESIM_DEBUG", raising=False)
    real_flush = TrajectoryWriter.flush
    calls = {"n": 0}

    def flush_until_full(self):
        calls["n"] += 1
        if calls["n"] > 3:
            raise OSError(28, "No space left on device")
        real_flush(self)

    monkeypatch.setattr(TrajectoryWriter, "flush", flush_until_full)
    scene = tmp_path / "s.yaml"
    scene.write_text(
        "duration: 1\nh: 0.001\nparticles: [{position: [1.0]}]\n"
        "forces: [{type: anchor, point: [0.0], k: 4.0}]\noutput: {flush_frames: 100}\n"
    )
    out = tmp_path / "o"
    code = run_reporting_errors(app, ["run", str(scene), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 1 and err == "error: [Errno 28] No space left on device\n"
    data = read_trajectory(out / "trajectory.h5.partial")
    assert len(data["step"]) == 300  # three blocks of 100 frames were committed
    np.testing.assert_array_equal(data["step"], np.arange(300))


def test_a_crash_mid_run_keeps_a_valid_file_with_status_error(tmp_path, capsys, monkeypatch):
    """An unexpected exception in the physics: one line, exit 1, the frames so far saved."""
    from particlesim.forces.anchor import Anchor

    monkeypatch.delenv("PARTICLESIM_DEBUG", raising=False)
    monkeypatch.setenv("PARTICLESIM_ENGINE", "numpy")  # the numpy steppers call accumulate
    real = Anchor.accumulate
    calls = {"n": 0}

    def accumulate_then_fail(self, x, v, F):
        calls["n"] += 1
        if calls["n"] > 4 * 250:  # rk4: 4 evaluations per step, fail in step 251
            raise ZeroDivisionError("simulated bug")
        real(self, x, v, F)

    monkeypatch.setattr(Anchor, "accumulate", accumulate_then_fail)
    out = tmp_path / "o"
    code = run_reporting_errors(app, ["run", str(CONFIGS / "harmonic.yaml"), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1
    assert err.startswith("error: internal error (ZeroDivisionError: simulated bug)")
    data = read_trajectory(out / "trajectory.h5")
    assert data["parameters"]["status"] == "error"
    np.testing.assert_array_equal(data["step"], np.arange(251))  # every step up to the crash


def test_run_and_a_sweep_member_give_bit_identical_datasets(tmp_path):
    """The same scene, solver and seed through ``run`` and as a ``sweep`` member."""
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(
        f"scene: {CONFIGS / 'cluster.yaml'}\nset: {{duration: 0.05}}\n"
        "grid:\n  solver: [verlet, rk4]\n  h: [0.001]\n"
    )
    res = invoke("sweep", sweep, "--out", tmp_path / "sw", "--jobs", "1", "--json")
    assert res.exit_code == 0, res.output
    members = sorted((tmp_path / "sw" / "members").iterdir())
    assert len(members) == 2
    for solver in ("verlet", "rk4"):
        single = run_json(CONFIGS / "cluster.yaml", "--duration", "0.05", "--solver", solver,
                          "--h", "0.001", "--out", tmp_path / solver)  # fmt: skip
        mine = _datasets(single["output"])
        matches = []
        for m in members:
            theirs = _datasets(m / "trajectory.h5")
            if read_trajectory(m / "trajectory.h5")["parameters"]["solver"] == solver:
                matches.append(theirs)
        assert len(matches) == 1, solver
        for key in ("position", "velocity"):
            assert mine[key].shape == matches[0][key].shape
            assert mine[key].tobytes() == matches[0][key].tobytes(), (solver, key)
