"""Contacts held inside the implicit solvers' solve (particlesim.solvers.contacts): the energy
books with them, no energy pumped into stiff springs at rest, Coulomb friction against the
analytic slope, release of a contact that pulls, numpy and compiled alike (the compiled solve
with either preconditioner: the small scenes' two-level one, and multigrid, which sets itself up
for the filtered system)."""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
import pytest

import particlesim.fast.implicit_hierarchy as hierarchy
from particlesim.solvers.contacts import Contacts
from tests.test_colliders import stepper_for as engine_stepper

G = 9.81


@pytest.fixture(params=["numpy", "compiled", "multigrid"])
def engine(request):
    return request.param


def stepper_for(body: str, engine: str):
    """The scene's stepper on ``engine``; "multigrid": the compiled one with a multigrid
    preconditioner of two levels or more however small the cloth (below MULTIGRID_MIN
    particles the compiled engine takes the two-level one, below MIN_PARTICLES the
    multigrid has one level)."""
    if engine != "multigrid":
        return engine_stepper(body, engine)
    with mock.patch.multiple(hierarchy, MULTIGRID_MIN=16, MIN_PARTICLES=16):
        return engine_stepper(body, "compiled")


def books(st, system) -> float:
    """K + U + dissipated (colliders included) + numerical dissipation, J."""
    return (
        system.kinetic_energy(st.y)
        + system.potential_energy(st.y)
        + st.energy_dissipated
        + st.numerical_dissipation
    )


# zero-rest-length springs without damping: linear forces, for which backward Euler's and the
# midpoint rule's books close to round-off (tests/test_stiff.py); the cloth drapes over the
# sphere, sliding and sticking, and slides off it again
LINEAR_DRAPE = """
duration: 1.6
h: 0.016666666666666666
solver: {name: SOLVER, cg_tol: 1.0e-13, jacobian: exact}
particles:
  - lattice:
      name: cloth
      shape: [8, 8]
      origin: [-0.5, -0.5, 0.5]
      span: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
      total_mass: 0.5
      fixed: [[0, 0], [0, -1]]
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: spring, topology: {lattice: cloth, links: [structural, shear]}, k: 3.0, rest_length: 0.0}
colliders:
  - {type: sphere, center: [-0.1, 0.0, 0.0], radius: 0.3, friction: 0.4, restitution: 0.0}
"""


@pytest.mark.parametrize("solver", ["backward_euler", "implicit_midpoint"])
def test_held_contacts_close_the_energy_balance_with_linear_forces(engine, solver):
    """Each held contact books -(lambda + f) . v (and backward Euler its inelastic
    1/2 m |P dv|^2, out of numerical_dissipation): with linear forces the balance then closes
    to round-off, contacts or not. Dropping either term fails this (by 0.7 J and 1.4 J)."""
    setup, st = stepper_for(LINEAR_DRAPE.replace("SOLVER", solver), engine)
    system = setup.system
    sphere = system.post_step[0]
    e0 = books(st, system)
    worst, most_held = 0.0, 0
    while not st.done:
        st.advance(1)
        worst = max(worst, abs(books(st, system) - e0))
        most_held = max(most_held, len(sphere.held))
    assert most_held >= 4  # the cloth lay on the sphere
    assert sphere.dissipated > 1e-3  # the contacts took energy (plastic arrival, friction)
    assert worst < 1e-10 * abs(e0)


# a cloth of stiff, damped springs (h omega ~ 11) that falls onto a sphere and comes to rest
RESTING_CLOTH = """
duration: 3.5
h: 0.016666666666666666
solver: {name: backward_euler, jacobian: definite, cg_tol: 1.0e-10}
particles:
  - lattice:
      name: cloth
      shape: [10, 10]
      origin: [-0.5, -0.5, 0.45]
      span: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
      total_mass: 0.5
      fixed: [[0, 0], [0, -1]]
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: spring, topology: {lattice: cloth, links: [structural, shear]}, k: 600.0, damping: 0.2}
colliders:
  - {type: sphere, center: [-0.1, 0.0, 0.0], radius: 0.3, friction: 0.4, restitution: 0.0}
"""


