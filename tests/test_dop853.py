"""DOP853 (Dormand-Prince 8(5,3)): its published coefficients, its order, its error estimator.

The coefficients are decimals (the exact ones are irrational), so the rooted-tree order
conditions are checked in exact arithmetic *on the decimals*: they hold to the decimals'
precision (about 1e-28) up to order 8 and fail by far more at order 9; a broken digit fails.
"""

from fractions import Fraction

import numpy as np
import pytest

from particlesim.build import load
from particlesim.solvers import SOLVERS
from particlesim.solvers.adaptive import CombinedEstimateStepper
from particlesim.solvers.coefficients import _DOP853_BHH, _DOP853_E5, DOP853, DORMAND_PRINCE_54, RK4
from particlesim.solvers.explicit_rk import rk_factory
from particlesim.solvers.tableau import (
    ButcherTableau,
    EmbeddedPair,
    order_conditions,
    order_residuals,
    rooted_trees,
    tree_order,
)
from tests.test_adaptive import HARMONIC, harmonic_run

DECIMALS = 1e-26  # the published decimals have 28-30 significant digits


def worst_by_order(a, b, order):
    worst = dict.fromkeys(range(1, order + 1), 0.0)
    for t, r in order_residuals(a, b, order):
        worst[tree_order(t)] = max(worst[tree_order(t)], abs(float(r)))
    return worst


def test_rooted_trees_and_the_generic_conditions():
    # OEIS A000081: the number of order conditions of each order
    assert [len(rooted_trees(p)) for p in range(1, 10)] == [1, 1, 2, 4, 9, 20, 48, 115, 286]
    # the generic tree conditions agree with the hand-written ones (exact, up to order 5)
    for a, b, c in [(RK4.a, RK4.b, RK4.c), (DORMAND_PRINCE_54.tableau.a, DORMAND_PRINCE_54.b_hat,
                    DORMAND_PRINCE_54.tableau.c)]:  # fmt: skip
        generic = sorted(r for _, r in order_residuals(a, b, 5))
        hand = sorted(v - req for _, v, req in order_conditions(a, b, c, 5))
        assert generic == hand


def test_dop853_conditions_hold_on_the_published_decimals():
    tab = DOP853.tableau
    assert (DOP853.order, DOP853.error_order, DOP853.low_order) == (8, 5, 3)
    assert all(isinstance(x, Fraction) for row in tab.a for x in row)  # exact decimals
    for i, row in enumerate(tab.a):
        assert abs(sum(row) - tab.c[i]) < DECIMALS
    for weights, order in [(tab.b, 8), (DOP853.b_hat, 5), (DOP853.b_low, 3)]:
        worst = worst_by_order(tab.a, weights, order + 1)
        assert max(worst[p] for p in range(1, order + 1)) < DECIMALS, worst
        assert worst[order + 1] > 1e-6  # exactly of that order, not higher
    # the three solutions differ: the estimates are not zero
    assert DOP853.b_hat != tab.b and DOP853.b_low != tab.b


@pytest.mark.parametrize(
    ("what", "index"), [("a", (8, 7)), ("a", (11, 10)), ("b", 5), ("e5", 7), ("bhh", 8)]
)
def test_a_broken_digit_fails_at_construction(what, index):
    """One coefficient changed in its 11th significant digit: the import-time check (float64,
    every rooted-tree condition) refuses it, and names which solution misses."""
    tab = DOP853.tableau
    a = [list(r) for r in tab.a]
    b, e5, bhh = list(tab.b), [Fraction(x) for x in _DOP853_E5], [Fraction(x) for x in _DOP853_BHH]
    bump = Fraction(1) + Fraction(1, 10**10)
    c = list(tab.c)
    if what == "a":
        i, j = index
        a[i][j] *= bump
        c[i] = sum(a[i])  # consistent c: the order conditions themselves must catch it
    elif what == "b":
        b[index] *= bump  # (the FSAL row a[12] keeps the published b: its row sum stays 1)
    elif what == "e5":
        e5[index] *= bump
    else:
        bhh[index] *= bump
    with pytest.raises(ValueError, match="misses an order"):
        EmbeddedPair.from_rows(
            "broken",
            8,
            5,
            a,
            b,
            [bi - ei for bi, ei in zip(b, e5, strict=True)],
            c,
            check=False,
            b_low=bhh,
            low_order=3,
            tolerance=1e-13,
        )


def fixed_errors(tab, hs):
    make = rk_factory(tab)
    errs = []
    for h in hs:
        setup = load(HARMONIC, text=True)
        st = make(setup.system, setup.state.y, 0.0, 3.0, h)
        st.advance(st.n_steps)
        errs.append(abs(st.y[0, 0, 0] - np.cos(6.0)))
    return np.array(errs)


