"""Physics sanity and nothing leaking (issue #14, points 7 and 8): a particle starting inside a
solid collider or outside a container is a warning naming it (refused under --strict), a
non-finite start is exit 3, an overflow is a divergence (exit 4) with its data; numpy warnings
and control characters never reach the terminal."""

from __future__ import annotations

import subprocess
import sys

from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.sanity import start_errors, start_warnings
from tests.conftest import without_notices

runner = CliRunner()

INSIDE = """\
duration: 0.05
h: 0.01
particles:
  - {position: [0.0, 0.0]}
  - {position: [3.0, 0.0]}
  - {position: [0.0, -2.0]}
  - {position: [2.0, 0.5]}
colliders:
  - {type: sphere, center: [0, 0], radius: 1}
  - {type: plane, point: [0, -1], normal: [0, 1]}
  - {type: sphere, center: [0, 0], radius: 2.5, inside: true}
"""


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def test_particles_on_the_wrong_side_are_named_per_collider():
    setup = load(INSIDE, text=True)
    found = start_warnings(setup)
    assert [p.path for p in found] == [("colliders", 0), ("colliders", 1), ("colliders", 2)]
    assert "particle(s) 0 start on the solid side of colliders[0] (sphere)" in found[0].message
    assert "particle(s) 2 start on the solid side of colliders[1] (plane)" in found[1].message
    assert "particle(s) 1 start outside the container colliders[2]" in found[2].message
    assert start_errors(setup) == []
    # particle 3 (inside the container, above the plane, outside the ball) is never named
    assert not any("3" in p.message.split("start")[0] for p in found)


def test_a_clean_start_says_nothing():
    text = INSIDE.replace("[0.0, 0.0]", "[1.5, 0.0]").replace("[3.0, 0.0]", "[2.0, 0.0]")
    text = text.replace("[0.0, -2.0]", "[0.0, 1.5]")
    assert start_warnings(load(text, text=True)) == []


def test_run_warns_and_strict_refuses(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(INSIDE)
    res = invoke("run", scene, "--out", tmp_path / "a", "--no-plots", "--json")
    assert res.exit_code == 0
    assert res.stderr.count("warning: ") == 3 and f"{scene}:9:" in res.stderr
    res = invoke("run", scene, "--out", tmp_path / "b", "--strict")
    assert res.exit_code == 3 and res.stderr.startswith(f"error: {scene}:9:")
    assert "(--strict)" in res.stderr and not (tmp_path / "b").exists()


def test_a_non_finite_start_is_exit_3(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(
        "duration: 0.1\nh: 0.01\nparticles:\n"
        "  - generate: {count: 4, seed: 3, position: {distribution: normal, mean: [0.0], "
        "std: 1.0e308}}\n"
    )
    res = invoke("run", scene, "--out", tmp_path / "o")
    assert res.exit_code == 3, res.output
    assert "non-finite position" in res.stderr and not (tmp_path / "o").exists()
    scene.write_text(
        "duration: 0.1\nh: 0.01\nparticles:\n  - generate: {count: 2, position: "
        "{distribution: uniform, low: [-1.0e308], high: [1.0e308]}}\n"
    )
    res = invoke("run", scene, "--out", tmp_path / "o")
    assert res.exit_code == 3 and "overflows" in res.stderr


def test_an_overflow_is_a_divergence_with_no_warning_text(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(
        "duration: 100\nh: 1\nparticles:\n  - {position: [1.0e300], velocity: [1.0e307]}\n"
        "forces:\n  - {type: gravity, g: [1.0e307]}\n"
    )
    messages = {}
    for engine in ("numpy", "compiled"):
        res = subprocess.run(
            [sys.executable, "-m", "particlesim", "run", str(scene), "--engine", engine,
             "--out", str(tmp_path / engine)],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        err = without_notices(res.stderr)  # a first compile adds its one-time notice
        assert res.returncode == 4, res.stderr
        assert err.count("\n") == 1 and "diverged at step" in err, res.stderr
        assert "Warning" not in err and (tmp_path / engine / "trajectory.h5").is_file()
        messages[engine] = err
    # both name the particle and stop at the same step (the numpy check once summed the state,
    # and huge finite entries overflowing the sum stopped it a step early, naming "?")
    assert "particle(s) 0;" in messages["numpy"]
    assert messages["numpy"] == messages["compiled"]


def test_control_characters_are_escaped_in_messages(tmp_path):
    scene = tmp_path / "bad\x1b[2J.yaml"
    scene.write_text("duration: 1\n")
    res = invoke("run", scene, "--out", tmp_path / "o")
    assert res.exit_code == 3 and "\x1b" not in res.stderr and "\\x1b[2J" in res.stderr
    res = invoke("run", tmp_path / "missing\x07.yaml")
    assert "\x07" not in res.stderr and "\\x07" in res.stderr
