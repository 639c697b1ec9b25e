"""Reference solutions: each closed form against the equations it solves, against fine
numerical runs, and each refusing (located, exit 3) a scene it does not describe."""

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.references import REFERENCES, make_reference
from particlesim.references.harmonic import cs
from particlesim.references.kepler import elements, propagate, solve_kepler, two_body
from particlesim.references.projectile import phi
from particlesim.solvers import SOLVERS
from tests.conftest import kepler_setup_text, scene_text


def fine_run(setup, steps, solver="rk4"):
    """RK4 over the whole scene with ``steps`` steps (error ~ C (T/steps)^4)."""
    st = SOLVERS[solver].make(
        setup.system, setup.state.y, 0.0, setup.duration, setup.duration / steps
    )
    st.advance(steps)
    return st.y


def ref_for(text, **kw):
    setup = load(text, text=True)
    return setup, make_reference(setup, finest_h=setup.h, **kw)


# -- Kepler ------------------------------------------------------------------------------------


@pytest.mark.parametrize("e", [0.0, 0.3, 0.9, 0.99])
def test_solve_kepler_residual_and_monotone(e):
    M = np.linspace(-20, 20, 2001)
    E = np.array([solve_kepler(m, e) for m in M])
    np.testing.assert_allclose(E - e * np.sin(E), M, atol=4e-15 * 20)
    assert np.all(np.diff(E) > 0)


@pytest.mark.parametrize("e", [0.0, 0.5, 0.99])
def test_propagate_matches_the_pericentre_closed_form(e):
    x0, v0 = two_body(0.0, 1.0, e, 1.0, 0.5, 0.5)
    t = np.linspace(0, 9, 31)
    r, v = propagate(x0[1] - x0[0], v0[1] - v0[0], 1.0, t)
    x, u = two_body(t, 1.0, e, 1.0, 0.5, 0.5)
    np.testing.assert_allclose(r, x[:, 1] - x[:, 0], atol=1e-12)
    np.testing.assert_allclose(v, u[:, 1] - u[:, 0], atol=1e-10 if e < 0.9 else 1e-9)


def test_propagate_is_a_flow_from_any_state():
    # a rotated, off-pericentre 3-D state: propagating t1 then t2 equals propagating t1 + t2
    rng = np.random.default_rng(3)
    r0 = np.array([0.9, 0.2, -0.3])
    v0 = np.array([-0.1, 0.8, 0.35])
    mu = 1.3
    a, e, _ = elements(r0, v0, mu)
    assert 0 < e < 1
    for t1, t2 in rng.uniform(0, 10, size=(5, 2)):
        r1, v1 = propagate(r0, v0, mu, t1)
        r2, v2 = propagate(r1[0], v1[0], mu, t2)
        r12, v12 = propagate(r0, v0, mu, t1 + t2)
        np.testing.assert_allclose(r2, r12, atol=1e-11)
        np.testing.assert_allclose(v2, v12, atol=1e-11)
        # energy and angular momentum are conserved
        energy = 0.5 * v12[0] @ v12[0] - mu / np.linalg.norm(r12[0])
        assert energy == pytest.approx(0.5 * v0 @ v0 - mu / np.linalg.norm(r0), rel=1e-12)
        np.testing.assert_allclose(np.cross(r12[0], v12[0]), np.cross(r0, v0), atol=1e-12)


def test_kepler_reference_with_moving_centre_of_mass_matches_a_fine_run():
    text = scene_text(
        """
        duration: 3.0
        h: 0.01
        particles:
          - {position: [0.1, -0.4, 0.2], velocity: [0.3, -0.5, 0.1], mass: 0.7}
          - {position: [-0.2, 0.5, 0.0], velocity: [0.1, 0.6, -0.2], mass: 0.4}
        forces:
          - {type: nbody, G: 1.5}
        reference: {type: kepler}
        """
    )
    setup, ref = ref_for(text)
    y = ref.states(np.array([setup.duration]))[0]
    # RK4's error against it falls 16-fold per halving of h: the reference is right to far
    # below that error (a reference off by d would make the ratio tend to 1 once err ~ d)
    e1, e2 = (np.max(np.abs(fine_run(setup, n) - y)) for n in (1024, 2048))
    assert e2 < 1e-8
    assert math.log2(e1 / e2) == pytest.approx(4, abs=0.25)


