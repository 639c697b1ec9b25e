"""Colliders: bounce heights, no tunnelling, resting contact, friction, counts and energy.

Every test runs on each engine in ENGINES: the numpy reference (``Collider.apply``) and the
compiled one (the colliders' per-particle law fused into the generated step kernels); a
compiled run that fell back to numpy fails the test rather than passing on the reference.
"""

import numpy as np
import pytest

import particlesim
from particlesim.implementation import Engine
from particlesim.output.h5md import read_trajectory
from particlesim.runner import run
from tests.conftest import scene_text

G = 9.81
ENGINES = ["numpy", "compiled"]


@pytest.fixture(params=ENGINES)
def engine(request):
    return request.param


def load(body: str, engine: str):
    setup = particlesim.load(scene_text(body), text=True)
    setup.engine = Engine(engine)
    return setup


def stepper_for(body: str, engine: str):
    setup = load(body, engine)
    st, impl = setup.choose_stepper()
    assert impl.engine is Engine(engine), impl.note  # no silent fallback to the reference
    return setup, st


def drop(solver: str, h: float, e: float, duration: float = 4.0) -> str:
    return f"""
    duration: {duration}
    h: {h}
    solver: {solver}
    particles:
      - {{position: [0.0, 1.0], velocity: [0.4, 0.0]}}
    forces:
      - {{type: gravity, g: [0.0, -{G}]}}
    colliders:
      - {{type: plane, point: [0, 0], normal: [0, 1], restitution: {e}}}
    """


def apexes(solver: str, h: float, e: float, engine: str) -> tuple[list[float], object, object]:
    """Height of the apex of each flight, from the state between bounces (y + vy^2 / 2g)."""
    setup, st = stepper_for(drop(solver, h, e), engine)
    col = setup.system.post_step[0]
    out, seen = [], -1
    while not st.done:
        st.advance(1)
        if col.collisions != seen and st.y[1, 1, 0] > 0:  # just after a bounce
            seen = col.collisions
            out.append(st.y[0, 1, 0] + st.y[1, 1, 0] ** 2 / (2 * G))
    return out, setup, st


@pytest.mark.parametrize("solver", ["rk4", "verlet", "midpoint"])
def test_bounce_height_is_restitution_squared(solver, engine):
    # these solvers are exact on the parabola of uniform gravity (solver error 0), so the only
    # error left is the collider's: the hit time on the Hermite path and the impulse at it are
    # exact too. Reflecting the end state about the plane instead would be off by O(g h).
    e = 0.8
    heights, setup, st = apexes(solver, 1e-3, e, engine)
    assert len(heights) >= 5
    ratios = np.array(heights[:5]) / np.r_[1.0, heights[:4]]
    np.testing.assert_allclose(ratios, e**2, rtol=1e-9)
    # energy: what the bounces took is m g H (1 - e^2k), kinetic + potential + dissipated = E0
    system = setup.system
    e_now = system.kinetic_energy(st.y) + system.potential_energy(st.y)
    assert e_now + st.energy_dissipated == pytest.approx(G * 1.0 + 0.5 * 0.4**2, rel=1e-9)


@pytest.mark.parametrize("solver", ["rk4", "{name: rk45, rtol: 1.0e-8, max_step: 0.5}"])
def test_a_long_step_still_bounces(solver, engine):
    # steps long against the fall (rk4 at h = 0.25 s; rk45 grows its step to max_step in free
    # flight, where it is exact): the first arrival (4.4 m/s) is slower than 2 g h, but its
    # rebound flies longer than the rest of the step, so it is a bounce, not a contact; the
    # heights are still e^2 to round-off
    setup, st = stepper_for(drop(solver, 0.25, 0.8), engine)
    col = setup.system.post_step[0]
    heights, seen = [], 0
    while not st.done and len(heights) < 2:
        st.advance(1)
        if col.collisions != seen:
            seen = col.collisions
            heights.append(st.y[0, 1, 0] + st.y[1, 1, 0] ** 2 / (2 * G))
    assert len(heights) == 2 and st.steps < 20  # two bounces in a few long steps
    np.testing.assert_allclose(np.array(heights) / [1.0, heights[0]], 0.8**2, rtol=1e-9)


