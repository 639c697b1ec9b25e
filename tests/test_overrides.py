"""Dotted-key overrides: parsing, application before validation, located errors, `run --set`."""

import json
import math

import h5py
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.config.load import read_scene_file
from particlesim.config.overrides import Origin, apply, make_override, parse_assignment, parse_key
from tests.conftest import CONFIGS

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.mark.parametrize(
    "key, path",
    [
        ("h", ("h",)),
        ("forces.0.G", ("forces", 0, "G")),
        ("forces[0].G", ("forces", 0, "G")),
        ("particles.1.velocity.0", ("particles", 1, "velocity", 0)),
        ("output.every", ("output", "every")),
    ],
)
def test_parse_key(key, path):
    assert parse_key(key) == path


@pytest.mark.parametrize("key", ["", "a..b", ".h", "forces[x].G", " h"])
def test_parse_key_rejects_malformed(key):
    with pytest.raises(ValueError):
        parse_key(key)


def test_overrides_reach_nested_keys_and_leave_the_source_alone():
    src = read_scene_file(CONFIGS / "kepler.yaml")
    before = json.dumps(src.data)
    new = apply(src, {"forces.0.G": 2.0, "particles.1.mass": 0.25, "output.every": 7})
    assert new.data["forces"][0]["G"] == 2.0
    assert new.data["particles"][1]["mass"] == 0.25
    assert new.data["output"]["every"] == 7
    assert json.dumps(src.data) == before


def test_override_creates_a_missing_mapping(write_scene):
    path = write_scene(
        """
        duration: 1.0
        h: 0.1
        particles: [{position: [0.0]}]
        """
    )
    setup = load(str(path), overrides={"output.every": 5})
    assert setup.every == 5


def test_bad_override_value_is_reported_at_the_override():
    origin = Origin("--set forces.0.G=abc")
    with pytest.raises(SceneError) as exc:
        load(str(CONFIGS / "kepler.yaml"), overrides=[make_override("forces.0.G", "abc", origin)])
    assert [str(p) for p in exc.value.problems] == [
        "--set forces.0.G=abc: forces[0].G: expected a number (got 'abc')"
    ]


def test_problems_outside_the_override_stay_in_the_scene_file(write_scene):
    path = write_scene(
        """
        duration: 1.0
        h: 0.1
        particles: [{position: [0.0], mass: -1}]
        """
    )
    with pytest.raises(SceneError) as exc:
        load(str(path), overrides=[parse_assignment("h=-2")])
    msgs = sorted(str(p) for p in exc.value.problems)
    assert msgs[0] == "--set h=-2: h: expected a number > 0 (got -2)"
    assert msgs[1].startswith(f"{path}:3:")
    assert "particles[0].mass: expected a number > 0" in msgs[1]


def test_build_problems_under_an_override_are_located_there():
    # a 3-vector for a 2-D scene passes the model but fails the force builder
    with pytest.raises(SceneError) as exc:
        load(str(CONFIGS / "projectile.yaml"), overrides=[parse_assignment("forces.0.g=[0, 1, 2]")])
    (problem,) = exc.value.problems
    assert str(problem).startswith("--set forces.0.g=[0, 1, 2]: forces[0].g: ")