# -- projectile --------------------------------------------------------------------------------


def test_phi_series_matches_the_closed_form_where_both_are_accurate():
    z = np.linspace(0.05, 0.499, 25)  # the series branch (|z| < 0.5)
    p1, p2 = phi(z)
    np.testing.assert_allclose(p1, -np.expm1(-z) / z, rtol=1e-14)
    np.testing.assert_allclose(p2, (z + np.expm1(-z)) / z**2, rtol=5e-14)
    p1, p2 = phi(np.array([1e-9, 0.0, 3.0]))
    assert p1[0] == pytest.approx(1 - 0.5e-9, rel=1e-16) and p2[0] == pytest.approx(
        0.5 - 1e-9 / 6, rel=1e-16
    )
    assert p1[1] == 1.0 and p2[1] == 0.5
    assert p1[2] == pytest.approx((1 - math.exp(-3)) / 3, rel=1e-15)
    assert p2[2] == pytest.approx((3 - 1 + math.exp(-3)) / 9, rel=1e-15)


PROJECTILE = """
duration: 2.0
h: 0.01
particles:
  - {position: [0.0, 1.0], velocity: [7.0, 7.0], mass: 1.0}
  - {position: [1.0, 0.0], velocity: [-2.0, 3.0], mass: 0.25}
forces:
  - {type: gravity, g: [0.0, -9.81]}
"""


def test_projectile_without_drag_is_the_parabola():
    setup, ref = ref_for(PROJECTILE + "reference: {type: projectile}\n")
    t = np.array([0.0, 0.7, 2.0])
    y = ref.states(t)
    x0, v0, g = setup.state.y[0], setup.state.y[1], np.array([0.0, -9.81])[:, None]
    for k, tk in enumerate(t):
        np.testing.assert_allclose(y[k, 0], x0 + v0 * tk + 0.5 * g * tk**2, atol=1e-14)
        np.testing.assert_allclose(y[k, 1], v0 + g * tk, atol=1e-14)


@pytest.mark.parametrize("k", [0.05, 0.5, 5.0])
def test_projectile_with_drag_matches_a_fine_run(k):
    text = PROJECTILE + f"  - {{type: drag, k: {k}}}\nreference: {{type: projectile}}\n"
    setup, ref = ref_for(text)
    y = ref.states(np.array([setup.duration]))[0]
    assert np.max(np.abs(fine_run(setup, 4096) - y)) < 1e-10


# -- harmonic ----------------------------------------------------------------------------------


def harmonic_text(k, c, m=1.0, x0=1.0, v0=0.5, extra=""):
    return scene_text(
        f"""
        duration: 2.5
        h: 0.01
        particles:
          - {{position: [{x0}, -0.5], velocity: [{v0}, 0.2], mass: {m}}}
        forces:
          - {{type: anchor, point: [0.2, 0.1], k: {k}, damping: {c}}}
        {extra}
        reference: {{type: harmonic}}
        """
    )


@pytest.mark.parametrize(
    "k, c, regime",
    [
        (4.0, 0.0, "undamped"),
        (4.0, 1.0, "under-damped"),
        (4.0, 4.0, "critically damped"),
        (4.0, 9.0, "over-damped"),
        (0.0, 0.0, "free"),
    ],
)
def test_harmonic_regimes_match_fine_runs_and_the_ode(k, c, regime):
    setup, ref = ref_for(harmonic_text(k, c))
    assert ref.regimes() == [regime]
    t = np.linspace(0.3, 2.5, 12)
    y = ref.states(t)
    assert np.max(np.abs(fine_run(setup, 4096) - y[-1])) < 1e-11
    # the ODE itself: x' = v and m v' = -k (x - p) - c v, by central differences (error ~ d^2)
    d = 1e-4
    yp, ym = ref.states(t + d), ref.states(t - d)
    np.testing.assert_allclose((yp[:, 0] - ym[:, 0]) / (2 * d), y[:, 1], atol=1e-7)
    p = np.array([0.2, 0.1])[:, None]
    acc = -k * (y[:, 0] - p) - c * y[:, 1]
    np.testing.assert_allclose((yp[:, 1] - ym[:, 1]) / (2 * d), acc, atol=1e-6)


