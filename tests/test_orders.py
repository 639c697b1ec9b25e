"""Observed order of every registered fixed-step solver, on two analytic problems.

The order is the least-squares slope of log(error) against log(h) over three step sizes in the
asymptotic range (well above round-off); it must be within 0.2 of the declared order
(OrdinaryDiffEq.jl's convention). A deliberately broken tableau must fail the same check.
"""

import numpy as np
import pytest

from particlesim.build import load
from particlesim.references.kepler import two_body
from particlesim.solvers import SOLVERS
from particlesim.solvers.explicit_rk import rk_factory
from particlesim.solvers.tableau import ButcherTableau
from tests.conftest import kepler_setup_text

FIXED = [name for name, info in SOLVERS.items() if not info.adaptive]

HARMONIC = """
duration: 1.0
h: 0.01
solver: rk4
particles:
  - {position: [1.0], velocity: [0.0], mass: 1.0}
forces:
  - {type: anchor, point: [0.0], k: 4.0}
"""

# steps per run: the finest grid stays well above round-off, the coarsest is asymptotic
HARMONIC_STEPS = {
    1: [2**11, 2**12, 2**13],
    2: [2**7, 2**8, 2**9],
    3: [2**6, 2**7, 2**8],
    4: [2**5, 2**6, 2**7],
}
KEPLER_STEPS = {
    1: [2**13, 2**14, 2**15],
    2: [2**10, 2**11, 2**12],
    3: [2**9, 2**10, 2**11],
    4: [2**9, 2**10, 2**11],
}

# per-solver grids where the default for its order would be needlessly slow: backward_euler is
# already asymptotic (fitted order 1.05) from 2^10 steps on Kepler, and each of its steps costs
# a CG solve with finite-difference Jacobian products of the n-body force
KEPLER_STEPS_BY_SOLVER = {"backward_euler": [2**10, 2**11, 2**12]}


def final_state(text, make, n_steps):
    setup = load(text, text=True)
    st = make(setup.system, setup.state.y, 0.0, setup.duration, setup.duration / n_steps)
    st.advance(n_steps)
    assert st.steps == n_steps and st.t == setup.duration
    return st.y


def fitted_order(errors, steps):
    h = 1.0 / np.asarray(steps, float)
    return float(np.polyfit(np.log(h), np.log(errors), 1)[0])


def harmonic_errors(make, steps):
    errs = []
    for n in steps:
        y = final_state(HARMONIC, make, n)
        # x(t) = cos(2 t), v = -2 sin(2 t) at t = 1 (not an extremum, so phase errors show)
        errs.append(max(abs(y[0, 0, 0] - np.cos(2.0)), abs(y[1, 0, 0] + 2 * np.sin(2.0)) / 2))
    return errs


def kepler_errors(make, steps):
    # 0.7 orbits, so that neither a whole period nor a symmetry hides part of the error
    text = kepler_setup_text(e=0.5, orbits=0.7)
    x_exact, _ = two_body(2 * np.pi * 0.7, a=1.0, e=0.5, G=1.0, m1=0.5, m2=0.5)  # (2, 2)
    errs = []
    for n in steps:
        y = final_state(text, make, n)
        errs.append(float(np.max(np.linalg.norm(y[0].T - x_exact, axis=1))))
    return errs


@pytest.mark.parametrize("name", FIXED)
def test_observed_order_harmonic(name):
    info = SOLVERS[name]
    steps = HARMONIC_STEPS[min(info.order, 4)]
    errs = harmonic_errors(info.make, steps)
    assert min(errs) > 1e-11, "grid too fine: round-off would spoil the fit"
    assert fitted_order(errs, steps) == pytest.approx(info.order, abs=0.2)


@pytest.mark.parametrize("name", FIXED)
def test_observed_order_kepler(name):
    info = SOLVERS[name]
    steps = KEPLER_STEPS_BY_SOLVER.get(name, KEPLER_STEPS[min(info.order, 4)])
    errs = kepler_errors(info.make, steps)
    assert min(errs) > 1e-11
    assert fitted_order(errs, steps) == pytest.approx(info.order, abs=0.2)


def test_broken_tableau_fails_the_order_check():
    # RK4 with one coefficient wrong (a32 = 1/3 instead of 1/2, c3 kept consistent): it is no
    # longer fourth order, and the same measurement must say so.
    broken = ButcherTableau.from_rows(
        "rk4_broken",
        4,
        [[], ["1/2"], [0, "1/3"], [0, 0, 1]],
        ["1/6", "1/3", "1/3", "1/6"],
        [0, "1/2", "1/3", 1],
        check=False,
    )
    errs = harmonic_errors(rk_factory(broken), HARMONIC_STEPS[4])
    assert abs(fitted_order(errs, HARMONIC_STEPS[4]) - 4) > 0.2
    errs = kepler_errors(rk_factory(broken), KEPLER_STEPS[4])
    assert abs(fitted_order(errs, KEPLER_STEPS[4]) - 4) > 0.2


def test_kepler_reference_matches_the_setup_and_conserves_energy():
    from tests.conftest import kepler_setup_text as kst

    for e in (0.0, 0.5, 0.9, 0.99):
        setup = load(kst(e=e), text=True)
        x0, v0 = two_body(0.0, 1.0, e, 1.0, 0.5, 0.5)
        np.testing.assert_allclose(setup.state.x, x0, atol=1e-15)
        np.testing.assert_allclose(setup.state.v, v0, rtol=1e-14, atol=1e-14)
        t = np.linspace(0, 7, 57)
        x, v = two_body(t, 1.0, e, 1.0, 0.5, 0.5)
        r = np.linalg.norm(x[:, 1] - x[:, 0], axis=1)
        energy = 0.5 * 0.5 * (np.sum(v[:, 0] ** 2, 1) + np.sum(v[:, 1] ** 2, 1)) - 0.25 / r
        np.testing.assert_allclose(energy, -0.25 / 2, rtol=1e-12)  # E = -G m1 m2 / (2 a)
