"""The notebook API: particlesim.simulate (path, bundled name, YAML text or dict; in memory or
out=) and particlesim.read (finished or .partial) give the same Result; errors speak Python;
the README's notebook session runs as written."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

import particlesim
from particlesim.config.errors import SceneError
from particlesim.outdir import MARKER
from tests.conftest import CONFIGS, ROOT

BALL = {
    "duration": 1.0,
    "h": 0.01,
    "particles": [{"position": [0, 0], "velocity": [3, 4]}],
    "forces": [{"type": "gravity", "g": [0, -9.81]}],
}


def test_a_dict_scene_runs_in_memory_against_the_closed_form(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = particlesim.simulate(BALL)
    assert r.path is None and list(tmp_path.iterdir()) == []  # nothing left on disk
    assert r.status == "completed" and r.frames == 101
    assert r.t.shape == (101,) and r.x.shape == r.v.shape == (101, 1, 2) and r.m.shape == (1,)
    # rk4 is exact for a constant force: x = v0 t + g t^2 / 2
    expected = np.stack([3 * r.t, 4 * r.t - 9.81 / 2 * r.t**2], axis=1)
    np.testing.assert_allclose(r.x[:, 0], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.total_energy, r.kinetic_energy + r.potential_energy)
    assert r.summary["status"] == "completed" and r.summary["steps"] == 100
    assert set(r.observables) >= {"kinetic_energy", "potential_energy", "total_energy"}


@pytest.mark.parametrize(
    "scene",
    [
        "harmonic",
        "harmonic.yaml",
        str(CONFIGS / "harmonic.yaml"),
        (CONFIGS / "harmonic.yaml").read_text(),
    ],
    ids=["name", "name.yaml", "path", "yaml-text"],
)
def test_every_form_of_scene_gives_the_same_run(scene):
    r = particlesim.simulate(scene, solver="verlet")
    ref = particlesim.simulate(CONFIGS / "harmonic.yaml", solver="verlet")
    np.testing.assert_array_equal(r.x, ref.x)
    assert r.summary["solver"] == "verlet"


def test_overrides_are_scene_keys_or_dotted_paths():
    r = particlesim.simulate(BALL, duration=0.5, **{"forces.0.g": [0, -1.62]})
    assert r.t[-1] == 0.5
    np.testing.assert_allclose(r.x[-1, 0, 1], 4 * 0.5 - 1.62 / 2 * 0.25, atol=1e-12)


def test_out_writes_the_usual_files_and_read_returns_the_same_object(tmp_path):
    r = particlesim.simulate("kepler", out=tmp_path / "k", duration=1.0)
    assert {p.name for p in (tmp_path / "k").iterdir()} == {
        MARKER,  # particlesim's own-folder marker (what --force / force=True may clear)
        "trajectory.h5",
        "trajectory.png",
        "energy.png",
    }
    back = particlesim.read(tmp_path / "k" / "trajectory.h5")
    assert type(back) is type(r) and back.path == r.path
    for name in ("t", "step", "x", "v", "m", "kinetic_energy", "potential_energy", "total_energy"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    for key in ("name", "status", "solver", "h", "steps", "t_final", "force_evaluations"):
        assert back.summary[key] == r.summary[key], key
    assert back.summary["resolved_scene"]["name"] == "kepler"  # JSON decoded


def test_read_takes_a_killed_runs_partial(tmp_path):
    r = particlesim.simulate("kepler", out=tmp_path / "k", duration=1.0, plots=False)
    final = tmp_path / "k" / "trajectory.h5"
    shutil.copy(final, tmp_path / "k" / "trajectory.h5.partial")
    final.unlink()
    back = particlesim.read(final)  # the finished name: its .partial is read
    assert back.path.name == "trajectory.h5.partial"
    np.testing.assert_array_equal(back.x, r.x)


def test_errors_speak_python(tmp_path):
    particlesim.simulate(BALL, out=tmp_path / "o", plots=False)
    with pytest.raises(FileExistsError) as exc:
        particlesim.simulate(BALL, out=tmp_path / "o")
    assert "force=True" in str(exc.value) and "--" not in str(exc.value)
    particlesim.simulate(BALL, out=tmp_path / "o", force=True, plots=False)
    with pytest.raises(SceneError) as exc:
        particlesim.simulate(BALL, h=1e-9)
    assert "max_steps=" in str(exc.value) and "--" not in str(exc.value)
    with pytest.raises(SceneError, match="unknown key 'vel'"):
        particlesim.simulate({**BALL, "particles": [{"position": [0, 0], "vel": [1, 1]}]})
    with pytest.raises(SceneError, match="no bundled scene has that name"):
        particlesim.simulate("keplr")
    with pytest.raises(OSError, match="file not found"):
        particlesim.read(tmp_path / "nothing.h5")


def test_the_readme_notebook_session_runs(tmp_path, monkeypatch):
    readme = (ROOT / "README.md").read_text()
    section = readme.split("### In a notebook: `simulate` and `read`", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    r = scope["r"]
    assert (tmp_path / "results/ball/trajectory.h5").is_file()
    assert r.frames == 101 and scope["same"].frames == 101