def test_fixed_step_order_is_eight_and_a_broken_coefficient_is_not():
    """The 8th-order solution with fixed steps on x'' = -4 x: observed order 8 (within 0.4) from
    h = 0.3 to 0.1 (errors 3e-9 .. 3e-13, above round-off); the same tableau with a[8][7]
    changed by 1e-6 relative (unchecked) converges visibly slower."""
    hs = np.array([0.3, 0.2, 0.15, 0.1])
    order = np.polyfit(np.log(hs), np.log(fixed_errors(DOP853.tableau, hs)), 1)[0]
    assert order == pytest.approx(8.0, abs=0.4)
    tab = DOP853.tableau
    a = [list(r) for r in tab.a]
    a[8][7] *= 1 + Fraction(1, 10**6)
    broken = ButcherTableau("broken", 8, tuple(map(tuple, a)), tab.b, tab.c, check=False)
    order_broken = np.polyfit(np.log(hs), np.log(fixed_errors(broken, hs)), 1)[0]
    assert order_broken < 7.0


def test_registry_entry_and_fsal_evaluations():
    info = SOLVERS["dop853"]
    assert info.adaptive and info.order == 8 and info.family == "adaptive"
    assert DOP853.stages == 13 and DOP853.fsal and info.evals_per_step == 12
    assert info.params is SOLVERS["rk45"].params  # rtol, atol, min_step, max_step
    err, st, evals = harmonic_run("dop853", 1e-9)
    assert st.stats["rejected"] == 0 and isinstance(st, CombinedEstimateStepper)
    assert evals == 1 + 12 * st.stats["accepted"]
    assert err < 100 * 1e-9


def test_combined_estimator_is_hairers():
    """One trial step: the stepper's norm equals Hairer's dop853.f formula computed here from the
    published ER and BHH coefficients directly (err5 = h sum ER_i k_i, err3 = h sum (b - BHH)_i
    k_i, both scaled by atol + rtol max(|y0|, |y1|); norm = S5 / sqrt(N (S5 + 0.01 S3)))."""
    setup = load(HARMONIC, text=True)
    rtol, atol, h = 1e-8, 1e-10, 0.4
    st = SOLVERS["dop853"].make(setup.system, setup.state.y, 0.0, 3.0, h, rtol=rtol, atol=atol)
    norm = st._trial(h)
    k = np.array(st.k)  # (13, 2, d, n)
    b = np.array([float(x) for x in DOP853.tableau.b])
    er = np.array([float(Fraction(x)) for x in _DOP853_E5])
    e3 = b - np.array([float(Fraction(x)) for x in _DOP853_BHH])
    sc = atol + rtol * np.maximum(np.abs(st.y), np.abs(st.y_new))
    s5 = np.sum((h * np.tensordot(er, k, 1) / sc) ** 2)
    s3 = np.sum((h * np.tensordot(e3, k, 1) / sc) ** 2)
    assert norm == pytest.approx(s5 / np.sqrt(st.y.size * (s5 + 0.01 * s3)), rel=1e-10)
    assert 1.0 < norm < 1e6  # h = 0.4 is too long for rtol 1e-8: this trial is rejected


def test_cli_runs_the_kepler_scene_with_dop853(tmp_path):
    """End to end: ``particlesim run configs/kepler.yaml --solver dop853 -O rtol=1e-11`` (ten
    orbits): the file's final positions match the closed form to the tolerance-sized error the
    benchmark relies on (~300x rtol on this orbit), with 12 evaluations per accepted step."""
    import json

    from typer.testing import CliRunner

    from particlesim.cli.app import app
    from particlesim.output.h5md import read_trajectory
    from particlesim.references.kepler import two_body

    res = CliRunner().invoke(
        app,
        ["run", "configs/kepler.yaml", "--solver", "dop853", "-O", "rtol=1e-11", "-O",
         "atol=1e-13", "--out", str(tmp_path / "o"), "--json", "--no-plots"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["solver"] == "dop853" and summary["solver_options"]["rtol"] == 1e-11
    stats = summary["stats"]
    assert summary["force_evaluations"] == 1 + 12 * (stats["accepted"] + stats["rejected"])
    traj = read_trajectory(summary["output"])
    T = float(traj["time"][-1])
    assert T == pytest.approx(20 * np.pi, rel=1e-12)
    x_exact, _ = two_body(T, a=1.0, e=0.5, G=1.0, m1=0.5, m2=0.5)
    err = np.max(np.linalg.norm(traj["position"][-1] - x_exact, axis=1))
    assert 1e-11 < err < 1e-8
