"""Bundled scenes as package data: `particlesim scenes`, bundled names wherever a scene path is
expected (an existing path wins), `scenes --copy`, and the commands from a folder outside the
repository."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from particlesim import bundled
from particlesim.build import load
from particlesim.cli.app import app
from tests.conftest import CONFIGS

runner = CliRunner()


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def test_the_bundled_scenes_are_the_repository_configs():
    assert bundled.configs_dir() == CONFIGS.resolve()
    names = [s.name for s in bundled.list_bundled()]
    assert names == sorted(p.stem for p in CONFIGS.glob("*.yaml"))
    sweeps = [s.name for s in bundled.list_bundled(sweeps=True)]
    assert sweeps == sorted(f"sweeps/{p.stem}" for p in (CONFIGS / "sweeps").glob("*.yaml"))


def test_scenes_lists_every_scene_with_a_one_line_description():
    res = invoke("scenes")
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    for s in bundled.list_bundled():
        (line,) = [x for x in lines if x.split()[:1] == [s.name]]
        assert s.description and "\n" not in s.description and len(s.description) <= 102
        assert line.endswith(s.description)
    data = json.loads(invoke("scenes", "--json").stdout)
    assert [s["name"] for s in data["scenes"]] == [s.name for s in bundled.list_bundled()]
    assert "sweeps/solvers_kepler" in [s["name"] for s in data["sweeps"]]


def test_a_description_is_its_first_sentence():
    (harmonic,) = [s for s in bundled.list_bundled() if s.name == "harmonic"]
    assert (
        harmonic.description
        == "A 1-D harmonic oscillator, x'' = -(k/m) x, omega = 2 rad/s, over one period."
    )


@pytest.mark.parametrize("name", ["harmonic", "harmonic.yaml"])
def test_a_bundled_name_loads_from_any_folder(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    setup = load(name)
    assert setup.name == "harmonic"
    assert Path(setup.source.file) == CONFIGS.resolve() / "harmonic.yaml"


def test_an_existing_path_wins_over_a_bundled_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (CONFIGS / "harmonic.yaml").read_text().replace("name: harmonic", "name: mine")
    Path("harmonic").write_text(text)
    assert load("harmonic").name == "mine"
    Path("harmonic").unlink()
    Path("harmonic.yaml").write_text(text)
    assert load("harmonic.yaml").name == "mine"
    assert load("harmonic").name == "harmonic"  # "harmonic" is no path here: the bundled one


def test_an_unknown_name_is_one_located_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = invoke("run", "keplr", "--no-plots")
    assert res.exit_code == 3
    assert res.stderr.strip() == (
        "error: keplr: file not found, and no bundled scene has that name "
        "(`particlesim scenes` lists them)"
    )
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("name", ["../configs/kepler", "/etc/passwd", ".hidden", ""])
def test_names_that_leave_the_folder_are_not_bundled(name):
    assert bundled.find(name) is None


def test_copy_writes_the_scene_and_refuses_to_overwrite(tmp_path):
    res = invoke("scenes", "--copy", "kepler", tmp_path / "mine")
    assert res.exit_code == 0, res.output
    target = tmp_path / "mine" / "kepler.yaml"
    assert target.read_bytes() == (CONFIGS / "kepler.yaml").read_bytes()
    assert res.stdout.strip() == f"wrote {target}"
    target.write_text("edited")
    res = invoke("scenes", "--copy", "kepler", tmp_path / "mine")
    assert res.exit_code == 2 and "already exists" in res.stderr
    assert target.read_text() == "edited"
    assert invoke("scenes", "--copy", "kepler", tmp_path / "mine", "--force").exit_code == 0
    assert target.read_bytes() == (CONFIGS / "kepler.yaml").read_bytes()
    res = invoke("scenes", "--copy", "keplr", tmp_path)
    assert res.exit_code == 2 and "no bundled scene 'keplr' (known: binary_star," in res.stderr
    assert invoke("scenes", tmp_path).exit_code == 2  # DIR without --copy


def test_copy_defaults_to_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert invoke("scenes", "--copy", "projectile").exit_code == 0
    assert (tmp_path / "projectile.yaml").is_file()


def test_a_sweep_names_a_bundled_scene(tmp_path):
    sweep = (CONFIGS / "sweeps" / "solvers_kepler.yaml").read_text()
    (tmp_path / "s.yaml").write_text(sweep.replace("scene: ../kepler.yaml", "scene: kepler"))
    from particlesim.sweep import load_sweep

    assert load_sweep(tmp_path / "s.yaml").scene_source.file == str(
        CONFIGS.resolve() / "kepler.yaml"
    )


def test_headline_commands_from_an_empty_folder(tmp_path):
    """`particlesim run kepler` and `particlesim convergence --solver rk4` outside the
    repository (shortened; .ci/run runs them in full from an installed wheel)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "particlesim"]
    run = subprocess.run(
        [*cmd, "run", "kepler", "--duration", "0.05", "--json", "--no-plots"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["output"] == str(Path("results/kepler/trajectory.h5"))
    assert (tmp_path / "results/kepler/trajectory.h5").is_file()
    conv = subprocess.run(
        [
            *cmd,
            "convergence",
            "--solver",
            "rk4",
            "--levels",
            "2",
            "--repeats",
            "1",
            "--json",
            "--no-plots",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert conv.returncode == 0, conv.stderr
    data = json.loads(conv.stdout)
    assert data["scene"] == "kepler_orbit" and [s["solver"] for s in data["solvers"]] == ["rk4"]
    assert (tmp_path / "results/kepler_orbit/convergence/convergence.json").is_file()


def test_a_copied_sweep_runs_from_its_new_folder(tmp_path):
    target = bundled.copy("sweeps/solvers_kepler", tmp_path)
    assert target == tmp_path / "solvers_kepler.yaml"
    assert "scene: kepler\n" in target.read_text()
    from particlesim.sweep import load_sweep

    sweep = load_sweep(target)
    assert sweep.scene_source.file == str(CONFIGS.resolve() / "kepler.yaml")
