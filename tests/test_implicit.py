"""Implicit solvers (backward_euler, implicit_midpoint) and the forces' Jacobian-vector products."""

import numpy as np
import pytest

from particlesim.build import load
from particlesim.config.errors import SceneError
from particlesim.forces.base import Force
from particlesim.solvers import SOLVERS
from tests.conftest import scene_text

SCENE = scene_text(
    """
    duration: 1.0
    h: 0.01
    solver: backward_euler
    particles:
      - {position: [0.0, 0.0, 0.0], velocity: [1.0, 0.0, 0.0], mass: 1.0}
      - {position: [1.0, 0.2, 0.0], velocity: [0.0, 1.0, 0.0], mass: 2.0}
      - {position: [0.5, 1.0, 0.3], velocity: [0.0, 0.0, 1.0], mass: 0.5}
    forces:
      - {type: gravity, g: [0.0, -9.81, 0.0]}
      - {type: drag, k: 0.3}
      - {type: spring, pairs: [[0, 1], [1, 2], [0, 2]], k: 50.0, damping: 0.4}
      - {type: anchor, particles: [0], point: [0.0, 0.0, 0.0], k: 10.0, damping: 0.1}
      - {type: anchor, particles: [1, 2], point: [0.0, 1.0, 0.0], k: 3.0, rest_length: 0.5}
      - {type: nbody, G: 0.5, softening: 0.1}
    """
)


def test_analytic_jacobian_products_match_finite_differences():
    """Each force's jvp against the base class's central difference (error ~ eps^(2/3))."""
    setup = load(SCENE, text=True)
    rng = np.random.default_rng(3)
    x = setup.state.y[0] + 0.1 * rng.standard_normal(setup.state.y[0].shape)
    v = rng.standard_normal(x.shape)
    dx, dv = rng.standard_normal(x.shape), rng.standard_normal(x.shape)
    kinds = []
    for f in setup.system.forces:
        assert type(f).jvp is not Force.jvp  # every built-in force has its analytic product
        got, want = np.zeros_like(x), np.zeros_like(x)
        f.jvp(x, v, dx, dv, got)
        Force.jvp(f, x, v, dx, dv, want)
        scale = max(1.0, float(np.max(np.abs(want))))
        np.testing.assert_allclose(got, want, atol=1e-7 * scale)
        kinds.append(f.kind)
    assert kinds == ["gravity", "drag", "spring", "anchor", "anchor", "nbody"]


def test_finite_difference_default_serves_forces_without_a_product():
    """A force added later without jvp still works with the implicit solvers: the default
    central difference matches the analytic product of a spring to ~1e-7."""

    from particlesim.forces.spring import DampedSprings

    class PlainSprings(DampedSprings):
        jvp = Force.jvp  # as if the force had no analytic product

    setup = load(SCENE, text=True)
    spring = setup.system.forces[2]
    plain = PlainSprings(spring.i, spring.j, spring.k, spring.c, spring.r)
    rng = np.random.default_rng(5)
    x, v = setup.state.y[0], setup.state.y[1]
    dx, dv = rng.standard_normal(x.shape), rng.standard_normal(x.shape)
    a, b = np.zeros_like(x), np.zeros_like(x)
    spring.jvp(x, v, dx, dv, a)
    plain.jvp(x, v, dx, dv, b)
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6)


def test_jacobian_products_are_linear_and_not_trivial():
    """A broken product (e.g. one that ignores dx) must not pass: J(2 dx, 0) = 2 J(dx, 0) != 0."""
    setup = load(SCENE, text=True)
    rng = np.random.default_rng(4)
    x, v = setup.state.y[0], setup.state.y[1]
    dx = rng.standard_normal(x.shape)
    for f in setup.system.forces[2:]:
        a, b = np.zeros_like(x), np.zeros_like(x)
        f.jvp(x, v, dx, np.zeros_like(x), a)
        f.jvp(x, v, 2 * dx, np.zeros_like(x), b)
        assert np.max(np.abs(a)) > 0
        np.testing.assert_allclose(b, 2 * a, rtol=1e-6, atol=1e-9)