@pytest.mark.parametrize(
    "assignment, message",
    [
        ("forces.3.G=1", "forces[3]: index 3 is out of range (forces has 1 entries)"),
        ("h.x=1", "h: h is a single value; it has no key 'x'"),
        ("forces.G=1", "forces: forces is a list: expected an index, got 'G'"),
        ("forces.0.G=[1", "forces[0].G: YAML syntax error"),
        ("forces.0.G", "forces.0.G: expected KEY=VALUE"),
        ("forces.0.Gx=1", "forces[0].Gx: unknown key 'Gx' (expected one of type, G, softening"),
        ("solver=rk5", "solver: unknown solver 'rk5'"),
    ],
)
def test_run_set_errors_exit_3_naming_the_override(assignment, message, tmp_path):
    res = invoke("run", CONFIGS / "kepler.yaml", "--set", assignment, "--out", tmp_path / "o")
    assert res.exit_code == 3, res.output
    assert res.stderr.startswith(f"error: --set {assignment}: {message}")
    assert "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_run_set_changes_the_physics(tmp_path):
    # harmonic.yaml: x'' = -(k/m) x, x(0) = 1; with k = 16, x(T) = cos(4 T)
    out = tmp_path / "o"
    res = invoke(
        "run", CONFIGS / "harmonic.yaml", "--set", "forces.0.k=16", "--set", "duration=0.5",
        "--out", out, "--json", "--no-plots",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    with h5py.File(out / "trajectory.h5") as f:
        x_final = f["particles/all/position/value"][-1, 0, 0]
        resolved = json.loads(f["parameters/particlesim"].attrs["resolved_scene"])
    assert resolved["forces"][0]["k"] == 16.0
    # RK4, h = 0.01, omega = 4: global error ~ T (h omega)^4 / 120 ~ 1e-8 per unit amplitude
    assert x_final == pytest.approx(math.cos(2.0), abs=1e-6)
    assert abs(x_final - math.cos(1.0)) > 0.5  # the unmodified scene would give cos(1)


def test_set_values_are_yaml_1_2(tmp_path):
    ov = parse_assignment("h=1e-3")
    assert ov.value == 1e-3 and isinstance(ov.value, float)
    assert parse_assignment("forces.0.g=[0, -9.81]").value == [0, -9.81]
    assert parse_assignment("name=kepler two").value == "kepler two"


@settings(max_examples=150, deadline=None)
@given(
    key=st.text(alphabet="forcesparticlesh.[]0123456789xG_", min_size=0, max_size=20),
    value=st.text(max_size=20),
)
def test_any_set_is_a_valid_scene_or_a_scene_error(key, value):
    """Whatever --set says, loading gives a Setup or a SceneError naming the option."""
    try:
        ov = parse_assignment(f"{key}={value}")
        load(str(CONFIGS / "harmonic.yaml"), overrides=[ov])
    except SceneError as exc:
        assert exc.problems
        assert all(p.file == f"--set {key}={value}" or p.file.endswith("harmonic.yaml")
                   for p in exc.problems)  # fmt: skip


def test_a_control_character_is_a_located_error_not_a_traceback(tmp_path):
    scene = tmp_path / "ctl.yaml"
    scene.write_text("duration: 1.0\nh: 0.1\x01\n")
    res = invoke("run", scene, "--out", tmp_path / "o")
    assert res.exit_code == 3
    assert res.stderr.startswith(f"error: {scene}:2:7: character #x0001 is not allowed in YAML")
    res = invoke("run", CONFIGS / "harmonic.yaml", "--set", "h=0.1\x01", "--out", tmp_path / "o")
    assert res.exit_code == 3
    assert res.stderr.startswith(
        "error: --set h=0.1\\x01: h: character #x0001 is not allowed in YAML"  # escaped
    )


ADAPTIVE = """
duration: 1.0
h: 0.01
solver: {name: rk45, rtol: 1.0e-8}
particles: [{position: [1.0], velocity: [0.0]}]
forces: [{type: anchor, point: [0.0], k: 4.0}]
"""


@pytest.mark.parametrize(
    "args, solver, rtol",
    [
        (["--solver", "rk45"], "rk45", 1e-8),  # the scene's own solver keeps its options
        (["--solver", "rk4"], "rk4", None),  # another solver drops them
        (["--set", "solver.rtol=1e-6"], "rk45", 1e-6),
        (["-O", "rtol=1e-6", "--solver", "rk45"], "rk45", 1e-6),
        (["--set", "solver=rk45", "--set", "solver.atol=1e-12"], "rk45", 1e-8),
    ],
)
def test_solver_overrides_and_options(write_scene, tmp_path, args, solver, rtol):
    path = write_scene(ADAPTIVE)
    res = invoke("run", path, *args, "--out", tmp_path / "o", "--json", "--no-plots")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout.splitlines()[-1])
    assert summary["solver"] == solver
    assert summary["solver_options"].get("rtol") == rtol


@pytest.mark.parametrize(
    "args, origin",
    [
        (["--set", "solver.rtol=abc"], "--set solver.rtol=abc"),
        (["-O", "rtol=abc"], "--solver-option rtol=abc"),
    ],
)
def test_bad_solver_option_names_its_option(write_scene, tmp_path, args, origin):
    res = invoke("run", write_scene(ADAPTIVE), *args, "--out", tmp_path / "o")
    assert res.exit_code == 3
    assert res.stderr.startswith(f"error: {origin}: solver.rtol: expected a number (got 'abc')")
