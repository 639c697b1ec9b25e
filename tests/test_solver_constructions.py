"""The lecture's constructions: each registered RK method equals its textbook build from Euler
calls, on a random state of a scene with springs, drag and gravity (to round-off)."""

import numpy as np
import pytest

from particlesim.build import load

SCENE = """
duration: 1.0
h: 0.01
solver: rk4
particles:
  - {position: [0.0, 0.0, 0.0], velocity: [1.0, 0.0, 0.0], mass: 1.0}
  - {position: [1.0, 0.2, 0.0], velocity: [0.0, 1.0, 0.0], mass: 2.0}
  - {position: [0.5, 1.0, 0.3], velocity: [0.0, 0.0, 1.0], mass: 0.5}
forces:
  - {type: gravity, g: [0.0, -9.81, 0.0]}
  - {type: drag, k: 0.3}
  - {type: spring, pairs: [[0, 1], [1, 2], [0, 2]], k: 50.0, damping: 0.4}
  - {type: anchor, particles: [0], point: [0.0, 0.0, 0.0], k: 10.0, damping: 0.1}
"""


def euler_call(s, h, k):
    """The lecture's Euler step with a given slope: s + h k."""
    return s + h * k


@pytest.fixture
def case():
    setup = load(SCENE, text=True)
    rng = np.random.default_rng(7)
    y = setup.state.y + 0.1 * rng.standard_normal(setup.state.y.shape)
    f = lambda s: setup.system(0.0, s)  # noqa: E731
    return setup, y, f


def one_step(setup, solver, y, h):
    from particlesim.solvers import SOLVERS

    st = SOLVERS[solver].make(setup.system, y, 0.0, h, h)
    st.advance(1)
    assert st.steps == 1
    return st.y


def textbook(name, f, s, h):
    if name == "euler":
        return euler_call(s, h, f(s))
    if name == "midpoint":
        mid = euler_call(s, h / 2, f(s))  # first Euler call: half a step
        return euler_call(s, h, f(mid))  # second: a full step with the midpoint slope
    if name == "rk3":
        k1 = f(s)
        k2 = f(euler_call(s, h / 2, k1))
        k3 = f(euler_call(s, h, -k1 + 2 * k2))
        return euler_call(s, h, (k1 + 4 * k2 + k3) / 6)
    if name == "rk4":
        k1 = f(s)
        k2 = f(euler_call(s, h / 2, k1))
        k3 = f(euler_call(s, h / 2, k2))
        k4 = f(euler_call(s, h, k3))
        return euler_call(s, h, (k1 + 2 * k2 + 2 * k3 + k4) / 6)
    raise AssertionError(name)


@pytest.mark.parametrize("name", ["euler", "midpoint", "rk3", "rk4"])
def test_registry_method_equals_textbook_construction(case, name):
    setup, y, f = case
    h = 0.01
    got = one_step(setup, name, y, h)
    want = textbook(name, f, y, h)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


def test_evaluation_counts_per_step(case):
    from particlesim.solvers import SOLVERS

    setup, y, _ = case
    for name in ["euler", "midpoint", "rk3", "rk4"]:
        before = setup.system.evaluations
        st = SOLVERS[name].make(setup.system, y, 0.0, 0.1, 0.01)
        st.advance(10)
        assert setup.system.evaluations - before == 10 * SOLVERS[name].evals_per_step


def conservative_setup():
    """The same scene without drag and damping (symplectic solvers need v-independent forces)."""
    text = SCENE.replace("  - {type: drag, k: 0.3}\n", "")
    return load(
        text.replace("damping: 0.4", "damping: 0.0").replace("damping: 0.1", "damping: 0.0"),
        text=True,
    )


def test_verlet_costs_one_evaluation_per_step_after_the_first():
    from particlesim.solvers import SOLVERS

    setup = conservative_setup()
    before = setup.system.evaluations
    st = SOLVERS["verlet"].make(setup.system, setup.state.y, 0.0, 1.0, 0.01)
    st.advance(100)
    assert st.steps == 100
    assert setup.system.evaluations - before == 101


def test_velocity_verlet_matches_its_definition():
    from particlesim.solvers import SOLVERS

    setup = conservative_setup()
    y = setup.state.y
    h = 0.02
    a = lambda x: setup.system(0.0, np.stack([x, np.zeros_like(x)]))[1]  # noqa: E731
    x, v = y[0], y[1]
    v_half = v + h / 2 * a(x)
    x1 = x + h * v_half
    v1 = v_half + h / 2 * a(x1)
    st = SOLVERS["verlet"].make(setup.system, y, 0.0, h, h)
    st.advance(1)
    np.testing.assert_allclose(st.y[0], x1, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(st.y[1], v1, rtol=1e-14, atol=1e-14)
