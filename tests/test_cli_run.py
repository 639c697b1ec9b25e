"""`particlesim run` end to end: bundled scenes, the H5MD layout, the JSON summary, exit codes."""

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.cli.app import app
from tests.conftest import CONFIGS

runner = CliRunner()
BUNDLED = sorted(CONFIGS.glob("*.yaml"))


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("scene", BUNDLED, ids=lambda p: p.stem)
def test_every_bundled_scene_runs_a_few_steps(scene, tmp_path):
    from particlesim.build import load

    setup = load(str(scene))
    h = setup.h
    res = invoke("run", scene, "--duration", 5 * h, "--out", tmp_path / "o", "--json", "--no-plots")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["status"] == "completed"
    if setup.solver.adaptive:  # its h is only the first trial step
        assert summary["steps"] == summary["stats"]["accepted"] >= 1
    else:
        assert summary["steps"] == 5
    assert summary["t_final"] == pytest.approx(5 * h, rel=1e-12)


def test_h5md_layout_and_json_summary(tmp_path):
    out = tmp_path / "proj"
    res = invoke("run", CONFIGS / "projectile.yaml", "--out", out, "--json")
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    for key in (
        "status",
        "steps",
        "force_evaluations",
        "wall_time_s",
        "setup_time_s",
        "t_final",
        "energy_initial",
        "energy_final",
        "max_relative_energy_error",
        "output",
    ):
        assert key in s
    assert s["steps"] == 2000 and s["force_evaluations"] == 8000
    assert (out / "trajectory.png").stat().st_size > 0 and (out / "energy.png").stat().st_size > 0
    with h5py.File(s["output"], "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == b"particlesim"  # fixed-length (H5MD 1.1)
        assert "version" in f["h5md/creator"].attrs
        pos = f["particles/all/position"]
        assert pos["value"].shape == (201, 1, 2)  # every 10th of 2000 steps, plus the first
        assert pos["step"][-1] == 2000 and pos["time"][-1] == pytest.approx(2.0)
        assert f["particles/all/velocity/value"].shape == (201, 1, 2)
        assert f["particles/all/mass"][()].tolist() == [1.0]
        box = f["particles/all/box"]
        assert box.attrs["dimension"] == 2 and [
            b.decode() if isinstance(b, bytes) else b for b in box.attrs["boundary"]
        ] == ["none", "none"]
        for name in ("kinetic_energy", "potential_energy", "total_energy"):
            g = f[f"observables/{name}"]
            assert g["value"].shape == g["step"].shape == g["time"].shape == (201,)
        params = f["parameters/particlesim"].attrs
        assert params["status"] == "completed"
        assert params["solver"] == "rk4" and params["h"] == 1e-3
        assert params["scene_text"] == (CONFIGS / "projectile.yaml").read_text()
        assert json.loads(params["resolved_scene"])["forces"][0]["type"] == "gravity"
        assert "numpy" in json.loads(params["versions"])
        # the trajectory is the analytic parabola to round-off (RK4 is exact on quadratics)
        t = pos["time"][()]
        x = pos["value"][:, 0, :]
        np.testing.assert_allclose(x[:, 0], 7 * t, atol=1e-11)
        np.testing.assert_allclose(x[:, 1], 7 * t - 0.5 * 9.81 * t**2, atol=1e-11)
        e = f["observables/total_energy/value"][()]
        np.testing.assert_allclose(e, 49.0, rtol=1e-12)


def test_overrides_and_human_summary(tmp_path):
    res = invoke(
        "run",
        CONFIGS / "harmonic.yaml",
        "--solver",
        "verlet",
        "--h",
        "0.05",
        "--duration",
        "1",
        "--out",
        tmp_path / "h",
    )
    assert res.exit_code == 0, res.output
    assert "verlet" in res.stdout and "20 steps" in res.stdout


def test_invalid_scene_exit_3_nothing_written(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: 1\nh: 0.1\nparticles:\n  - {position: [0], mass: -1}\n")
    out = tmp_path / "never"
    res = invoke("run", bad, "--out", out)
    assert res.exit_code == 3
    assert f"{bad}:4:" in res.stderr and "particles[0].mass" in res.stderr
    assert "Traceback" not in res.output
    assert not out.exists()


def test_usage_error_is_exit_2(tmp_path):
    res = invoke("run", CONFIGS / "harmonic.yaml", "--h", "abc")
    assert res.exit_code == 2


def test_existing_output_needs_force(tmp_path):
    out = tmp_path / "o"
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots").exit_code == 0
    res = invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots")
    assert res.exit_code == 2 and "--force" in res.stderr
    assert (
        invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots", "--force").exit_code
        == 0
    )


def test_divergence_exit_4_keeps_valid_prefix(tmp_path):
    # Explicit Euler on an undamped stiff spring grows by sqrt(1 + (h w)^2) per step: with
    # h w = 10 the state overflows to inf after a few hundred steps.
    scene = tmp_path / "stiff.yaml"
    scene.write_text(
        "duration: 100\nh: 0.1\nsolver: euler\nparticles: [{position: [1.0]}]\n"
        "forces: [{type: anchor, point: [0.0], k: 10000.0}]\noutput: {every: 7}\n"
    )
    out = tmp_path / "o"
    res = invoke("run", scene, "--out", out, "--json", "--no-plots")
    assert res.exit_code == 4
    s = json.loads(res.stdout)
    assert s["status"] == "diverged"
    assert "diverged at step" in res.stderr and "particle(s) 0" in res.stderr
    with h5py.File(out / "trajectory.h5", "r") as f:
        assert f["parameters/particlesim"].attrs["status"] == "diverged"
        x = f["particles/all/position/value"][()]
        steps = f["particles/all/position/step"][()]
        assert np.isfinite(x).all()
        assert steps[-1] == s["steps"] == s["failure"]["step"] - 1
        assert list(steps[:-1]) == list(range(0, steps[-1], 7))[: len(steps) - 1]


def test_python_m_entry_point():
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "particlesim", "--help"], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and "run" in r.stdout