def test_harmonic_is_continuous_through_critical_damping():
    ys = [
        ref_for(harmonic_text(4.0, 4.0 * (1 + s)))[1].states(np.array([1.7]))[0]
        for s in (-1e-7, 0, 1e-7)
    ]
    np.testing.assert_allclose(ys[0], ys[1], atol=1e-7)
    np.testing.assert_allclose(ys[2], ys[1], atol=1e-7)


def test_cs_series_matches_cos_and_cosh_where_both_are_accurate():
    q = np.linspace(0.01, 0.249, 20)  # the series branch (|q| < 0.25)
    t = np.full_like(q, 2.0)
    c, s = cs(q, t)
    np.testing.assert_allclose(c, np.cos(np.sqrt(q)), rtol=1e-15)
    np.testing.assert_allclose(s, t * np.sin(np.sqrt(q)) / np.sqrt(q), rtol=1e-15)
    c, s = cs(-q, t)
    np.testing.assert_allclose(c, np.cosh(np.sqrt(q)), rtol=1e-15)
    np.testing.assert_allclose(s, t * np.sinh(np.sqrt(q)) / np.sqrt(q), rtol=1e-15)


# -- applicability -----------------------------------------------------------------------------


def problems_of(text, **kw):
    with pytest.raises(SceneError) as exc:
        ref_for(text, **kw)
    return exc.value.problems


def test_kepler_refuses_three_bodies_softening_and_unbound_orbits():
    two_forces = kepler_setup_text().replace(
        "{type: nbody, G: 1.0}", "{type: nbody, G: 1.0}\n  - {type: gravity, g: [0.0, -1.0]}"
    )
    (p,) = problems_of(two_forces + "reference: {type: kepler}\n")
    assert p.path == ("reference", "type") and "exactly one force of type nbody" in p.message
    assert p.line is not None
    text = kepler_setup_text().replace(
        "{type: nbody, G: 1.0}", "{type: nbody, G: 1.0, softening: 0.1}"
    )
    (p,) = problems_of(text + "reference: {type: kepler}\n")
    assert p.path == ("forces", 0, "softening")
    fast = kepler_setup_text(e=0.5).replace("0.8660254037844386", "3.0")
    (p,) = problems_of(fast + "reference: {type: kepler}\n")
    assert "not bound" in p.message


def test_kepler_needs_two_particles():
    text = scene_text(
        """
        duration: 1.0
        h: 0.1
        particles:
          - {position: [0.0, 0.0]}
          - {position: [1.0, 0.0], velocity: [0.0, 1.0]}
          - {position: [0.0, 2.0], velocity: [0.5, 0.0]}
        forces:
          - {type: nbody}
        reference: {type: kepler}
        """
    )
    (p,) = problems_of(text)
    assert "exactly 2 particles, the scene has 3" in p.message


def test_projectile_and_harmonic_refuse_other_forces_at_their_keys():
    text = PROJECTILE + "  - {type: anchor, point: [0, 0], k: 1.0}\nreference: {type: projectile}\n"
    (p,) = problems_of(text)
    assert p.path == ("forces", 1, "type") and p.line == 9  # PROJECTILE starts with a blank line
    text = harmonic_text(4.0, 0.0).replace("damping: 0.0}", "damping: 0.0, rest_length: 0.5}")
    (p,) = problems_of(text)
    assert p.path == ("forces", 0, "rest_length")
    (p,) = problems_of(PROJECTILE + "reference: {type: harmonic}\n")
    assert p.path == ("forces", 0, "type")


def test_reference_keys_are_validated_in_the_scene():
    with pytest.raises(SceneError) as exc:
        load(PROJECTILE + "reference: {type: projectle}\n", text=True)
    assert "did you mean 'projectile'" in str(exc.value)
    with pytest.raises(SceneError) as exc:
        load(PROJECTILE + "reference: {type: numerical, refine: 3}\n", text=True)
    assert "reference.refine" in str(exc.value) and "power of two" in str(exc.value)
    with pytest.raises(SceneError) as exc:
        load(PROJECTILE + "reference: {type: kepler, e: 0.5}\n", text=True)
    assert "reference.e" in str(exc.value)