def rest_flows(engine: str, hold: bool = True) -> tuple[float, float, int]:
    """Run RESTING_CLOTH; over its last second (at rest): the energy the collider booked and
    backward Euler's numerical dissipation (J), and the contacts held at the end."""
    setup, st = stepper_for(RESTING_CLOTH, engine)
    if not hold:  # the collider's correction after the step alone (the old behaviour)
        st.contacts = Contacts(setup.system, False)
        st.contacts.holders = []
        setup.system.post_step[0].holding = False
    sphere = setup.system.post_step[0]
    st.advance(st.n_steps - 60)
    c0, n0 = sphere.dissipated, st.numerical_dissipation
    st.advance(60)
    assert st.done and st.failure is None
    return sphere.dissipated - c0, st.numerical_dissipation - n0, len(sphere.held)


def test_a_resting_cloth_pumps_no_energy_through_its_contacts(engine):
    """Resting on the sphere, the cloth's contacts move nothing: over a second the collider
    and backward Euler's numerical damping book next to nothing. Without holding, the
    collider's correction after each step stretched the springs and backward Euler damped it
    (checked below: watts of injection and damping every second)."""
    collider, numerical, held = rest_flows(engine)
    assert held >= 5
    assert abs(collider) < 1e-3 and abs(numerical) < 1e-3


def test_without_holding_the_resting_cloth_pumps_energy():
    """The negative control of the test above (numpy only: it swaps out the stepper's
    contacts, which the compiled kernels read the same way)."""
    collider, numerical, _ = rest_flows("numpy", hold=False)
    assert collider < -0.05 and numerical > 0.05


def slope(mu: float, duration: float = 1.0) -> str:
    """A particle at rest on a plane tilted by 20 degrees about y, in gravity."""
    th = math.radians(20.0)
    return f"""
    duration: {duration}
    h: 0.01
    solver: {{name: backward_euler, cg_tol: 1.0e-12}}
    particles:
      - {{position: [0.0, 0.0, 0.0], mass: 0.2}}
    forces:
      - {{type: gravity, g: [0.0, 0.0, -{G}]}}
    colliders:
      - {{type: plane, point: [0, 0, 0], normal: [{-math.sin(th)!r}, 0.0, {math.cos(th)!r}],
         restitution: 0.0, friction: {mu}}}
    """


def test_static_friction_holds_a_particle_on_a_slope(engine):
    """mu = 0.5 > tan 20 deg: the held contact sticks, and the particle stays where it is to
    round-off (friction in the solve, not a correction after it)."""
    setup, st = stepper_for(slope(0.5), engine)
    st.advance(st.n_steps)
    assert np.abs(st.y[0]).max() < 1e-12
    assert np.abs(st.y[1]).max() < 1e-12


def test_kinetic_friction_slides_at_the_coulomb_rate(engine):
    """mu = 0.1 < tan 20 deg: it slides down the slope with a = g (sin th - mu cos th).
    Backward Euler's x_k = h^2 a k (k + 1) / 2, less the first step, in which the new contact
    sticks, makes an O(h) difference; without friction (a = g sin th) it would be 12 cm."""
    th = math.radians(20.0)
    setup, st = stepper_for(slope(0.1), engine)
    st.advance(st.n_steps)
    a = G * (math.sin(th) - 0.1 * math.cos(th))
    along = -(st.y[0][0, 0] * math.cos(th) + st.y[0][2, 0] * math.sin(th))  # down the slope
    normal = -math.sin(th) * st.y[0][0, 0] + math.cos(th) * st.y[0][2, 0]
    t, h = 1.0, 0.01
    assert abs(normal) < 1e-12
    assert along == pytest.approx(0.5 * a * t * t, abs=1.5 * a * h * t)


