"""The generic embedded-pair adaptive stepper (rk45 = Dormand-Prince 5(4)) and its contract."""

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.references.kepler import two_body
from particlesim.solvers import SOLVERS
from particlesim.solvers.coefficients import DORMAND_PRINCE_54
from particlesim.solvers.tableau import EmbeddedPair
from tests.conftest import scene_text, without_notices

ADAPTIVE = [name for name, info in SOLVERS.items() if "pair" in info.method]  # embedded pairs
runner = CliRunner()

HARMONIC = scene_text(
    """
    duration: 3.0
    h: 0.01
    solver: rk45
    particles:
      - {position: [1.0], velocity: [0.0], mass: 1.0}
    forces:
      - {type: anchor, point: [0.0], k: 4.0}
    """
)


def harmonic_run(name, rtol, duration=3.0, **extra):
    """x'' = -4 x from x = 1, v = 0: (max error of x and v / omega, stepper, evaluations)."""
    setup = load(HARMONIC, text=True, overrides={"duration": duration})
    evals = setup.system.evaluations
    st = SOLVERS[name].make(
        setup.system, setup.state.y, 0.0, setup.duration, setup.h, rtol=rtol, atol=rtol, **extra
    )
    st.advance(10**9)
    assert st.failure is None and st.t == setup.duration  # lands exactly on t_end
    w = 2.0 * duration
    err = max(abs(st.y[0, 0, 0] - np.cos(w)), abs(st.y[1, 0, 0] + 2 * np.sin(w)) / 2)
    return err, st, setup.system.evaluations - evals


def kepler_run(name, rtol, orbits=2.0):
    """The bundled Kepler scene (e = 0.5) for ``orbits`` periods, atol = rtol, numpy path:
    (final position error against the closed form, stepper)."""
    T = 2 * np.pi * orbits
    setup = load("configs/kepler.yaml", overrides={"duration": T, "solver": name})
    st = SOLVERS[name].make(setup.system, setup.state.y, 0.0, T, 1e-2, rtol=rtol, atol=rtol)
    st.advance(10**9)
    assert st.failure is None and st.t == T
    x_exact, _ = two_body(T, a=1.0, e=0.5, G=1.0, m1=0.5, m2=0.5)
    return float(np.max(np.linalg.norm(st.y[0].T - x_exact, axis=1))), st


def test_dormand_prince_pair_is_checked_and_fsal():
    pair = DORMAND_PRINCE_54
    assert (pair.order, pair.error_order, pair.stages) == (5, 4, 7)
    assert pair.fsal and pair.evals_per_step == 6
    # a one-digit typo in the embedded weights breaks its 4th-order conditions
    bad = list(pair.b_hat)
    bad[2] = bad[2] + 1 / 10**4
    with pytest.raises(ValueError, match="embedded order condition"):
        EmbeddedPair.from_rows(
            "bad",
            5,
            4,
            [list(r) for r in pair.tableau.a],
            list(pair.tableau.b),
            bad,
            list(pair.tableau.c),
        )


@pytest.mark.parametrize("name", ADAPTIVE)
def test_error_is_proportional_to_tolerance(name):
    """Tolerance proportionality: with local extrapolation and a controller exponent 1/(k+1)
    (k = the estimate's order: q for a p(q) pair, 2q - q3 for the combined estimate of 8(5,3)),
    the global error scales like tol^(p/(k+1)) (= tol for 5(4) and for 8(5,3)); the fitted slope
    over four decades must be within 0.25 of that, and each error within 100x of its rtol."""
    info = SOLVERS[name]
    pair = info.method["pair"]
    tols = [1e-5, 1e-7, 1e-9, 1e-11]
    errs = [harmonic_run(name, tol, duration=30.0)[0] for tol in tols]
    slope = np.polyfit(np.log(tols), np.log(errs), 1)[0]
    assert slope == pytest.approx(pair.order / (pair.estimate_order + 1), abs=0.25)
    for tol, err in zip(tols, errs, strict=True):
        assert err < 100 * tol