def test_fast_particle_does_not_pass_a_thin_plane(engine):
    # 1e4 m/s, h = 0.01: 100 m per step, the plane 1 m away
    for two_sided, start, vel in ((False, 1.0, -1e4), (True, -1.0, 1e4), (True, 1.0, -1e4)):
        setup, st = stepper_for(
            f"""
            duration: 0.1
            h: 0.01
            solver: rk4
            particles: [{{position: [0.0, {start}, 0.0], velocity: [0.0, {vel}, 0.0]}}]
            colliders:
              - {{type: plane, point: [0, 0, 0], normal: [0, 1, 0], two_sided: {str(two_sided).lower()}}}
            """,
            engine,
        )
        side = np.sign(start)
        st.advance(1)
        # hit after 1 m, 99 m back: exact reflection of free flight
        assert st.y[0, 1, 0] == pytest.approx(side * 99.0, rel=1e-12)
        assert st.y[1, 1, 0] == pytest.approx(-vel, rel=1e-12)
        st.advance(10)
        assert side * st.y[0, 1, 0] > 0
        assert setup.system.post_step[0].collisions == 1


def test_fast_particle_does_not_pass_a_small_sphere(engine):
    # both ends of the step are outside the sphere: only the segment test sees the hit
    setup, st = stepper_for(
        """
        duration: 0.02
        h: 0.01
        solver: rk4
        particles: [{position: [-50.0, 0.0], velocity: [10000.0, 0.0]}]
        colliders:
          - {type: sphere, center: [0, 0], radius: 0.1}
        """,
        engine,
    )
    st.advance(1)
    # hits at x = -0.1 after 49.9 m, then 50.1 m back
    assert st.y[0, 0, 0] == pytest.approx(-50.2, abs=1e-9)
    assert st.y[1, 0, 0] == pytest.approx(-1e4)
    assert setup.system.post_step[0].collisions == 1


def test_particles_stay_inside_a_spherical_container(engine):
    setup, st = stepper_for(
        """
        duration: 3.0
        h: 1.0e-3
        solver: rk4
        particles:
          - generate:
              count: 200
              seed: 3
              position: {distribution: ball, center: [0, 0, 0], radius: 0.9}
              velocity: {distribution: normal, mean: [0, 0, 0], std: 5.0}
        forces:
          - {type: gravity, g: [0, 0, -9.81]}
        colliders:
          - {type: sphere, center: [0, 0, 0], radius: 1.0, inside: true, restitution: 0.9}
        """,
        engine,
    )
    worst = 0.0
    while not st.done:
        st.advance(50)
        worst = max(worst, float(np.max(np.linalg.norm(st.y[0], axis=0))))
    assert worst <= 1.0 + 1e-12
    assert setup.system.post_step[0].collisions > 200


@pytest.mark.parametrize("solver", ["rk4", "verlet"])
def test_resting_particle_stays_on_the_plane(solver, engine):
    setup, st = stepper_for(
        f"""
        duration: 10.0
        h: 1.0e-3
        solver: {solver}
        particles: [{{position: [0.3, 0.0]}}]
        forces:
          - {{type: gravity, g: [0.0, -9.81]}}
        colliders:
          - {{type: plane, point: [0, 0], normal: [0, 1], restitution: 0.5}}
        """,
        engine,
    )
    assert st.n_steps == 10_000
    worst = 0.0
    while not st.done:
        st.advance(1)
        worst = max(worst, abs(st.y[0, 1, 0]))
    assert worst <= 1e-9  # no sinking
    assert abs(st.y[1, 1, 0]) <= 1e-12 and st.y[0, 0, 0] == 0.3  # no jitter, no drift
    assert setup.system.post_step[0].collisions == 0  # resting is contact, not impacts


def test_bouncing_ball_comes_to_rest_on_the_plane(engine):
    setup, st = stepper_for(drop("rk4", 1e-3, 0.5, duration=4.0), engine)
    st.advance(3000)
    heights = []
    while not st.done:
        st.advance(1)
        heights.append(st.y[0, 1, 0])
    assert max(np.abs(heights)) <= 1e-9


