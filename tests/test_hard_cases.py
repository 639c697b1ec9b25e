"""The hard cases of issue 4: stiff springs, close encounters, long runs, high eccentricity, tiny
steps and time reversal. Each test says why its claim holds and why its sizes were chosen."""

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.solvers import SOLVERS
from tests.conftest import kepler_setup_text, scene_text

runner = CliRunner()

STIFF_CHAIN = scene_text(
    """
    name: stiff_chain
    duration: 10.0
    h: 0.02
    solver: rk4
    particles:
      - {position: [0.0, 0.0], mass: 1.0}
      - {position: [1.0, 0.0], mass: 1.0}
      - {position: [2.0, 0.0], mass: 1.0}
      - {position: [3.0, 0.0], mass: 1.0}
      - {position: [4.0, 0.0], velocity: [0.2, 0.0], mass: 1.0}
    forces:
      - {type: spring, pairs: [[0, 1], [1, 2], [2, 3], [3, 4]], k: 1.0e4}
    output: {every: 10}
    """
)


def energy(setup, y):
    return setup.system.kinetic_energy(y) + setup.system.potential_energy(y)


def run_stepper(setup, solver=None, n=10**9, **options):
    info = SOLVERS[solver or setup.solver.name]
    st = info.make(setup.system, setup.state.y, 0.0, setup.duration, setup.h, **options)
    st.advance(n)
    return st


# -- stiff springs -------------------------------------------------------------------------------
def test_stiff_chain_rk4_diverges_with_exit_4_and_a_valid_file(tmp_path):
    """k = 1e4, m = 1: the chain's stiffest mode has omega < 2 sqrt(k/m) = 200 rad/s (it is
    1.9e2 for 5 beads), so h omega ~ 3.8 > 2 sqrt 2, rk4's limit: |R| > 1 multiplies that mode's
    amplitude each step until it overflows (500 steps are enough to pass 1e308). The run must stop
    at once with exit code 4 and keep a readable file whose frames are all finite."""
    scene = tmp_path / "stiff.yaml"
    scene.write_text(STIFF_CHAIN)
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(scene), "--out", str(out), "--json", "--no-plots"])
    assert res.exit_code == 4, res.output
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["status"] == "diverged"
    assert 0 < summary["steps"] < 500 and summary["failure"]["step"] == summary["steps"] + 1
    assert "warning" in res.stderr and "unstable for rk4" in res.stderr  # said before the run
    assert "diverged at step" in res.stderr and "particle" in res.stderr
    with h5py.File(out / "trajectory.h5") as f:
        pos = f["particles/all/position/value"][()]
        assert f["parameters/particlesim"].attrs["status"] == "diverged"
        assert np.isfinite(pos).all() and len(pos) == summary["frames"]
        assert f["particles/all/position/step"][-1] == summary["steps"]


@pytest.mark.parametrize("solver", ["backward_euler", "implicit_midpoint"])
def test_stiff_chain_implicit_solvers_finish_with_bounded_energy(solver):
    """The implicit solvers are A-stable, so h omega ~ 3.8 is no problem. The chain moves along
    its axis, where the springs are linear. Backward Euler damps: per mode the energy shrinks by
    1/(1 + (h omega)^2) per step, so it never gains energy and loses most of it (its documented
    numerical damping). The implicit midpoint rule maps a linear system by a Cayley transform,
    which conserves quadratic energies exactly: the error is the Newton/CG tolerance's, ~1e-12."""
    setup = load(STIFF_CHAIN.replace("solver: rk4", f"solver: {solver}"), text=True)
    st = SOLVERS[solver].make(setup.system, setup.state.y, 0.0, setup.duration, setup.h)
    e0 = energy(setup, setup.state.y)
    errs = []
    while not st.done:
        st.advance(25)
        errs.append(energy(setup, st.y) / e0 - 1)
    assert st.failure is None and st.t == setup.duration and st.steps == 500
    errs = np.asarray(errs)
    if solver == "backward_euler":
        assert np.all(errs <= 1e-9)  # never gains energy
        assert errs[-1] < -0.1  # and does damp: the numerical damping is documented
    else:
        assert np.max(np.abs(errs)) < 1e-9


# -- close encounters ----------------------------------------------------------------------------
CLOSE_ENCOUNTER = """
name: flyby
duration: 4.0
h: 1.0e-3
solver: {{name: rk45, rtol: 1.0e-10, atol: 1.0e-13}}
particles:
  - {{position: [-1.0, 0.01], velocity: [0.5, 0.0], mass: 1.0}}
  - {{position: [1.0, -0.01], velocity: [-0.5, 0.0], mass: 1.0}}
  - {{position: [0.0, 3.0], velocity: [0.0, -0.1], mass: 0.1}}
forces:
  - {{type: nbody, G: 1.0, softening: {eps}}}
output: {{every: 1000}}
"""


