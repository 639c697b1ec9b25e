"""ias15: the 15th-order Gauss-Radau integrator (constants, order, accuracy, contract, compiled)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import particlesim.solvers.gauss_radau as gr
import particlesim.solvers.gauss_radau_coefficients as grc
from particlesim.build import load
from particlesim.references.kepler import two_body
from particlesim.solvers import SOLVERS
from tests.conftest import kepler_setup_text, scene_text

KEPLER = kepler_setup_text(e=0.5, orbits=2.0, solver="ias15")
COLLISION = scene_text(
    """
    duration: 5.0
    h: 0.01
    solver: ias15
    particles:
      - {position: [-1.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
      - {position: [1.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
    forces:
      - {type: nbody, G: 1.0}
    """
)


def kepler_error(st, t: float) -> float:
    x_exact, _ = two_body(t, a=1.0, e=0.5, G=1.0, m1=0.5, m2=0.5)
    return float(np.max(np.linalg.norm(st.y[0].T - x_exact, axis=1)))


# -- constants ------------------------------------------------------------------------------


def test_registered_with_its_options():
    info = SOLVERS["ias15"]
    assert info.adaptive and info.order == 15
    assert set(info.params.model_fields) == {
        "epsilon",
        "min_step",
        "max_step",
        "step_control",
        "corrector",
    }
    assert info.params.TOLERANCE == "epsilon"


@pytest.mark.parametrize(
    "table,index",
    [("H", 3), ("C", (2, 5)), ("C", (0, 6)), ("D", (1, 4)), ("D", (0, 6)), ("W", 5)],
)
def test_a_wrong_digit_in_any_table_fails_the_import_check(monkeypatch, table, index):
    """check() recomputes the tables from (P_7 + P_8)(2h - 1) exactly: a change in the 13th
    significant digit of one entry (far below anything a step could show) is caught."""
    grc.check()
    arr = getattr(grc, table).copy()
    arr[index] *= 1 + 1e-12
    monkeypatch.setattr(grc, table, arr)
    with pytest.raises(AssertionError, match="Gauss-Radau constants"):
        grc.check()


def test_the_quadrature_is_exact_to_degree_14_only():
    moments = [float(np.dot(grc.W, grc.H**p)) for p in range(16)]
    assert moments[:15] == pytest.approx([1 / (p + 1) for p in range(15)], abs=1e-15)
    assert abs(moments[15] - 1 / 16) > 1e-9


# -- order ----------------------------------------------------------------------------------


def local_order(setup) -> tuple[float, np.ndarray]:
    """Observed order of the one-step position error (fixed steps, epsilon = 0) from pericentre
    of Kepler e = 0.5, h = 0.5 ... 0.1, fitted where the error is above 1e-14 (round-off)."""
    hs, errs = [], []
    for k in range(8):
        h = 0.5 * 0.8**k
        st = gr.make(setup.system, setup.state.y, 0.0, h, h, epsilon=0.0)
        st.advance(1)
        hs.append(h)
        errs.append(kepler_error(st, h))
    h_arr, e_arr = np.array(hs), np.array(errs)
    keep = e_arr > 1e-14
    return float(np.polyfit(np.log(h_arr[keep]), np.log(e_arr[keep]), 1)[0]), e_arr


def test_observed_local_order():
    """A 15th-order method has local error O(h^16). Kepler's pericentre passage keeps the series
    pre-asymptotic until round-off (its radius of convergence is near these steps; the local
    slopes are 13-15 there), so the check is order >= 13: far above any lower-order scheme
    (dop853's local order is 9), and a single wrong coefficient drops it to ~6 (next test)."""
    setup = load(kepler_setup_text(e=0.5, orbits=1.0, solver="ias15"), text=True)
    order, errs = local_order(setup)
    assert order >= 13.0
    assert (errs > 1e-14).sum() >= 4  # the fit has at least four points above round-off


@pytest.mark.parametrize("table,index", [("C", (1, 4)), ("C", (0, 6)), ("H", 3), ("X_DIV", 3)])
def test_a_broken_coefficient_fails_the_order_test(monkeypatch, table, index):
    setup = load(kepler_setup_text(e=0.5, orbits=1.0, solver="ias15"), text=True)
    arr = getattr(gr, table).copy()
    arr[index] *= 1 + 1e-4
    monkeypatch.setattr(gr, table, arr)
    if table == "H":
        monkeypatch.setattr(gr, "RR", arr[:, None] - arr[None, :])
    order, _ = local_order(setup)
    assert order < 10.0


def test_error_falls_with_epsilon_as_the_seventh_root_of_the_steps():
    """Closed-form Kepler (e = 0.5, two orbits): at epsilon 1e-9 .. 1e-12 the final position
    error is at round-off (below 1e-12: the paper's claim for the default epsilon), and the step
    count grows like epsilon^(-1/7) (the step comes from the 7th root of epsilon)."""
    setup = load(KEPLER, text=True)
    steps = {}
    for eps in (1e-9, 1e-10, 1e-12):
        st = gr.make(setup.system, setup.state.y, 0.0, setup.duration, setup.h, epsilon=eps)
        st.advance(10**9)
        assert st.failure is None and st.t == setup.duration
        assert kepler_error(st, setup.duration) < 1e-12
        steps[eps] = st.stats["accepted"]
    assert steps[1e-12] / steps[1e-9] == pytest.approx(1e3 ** (1 / 7), rel=0.1)
    loose = gr.make(setup.system, setup.state.y, 0.0, setup.duration, setup.h, epsilon=1e-4)
    loose.advance(10**9)
    assert 1e-9 < kepler_error(loose, setup.duration) < 1e-4  # a loose epsilon is not free


@pytest.mark.parametrize("control", ["prs23", "global"])
def test_both_step_controls_reach_round_off(control):
    setup = load(KEPLER, text=True)
    st = gr.make(
        setup.system, setup.state.y, 0.0, setup.duration, 1e-3, epsilon=1e-9, step_control=control
    )
    st.advance(10**9)
    assert kepler_error(st, setup.duration) < 1e-12
    assert st.stats["unconverged"] == 0


def test_the_increment_rule_saves_iterations_not_accuracy():
    """corrector="increment" stops when the step's result has settled, not b6 (REBOUND's rule):
    fewer iterations, the same steps and the same round-off-level error."""
    setup = load(KEPLER, text=True)
    runs = {}
    for rule in ("increment", "ias15"):
        st = gr.make(
            setup.system, setup.state.y, 0.0, setup.duration, 1e-3, epsilon=1e-9, corrector=rule
        )
        st.advance(10**9)
        assert kepler_error(st, setup.duration) < 1e-12
        runs[rule] = st.stats
    assert runs["increment"]["accepted"] == runs["ias15"]["accepted"]
    assert runs["increment"]["iterations"] < 0.8 * runs["ias15"]["iterations"]
    assert runs["increment"]["iterations"] >= 2 * runs["increment"]["accepted"]


# -- the adaptive contract ------------------------------------------------------------------


def test_advance_counts_accepted_steps_and_ends_on_t_end():
    setup = load(KEPLER, text=True)
    evals0 = setup.system.evaluations
    st = gr.make(setup.system, setup.state.y, 0.0, setup.duration, 1.0, epsilon=1e-9)
    st.advance(3)
    assert st.steps == 3 == st.stats["accepted"]
    st.advance(10**9)
    assert st.t == setup.duration and st.done
    assert st.stats["rejected"] >= 1  # h = 1 s at pericentre is far too long: rejected first
    s = st.stats
    # one evaluation at each step start (kept over rejections) and 7 per corrector iteration
    assert setup.system.evaluations - evals0 <= s["accepted"] + s["rejected"] + 7 * s["iterations"]
    assert setup.system.evaluations - evals0 >= s["accepted"] + 7 * s["iterations"]


def test_the_declared_stability_limit_is_where_the_corrector_converges():
    """Fixed steps on x'' = -x: at h omega = 1.5 the corrector converges every step; at 2.0 it
    does not (the declared limit 1.6 lies between)."""
    text = scene_text(
        """
        duration: 1.0
        h: 0.1
        solver: ias15
        particles:
          - {position: [1.0], velocity: [0.0], mass: 1.0}
        forces:
          - {type: anchor, point: [0.0], k: 1.0}
        """
    )
    setup = load(text, text=True)
    assert 1.5 < SOLVERS["ias15"].stability_limit_imag < 2.0
    unconverged = {}
    for hw in (1.5, 2.0):
        st = gr.make(setup.system, setup.state.y, 0.0, 100 * hw, hw, epsilon=0.0)
        st.advance(10**9)
        unconverged[hw] = st.stats["unconverged"]
        assert abs(0.5 * float(np.sum(st.y**2)) - 0.5) < 1e-5  # bounded either way
    assert unconverged[1.5] == 0 and unconverged[2.0] > 0


def test_max_step_and_fixed_steps():
    setup = load(KEPLER, text=True)
    st = gr.make(setup.system, setup.state.y, 0.0, 3.0, 0.1, epsilon=1e-9, max_step=0.01)
    st.advance(10**9)
    assert st.stats["accepted"] >= 300
    fixed = gr.make(setup.system, setup.state.y, 0.0, 1.05, 0.1, epsilon=0.0)
    fixed.advance(10**9)
    assert fixed.steps == 11 and fixed.t == 1.05  # ten of 0.1 and the last one shortened


def test_a_collision_stops_below_min_step_with_a_diagnosis():
    setup = load(COLLISION, text=True)
    st = gr.make(setup.system, setup.state.y, 0.0, setup.duration, setup.h)
    with np.errstate(all="ignore"):
        st.advance(10**6)
    assert st.failure is not None
    assert "min_step" in st.failure.reason and "softening" in st.failure.reason
    # radial free fall from rest at separation r0 = 2 (mu = G (m1 + m2) = 2): collision at
    # t = pi / 2 sqrt(r0^3 / (2 mu)); the stop is just before it
    t_hit = math.pi / 2 * math.sqrt(2.0**3 / (2 * 2.0))
    assert st.failure.t == pytest.approx(t_hit, rel=1e-3)


def test_velocity_dependent_and_dissipative_forces():
    """Drag: the sub-step velocities are predicted too, and the Radau quadrature of the drag
    power gives the dissipated energy; x'' = -k v / m from v0: v = v0 exp(-k t / m)."""
    text = scene_text(
        """
        duration: 2.0
        h: 0.1
        solver: ias15
        particles:
          - {position: [0.0], velocity: [1.0], mass: 2.0}
        forces:
          - {type: drag, k: 0.5}
        """
    )
    setup = load(text, text=True)
    st = gr.make(setup.system, setup.state.y, 0.0, 2.0, 0.1, epsilon=1e-10)
    st.advance(10**9)
    v_exact = math.exp(-0.25 * 2.0)
    assert st.y[1, 0, 0] == pytest.approx(v_exact, rel=1e-12)
    assert st.y[0, 0, 0] == pytest.approx((1 - v_exact) / 0.25, rel=1e-12)
    assert st.dissipated == pytest.approx(0.5 * 2.0 * (1 - v_exact**2), rel=1e-12)


def test_cli_convergence_sweeps_epsilon(tmp_path):
    import json
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "particlesim", "convergence", "--solver", "ias15", "--levels",
         "4", "--repeats", "1", "--no-plots", "--json", "--out", str(tmp_path)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    result = json.loads(out.stdout)
    entry = next(s for s in result["solvers"] if s["solver"] == "ias15")
    rows = entry["rows"]
    assert [r["rtol"] for r in rows] == pytest.approx([1e-3, 1e-4, 1e-5, 1e-6])
    assert rows[-1]["steps"] > rows[0]["steps"]
    assert rows[-1]["error"] < 1e-9
    assert "swept over epsilon" in entry["note"]


# -- compiled twin --------------------------------------------------------------------------


def cluster(n: int = 5, seed: int = 3):
    """A small bound cluster in 3-D (softened), close passages included."""
    rng = np.random.default_rng(seed)
    lines = ["duration: 4.0", "h: 0.01", "solver: ias15", "particles:"]
    for _ in range(n):
        x = [float(c) for c in rng.normal(size=3)]
        v = [float(c) for c in 0.3 * rng.normal(size=3)]
        lines.append(
            f"  - {{position: [{x[0]!r}, {x[1]!r}, {x[2]!r}], "
            f"velocity: [{v[0]!r}, {v[1]!r}, {v[2]!r}], mass: {float(rng.uniform(0.5, 1.5))!r}}}"
        )
    lines += ["forces:", "  - {type: nbody, G: 1.0, softening: 0.01}", "  - {type: gravity, g: [0.0, 0.0, -0.1]}"]  # fmt: skip
    return load("\n".join(lines) + "\n", text=True)


@pytest.mark.parametrize("scene", ["kepler", "cluster"])
def test_compiled_matches_numpy(scene):
    """Same arithmetic in the same order except the force sum (a symmetric pair loop): the
    same accepted steps and states that agree to round-off (1e-12 of the scale)."""
    fast_mod = pytest.importorskip("particlesim.fast.gauss_radau")
    setup = load(KEPLER, text=True) if scene == "kepler" else cluster()
    ref = gr.make(setup.system, setup.state.y, 0.0, setup.duration, setup.h, epsilon=1e-9)
    fast = fast_mod.compiled_gauss_radau(
        setup.system, setup.state.y, 0.0, setup.duration, setup.h, {"epsilon": 1e-9}
    )
    for chunk in (1, 5, 10**6):
        ref.advance(chunk)
        fast.advance(chunk)
        assert fast.steps == ref.steps
    assert fast.done and fast.t == ref.t == setup.duration
    assert fast.stats["accepted"] == ref.stats["accepted"]
    # the corrector's stopping test compares round-off-sized changes: a borderline step may
    # take one iteration more in one of them, rarely
    assert abs(fast.stats["iterations"] - ref.stats["iterations"]) <= 0.02 * ref.stats["iterations"]
    scale = float(np.max(np.abs(ref.y)))
    np.testing.assert_allclose(fast.y, ref.y, rtol=0, atol=1e-12 * scale)


def test_compiled_refuses_what_it_does_not_run():
    fast_mod = pytest.importorskip("particlesim.fast.gauss_radau")
    text = scene_text(
        """
        duration: 1.0
        h: 0.1
        solver: ias15
        particles:
          - {position: [0.0], velocity: [1.0], mass: 2.0}
        forces:
          - {type: drag, k: 0.5}
        """
    )
    setup = load(text, text=True)
    with pytest.raises(fast_mod.Unsupported, match="drag"):
        fast_mod.compiled_gauss_radau(setup.system, setup.state.y, 0.0, 1.0, 0.1, {})


def test_compiled_collision_failure_matches_numpy():
    fast_mod = pytest.importorskip("particlesim.fast.gauss_radau")
    setup = load(COLLISION, text=True)
    ref = gr.make(setup.system, setup.state.y, 0.0, setup.duration, setup.h)
    fast = fast_mod.compiled_gauss_radau(
        setup.system, setup.state.y, 0.0, setup.duration, setup.h, {}
    )
    with np.errstate(all="ignore"):
        ref.advance(10**6)
        fast.advance(10**6)
    assert ref.failure is not None and fast.failure is not None
    assert fast.failure.t == pytest.approx(ref.failure.t, rel=1e-9)
    assert "min_step" in fast.failure.reason


def test_the_chooser_runs_ias15_compiled_where_it_can():
    from particlesim.implementation import make_stepper

    setup = load(KEPLER, text=True)
    info = SOLVERS["ias15"]
    st, impl = make_stepper(
        info, setup.system, setup.state.y, 0.0, 1.0, 0.01, {"epsilon": 1e-9}, engine="compiled"
    )
    assert impl.engine.value == "compiled" and getattr(st, "compiled", False)
    text = scene_text(
        """
        duration: 1.0
        h: 0.1
        solver: ias15
        particles:
          - {position: [0.0], velocity: [1.0], mass: 2.0}
        forces:
          - {type: drag, k: 0.5}
        """
    )
    drag = load(text, text=True)
    st, impl = make_stepper(info, drag.system, drag.state.y, 0.0, 1.0, 0.1, {}, engine="compiled")
    assert impl.engine.value == "numpy" and "drag" in (impl.note or "")
    assert type(st) is gr.GaussRadauStepper


def test_compiled_energies_and_per_step_tracking_match_numpy():
    """The compiled loop folds K + U of every accepted step into the statistics as the numpy
    stepper does (Stepper.note_energy); both stay at round-off on the cluster (nbody + gravity)."""
    fast_mod = pytest.importorskip("particlesim.fast.gauss_radau")
    setup = cluster()
    ref = gr.make(setup.system, setup.state.y, 0.0, 1.0, setup.h, epsilon=1e-9)
    fast = fast_mod.compiled_gauss_radau(
        setup.system, setup.state.y, 0.0, 1.0, setup.h, {"epsilon": 1e-9}
    )
    assert fast.tracks_every_step
    assert fast.energies() == pytest.approx(ref.energies(), rel=1e-13)
    for st in (ref, fast):
        st.start_energy_tracking()
        st.advance(10**6)
    e0 = abs(ref.energy_e0)
    assert fast.energy_e0 == pytest.approx(ref.energy_e0, rel=1e-13)
    assert fast.energy_now == pytest.approx(ref.energy_now, rel=1e-12)
    assert fast.energy_max_deviation / e0 < 1e-12 and ref.energy_max_deviation / e0 < 1e-12
    assert fast.energy_max_deviation > 0 and fast.energy_max_scale >= abs(fast.energy_e0)


def test_convergence_table_names_the_swept_tolerance():
    """The human table's first column is the option the sweep varies: epsilon for ias15."""
    from particlesim.cli.convergence_cmd import _tolerance_name

    assert _tolerance_name("ias15") == "epsilon"
    assert _tolerance_name("rk45") == "rtol"