def test_friction_on_a_slope(engine):
    # slope angle 30 degrees: static if mu > tan 30 = 0.577; frictionless slides at g sin 30
    n = [-0.5, float(np.sqrt(3) / 2)]
    for mu, accel in ((0.8, 0.0), (0.0, G * 0.5), (0.3, G * (0.5 - 0.3 * np.sqrt(3) / 2))):
        setup, st = stepper_for(
            f"""
            duration: 1.0
            h: 1.0e-3
            solver: rk4
            particles: [{{position: [0.0, 0.0]}}]
            forces:
              - {{type: gravity, g: [0.0, -{G}]}}
            colliders:
              - {{type: plane, point: [0, 0], normal: {n}, friction: {mu}}}
            """,
            engine,
        )
        st.advance(1000)
        x = st.y[0, :, 0]
        assert abs(x @ np.array(n)) <= 1e-9  # on the plane
        along = -x @ np.array([np.sqrt(3) / 2, 0.5])  # distance down the slope
        assert along == pytest.approx(0.5 * accel * 1.0**2, abs=2e-2 * G * 1e-3 + 1e-12)


def test_verlet_drops_its_cached_acceleration_after_a_collision(engine):
    # anchor spring pulls toward a wall at its centre: x(t) = |cos t| (elastic bounces)
    setup, st = stepper_for(
        """
        duration: 6.0
        h: 1.0e-3
        solver: verlet
        particles: [{position: [1.0]}]
        forces:
          - {type: anchor, point: [0.0], k: 1.0}
        colliders:
          - {type: plane, point: [0.0], normal: [1.0]}
        """,
        engine,
    )
    changed = 0
    col = setup.system.post_step[0]
    worst = 0.0
    while not st.done:
        before = col.collisions
        st.advance(1)
        changed += col.collisions - before
        worst = max(worst, abs(st.y[0, 0, 0] - abs(np.cos(st.t))))
    assert col.collisions == 2  # at t = pi/2 and 3 pi/2
    assert setup.system.evaluations == st.steps + 1 + changed
    assert worst < 1e-5  # second order: (h omega)^2 / 12 * amplitude, plus the bounce error


def test_collisions_per_frame_are_recorded(tmp_path, engine):
    setup = load(drop("rk4", 1e-3, 0.8, duration=2.0) + "output: {every: 100}\n", engine)
    assert setup.choose_stepper()[1].engine is Engine(engine)  # what run() will step it with
    summary = run(setup, tmp_path / "o", plots=False)
    data = read_trajectory(summary.output)
    counts = data["collisions"]
    assert counts.dtype.kind == "i" and counts.shape == data["time"].shape
    # bounces at t_k = t0 (1 + 2 (e + ... + e^(k-1))), t0 = sqrt(2 / g): 0.45, 1.17, 1.75 s
    assert counts[0] == 0 and counts.sum() == summary.collisions == 3
    assert summary.max_relative_energy_balance_error < 1e-9


def test_colliders_never_move_a_pinned_particle(engine):
    """A pinned particle (``fixed: true``) behind a plane or inside a solid sphere stays where
    it is, to the bit, while a free one beside it bounces (the colliders' position correction
    would otherwise put it on the surface: the solvers hold pins through inverse mass 0 only)."""
    body = """
    duration: 1.0
    h: 0.01
    solver: rk4
    particles:
      - {position: [0.0, -0.1], fixed: true}
      - {position: [3.0, 0.2], fixed: true}
      - {position: [1.0, 0.5]}
    forces:
      - {type: gravity, g: [0.0, -9.81]}
    colliders:
      - {type: plane, point: [0, 0], normal: [0, 1], restitution: 0.5}
      - {type: sphere, center: [3.0, 0.0], radius: 0.5}
    """
    setup, st = stepper_for(body, engine)
    y0 = st.y.copy()
    while not st.done:
        st.advance(10)
    assert np.array_equal(st.y[:, :, :2], y0[:, :, :2])
    assert setup.system.post_step[0].collisions > 0  # the free particle did bounce


def worst_balance(body: str, engine: str, chunk: int):
    """Run ``body`` on ``engine`` in chunks of ``chunk`` steps: (system, the largest
    |K + U + dissipated + numerical dissipation - E0| after a chunk, E0); the scene must book
    its colliders exactly (System.exact_post_books)."""
    setup, st = stepper_for(body, engine)
    system = setup.system
    assert system.exact_post_books

    def energy(y):  # type: ignore[no-untyped-def]
        return system.kinetic_energy(y) + system.potential_energy(y)

    e0 = energy(st.y)
    worst = 0.0
    while not st.done:
        st.advance(chunk)
        closing = energy(st.y) + st.energy_dissipated + st.numerical_dissipation - e0
        worst = max(worst, abs(closing))
    return system, worst, e0


