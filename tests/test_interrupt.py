"""Interruptions: SIGINT/SIGTERM save and exit 130/143; SIGKILL leaves a readable prefix.

The kill test runs real ``python -m particlesim run`` processes and signals them at random
moments; each time the file must open and its frames must be exactly (bit for bit) the first
frames of an uninterrupted integration of the same scene.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.engine import integrate
from particlesim.output.h5md import read_trajectory
from particlesim.runner import run

# Three particles on anchors in gravity, 2-D; every step recorded, flushed every 32 frames or
# 20 ms. 10^6 steps: no kill below comes near the end.
KILL_SCENE = """\
name: kill
duration: 1000.0
h: 0.001
solver: rk4
particles:
  - {position: [1.0, 0.0], velocity: [0.0, 1.0]}
  - {position: [0.0, 2.0], velocity: [0.5, 0.0], mass: 2.0}
  - {position: [-1.0, 0.5], velocity: [0.0, -0.3], mass: 0.5}
forces:
  - {type: anchor, point: [0.0, 0.0], k: 4.0}
  - {type: gravity, g: [0.0, -1.0]}
output: {every: 1, flush_frames: 32, flush_seconds: 0.02}
"""


def reference_states(scene: Path, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (steps + 1, n, d) of the uninterrupted integration."""
    stepper = load(str(scene)).make_stepper()
    xs, vs = [stepper.y[0].T.copy()], [stepper.y[1].T.copy()]
    for _ in range(steps):
        stepper.advance(1)
        xs.append(stepper.y[0].T.copy())
        vs.append(stepper.y[1].T.copy())
    return np.asarray(xs), np.asarray(vs)


def test_kill_at_random_moments_keeps_an_exact_prefix(tmp_path):
    scene = tmp_path / "kill.yaml"
    scene.write_text(KILL_SCENE)
    rng = random.Random()
    env = dict(os.environ, PYTHONPATH=os.environ.get("PYTHONPATH", str(Path.cwd())))
    procs = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        out = tmp_path / sig.name
        procs[sig] = (
            subprocess.Popen(
                [sys.executable, "-m", "particlesim", "run", str(scene), "--out", str(out)]
                + ["--no-plots", "--json"],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                env=env,
                text=True,
            ),
            out,
        )
    delays = {}
    deadline = time.monotonic() + 60
    for sig, (proc, out) in procs.items():
        while not (out / "trajectory.h5.partial").exists():  # the run has begun
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.005)
        delays[sig] = rng.uniform(0.05, 0.5)
    start = time.monotonic()
    for sig in sorted(procs, key=lambda s: delays[s]):
        time.sleep(max(0.0, start + delays[sig] - time.monotonic()))
        procs[sig][0].send_signal(sig)
    results = {
        sig: (proc.communicate(timeout=60), proc.returncode) for sig, (proc, _) in procs.items()
    }

    files = {}
    for sig, ((stdout, stderr), rc) in results.items():
        out = procs[sig][1]
        info = f"{sig.name} after {delays[sig]:.3f} s: rc={rc} {stderr}"
        assert "Traceback" not in stderr, info
        if sig is signal.SIGKILL:
            assert rc == -signal.SIGKILL, info
            path = out / "trajectory.h5.partial"
            assert path.exists() and not (out / "trajectory.h5").exists(), info
        else:
            assert rc == {signal.SIGINT: 130, signal.SIGTERM: 143}[sig], info
            assert not (out / "trajectory.h5.partial").exists(), info
            path = out / "trajectory.h5"
            summary = json.loads(stdout)
            assert summary["status"] == "interrupted" and summary["signal"] == sig.name, info
        files[sig] = (read_trajectory(path), info)

    most = max(len(d["step"]) for d, _ in files.values())
    ref_x, ref_v = reference_states(scene, most)
    for sig, (data, info) in files.items():
        k = len(data["step"])
        assert k >= 1, info
        np.testing.assert_array_equal(data["step"], np.arange(k), err_msg=info)
        np.testing.assert_array_equal(data["position"], ref_x[:k], err_msg=info)
        np.testing.assert_array_equal(data["velocity"], ref_v[:k], err_msg=info)
        params = data["parameters"]
        if sig is signal.SIGKILL:
            assert params["status"] == "running", info
        else:
            assert params["status"] == "interrupted" and params["stop_signal"] == sig.name
            assert params["steps"] == k - 1 and params["frames"] == k, info
            assert params["t_final"] == data["time"][-1], info

    res = CliRunner().invoke(
        app, ["inspect", str(procs[signal.SIGKILL][1] / "trajectory.h5.partial")]
    )
    assert res.exit_code == 0, res.output
    k = len(files[signal.SIGKILL][0]["step"])
    assert "status     incomplete" in res.stdout
    assert f"recovered  {k} complete frames" in res.stdout


