"""One hand-written bad scene per rule, each with its exact one-line message.

The message format is ``file:line:column: key.path: what was expected (got what)``; the CLI
prints each as ``error: <message>``, exits with 3 and writes nothing.
"""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.colliders import COLLIDER_PARAMS
from particlesim.config.errors import SceneError
from particlesim.config.scene import ParticleSpec, Scene
from particlesim.forces import FORCE_PARAMS
from particlesim.solvers import SOLVERS

# Lists that grow as models and registries grow (the rest of each message is exact)
SCENE_KEYS = ", ".join(Scene.model_fields)
PARTICLE_KEYS = ", ".join(ParticleSpec.model_fields)
FORCE_TYPES = ", ".join(FORCE_PARAMS)
GRAVITY_KEYS = ", ".join(FORCE_PARAMS["gravity"].model_fields)
SPRING_KEYS = ", ".join(FORCE_PARAMS["spring"].model_fields)
PLANE_KEYS = ", ".join(COLLIDER_PARAMS["plane"].model_fields)
SOLVER_NAMES = ", ".join(SOLVERS)

HEAD = "duration: 1\nh: 0.1\n"
ONE = HEAD + "particles: [{position: [0]}]\n"
TWO = HEAD + "particles: [{position: [0]}, {position: [1]}]\n"