@pytest.mark.parametrize("name", ADAPTIVE)
def test_kepler_error_is_proportional_to_tolerance(name):
    """The same on the bundled Kepler scene (e = 0.5, two orbits; the step varies by about 10x
    between pericentre and apocentre): slope within 0.25 of p/(k+1), each final position error
    between rtol and 1000x rtol, and the run reaches a tolerance-sized error, not just any."""
    pair = SOLVERS[name].method["pair"]
    tols = [1e-6, 1e-8, 1e-10, 1e-12]
    errs = [kepler_run(name, tol)[0] for tol in tols]
    slope = np.polyfit(np.log(tols), np.log(errs), 1)[0]
    assert slope == pytest.approx(pair.order / (pair.estimate_order + 1), abs=0.25)
    for tol, err in zip(tols, errs, strict=True):
        assert tol < err < 1000 * tol


@pytest.mark.parametrize("name", ADAPTIVE)
def test_observed_order_against_mean_step(name):
    """Error against the mean accepted step h = T / steps follows h^p (the propagated order)
    within 0.5 (the step sizes vary along the run, so the fit is looser than for fixed steps)."""
    info = SOLVERS[name]
    hs, errs = [], []
    for tol in [1e-6, 1e-8, 1e-10]:
        # ten periods, so that even the 8th-order pair takes a few hundred steps
        err, st, _ = harmonic_run(name, tol, duration=30.0)
        hs.append(30.0 / st.stats["accepted"])
        errs.append(err)
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert order == pytest.approx(info.order, abs=0.5)


def test_fsal_costs_six_evaluations_per_accepted_step():
    err, st, evals = harmonic_run("rk45", 1e-8)
    assert st.stats["rejected"] == 0
    assert evals == 1 + 6 * st.stats["accepted"]


def test_advance_takes_accepted_steps_and_rejections_are_counted():
    # h = 1 s is far too large for rtol = 1e-9 on omega = 2 rad/s: the first trials are rejected
    setup = load(HARMONIC, text=True)
    st = SOLVERS["rk45"].make(setup.system, setup.state.y, 0.0, 3.0, 1.0, rtol=1e-9, atol=1e-12)
    st.advance(5)
    assert st.steps == 5 and st.stats["accepted"] == 5 and st.stats["rejected"] >= 1


def test_max_step_is_respected():
    setup = load(HARMONIC, text=True)
    st = SOLVERS["rk45"].make(
        setup.system, setup.state.y, 0.0, 3.0, 0.01, rtol=1e-3, atol=1e-3, max_step=0.05
    )
    while not st.done:
        st.advance(1)
        assert st.last_h <= 0.05 * (1 + 1e-12)
    assert st.steps >= 60 and st.t == 3.0


def test_min_step_limit_stops_a_collision_with_a_diagnosis(tmp_path):
    """Two bodies released at rest fall straight into each other (no softening): the force is
    singular at contact, so rk45 must shrink h without end. The min_step limit stops it with status
    "diverged", a one-line reason, exit code 4 and a valid file."""
    scene = tmp_path / "collide.yaml"
    scene.write_text(
        scene_text(
            """
            duration: 2.0
            h: 0.01
            solver: {name: rk45, rtol: 1.0e-8, atol: 1.0e-10}
            particles:
              - {position: [-0.5, 0.0], mass: 1.0}
              - {position: [0.5, 0.0], mass: 1.0}
            forces:
              - {type: nbody, G: 1.0}
            output: {every: 10}
            """
        )
    )
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(scene), "--out", str(out), "--json", "--no-plots"])
    assert res.exit_code == 4, res.output
    summary = json.loads(res.stdout)
    assert summary["status"] == "diverged"
    assert "fell below min_step" in summary["failure"]["reason"]
    err = without_notices(res.stderr)
    assert "softening" in err and "\n" not in err.strip()
    # radial free fall of two unit masses from rest at distance d = 1 (G = 1, M = m1 + m2 = 2)
    # hits at t = pi/2 sqrt(d^3 / (2 G M)) = pi/4 s; the run stops just before it
    assert summary["t_final"] == pytest.approx(np.pi / 4, abs=1e-3)
    with h5py.File(out / "trajectory.h5") as f:
        assert f["parameters/particlesim"].attrs["status"] == "diverged"
        assert np.isfinite(f["particles/all/position/value"][()]).all()


