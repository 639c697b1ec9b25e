"""Stability diagnosis: the registry's limits are true, the verdicts and the CLI warning/--strict."""

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.solvers import SOLVERS
from particlesim.stability import diagnose, verdict
from tests.conftest import scene_text

runner = CliRunner()

OSC = scene_text(
    """
    duration: 1.0
    h: 0.01
    solver: rk4
    particles:
      - {position: [1.0], velocity: [0.0], mass: 1.0}
    forces:
      - {type: anchor, point: [0.0], k: 1.0}
    """
)

BOUNDED = [
    n
    for n, info in SOLVERS.items()
    if not info.adaptive and info.stability_limit_imag and math.isfinite(info.stability_limit_imag)
]


def amplitude_after(name, z, steps=400):
    """max |state| after ``steps`` steps of h omega = z on x'' = -x (omega = 1)."""
    setup = load(OSC, text=True)
    st = SOLVERS[name].make(setup.system, setup.state.y, 0.0, steps * z, z)
    st.advance(steps)
    return float(np.hypot(st.y[0, 0, 0], st.y[1, 0, 0])) if st.failure is None else math.inf


@pytest.mark.parametrize("name", BOUNDED)
def test_registered_limits_are_what_the_solvers_do(name):
    """Just below the registered h*omega limit the oscillator stays bounded; just above, it grows
    (400 steps at 1.03x the limit multiply the amplitude by far more than 10)."""
    limit = SOLVERS[name].stability_limit_imag
    assert amplitude_after(name, 0.97 * limit) < 10
    assert amplitude_after(name, 1.03 * limit) > 10


def test_known_limits():
    assert SOLVERS["euler"].stability_limit_imag == 0.0  # unstable for any h, undamped
    assert SOLVERS["rk4"].stability_limit_imag == pytest.approx(2 * math.sqrt(2), rel=1e-12)
    assert SOLVERS["verlet"].stability_limit_imag == pytest.approx(2.0, rel=1e-9)
    assert SOLVERS["yoshida4"].stability_limit_imag == pytest.approx(1.5734, abs=1e-4)
    for name in ("backward_euler", "implicit_midpoint"):
        assert SOLVERS[name].stability_limit_imag is None  # A-stable
    assert amplitude_after("euler", 0.01, 2000) > 1.05  # grows even at h omega = 0.01


def test_verdicts_and_suggestions():
    rk4 = SOLVERS["rk4"]
    assert verdict(rk4, 0.01, 280.0).ok  # h omega = 2.8 < 2.83
    bad = verdict(rk4, 0.01, 290.0)
    assert not bad.ok and bad.limit == pytest.approx(2.828, abs=1e-3)
    assert bad.suggested_h == pytest.approx(0.9 * 2 * math.sqrt(2) / 290.0, rel=1e-6)
    assert "backward_euler" in bad.message and "2.828" in bad.message
    euler = verdict(SOLVERS["euler"], 1e-6, 1.0)
    assert not euler.ok and euler.suggested_h is None and "every h" in euler.message
    # damping helps Euler: |1 + h lambda| <= 1 iff h <= gamma / omega^2 for gamma << omega
    damped = verdict(SOLVERS["euler"], 0.002, 200.0, 50.0)
    assert not damped.ok and damped.suggested_h == pytest.approx(0.9 * 50 / 200**2, rel=0.05)
    assert verdict(SOLVERS["euler"], 0.001, 200.0, 50.0).ok
    assert verdict(SOLVERS["backward_euler"], 10.0, 1e4).ok
    assert verdict(SOLVERS["rk45"], 1.0, 1e4).ok  # adaptive: stays stable by itself
    assert verdict(rk4, 1.0, 0.0).ok


def test_frequency_estimate_of_springs():
    """One pair: exactly sqrt(k/mu) with the reduced mass; a chain: an upper bound within 2x of the
    largest eigenfrequency of its stiffness matrix (Gershgorin)."""
    pair = load(
        scene_text(
            """
            duration: 1.0
            h: 0.01
            particles:
              - {position: [0.0], mass: 1.0}
              - {position: [1.0], mass: 3.0}
            forces:
              - {type: spring, pairs: [[0, 1]], k: 300.0, damping: 2.0}
            """
        ),
        text=True,
    )
    report = diagnose(pair.system, pair.solver, pair.h)
    assert report.omega == pytest.approx(math.sqrt(300 / 0.75), rel=1e-12)
    assert report.gamma == pytest.approx(2.0 / 0.75, rel=1e-12)
    n, k = 8, 1e4
    particles = "\n".join(f"  - {{position: [{i}.0], mass: 1.0}}" for i in range(n))
    pairs = [[i, i + 1] for i in range(n - 1)]
    chain = load(
        f"duration: 1.0\nh: 0.02\nparticles:\n{particles}\nforces:\n"
        f"  - {{type: spring, pairs: {pairs}, k: {k}}}\n",
        text=True,
    )
    K = np.zeros((n, n))
    for i, j in pairs:
        K[[i, j], [i, j]] += k
        K[i, j] -= k
        K[j, i] -= k
    true = math.sqrt(np.linalg.eigvalsh(K).max())
    est = diagnose(chain.system, chain.solver, chain.h).omega
    assert true <= est <= 2 * true and est == pytest.approx(2 * math.sqrt(k), rel=1e-12)


def test_cli_warns_and_strict_refuses(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(OSC.replace("k: 1.0", "k: 1.0e6").replace("h: 0.01", "h: 0.01"))
    res = runner.invoke(app, ["run", str(scene), "--out", str(tmp_path / "a"), "--no-plots"])
    assert "warning:" in res.stderr and f"{scene}:3:" in res.stderr
    assert "h <= 0.00255" in res.stderr  # 0.9 * 2 sqrt 2 / 1000
    res = runner.invoke(
        app, ["run", str(scene), "--out", str(tmp_path / "b"), "--no-plots", "--strict"]
    )
    assert res.exit_code == 3
    assert res.stderr.startswith(f"error: {scene}:3:") and "\n" not in res.stderr.strip()
    assert not (tmp_path / "b").exists()  # nothing written
    ok = runner.invoke(
        app,
        ["run", str(scene), "--out", str(tmp_path / "c"), "--no-plots", "--strict", "--h", "0.002"],
    )
    assert ok.exit_code == 0 and "warning" not in ok.stderr


def test_energy_growth_check_stops_a_run(tmp_path):
    """Euler on an undamped oscillator gains energy every step: (1 + (h omega)^2)^n; with
    --max-energy-growth 2 the run stops (exit 4) once the energy has doubled, far before any
    overflow, and says why."""
    scene = tmp_path / "e.yaml"
    scene.write_text(
        OSC.replace("solver: rk4", "solver: euler")
        .replace("duration: 1.0", "duration: 100.0")
        .replace("h: 0.01", "h: 0.1")
    )
    res = runner.invoke(
        app,
        [
            "run",
            str(scene),
            "--out",
            str(tmp_path / "o"),
            "--no-plots",
            "--max-energy-growth",
            "2",
            "--json",
        ],
    )
    assert res.exit_code == 4
    import json

    s = json.loads(res.stdout)
    assert "grew" in s["failure"]["reason"]
    # (1.01)^n > 2 first at n = 70
    assert s["steps"] == 70
    plain = runner.invoke(app, ["run", str(scene), "--out", str(tmp_path / "p"), "--no-plots"])
    assert plain.exit_code == 0  # without the check the (finite) blow-up completes
