"""kinetic + potential + dissipated is conserved to the solver's error (its order in h)."""

import numpy as np
import pytest

import particlesim
from particlesim.runner import run
from tests.conftest import scene_text

DAMPED_SPRING = """
duration: 6.0
h: {h}
solver: {solver}
particles:
  - {{position: [1.0, 0.0], velocity: [0.0, 1.0], mass: 1.0}}
forces:
  - {{type: anchor, point: [0, 0], k: 4.0, damping: 0.4, rest_length: 0.3}}
"""
DRAG_PROJECTILE = """
duration: 2.0
h: {h}
solver: {solver}
particles:
  - {{position: [0.0, 0.0], velocity: [7.0, 7.0], mass: 1.0}}
forces:
  - {{type: gravity, g: [0.0, -9.81]}}
  - {{type: quadratic_drag, c: 0.05}}
  - {{type: wind, velocity: [-3, 0], k: 0.2}}
"""
SWIRL = """
duration: 6.0
h: {h}
solver: {solver}
particles:
  - {{position: [1.0, 0.0], velocity: [0.0, 0.5], mass: 1.0}}
forces:
  - {{type: anchor, point: [0, 0], k: 4.0}}
  - {{type: vortex, center: [0, 0], strength: 0.3, core: 0.5}}
"""


def balance_error(template: str, solver: str, h: float) -> tuple[float, float]:
    """max over steps of |E + D - E0| / |E0|, and the final D / |E0|."""
    setup = particlesim.load(scene_text(template.format(h=h, solver=solver)), text=True)
    stepper, system = setup.make_stepper(), setup.system
    e0 = system.kinetic_energy(stepper.y) + system.potential_energy(stepper.y)
    worst = 0.0
    while not stepper.done:
        stepper.advance(1)
        e = system.kinetic_energy(stepper.y) + system.potential_energy(stepper.y)
        worst = max(worst, abs(e + stepper.energy_dissipated - e0))
    return worst / abs(e0), stepper.energy_dissipated / abs(e0)


@pytest.mark.parametrize(
    ("name", "solver", "order"),
    [
        ("damped_spring", "euler", 1),
        ("damped_spring", "midpoint", 2),
        ("damped_spring", "rk3", 3),
        ("damped_spring", "rk4", 4),
        ("drag_projectile", "midpoint", 2),
        ("drag_projectile", "rk4", 4),
        ("swirl", "symplectic_euler", 1),  # velocity-independent but non-conservative
        ("swirl", "verlet", 2),
        ("swirl", "rk4", 4),
        ("damped_spring", "backward_euler", 1),  # implicit: the power at the end state
        ("damped_spring", "implicit_midpoint", 2),  # the power at the midpoint state
    ],
)
def test_energy_plus_dissipated_converges_at_the_solver_order(name, solver, order):
    template = {"damped_spring": DAMPED_SPRING, "drag_projectile": DRAG_PROJECTILE, "swirl": SWIRL}[
        name
    ]
    e1, d1 = balance_error(template, solver, 0.02)
    e2, d2 = balance_error(template, solver, 0.01)
    # a real loss (or gain: the vortex feeds energy in), not a bookkeeping artefact
    assert abs(d1) > 0.3 and d1 == pytest.approx(d2, rel=0.1)
    # halving h divides the balance error by about 2^p; a quadrature of lower order than the
    # method (e.g. the rectangle rule, order 1) would fail the lower bound for p >= 2
    assert 0.75 * 2**order <= e1 / e2 <= 3.0 * 2**order
    # and the error itself is the method's: (h omega)^p-sized, omega = 2 rad/s
    assert e2 <= 10 * (0.01 * 2.0) ** order


def test_implicit_midpoint_balance_is_exact_with_linear_potentials():
    """With the power taken at the midpoint state, K1 - K0 = h F(x_m, v_m).v_m exactly and a
    linear potential changes by -h F_c.v_m: the balance closes to round-off for any drag."""
    e1, d1 = balance_error(DRAG_PROJECTILE, "implicit_midpoint", 0.02)
    assert abs(d1) > 0.3
    assert e1 < 1e-13


def test_conservative_scene_dissipates_nothing():
    setup = particlesim.load(
        scene_text(DAMPED_SPRING.format(h=0.01, solver="rk4")).replace(
            "damping: 0.4", "damping: 0"
        ),
        text=True,
    )
    assert setup.system.nonconservative == ()
    stepper = setup.make_stepper()
    stepper.advance(100)
    assert stepper.energy_dissipated == 0.0


def test_dissipated_energy_recorded_and_plotted(tmp_path):
    setup = particlesim.load(scene_text(DRAG_PROJECTILE.format(h=0.001, solver="rk4")), text=True)
    summary = run(setup, tmp_path / "o")
    from particlesim.output.h5md import read_trajectory

    data = read_trajectory(summary.output)
    d = data["dissipated_energy"]
    assert d.shape == data["total_energy"].shape and d[0] == 0.0
    assert np.all(np.diff(d) > 0)  # drag always takes energy out (the wind only opposes here)
    np.testing.assert_allclose(data["total_energy"] + d, data["total_energy"][0], rtol=1e-11)
    assert summary.energy_dissipated == pytest.approx(d[-1])
    assert summary.max_relative_energy_balance_error < 1e-11
    assert (tmp_path / "o" / "energy.png").stat().st_size > 0