# (rule, scene text, the exact problem lines)
TABLE = [
    (
        "yaml syntax",
        "duration: [1\nh: 0.1\n",
        ["<scene>:2:2: YAML syntax error: expected ',' or ']', but got ':'"],
    ),
    (
        "duplicate key",
        "duration: 1\nh: 0.1\nh: 0.2\nparticles: [{position: [0]}]\n",
        ["<scene>:3:1: h: duplicate key (first given on line 2)"],
    ),
    (
        "object-constructing tag",
        "duration: !!python/object/apply:os.system [ls]\nh: 0.1\nparticles: [{position: [0]}]\n",
        [
            "<scene>:1:11: duration: YAML tag 'tag:yaml.org,2002:python/object/apply:os.system' "
            "is not allowed"
        ],
    ),
    (
        "custom tag",
        "duration: !seconds 1\nh: 0.1\nparticles: [{position: [0]}]\n",
        ["<scene>:1:11: duration: YAML tag '!seconds' is not allowed"],
    ),
    (
        "bad explicit int",
        "duration: !!int abc\nh: 0.1\nparticles: [{position: [0]}]\n",
        ["<scene>:1:11: duration: 'abc' is not a valid int"],
    ),
    (
        "non-string key",
        "1: 2\n" + ONE,
        ["<scene>:1:1: key 1 must be a string"],
    ),
    (
        "not a mapping",
        "- 1\n- 2\n",
        ["<scene>:1:1: a scene must be a mapping of keys (name, duration, h, ...)"],
    ),
    (
        "empty file",
        "",
        ["<scene>: a scene must be a mapping of keys (name, duration, h, ...)"],
    ),
    (
        "top-level typo",
        ONE + "solvr: rk4\n",
        [
            f"<scene>:4:1: solvr: unknown key 'solvr' (expected one of {SCENE_KEYS}); "
            "did you mean 'solver'?"
        ],
    ),
    (
        "missing key",
        "h: 0.1\nparticles: [{position: [0]}]\n",
        ["<scene>:1:1: duration: required key is missing"],
    ),
    (
        "word for a number",
        "duration: one\nh: 0.1\nparticles: [{position: [0]}]\n",
        ["<scene>:1:1: duration: expected a number (got 'one')"],
    ),
    (
        "nan",
        "duration: 1\nh: .nan\nparticles: [{position: [0]}]\n",
        ["<scene>:2:1: h: expected a finite number (got .nan)"],
    ),
    (
        "inf",
        "duration: .inf\nh: 0.1\nparticles: [{position: [0]}]\n",
        ["<scene>:1:1: duration: expected a finite number (got .inf)"],
    ),
    (
        "overflowing number",
        "duration: 1e400\nh: 0.1\nparticles: [{position: [0]}]\n",
        ["<scene>:1:1: duration: expected a finite number (got .inf)"],
    ),
    (
        "inf in a vector",
        HEAD + "particles: [{position: [0], velocity: [-.inf]}]\n",
        ["<scene>:3:40: particles[0].velocity[0]: expected a finite number (got -.inf)"],
    ),
    (
        "boolean for a number",
        "duration: 1\nh: true\nparticles: [{position: [0]}]\n",
        ["<scene>:2:1: h: expected a number (got 'true')"],
    ),
    (
        "non-positive h",
        "duration: 1\nh: -0.1\nparticles: [{position: [0]}]\n",
        ["<scene>:2:1: h: expected a number > 0 (got -0.1)"],
    ),
    (
        "non-positive mass",
        HEAD + "particles:\n  - {position: [0], mass: 0}\n",
        ["<scene>:4:21: particles[0].mass: expected a number > 0 (got 0)"],
    ),
    (
        "no particles",
        HEAD + "particles: []\n",
        ["<scene>:3:1: particles: expected at least 1 item(s), got 0"],
    ),
    (
        "particle not a mapping",
        HEAD + "particles: [3]\n",
        ["<scene>:3:13: particles[0]: expected a mapping of keys (got 3)"],
    ),
    (
        "particle key typo",
        HEAD + "particles: [{position: [0], mas: 2}]\n",
        [
            f"<scene>:3:29: particles[0].mas: unknown key 'mas' (expected one of {PARTICLE_KEYS}); "
            "did you mean 'mass'?"
        ],
    ),
    (
        "four coordinates",
        HEAD + "particles: [{position: [0, 0, 0, 0]}]\n",
        ["<scene>:3:14: particles[0].position: expected at most 3 item(s), got 4"],
    ),
    (
        "mismatched dimensions",
        HEAD + "particles:\n  - {position: [0, 0]}\n  - {position: [0, 0, 1]}\n",
        ["<scene>:5:6: particles[1].position: expected 2 coordinates like particle 0, got 3"],
    ),
    (
        "fractional count",
        HEAD + "particles: [{generate: {count: 2.5, position: [0]}}]\n",
        ["<scene>:3:25: particles[0].generate.count: expected a whole number (got 2.5)"],
    ),
    (
        "negative seed",
        HEAD + "particles: [{generate: {count: 3, seed: -5, position: [0]}}]\n",
        ["<scene>:3:35: particles[0].generate.seed: expected a number >= 0 (got -5)"],
    ),
    (
        "distribution typo",
        HEAD
        + "particles: [{generate: {count: 3, position: {distribution: unifrom, low: [0], high: [1]}}}]\n",
        [
            "<scene>:3:46: particles[0].generate.position.distribution: unknown distribution "
            "'unifrom' (expected one of uniform, normal, ball); did you mean 'uniform'?"
        ],
    ),
    (
        "distribution key typo",
        HEAD
        + "particles: [{generate: {count: 3, position: {distribution: ball, center: [0], radus: 1}}}]\n",
        [
            "<scene>:3:35: particles[0].generate.position.radius: required key is missing",
            "<scene>:3:79: particles[0].generate.position.radus: unknown key 'radus' (expected one "
            "of distribution, center, radius); did you mean 'radius'?",
        ],
    ),
    (
        "nan standard deviation",
        HEAD
        + "particles: [{generate: {count: 3, position: {distribution: normal, mean: [0], std: .nan}}}]\n",
        ["<scene>:3:79: particles[0].generate.position.std: expected a finite number (got .nan)"],
    ),
    (
        "unknown force type",
        ONE + "forces:\n  - {type: gravty, g: [0]}\n",
        [
            f"<scene>:5:6: forces[0].type: unknown type 'gravty' (expected one of {FORCE_TYPES}); "
            "did you mean 'gravity'?"
        ],
    ),
    (
        "force without type",
        ONE + "forces: [{g: [1]}]\n",
        [f"<scene>:4:10: forces[0].type: required key is missing (one of {FORCE_TYPES})"],
    ),
    (
        "key of another force",
        ONE + "forces: [{type: gravity, g: [1], k: 3}]\n",
        [f"<scene>:4:34: forces[0].k: unknown key 'k' (expected one of {GRAVITY_KEYS})"],
    ),
    (
        "infinite force parameter",
        TWO + "forces: [{type: spring, pairs: [[0, 1]], k: .inf}]\n",
        ["<scene>:4:42: forces[0].k: expected a finite number (got .inf)"],
    ),
    (
        "word for a number-or-list",
        TWO + "forces: [{type: spring, pairs: [[0, 1]], k: stiff}]\n",
        ["<scene>:4:42: forces[0].k: expected a number or a list (got 'stiff')"],
    ),
    (
        "two problems in one force",
        TWO + "forces: [{type: spring, pairs: [[0, 1]], k: stiff, dampin: 3}]\n",
        [
            "<scene>:4:42: forces[0].k: expected a number or a list (got 'stiff')",
            f"<scene>:4:52: forces[0].dampin: unknown key 'dampin' (expected one of {SPRING_KEYS}); "
            "did you mean 'damping'?",
        ],
    ),
    (
        "collider: nan and a typo",
        HEAD
        + "particles: [{position: [0, 1]}]\n"
        + "colliders: [{type: plane, normal: [0, 1], point: [0, .nan], restituton: 0.5}]\n",
        [
            "<scene>:4:54: colliders[0].point[1]: expected a finite number (got .nan)",
            "<scene>:4:61: colliders[0].restituton: unknown key 'restituton' (expected one of "
            f"{PLANE_KEYS}); did you mean 'restitution'?",
        ],
    ),
    (
        "collider type typo",
        HEAD + "particles: [{position: [0, 1]}]\ncolliders: [{type: plnae}]\n",
        [
            f"<scene>:4:14: colliders[0].type: unknown type 'plnae' (expected one of "
            f"{', '.join(COLLIDER_PARAMS)}); did you mean 'plane'?"
        ],
    ),
    (
        "vector of the wrong length",
        HEAD + "particles: [{position: [0, 0]}]\nforces:\n  - {type: gravity, g: [0, 0, -9.8]}\n",
        ["<scene>:5:21: forces[0].g: expected a vector of 2 numbers (the scene is 2-D), got 3"],
    ),
    (
        "particle index out of range",
        TWO + "forces:\n  - {type: spring, pairs: [[0, 2]], k: 1}\n",
        [
            "<scene>:5:32: forces[0].pairs[0][1]: particle index 2 out of range (scene has 2 "
            "particles)"
        ],
    ),
    (
        "unknown solver",
        HEAD + "solver: verlte\nparticles: [{position: [0]}]\n",
        [
            f"<scene>:3:1: solver: unknown solver 'verlte' (known: {SOLVER_NAMES}); "
            "did you mean 'verlet'?"
        ],
    ),
    (
        "nan solver option",
        HEAD + "solver: {name: rk45, rtol: .nan}\nparticles: [{position: [0]}]\n",
        ["<scene>:3:22: solver.rtol: expected a finite number (got .nan)"],
    ),
    (
        "boolean solver option",
        HEAD + "solver: {name: rk45, rtol: true}\nparticles: [{position: [0]}]\n",
        ["<scene>:3:22: solver.rtol: expected a number (got 'true')"],
    ),
    (
        "symplectic solver with drag",
        HEAD + "solver: verlet\nparticles: [{position: [0]}]\nforces: [{type: drag, k: 1}]\n",
        [
            "<scene>:3:1: solver: verlet is symplectic and needs forces that do not depend on "
            "velocity, but forces[0] (drag) do; use rk4 or another explicit solver"
        ],
    ),
    (
        "output key typo",
        ONE + "output: {evry: 3}\n",
        [
            "<scene>:4:10: output.evry: unknown key 'evry' (expected one of every, flush_frames, "
            "flush_seconds); did you mean 'every'?"
        ],
    ),
    (
        "output every zero",
        ONE + "output: {every: 0}\n",
        ["<scene>:4:10: output.every: expected a number > 0 (got 0)"],
    ),
    (
        "too many particles for memory",
        HEAD + "particles: [{generate: {count: 1000000000000000, position: [0]}}]\n",
        None,  # the numbers depend on the machine: checked by fragment below
    ),
]