def test_output_every_counts_accepted_steps(tmp_path):
    scene = tmp_path / "h.yaml"
    scene.write_text(
        HARMONIC.replace("solver: rk45", "solver: {name: rk45, rtol: 1.0e-8}")
        + "output: {every: 7}\n"
    )
    res = runner.invoke(
        app, ["run", str(scene), "--out", str(tmp_path / "o"), "--json", "--no-plots"]
    )
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    accepted = s["stats"]["accepted"]
    assert s["steps"] == accepted and s["solver_options"]["rtol"] == 1e-8
    assert s["frames"] == 1 + accepted // 7 + (1 if accepted % 7 else 0)
    with h5py.File(s["output"]) as f:
        steps = f["particles/all/position/step"][()]
        assert list(steps[:-1]) == list(range(0, 7 * (len(steps) - 1), 7))
        assert f["particles/all/position/time"][-1] == 3.0


@pytest.mark.parametrize(
    ("options", "key", "message"),
    [
        ("{name: rk45, rtol: 1.0e-20}", "rtol", "machine epsilon"),
        ("{name: rk45, atl: 1.0e-9}", "atl", "did you mean 'atol'"),
        ("{name: rk4, rtol: 1.0e-9}", "rtol", "unknown option 'rtol' for solver rk4"),
        ("{name: rk45, compensated: true}", "compensated", "unknown option"),
        ("{name: rk45, max_step: 0}", "max_step", "expected a number > 0"),
        ("{name: rk99}", "name", "unknown solver 'rk99'"),
    ],
)
def test_solver_options_are_validated_per_solver(options, key, message):
    text = HARMONIC.replace("solver: rk45", f"solver: {options}")
    with pytest.raises(SceneError) as exc:
        load(text, text=True)
    (problem,) = exc.value.problems
    assert problem.path[-1] == key and problem.path[0] == "solver"
    assert problem.line == 3 and message in problem.message


def test_solver_options_from_the_command_line(tmp_path):
    """-O KEY=VALUE merges into the solver mapping; restating the scene's own solver with
    --solver keeps its options, naming another one drops them."""
    scene = tmp_path / "h.yaml"
    scene.write_text(HARMONIC.replace("solver: rk45", "solver: {name: rk45, rtol: 1.0e-8}"))

    def summary(*args):
        res = runner.invoke(
            app,
            [
                "run",
                str(scene),
                "--out",
                str(tmp_path / "o"),
                "--force",
                "--json",
                "--no-plots",
                *args,
            ],
        )
        assert res.exit_code == 0, res.output
        return json.loads(res.stdout)

    assert summary("-O", "atol=1e-12")["solver_options"] == {
        "rtol": 1e-8,
        "atol": 1e-12,
        "min_step": None,
        "max_step": None,
    }
    assert summary("--solver", "rk45")["solver_options"]["rtol"] == 1e-8
    assert summary("--solver", "rk4", "-O", "compensated=true")["solver_options"] == {
        "compensated": True
    }
    res = runner.invoke(app, ["run", str(scene), "--out", str(tmp_path / "p"), "-O", "rtol"])
    assert res.exit_code == 2 and "KEY=VALUE" in res.stderr


def test_dissipated_energy_balance_to_the_tolerance():
    """A damped spring with rk45: kinetic + potential + dissipated stays at E0 to ~ the tolerance
    (the dissipated work uses the pair's own b-quadrature of the stage powers, order 5), and the
    loss itself is real (about half of E0 over the run)."""
    setup = load(
        scene_text(
            """
            duration: 6.0
            h: 0.01
            solver: {name: rk45, rtol: 1.0e-9, atol: 1.0e-12}
            particles:
              - {position: [1.0, 0.0], velocity: [0.0, 1.0], mass: 1.0}
            forces:
              - {type: anchor, point: [0, 0], k: 4.0, damping: 0.4, rest_length: 0.3}
            """
        ),
        text=True,
    )
    st, system = setup.make_stepper(), setup.system
    e = lambda y: system.kinetic_energy(y) + system.potential_energy(y)  # noqa: E731
    e0, worst = e(st.y), 0.0
    while not st.done:
        st.advance(1)
        worst = max(worst, abs(e(st.y) + st.energy_dissipated - e0))
    assert st.energy_dissipated > 0.3 * e0
    assert worst < 1e-7 * e0