def test_registry_lists_every_reference():
    assert set(REFERENCES) == {"kepler", "projectile", "harmonic", "numerical"}


def test_cli_refuses_a_mismatched_reference_with_a_located_line(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(scene_text(PROJECTILE) + "reference: {type: kepler}\n")
    res = CliRunner().invoke(app, ["convergence", str(scene), "--out", str(tmp_path / "o")])
    assert res.exit_code == 3
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {scene}:8:") and "kepler" in lines[0]
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()


def test_selections_per_particle_and_groups():
    # gravity on particle 0 only, drag on the group 'slow' (particle 1): each moves by its own law
    text = scene_text(
        """
        duration: 1.5
        h: 0.01
        particles:
          - {position: [0.0, 1.0], velocity: [3.0, 2.0], mass: 1.0}
          - {position: [1.0, 0.0], velocity: [-2.0, 3.0], mass: 0.5, group: slow}
        forces:
          - {type: gravity, g: [0.0, -9.81], particles: [0]}
          - {type: drag, k: 0.4, particles: slow}
        reference: {type: projectile}
        """
    )
    setup, ref = ref_for(text)
    y = ref.states(np.array([1.5]))[0]
    np.testing.assert_allclose(y[0, :, 0], [0 + 3 * 1.5, 1 + 2 * 1.5 - 0.5 * 9.81 * 1.5**2])
    decay = math.exp(-0.8 * 1.5)
    np.testing.assert_allclose(y[1, :, 1], np.array([-2.0, 3.0]) * decay)
    assert np.max(np.abs(fine_run(setup, 2048) - y)) < 1e-10
    text = harmonic_text(4.0, 1.0).replace(
        "{type: anchor, point: [0.2, 0.1], k: 4.0, damping: 1.0}",
        "{type: anchor, point: [0.2, 0.1], k: 4.0, damping: 1.0, particles: [0]}",
    )
    setup, ref = ref_for(text)
    assert np.max(np.abs(fine_run(setup, 4096) - ref.states(np.array([2.5]))[0])) < 1e-11


def test_kepler_refuses_a_sources_selection_and_references_refuse_colliders():
    text = kepler_setup_text().replace(
        "{type: nbody, G: 1.0}", "{type: nbody, G: 1.0, sources: [1]}"
    )
    (p,) = problems_of(text + "reference: {type: kepler}\n")
    assert p.path == ("forces", 0, "sources")
    text = PROJECTILE + "colliders:\n  - {type: plane, point: [0, -5], normal: [0, 1]}\n"
    (p,) = problems_of(text + "reference: {type: projectile}\n")
    assert "colliders" in p.message
    # the numerical reference runs the scene itself, colliders included
    setup, ref = ref_for(text + "reference: {type: numerical}\n")
    assert ref.type == "numerical"


def test_a_reference_takes_the_problem_not_a_setup():
    """A closed form is built from what it reads — the force entries, a System, a State, the
    duration — with no scene file, Setup or build step; it matches the one make_reference
    builds from the loaded scene."""
    from particlesim.forces.base import BuildContext
    from particlesim.forces.gravity import GravityParams
    from particlesim.references import InitialValueProblem
    from particlesim.references.projectile import ProjectileParams, ProjectileReference
    from particlesim.state import State
    from particlesim.system import System

    setup, via_setup = ref_for(PROJECTILE + "reference: {type: projectile}\n")
    state = State.from_arrays(setup.state.x.copy(), setup.state.v.copy(), setup.state.m.copy())
    entry = GravityParams.model_validate({"type": "gravity", "g": [0.0, -9.81]})
    ctx = BuildContext(state.n, state.d, state.m, state.y[0], state.y[1])
    problem = InitialValueProblem([entry], System([entry.build(ctx)], state.m, state.d), state, 2.0)
    params = ProjectileParams(type="projectile")
    assert ProjectileReference.applicable(problem, params) == []
    ref = ProjectileReference(problem, params)
    t = np.array([0.0, 0.5, 1.5])
    np.testing.assert_array_equal(ref.states(t), via_setup.states(t))
    no_gravity = InitialValueProblem([], System([], state.m, state.d), state, 2.0)
    assert ProjectileReference.applicable(no_gravity, params) == [
        (("reference", "type"), "the projectile reference needs a gravity force")
    ]