@pytest.mark.parametrize(("rule", "text", "expected"), TABLE, ids=[t[0] for t in TABLE])
def test_bad_scene_exact_message(rule, text, expected):
    with pytest.raises(SceneError) as info:
        load(text, text=True)
    lines = [str(p) for p in info.value.problems]
    if expected is None:
        assert len(lines) == 1 and lines[0].startswith(
            "<scene>:3:25: particles[0].generate.count: 1000000000000000 particles need about "
        )
        assert "of memory but only" in lines[0] and lines[0].endswith("use fewer particles")
        return
    assert lines == expected


def test_yaml_12_scalars():
    from particlesim.config.yaml_loader import load_yaml

    data, _ = load_yaml(
        "a: [1e-3, 010, 0o17, 0x1F, -.5, '1:30', 1:30, yes, no, on, true, False, ~]", "f"
    )
    assert data["a"] == [
        0.001,
        10,
        15,
        31,
        -0.5,
        "1:30",
        "1:30",
        "yes",
        "no",
        "on",
        True,
        False,
        None,
    ]


def test_all_problems_at_once_one_line_each(tmp_path):
    scene = tmp_path / "bad.yaml"
    scene.write_text(
        "duration: .nan\nh: -1\nsolver: rk44\nparticles:\n  - {position: [0], mass: -2, vel: [1]}\n"
    )
    out = tmp_path / "never"
    res = CliRunner().invoke(app, ["run", str(scene), "--out", str(out)])
    assert res.exit_code == 3
    lines = res.stderr.strip().splitlines()
    assert lines == [
        f"error: {scene}:1:1: duration: expected a finite number (got .nan)",
        f"error: {scene}:2:1: h: expected a number > 0 (got -1)",
        f"error: {scene}:3:1: solver: unknown solver 'rk44' (known: {SOLVER_NAMES}); "
        "did you mean 'rk4'?",
        f"error: {scene}:5:21: particles[0].mass: expected a number > 0 (got -2)",
        f"error: {scene}:5:31: particles[0].vel: unknown key 'vel' (expected one of "
        f"{PARTICLE_KEYS}); did you mean 'velocity'?",
    ]
    assert "Traceback" not in res.output and not out.exists()


def test_solver_typo_on_the_command_line(tmp_path):
    from tests.conftest import CONFIGS

    out = tmp_path / "never"
    res = CliRunner().invoke(
        app, ["run", str(CONFIGS / "harmonic.yaml"), "--solver", "rk-4", "--out", str(out)]
    )
    assert res.exit_code == 3
    assert "unknown solver 'rk-4'" in res.stderr and "did you mean 'rk4'?" in res.stderr
    assert not out.exists()
