"""Bounded input (issue #14, point 2): alias bombs, huge or endless files and deep nesting are
one located exit 3 found before anything is expanded, on every way in (a scene, --set, -O, a
solver variant, a stored scene under run --from, a sweep file); sweeps and convergence get the
size guard of run (members, steps, output size) and refuse with the numbers."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import pytest
from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.config.yaml_loader import MAX_DEPTH, MAX_VALUES, load_yaml
from tests.conftest import CONFIGS

runner = CliRunner()


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def bomb(levels: int = 9) -> str:
    """A "billion laughs": 10^levels values from a few hundred characters of flow YAML."""
    parts = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(1, levels + 1):
        parts.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    return "{" + ", ".join(parts) + "}"


BASE = """\
duration: 0.05
h: 0.01
particles:
  - {position: [1.0], velocity: [0.0]}
forces:
  - {type: anchor, point: [0.0], k: 4.0}
"""


def one_error(res, code: int = 3) -> str:
    assert res.exit_code == code, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.output
    return lines[0]


def test_the_loader_refuses_an_alias_bomb_without_expanding_it():
    with pytest.raises(SceneError) as exc:
        load_yaml(f"description: {bomb()}\n", "s.yaml")
    (p,) = exc.value.problems
    assert p.line == 1 and f"more than {MAX_VALUES} values" in p.message
    # a modest use of aliases stays fine
    data, _ = load_yaml("a: &x [1, 2]\nb: *x\n", "s.yaml")
    assert data == {"a": [1, 2], "b": [1, 2]}


def test_nesting_limit_just_below_and_above():
    ok = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    load_yaml(f"d: {ok[1:-1]}\n", "s.yaml")  # MAX_DEPTH levels below the top mapping
    for depth in (MAX_DEPTH + 1, 5000):  # 5000: deeper than PyYAML's recursion allows
        with pytest.raises(SceneError) as exc:
            load_yaml("d: " + "[" * depth + "]" * depth + "\n", "s.yaml")
        assert f"nesting deeper than {MAX_DEPTH} levels" in exc.value.problems[0].message


def test_alias_bomb_in_a_scene_file(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(BASE + f"description: {bomb()}\n")
    line = one_error(invoke("run", scene, "--out", tmp_path / "o"))
    assert f"{scene}:7:" in line and "expands to more than" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "extra",
    [
        ["--set", f"description={bomb()}"],
        ["-O", f"rtol={bomb()}"],
    ],
    ids=["set", "solver-option"],
)
def test_alias_bomb_through_the_command_line(tmp_path, extra):
    scene = tmp_path / "s.yaml"
    scene.write_text(BASE)
    line = one_error(invoke("run", scene, "--out", tmp_path / "o", *extra))
    assert "expands to more than" in line and ("--set" in line or "--solver-option" in line)


def test_alias_bomb_in_a_solver_variant(tmp_path):
    res = invoke("convergence", "--solver", f"rk4:compensated={bomb()}", "--out", tmp_path / "o")
    assert res.exit_code in (2, 3), res.output
    assert "expands to more than" in res.stderr and "Traceback" not in res.output


def test_alias_bomb_and_deep_json_in_a_stored_scene(tmp_path):
    out = tmp_path / "o"
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots").exit_code == 0
    crafted = tmp_path / "c.h5"
    crafted.write_bytes((out / "trajectory.h5").read_bytes())
    with h5py.File(crafted, "r+") as f:
        f["parameters/particlesim"].attrs["scene_text"] = BASE + f"description: {bomb()}\n"
    line = one_error(invoke("run", "--from", crafted, "--out", tmp_path / "o2"))
    assert "expands to more than" in line
    with h5py.File(crafted, "r+") as f:
        attrs = f["parameters/particlesim"].attrs
        attrs["scene_text"] = BASE
        scene = json.loads(attrs["resolved_scene"])
        deep = "[" * 5000 + "]" * 5000  # json.loads itself fails on it (RecursionError)
        attrs["resolved_scene"] = json.dumps(scene)[:-1] + f', "x": {deep}}}'
    one_error(invoke("run", "--from", crafted, "--out", tmp_path / "o3"))


def test_dev_zero_and_huge_files_are_refused_at_once(tmp_path):
    line = one_error(invoke("run", "/dev/zero"))
    assert "larger than the limit" in line
    line = one_error(invoke("sweep", "/dev/zero"))
    assert "larger than the limit" in line
    big = tmp_path / "big.yaml"
    big.write_text(BASE + "description: '" + "x" * (17 << 20) + "'\n")
    assert "larger than the limit" in one_error(invoke("explain", big))


def write_sweep(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "sweep.yaml"
    p.write_text(f"scene: {CONFIGS / 'harmonic.yaml'}\n" + body)
    return p


def test_a_sweep_of_a_million_members_is_refused_before_any_is_built(tmp_path, monkeypatch):
    import particlesim.sweep.spec as spec

    def no_build(*a, **k):  # proves the refusal comes before any member is validated
        raise AssertionError("a member was built")

    monkeypatch.setattr(spec, "validate_scene", no_build)
    values = ", ".join(f"{0.01 + i * 1e-5!r}" for i in range(1000))
    path = write_sweep(tmp_path, f"grid:\n  h: [{values}]\n  duration: [{values}]\n")
    line = one_error(invoke("sweep", path, "--out", tmp_path / "o"))
    assert "sweep.yaml:2:" in line and "1e+06 members" in line and "limit of 10000" in line
    assert not (tmp_path / "o").exists()


def test_a_sweep_member_over_the_step_limit_is_refused_up_front(tmp_path):
    path = write_sweep(tmp_path, "grid:\n  h: [1.0e-3, 1.0e-9]\n")
    line = one_error(invoke("sweep", path, "--out", tmp_path / "o"))
    assert "sweep.yaml:3:" in line and "3.14e+09 steps" in line and "--max-steps" in line
    assert not (tmp_path / "o").exists()
    # --max-steps raises the limit as for run (here: the guard then moves on to the disk)
    path = write_sweep(tmp_path, "grid:\n  h: [1.0e-3, 1.0e-4]\n")
    assert one_error(invoke("sweep", path, "--out", tmp_path / "o", "--max-steps", 5000))


def test_a_sweep_whose_files_would_not_fit_is_refused(tmp_path, monkeypatch):
    import particlesim.size_limits as sl

    monkeypatch.setattr(sl, "free_bytes", lambda path: 3 << 20)
    path = write_sweep(tmp_path, "grid:\n  h: [0.01, 0.02]\n")
    line = one_error(invoke("sweep", path, "--out", tmp_path / "o"))
    assert "2 members' output is estimated at" in line and "free under" in line
    assert not (tmp_path / "o").exists()


def test_convergence_with_too_many_levels_is_refused_with_the_numbers(tmp_path):
    line = one_error(invoke("convergence", "--levels", 60, "--out", tmp_path / "o"))
    assert "--levels 60" in line and "1.48e+20 steps" in line and "--levels 19 or fewer" in line
    assert not (tmp_path / "o").exists()
    line = one_error(
        invoke("convergence", "--levels", 4, "--max-steps", 100, "--out", tmp_path / "o")
    )
    assert "limit of 100" in line