@pytest.mark.parametrize("eps", [0.0, 0.01])
def test_close_encounter_rk45_keeps_energy_to_1e6(eps):
    """Two bodies fly at each other with impact parameter 0.02 (pericentre ~ 1e-4 unsoftened:
    the force there is ~4e8 times the initial one, the speed ~200, and kinetic and potential
    energy cancel to 1 part in 1e5) while a third watches. Fixed steps would
    need ~1e-9 s everywhere; rk45's error control shrinks h only through the encounter and must
    keep the relative energy error below 1e-6 at rtol = 1e-10, softened or not."""
    setup = load(scene_text(CLOSE_ENCOUNTER.format(eps=eps)), text=True)
    st = run_stepper(setup, **setup.solver_options)
    assert st.failure is None and st.t == setup.duration
    r = np.linalg.norm(st.y[0][:, 0] - st.y[0][:, 1])
    assert r > 0.5  # they passed each other
    e0 = energy(setup, setup.state.y)
    assert abs(energy(setup, st.y) - e0) < 1e-6 * abs(e0)
    assert st.stats["accepted"] < 20_000  # far fewer steps than a fixed h resolving pericentre


# -- long runs -----------------------------------------------------------------------------------
def orbit_energy_errors(solver, orbits, steps_per_orbit, sample=8):
    """|E - E0| / |E0| every ``sample`` steps of the e = 0.5 Kepler problem."""
    h = 2 * np.pi / steps_per_orbit
    setup = load(kepler_setup_text(e=0.5, orbits=orbits, h=h, solver=solver), text=True)
    st = SOLVERS[solver].make(setup.system, setup.state.y, 0.0, setup.duration, h)
    e0 = energy(setup, setup.state.y)
    errs = []
    while not st.done:
        st.advance(sample)
        errs.append(abs(energy(setup, st.y) / e0 - 1))
    assert st.failure is None
    return np.asarray(errs)


def tenths(errs):
    """The largest error in the first and in the last tenth of the run."""
    k = len(errs) // 10
    return errs[:k].max(), errs[-k:].max()


@pytest.mark.parametrize("solver", ["verlet", "yoshida4"])
def test_long_kepler_run_symplectic_energy_error_is_bounded(solver):
    """Symplectic methods conserve a modified energy, so the energy error oscillates without
    secular drift: its largest value in the last tenth of the run is no larger than in the first
    (sampled every 8 steps, so the oscillation within an orbit is seen, not aliased). 10,000
    orbits cost ~15 minutes in numpy; 300 orbits at 64 steps per orbit (coarse, so the error is
    large and any drift would show within the run: rk4 drifts by more than 10x over a third of that
    span, see below) make the same point in a few seconds."""
    errs = orbit_energy_errors(solver, orbits=300, steps_per_orbit=64)
    first, last = tenths(errs)
    assert last < 1.1 * first
    assert errs.max() < (5e-2 if solver == "verlet" else 5e-3)


def test_long_kepler_run_rk4_drifts():
    """rk4 is not symplectic: its energy error grows secularly (linearly: the largest error in the
    last tenth of 100 orbits is ~10x that of the first; asserted > 5x) and the drift shrinks at least like h^4 when h is halved (the global
    error bound of a 4th-order method). Measured here: 2^5.0, between 64 and 128 and between 128
    and 256 steps per orbit, one order better than h^4 for this problem, so the exponent is
    asserted in [3.5, 5.5]."""
    coarse = orbit_energy_errors("rk4", orbits=100, steps_per_orbit=64, sample=64)
    first, last = tenths(coarse)
    assert last > 5 * first
    fine = orbit_energy_errors("rk4", orbits=100, steps_per_orbit=128, sample=128)
    order = np.log2(coarse[-1] / fine[-1])
    assert 3.5 < order < 5.5


# -- high eccentricity ---------------------------------------------------------------------------
def kepler_rk45(e, rtol):
    setup = load(kepler_setup_text(e=e, orbits=1, h=1e-3, solver="rk45"), text=True)
    evals = setup.system.evaluations
    st = run_stepper(setup, rtol=rtol, atol=rtol * 1e-2)
    assert st.failure is None and st.t == setup.duration
    close = float(np.max(np.abs(st.y[0] - setup.state.y[0])))
    e0 = energy(setup, setup.state.y)
    return close, abs(energy(setup, st.y) / e0 - 1), setup.system.evaluations - evals


def kepler_rk4(e, steps):
    setup = load(kepler_setup_text(e=e, orbits=1, h=2 * np.pi / steps), text=True)
    evals = setup.system.evaluations
    st = run_stepper(setup, "rk4")
    return float(np.max(np.abs(st.y[0] - setup.state.y[0]))), setup.system.evaluations - evals


