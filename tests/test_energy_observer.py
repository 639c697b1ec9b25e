"""The energy observer: max_relative_energy_error covers every step, not only the recorded
frames; the writer stores the frames' energies and computes nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.energy import EnergyObserver, relative_energy_error
from particlesim.implementation import Engine
from particlesim.output.h5md import read_trajectory
from tests.conftest import CONFIGS

runner = CliRunner()


def every_step_errors(scene: str, overrides: dict) -> tuple[float, float, float]:
    """(max |E - E0| / |E0|, the same for E + dissipated, E0) by stepping one step at a time on
    the numpy engine and computing the energies after each step here."""
    setup = load(str(CONFIGS / scene), overrides=overrides)
    setup.engine = Engine.NUMPY
    st = setup.make_stepper()
    system = setup.system

    def energy() -> float:
        return float(system.kinetic_energy(st.y) + system.potential_energy(st.y))

    e0 = energy()
    dev = bal = 0.0
    while not st.done:
        st.advance(1)
        e = energy()
        dev = max(dev, abs(e - e0))
        bal = max(bal, abs(e + st.energy_dissipated - e0))
    return dev / abs(e0), bal / abs(e0), e0


@pytest.mark.parametrize(
    "scene,overrides,frames_miss",
    [
        # Verlet's energy error oscillates with period pi/2 = 157 steps: the frames all land
        # where it is near zero, the worst steps lie between them
        ("harmonic.yaml", {"solver": "verlet", "output.every": 157}, True),
        # drag: K + U falls all the way (the worst is the last frame), K + U + D is the test
        ("projectile_drag.yaml", {"output.every": 97}, False),
    ],
)
@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_max_energy_error_covers_every_step(tmp_path, scene, overrides, frames_miss, engine):
    """The summary's errors are the every-step maxima (which frames alone can miss), the same
    as computed here one step at a time."""
    want, want_balance, e0 = every_step_errors(scene, overrides)
    args = ["run", str(CONFIGS / scene), "--engine", engine, "--out", str(tmp_path / "o")]
    for key, value in overrides.items():
        args += ["--set", f"{key}={value}"]
    res = runner.invoke(app, [*args, "--json", "--no-plots"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    data = read_trajectory(tmp_path / "o" / "trajectory.h5")
    total = data["total_energy"]
    frames_only = float(np.max(np.abs(total - total[0]))) / abs(total[0])
    if frames_miss:
        assert frames_only < 0.1 * want  # the frames miss the worst steps: the test can fail
    if s["energy_statistics"] == "every step":
        assert s["max_relative_energy_error"] == pytest.approx(want, rel=1e-9)
    else:  # a stepper that cannot track every step (said so in the summary)
        assert s["engine"] == "compiled"
        assert s["max_relative_energy_error"] == pytest.approx(frames_only, rel=1e-12)
    assert s["energy_initial"] == pytest.approx(e0, rel=1e-14)
    assert s["energy_final"] == pytest.approx(float(total[-1]), rel=0, abs=0)
    if (
        s["max_relative_energy_balance_error"] is not None
        and s["energy_statistics"] == "every step"
    ):
        assert s["max_relative_energy_balance_error"] == pytest.approx(want_balance, rel=1e-6)
    # the file keeps the run's statistic, and inspect reports it
    assert data["parameters"]["max_relative_energy_error"] == s["max_relative_energy_error"]
    res = runner.invoke(app, ["inspect", str(tmp_path / "o" / "trajectory.h5"), "--json"])
    assert json.loads(res.stdout)["max_relative_energy_error"] == s["max_relative_energy_error"]


def test_observer_with_a_stepper_that_tracks_frames_only():
    """tracks_every_step = False: the frames fed by the observer are the statistics."""
    setup = load(str(CONFIGS / "kepler.yaml"), overrides={"duration": 1.0, "h": 0.01})
    setup.engine = Engine.NUMPY
    st = setup.make_stepper()
    st.tracks_every_step = False
    st.track_energy = False  # (a stepper that ignores tracking)
    obs = EnergyObserver(st)
    st.track_energy = False
    obs.record(0, st.t, st.y)
    errs = []
    while not st.done:
        st.advance(10)
        obs.record(st.steps, st.t, st.y)
        k, u = obs.frame_energies
        errs.append(abs(k + u - obs.energy_initial))
    assert obs.max_relative_energy_error == pytest.approx(
        max(errs) / abs(obs.energy_initial), rel=1e-12
    )


def test_relative_error_uses_the_energy_scale_when_e0_is_zero():
    assert relative_energy_error(2.0, 0.0, 4.0) == 0.5
    assert relative_energy_error(2.0, -4.0, 100.0) == 0.5
    assert relative_energy_error(0.0, 0.0, 0.0) == 0.0