LINEAR_CHAIN_ON_A_FLOOR = """
duration: 1.5
h: 0.01
solver: {name: backward_euler, cg_tol: 1.0e-12}
particles:
  - {position: [0.0, 0.0, 0.5]}
  - {position: [0.1, 0.0, 0.55]}
  - {position: [0.2, 0.0, 0.5]}
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: spring, pairs: [[0, 1], [1, 2]], k: 1000.0, rest_length: 0.0}
colliders:
  - {type: plane, point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0], restitution: 0.3, friction: 0.2}
"""


def test_collider_books_close_the_balance_against_springs(engine):
    """Linear forces (gravity, zero-rest-length springs): backward Euler's K + U + dissipated +
    numerical_dissipation is constant to round-off (tests/test_stiff.py), so the balance
    closes only if each collider correction is booked exactly. The first-order estimate the
    collider makes itself (-m a . dx) misses the springs' part: the test fails with it."""
    system, worst, e0 = worst_balance(LINEAR_CHAIN_ON_A_FLOOR, engine, 1)
    col = system.post_step[0]
    assert col.collisions > 0 and col.dissipated > 0.1  # the bounces took real energy
    assert worst < 1e-9 * abs(e0)


SPRINGS_ON_A_FLOOR = """
duration: 2.0
h: 0.001
solver: SOLVER
particles:
  - {position: [0.0, 0.0, 1.0], velocity: [0.3, 0.0, 0.0], mass: 1.0}
  - {position: [0.2, 0.0, 1.2], velocity: [0.0, 0.1, 0.0], mass: 1.0}
  - {position: [0.0, 0.2, 1.4], mass: 1.0}
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: spring, pairs: [[0, 1], [1, 2], [0, 2]], k: 200.0, damping: DAMPING}
colliders:
  - {type: plane, point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0], restitution: 0.5, friction: 0.3}
  - {type: sphere, center: [0.1, 0.1, 0.0], radius: 0.2, restitution: 0.2}
"""

ANCHORED_ON_A_FLOOR = """
duration: 2.0
h: 0.001
solver: SOLVER
particles:
  - {position: [0.0, 0.0, 0.5], velocity: [0.3, 0.0, -2.0], mass: 1.0}
  - {position: [0.2, 0.0, 0.7], velocity: [0.0, 0.1, -1.0], mass: 2.0}
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: anchor, particles: [0, 1], point: [0.0, 0.0, 0.2], k: 20.0}
colliders:
  - {type: plane, point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0], restitution: 0.5, friction: 0.3}
"""


@pytest.mark.parametrize(
    "body, solver, damping, closes",
    [
        # springs (forces between particles): each collider bracketed by the whole K + U
        pytest.param(SPRINGS_ON_A_FLOOR, "rk4", 0.5, 1e-8, id="springs-rk4"),
        pytest.param(
            SPRINGS_ON_A_FLOOR,
            "{name: rk45, rtol: 1.0e-10, atol: 1.0e-12}",
            0.5,
            1e-8,
            id="springs-rk45",
        ),  # fmt: skip
        pytest.param(SPRINGS_ON_A_FLOOR, "yoshida4", 0.0, 1e-8, id="springs-yoshida4"),
        # an anchor (a point law): each response books the particle's own K + U
        pytest.param(ANCHORED_ON_A_FLOOR, "rk4", 0.0, 1e-10, id="anchor-rk4"),
        pytest.param(ANCHORED_ON_A_FLOOR, "yoshida4", 0.0, 1e-10, id="anchor-yoshida4"),
    ],
)
def test_explicit_collider_books_are_exact_on_both_engines(engine, body, solver, damping, closes):
    """Colliders against potentials other than a uniform field (springs, anchors), explicit
    solvers: K + U + dissipated stays at E0 to the method's own error (4th-5th order at
    h = 1 ms: below 1e-10 of E0 here), on the compiled engine as on numpy, only when every
    correction books the exact change of K + U it makes. The colliders' own first-order
    estimate (-m a . dx), which the compiled kernels booked before, fails every case (checked;
    by 7e-4 of E0 with the springs and rk4)."""
    text = body.replace("SOLVER", solver).replace("DAMPING", str(damping))
    system, worst, e0 = worst_balance(text, engine, 10)
    assert sum(c.collisions for c in system.post_step) > 0
    assert sum(c.dissipated for c in system.post_step) > 0.05 * abs(e0)  # real losses
    assert worst < closes * abs(e0)