@pytest.mark.parametrize("e", [0.9, 0.99])
def test_high_eccentricity_rk45_closes_the_orbit_and_beats_rk4(e):
    """At e = 0.99 the pericentre distance is 0.01 and the speed there 14: a fixed step must be
    small enough for the pericentre everywhere. rk45 concentrates steps there. Over one orbit
    (starting and ending at pericentre, the most sensitive phase) the energy, which fixes the
    orbit's size, is kept near the tolerance (< 200 rtol: the error control bounds each step's
    local error, and ~10^3 steps through the pericentre add up), the closing error is proportional to
    the tolerance (tolerance proportionality: x100 tighter rtol gives 30-300x smaller error) and
    below 1e-6 (a = 1) at rtol 1e-10, and fixed-step rk4 with 8000 steps (32000 evaluations, >
    10x rk45's at rtol 1e-8) is still less accurate than rk45 there."""
    close8, energy8, evals8 = kepler_rk45(e, 1e-8)
    close10, energy10, evals10 = kepler_rk45(e, 1e-10)
    assert energy8 < 200 * 1e-8 and energy10 < 200 * 1e-10
    assert 30 < close8 / close10 < 300
    assert close10 < 1e-6
    rk4_close, rk4_evals = kepler_rk4(e, 8000)
    assert rk4_evals > 10 * evals8
    assert rk4_close > close8


# -- tiny steps: compensated summation -----------------------------------------------------------
HARMONIC = scene_text(
    """
    duration: 1.0
    h: 0.01
    solver: rk4
    particles:
      - {position: [1.0], velocity: [0.0], mass: 1.0}
    forces:
      - {type: anchor, point: [0.0], k: 4.0}
    """
)


def harmonic_error(solver, steps, compensated):
    setup = load(HARMONIC, text=True)
    st = SOLVERS[solver].make(
        setup.system, setup.state.y, 0.0, 1.0, 1.0 / steps, compensated=compensated
    )
    st.advance(steps)
    assert st.steps == steps
    return max(abs(st.y[0, 0, 0] - np.cos(2.0)), abs(st.y[1, 0, 0] + 2 * np.sin(2.0)) / 2)


@pytest.mark.parametrize("solver", ["rk4", "yoshida4"])
def test_compensated_summation_lowers_the_round_off_floor(solver):
    """At 2^14 steps the truncation error of a 4th-order method on x'' = -4 x is ~1e-18, far
    below round-off: the plain update y + h*sum(b k) loses up to eps |y| / 2 per step, which
    accumulates (measured: 3.7e-15 for rk4, 1.9e-14 for yoshida4, growing with the step count);
    the Kahan-compensated update carries the lost bits, so the error stays at a few eps
    (measured 1.1e-16 and 4.4e-16). benchmarks/compensated_floor.py draws the whole convergence
    curve. The claim is at least 10x lower there; at a coarse h, where truncation dominates,
    both agree."""
    plain = harmonic_error(solver, 2**14, compensated=False)
    comp = harmonic_error(solver, 2**14, compensated=True)
    assert plain > 1e-15  # the plain run sits on its round-off floor, well above eps
    assert comp * 10 <= plain
    coarse = harmonic_error(solver, 2**5, False), harmonic_error(solver, 2**5, True)
    assert coarse[1] == pytest.approx(coarse[0], rel=1e-6)


# -- reversibility -------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["verlet", "yoshida4", "implicit_midpoint"])
def test_symmetric_methods_are_time_reversible(solver):
    """Symmetric one-step methods satisfy Phi_{-h} = Phi_h^{-1}; with velocities negated that is
    N steps forward then N steps "back" (Hairer, Lubich & Wanner, *Geometric Numerical
    Integration*, V.1). Only round-off (and, for implicit_midpoint, its iteration tolerance
    1e-12... of which Newton's quadratic convergence leaves far less) separates the return from
    the start. rk4 is not symmetric and must miss by far more (a control)."""
    text = kepler_setup_text(e=0.5, orbits=0.5, h=2 * np.pi / 400, solver=solver)
    setup = load(text, text=True)
    n = 200
    forward = run_stepper(setup, solver, n)
    back_start = forward.y.copy()
    back_start[1] *= -1
    back = SOLVERS[solver].make(setup.system, back_start, 0.0, setup.duration, setup.h)
    back.advance(n)
    back.y[1] *= -1
    err = float(np.max(np.abs(back.y - setup.state.y)))
    assert err < 1e-12
    control = SOLVERS["rk4"].make(setup.system, back_start, 0.0, setup.duration, setup.h)
    control.advance(n)
    control.y[1] *= -1
    assert float(np.max(np.abs(control.y - setup.state.y))) > 1e3 * max(err, 1e-16)