OSC = scene_text(
    """
    duration: 2.0
    h: 0.1
    solver: rk4
    particles:
      - {position: [1.0, 0.0], velocity: [0.0, 0.5], mass: 2.0}
    forces:
      - {type: anchor, point: [0.0, 0.0], k: 50.0}
    """
)


def linear_map(solver, h, omega):
    """The exact one-step matrix on (x, v) of each method for x'' = -omega^2 x."""
    w2 = omega * omega
    if solver == "backward_euler":  # (I - h A)^-1
        return np.linalg.inv(np.array([[1.0, -h], [h * w2, 1.0]]))
    # implicit midpoint: Cayley transform (I - h/2 A)^-1 (I + h/2 A)
    A = np.array([[0.0, 1.0], [-w2, 0.0]])
    return np.linalg.solve(np.eye(2) - h / 2 * A, np.eye(2) + h / 2 * A)


@pytest.mark.parametrize("solver", ["backward_euler", "implicit_midpoint"])
def test_linear_oscillator_matches_the_exact_method_map(solver):
    """On a linear force both methods are rational maps of h A; 20 steps at h omega = 0.5 must
    equal the matrix power to the CG / Newton tolerance."""
    setup = load(OSC, text=True)
    omega = 5.0
    st = SOLVERS[solver].make(setup.system, setup.state.y, 0.0, 2.0, 0.1)
    st.advance(20)
    R = np.linalg.matrix_power(linear_map(solver, 0.1, omega), 20)
    for c in range(2):
        want = R @ np.array([setup.state.y[0, c, 0], setup.state.y[1, c, 0]])
        np.testing.assert_allclose([st.y[0, c, 0], st.y[1, c, 0]], want, rtol=1e-9, atol=1e-10)


def test_backward_euler_numerical_damping_is_as_documented():
    """Energy of an undamped linear oscillator shrinks by exactly 1/(1 + (h omega)^2) per step."""
    setup = load(OSC, text=True)
    e = lambda y: setup.system.kinetic_energy(y) + setup.system.potential_energy(y)  # noqa: E731
    st = SOLVERS["backward_euler"].make(setup.system, setup.state.y, 0.0, 2.0, 0.1)
    st.advance(10)
    assert e(st.y) / e(setup.state.y) == pytest.approx((1 + 0.5**2) ** -10, rel=1e-9)


def test_implicit_midpoint_is_stable_at_large_h_omega_and_conserves_energy():
    """h omega = 50: far past any explicit limit; the Cayley map has |eigenvalues| = 1."""
    setup = load(
        OSC.replace("h: 0.1", "h: 10.0").replace("duration: 2.0", "duration: 1000.0"), text=True
    )
    e = lambda y: setup.system.kinetic_energy(y) + setup.system.potential_energy(y)  # noqa: E731
    st = SOLVERS["implicit_midpoint"].make(setup.system, setup.state.y, 0.0, 1000.0, 10.0)
    st.advance(100)
    assert st.failure is None
    assert e(st.y) == pytest.approx(e(setup.state.y), rel=1e-9)
    assert st.stats["newton_iterations"] >= 200 and st.stats["cg_iterations"] > 0


def test_fixed_point_iteration_fails_clearly_beyond_its_convergence_limit():
    """Fixed-point iteration contracts only for h omega < 2: at h omega = 5 it must stop the run
    with a diagnosis (status diverged, last good state kept), while Newton converges."""
    text = OSC.replace("h: 0.1", "h: 1.0").replace(
        "solver: rk4", "solver: {name: implicit_midpoint, iteration: fixed_point}"
    )
    setup = load(text, text=True)
    st = setup.make_stepper()
    st.advance(2)
    assert st.failure is not None and st.steps == 0
    assert "did not converge" in st.failure.reason and "newton" in st.failure.reason
    np.testing.assert_array_equal(st.y, setup.state.y)
    ok = SOLVERS["implicit_midpoint"].make(setup.system, setup.state.y, 0.0, 2.0, 1.0)
    ok.advance(2)
    assert ok.failure is None and ok.steps == 2