def _scene(tmp_path: Path, every: int = 1, duration: float = 50.0) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(
        f"duration: {duration}\nh: 0.001\nparticles: [{{position: [1.0], velocity: [0.0]}}]\n"
        f"forces: [{{type: anchor, point: [0.0], k: 4.0}}]\noutput: {{every: {every}}}\n"
    )
    return p


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_in_process_saves_and_exits(tmp_path, sig, code, monkeypatch):
    """The CLI run of a scene signalled mid-run: exit 130/143, a complete file, status set."""
    import particlesim.engine as engine

    calls = {"n": 0}
    real = engine.integrate

    def integrate_and_signal(stepper, every, observers=(), progress=None, *args, **kwargs):
        def progress_and_kill(steps, t):
            calls["n"] += 1
            if calls["n"] == 3:
                os.kill(os.getpid(), sig)

        return real(stepper, every, observers, progress_and_kill, *args, **kwargs)

    monkeypatch.setattr("particlesim.runner.integrate", integrate_and_signal)
    before_term, before_int = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    out = tmp_path / "o"
    res = CliRunner().invoke(
        app, ["run", str(_scene(tmp_path)), "--out", str(out), "--no-plots", "--json"]
    )
    assert res.exit_code == code, res.output
    s = json.loads(res.stdout)
    assert s["status"] == "interrupted" and s["signal"] == sig.name
    assert 0 < s["steps"] < 50_000
    assert f"interrupted by {sig.name} at step {s['steps']}" in res.stderr
    data = read_trajectory(out / "trajectory.h5")
    assert data["parameters"]["status"] == "interrupted"
    assert data["step"][-1] == s["steps"] == data["parameters"]["steps"]
    # the handlers are restored afterwards
    assert signal.getsignal(signal.SIGTERM) == before_term
    assert signal.getsignal(signal.SIGINT) == before_int


def test_stop_is_honoured_inside_a_long_recording_interval(tmp_path):
    """With every = 10^6 the engine still asks for a stop between small chunks of steps.

    The stop request turns true at the engine's sixth question, whatever the engine's speed (a
    time-based request let the compiled engine finish all 10^6 steps first)."""
    setup = load(str(_scene(tmp_path, every=10**6, duration=1000.0)))
    stepper = setup.make_stepper()
    asked = {"n": 0}

    def should_stop() -> bool:
        asked["n"] += 1
        return asked["n"] > 5

    outcome = integrate(stepper, setup.every, should_stop=should_stop)
    assert outcome.status == "interrupted"
    assert 0 < outcome.steps < setup.every  # stopped long before the first recorded step
    assert outcome.frames == 2  # the first state and the state it stopped at


def test_api_run_without_signal_handling_leaves_handlers_alone(tmp_path):
    before = signal.getsignal(signal.SIGINT)
    seen = []

    def progress(steps, t):
        seen.append(signal.getsignal(signal.SIGINT))

    run(load(str(_scene(tmp_path, duration=0.1))), tmp_path / "o", plots=False,
        handle_signals=False, progress=progress)  # fmt: skip
    assert seen and all(h is before for h in seen)