PULLED_OFF = """
duration: 0.3
h: 0.005
solver: {name: backward_euler, cg_tol: 1.0e-12}
particles:
  - {position: [0.0, 0.0, 0.0], mass: 0.1}
  - {position: [0.0, 0.0, 0.1], velocity: [0.0, 0.0, 1.5], mass: 0.1}
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: spring, pairs: [[0, 1]], k: 50.0, damping: 0.1}
colliders:
  - {type: plane, point: [0, 0, 0], normal: [0, 0, 1], restitution: 0.0, friction: 0.3}
"""


def test_a_contact_that_pulls_lets_go(engine):
    """A bead resting on the floor, its spring's other end thrown upward: first held (pressed
    by gravity), then the stretched spring pulls harder than gravity, the contact's impulse
    turns negative, and it is released: the bead leaves the floor."""
    setup, st = stepper_for(PULLED_OFF, engine)
    floor = setup.system.post_step[0]
    held, height = [], []
    while not st.done:
        st.advance(1)
        held.append(0 in floor.held)
        height.append(st.y[0][2, 0])
    assert held[0]  # it rested on the floor at first
    lift = int(np.argmax(height))
    assert height[lift] > 0.02 and not held[lift]  # let go, and lifted well off the floor
    assert held[-1] and abs(height[-1]) < 1e-12  # back on the floor, held there


FLAT_LANDING = """
duration: 0.5
h: 0.016666666666666666
solver: {name: backward_euler, jacobian: definite, cg_tol: 1.0e-10}
particles:
  - lattice:
      name: cloth
      shape: [12, 12]
      origin: [-0.5, -0.5, 0.02]
      span: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
      total_mass: 0.5
      velocity: [0.2, 0.0, 0.0]
forces:
  - {type: gravity, g: [0.0, 0.0, -9.81]}
  - {type: spring, topology: {lattice: cloth, links: [structural, shear]}, k: 800.0, damping: 0.2}
colliders:
  - {type: plane, point: [0, 0, 0], normal: [0, 0, 1], friction: MU, restitution: 0.0}
"""


@pytest.mark.parametrize("mu", [0.5, 0.0])
def test_a_cloth_landing_flat_sticks_where_friction_stops_it(engine, mu):
    """A flat cloth sliding at 0.2 m/s lands from 2 cm (v_n 0.63 m/s): with mu = 0.5 the
    landing's friction impulse (up to 0.31 m/s) stops it, every contact sticks (on the
    compiled engine every aggregate of the two-level preconditioner is then empty of free
    particles) and it stays where it landed; without friction it slides on at 0.2 m/s."""
    setup, st = stepper_for(FLAT_LANDING.replace("MU", str(mu)), engine)
    x_start = st.y[0].copy()
    st.advance(12)  # it has landed (after about 4 steps)
    x_landed = st.y[0].copy()
    st.advance(st.n_steps - 12)
    assert st.done and st.failure is None
    assert np.abs(st.y[0][2]).max() < 1e-12  # on the floor
    if mu:
        assert np.abs(st.y[0] - x_landed).max() < 1e-12
        assert np.abs(st.y[1]).max() < 1e-12
        assert 0.0 < (x_landed - x_start)[0].min()  # it slid a little before it landed
    else:
        np.testing.assert_allclose(st.y[1][0], 0.2, rtol=1e-9)


def test_explain_says_how_the_colliders_act_with_the_solver():
    """``particlesim explain`` names it: held in the implicit solve, or corrected after each
    step; nothing for a scene without colliders."""
    import particlesim
    from particlesim.explain import explain, format_explain

    implicit = particlesim.load(slope(0.5), text=True)
    explicit = particlesim.load(
        slope(0.5).replace("{name: backward_euler, cg_tol: 1.0e-12}", "rk4"), text=True
    )
    free = particlesim.load(slope(0.5).split("    colliders:")[0], text=True)
    assert "held in the implicit solve" in format_explain(explain(implicit))
    assert "arrivals" in explain(implicit)["contacts"]
    assert explain(explicit)["contacts"] == "each collider corrects the particles after every step"
    assert explain(free)["contacts"] is None
    assert "contacts:" not in format_explain(explain(free))