def test_implicit_options_are_validated():
    with pytest.raises(SceneError, match="unknown option 'tol' for solver backward_euler"):
        load(OSC.replace("solver: rk4", "solver: {name: backward_euler, tol: 1.0e-9}"), text=True)
    with pytest.raises(SceneError, match="iteration"):
        load(
            OSC.replace("solver: rk4", "solver: {name: implicit_midpoint, iteration: magic}"),
            text=True,
        )


def test_implicit_solvers_accept_velocity_dependent_forces():
    """Unlike the symplectic splittings, they handle damping (drag, damped springs) directly."""
    setup = load(SCENE, text=True)
    for solver in ("backward_euler", "implicit_midpoint"):
        st = SOLVERS[solver].make(setup.system, setup.state.y, 0.0, 1.0, 0.01)
        st.advance(100)
        assert st.failure is None and st.t == 1.0
        ref = SOLVERS["rk4"].make(setup.system, setup.state.y, 0.0, 1.0, 0.001)
        ref.advance(1000)
        err = float(np.max(np.abs(st.y - ref.y)))
        assert err < (0.2 if solver == "backward_euler" else 5e-3)


def test_definite_jacobian_of_compressed_springs():
    """A spring compressed below its rest length has negative transverse stiffness, so
    dx.(dF/dx)dx > 0 for a sideways dx: A = M - h^2 K is indefinite at large h and CG breaks
    down. The definite approximation clamps that stiffness at 0: dx.J dx <= 0 for every dx."""
    setup = load(
        scene_text(
            """
            duration: 1.0
            h: 0.1
            particles:
              - {position: [0.0, 0.0], mass: 1.0}
              - {position: [0.5, 0.0], mass: 1.0}
              - {position: [0.2, 0.9], mass: 1.0}
            forces:
              - {type: spring, pairs: [[0, 1], [1, 2]], k: 100.0, rest_length: 1.0, damping: 0.5}
              - {type: anchor, particles: [2], point: [0.0, 0.0], k: 10.0, rest_length: 2.0}
            """
        ),
        text=True,
    )
    x, v = setup.state.y[0], np.ones_like(setup.state.y[0])
    sideways = np.zeros_like(x)
    sideways[1, 1] = 1.0  # particle 1 moves perpendicular to the compressed spring 0-1
    zero = np.zeros_like(x)
    rng = np.random.default_rng(6)
    for f in setup.system.forces:
        exact, definite = np.zeros_like(x), np.zeros_like(x)
        f.jvp(x, v, sideways, zero, exact)
        f.definite_jvp(x, v, sideways, zero, definite)
        if f.kind == "spring":
            assert np.vdot(sideways, exact) > 0  # the exact Jacobian is indefinite here
        for _ in range(20):
            dx = rng.standard_normal(x.shape)
            out = np.zeros_like(x)
            f.definite_jvp(x, v, dx, zero, out)
            assert np.vdot(dx, out) <= 1e-12
            # symmetric: a.(J b) == b.(J a)
            b = rng.standard_normal(x.shape)
            jb = np.zeros_like(x)
            f.definite_jvp(x, v, b, zero, jb)
            assert np.vdot(dx, jb) == pytest.approx(np.vdot(b, out), rel=1e-9, abs=1e-9)


def test_large_steps_on_a_stiff_chain_fall_back_to_the_definite_jacobian():
    """configs/stiff_chain.yaml at h = 0.5 s (h omega = 100): the swinging chain compresses
    springs, CG meets negative curvature, and the solver retries with the definite Jacobian
    instead of stopping; both implicit solvers finish."""
    from tests.conftest import CONFIGS

    for solver in ("backward_euler", "implicit_midpoint"):
        setup = load(str(CONFIGS / "stiff_chain.yaml"), overrides={"solver": solver, "h": 0.5})
        st = setup.make_stepper()
        st.advance(10)
        assert st.failure is None and st.t == setup.duration
        assert st.stats["definite_retries"] >= 1
        assert np.isfinite(st.y).all()
