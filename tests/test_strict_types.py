"""YAML 1.2 core schema and strict types everywhere (issue #14, point 6): text where a number
or boolean is needed is a located exit 3, ``1_0`` and ``yes`` are text, dates are text."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.config.load import read_scene_text, validate_scene
from particlesim.config.yaml_loader import load_yaml

BASE = """\
duration: 0.05
h: 0.01
particles:
  - {position: [1.0], velocity: [0.0]}
forces:
  - {type: anchor, point: [0.0], k: 4.0}
"""


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1_0", "1_0"),
        ("1_000.5", "1_000.5"),
        ("yes", "yes"),
        ("on", "on"),
        ("2024-01-15", "2024-01-15"),
        ("2024-01-15T10:00:00Z", "2024-01-15T10:00:00Z"),
        ("1:30", "1:30"),
        ("'0.01'", "0.01"),
        ("<<", "<<"),
        ("=", "="),
        ("010", 10),
        ("0x1F", 31),
        ("0o17", 15),
        ("1e-3", 0.001),
        (".5", 0.5),
        ("+1.5E+2", 150.0),
        ("true", True),
        ("~", None),
    ],
)
def test_yaml_12_core_scalars(text, value):
    data, _ = load_yaml(f"a: {text}\n", "s.yaml")
    assert data["a"] == value and type(data["a"]) is type(value)


def errors(extra: str, base: str = BASE) -> list[str]:
    try:
        validate_scene(read_scene_text(base + extra, "s.yaml"))
    except SceneError as exc:
        return [str(p) for p in exc.problems]
    return []


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            "output: {every: 1_0}\n",
            "s.yaml:7:10: output.every: expected a whole number (got '1_0')",
        ),
        (
            "output: {every: '10'}\n",
            "s.yaml:7:10: output.every: expected a whole number (got '10')",
        ),
        ("output: {flush_seconds: '1.5'}\n", "output.flush_seconds: expected a number (got '1.5')"),
        (
            "colliders:\n  - {type: plane, point: [0.0], normal: [1.0], two_sided: yes}\n",
            "colliders[0].two_sided: expected true or false (got 'yes')",
        ),
        ("groups: {a: ['0']}\n", "groups.a[0]: expected a whole number (got '0')"),
    ],
)
def test_text_where_a_number_or_boolean_is_needed_is_refused(extra, message):
    found = errors(extra)
    assert len(found) == 1 and found[0].endswith(message), found


def test_quoted_numbers_in_every_model():
    text = BASE.replace("h: 0.01", "h: '0.01'").replace("k: 4.0", "k: '4.0'")
    text = text.replace("position: [1.0]", "position: ['1.0']")
    found = errors("", text)
    assert [f.split(": ", 2)[1] for f in found] == ["h", "particles[0].position[0]", "forces[0].k"]
    assert all("(got '" in f for f in found)


def test_dates_and_words_in_free_text_are_text():
    assert errors("description: 2024-01-15\nname: '2024-01-15'\n") == []
    assert errors("description: yes\n") == []


def test_solver_options_and_overrides_are_strict_too(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(BASE + "solver: {name: rk45, rtol: '1e-6'}\n")
    runner = CliRunner()
    res = runner.invoke(app, ["run", str(scene), "--out", str(tmp_path / "o")])
    assert res.exit_code == 3 and "solver.rtol: expected a number (got '1e-6')" in res.stderr
    scene.write_text(BASE)
    res = runner.invoke(app, ["run", str(scene), "--out", str(tmp_path / "o"), "--set", "h='0.01'"])
    assert res.exit_code == 3 and "expected a number (got '0.01')" in res.stderr
    res = runner.invoke(
        app, ["run", str(scene), "--out", str(tmp_path / "o"), "--set", "output.every=1_0"]
    )
    assert res.exit_code == 3 and "(got '1_0')" in res.stderr
    assert not (tmp_path / "o").exists()
