"""Scene loading: numbers, defaults, step plans, and located errors."""

import numpy as np
import pytest

from particlesim.build import load
from particlesim.config.errors import SceneError
from particlesim.solvers.base import plan_steps

GOOD = """
duration: 1
h: 1e-3
particles:
  - {position: [0, 0], velocity: [1, 0], mass: 2}
forces:
  - {type: gravity, g: [0, -9.81]}
"""


def test_yaml_12_numbers_and_defaults():
    s = load(GOOD, text=True)
    assert s.h == 0.001 and isinstance(s.h, float)
    assert s.solver.name == "rk4" and s.every == 1 and s.name == "scene"
    assert s.state.d == 2 and s.state.n == 1 and s.state.m[0] == 2.0


@pytest.mark.parametrize(
    ("duration", "h", "steps", "last"),
    [
        (3.0, 1e-4, 30000, 1e-4),
        (1.0, 0.3, 4, 0.1),
        (0.1, 0.1, 1, 0.1),
        (1.0, 3.0, 1, 1.0),
        (2 * np.pi, 2 * np.pi / 7, 7, 2 * np.pi / 7),
    ],
)
def test_step_plan_ends_exactly_on_duration(duration, h, steps, last):
    n, h_last = plan_steps(duration, h)
    assert n == steps
    assert h_last == pytest.approx(last, rel=1e-9)
    assert (n - 1) * h + h_last == pytest.approx(duration, rel=1e-12)


def test_run_ends_exactly_at_duration():
    s = load(GOOD.replace("h: 1e-3", "h: 0.3"), text=True)
    st = s.make_stepper()
    st.advance(100)
    assert st.steps == 4 and st.t == 1.0


def test_generated_particles_are_seeded_and_shaped():
    text = """
    duration: 1
    h: 0.1
    particles:
      - {position: [0, 0, 0]}
      - generate: {count: 50, seed: 4, position: {distribution: ball, center: [1, 1, 1], radius: 0.5},
                   velocity: {distribution: normal, mean: [0, 0, 0], std: 0.1},
                   mass: {distribution: uniform, low: 1, high: 2}}
    """
    a, b = load(text, text=True), load(text, text=True)
    assert a.state.n == 51 and a.state.d == 3
    np.testing.assert_array_equal(a.state.y, b.state.y)
    r = np.linalg.norm(a.state.x[1:] - 1.0, axis=1)
    assert r.max() <= 0.5
    assert np.all((a.state.m[1:] >= 1) & (a.state.m[1:] <= 2))


BAD = [
    (
        "unknown top key",
        "duration: 1\nh: 0.1\nparticles: [{position: [0]}]\nsolvr: rk4\n",
        4,
        "solvr",
        "did you mean 'solver'",
    ),
    (
        "wrong type",
        "duration: one\nh: 0.1\nparticles: [{position: [0]}]\n",
        1,
        "duration",
        "expected a number",
    ),
    (
        "non-positive mass",
        "duration: 1\nh: 0.1\nparticles:\n  - {position: [0], mass: 0}\n",
        4,
        "particles[0].mass",
        "expected a number > 0",
    ),
    (
        "non-positive h",
        "duration: 1\nh: -0.1\nparticles: [{position: [0]}]\n",
        2,
        "h",
        "expected a number > 0",
    ),
    (
        "vector length",
        "duration: 1\nh: 0.1\nparticles:\n  - {position: [0, 0]}\n  - {position: [0, 0, 1]}\n",
        5,
        "particles[1].position",
        "expected 2 coordinates",
    ),
    (
        "g length",
        "duration: 1\nh: 0.1\nparticles: [{position: [0, 0]}]\nforces:\n  - {type: gravity, g: [0, 0, -9.8]}\n",
        5,
        "forces[0].g",
        "vector of 2 numbers",
    ),
    (
        "pair out of range",
        "duration: 1\nh: 0.1\nparticles: [{position: [0]}, {position: [1]}]\nforces:\n  - {type: spring, pairs: [[0, 2]], k: 1}\n",
        5,
        "forces[0].pairs[0][1]",
        "out of range",
    ),
    (
        "unknown force",
        "duration: 1\nh: 0.1\nparticles: [{position: [0]}]\nforces:\n  - {type: gravty, g: [0]}\n",
        5,
        "forces[0].type",
        "did you mean 'gravity'",
    ),
    (
        "unknown solver",
        "duration: 1\nh: 0.1\nsolver: rk5\nparticles: [{position: [0]}]\n",
        3,
        "solver",
        "unknown solver 'rk5'",
    ),
    (
        "duplicate key",
        "duration: 1\nh: 0.1\nh: 0.2\nparticles: [{position: [0]}]\n",
        3,
        "h",
        "duplicate key",
    ),
    (
        "symplectic with drag",
        "duration: 1\nh: 0.1\nsolver: verlet\nparticles: [{position: [0]}]\nforces: [{type: drag, k: 1}]\n",
        3,
        "solver",
        "velocity",
    ),
    ("missing key", "h: 0.1\nparticles: [{position: [0]}]\n", None, "duration", "required"),
]


@pytest.mark.parametrize(("label", "text", "line", "key", "fragment"), BAD, ids=[b[0] for b in BAD])
def test_bad_scenes_name_line_and_key(label, text, line, key, fragment):
    with pytest.raises(SceneError) as info:
        load(text, text=True)
    problems = info.value.problems
    match = [p for p in problems if key == p.__str__().split(": ")[1]]
    assert match, [str(p) for p in problems]
    p = match[0]
    assert fragment in p.message
    if line is not None:
        assert p.line == line
    assert str(p).startswith(f"<scene>:{line}:" if line is not None else "<scene>")


def test_all_problems_reported_at_once():
    text = "duration: -1\nh: 0\nparticles: [{position: [0], mass: -2}]\nbogus: 1\n"
    with pytest.raises(SceneError) as info:
        load(text, text=True)
    keys = {p.__str__().split(": ")[1] for p in info.value.problems}
    assert {"duration", "h", "particles[0].mass", "bogus"} <= keys
