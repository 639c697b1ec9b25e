"""Exact identities of the Butcher tableaux, and that a typo fails at construction."""

from fractions import Fraction

import pytest

from particlesim.solvers import SOLVERS
from particlesim.solvers.coefficients import RK3
from particlesim.solvers.tableau import ButcherTableau, order_conditions

# every registered exact tableau (explicit RK and the embedded pairs' propagating tableaux whose
# order is within the exact conditions, up to 5), walked from the registry
TABLEAUX = [
    info.method["tableau"]
    for info in SOLVERS.values()
    if "tableau" in info.method
    and info.method["tableau"].check
    and info.method["tableau"].order <= 5
]


@pytest.mark.parametrize("tab", TABLEAUX, ids=lambda t: t.name)
def test_identities_hold_exactly(tab):
    for i, row in enumerate(tab.a):
        assert sum(row) == tab.c[i]
        assert all(isinstance(x, Fraction) for x in row)
    assert sum(tab.b) == 1
    for name, value, required in order_conditions(tab.a, tab.b, tab.c, tab.order):
        assert value == required, name


@pytest.mark.parametrize("tab", [t for t in TABLEAUX if t.order < 5], ids=lambda t: t.name)
def test_not_higher_order_than_declared(tab):
    # The methods are exactly of their declared order: the next conditions fail (the exact
    # conditions reach order 5, so a 5th-order tableau cannot be checked for a 6th).
    conds = order_conditions(tab.a, tab.b, tab.c, tab.order + 1)
    assert any(v != r for _, v, r in conds)


def test_kutta_rk3_uses_minus_k1_plus_2k2():
    assert RK3.a[2][:2] == (Fraction(-1), Fraction(2))


def test_typo_fails_at_construction():
    with pytest.raises(ValueError, match="order condition"):
        ButcherTableau.from_rows(
            "bad_rk4",
            4,
            [[], ["1/2"], [0, "1/2"], [0, 0, 1]],
            ["1/6", "1/3", "1/3", "1/5"],
            [0, "1/2", "1/2", 1],
        )
    with pytest.raises(ValueError, match="row sum"):
        ButcherTableau.from_rows("bad_c", 2, [[], ["1/2"]], [0, 1], [0, 1])
    with pytest.raises(ValueError, match="order condition"):
        # the tempting third-order variant with k3 at y + h k2 is only second order
        ButcherTableau.from_rows(
            "rk3_wrong", 3, [[], ["1/2"], [0, 1]], ["1/6", "2/3", "1/6"], [0, "1/2", 1]
        )


def test_imaginary_stability_limits():
    # |R(iy)| <= 1: none for Euler and midpoint, sqrt(3) for RK3, 2 sqrt(2) for RK4
    assert SOLVERS["euler"].stability_limit_imag == 0.0
    assert SOLVERS["midpoint"].stability_limit_imag == 0.0
    assert SOLVERS["rk3"].stability_limit_imag == pytest.approx(3**0.5, abs=1e-3)
    assert SOLVERS["rk4"].stability_limit_imag == pytest.approx(8**0.5, abs=1e-3)


def test_registry_entries_are_consistent():
    for name, info in SOLVERS.items():
        assert info.name == name
        assert info.order >= 1 and info.evals_per_step >= 1
        tab = info.method.get("tableau")
        pair = info.method.get("pair")
        if pair is not None:  # an embedded pair: FSAL saves the last stage of each step
            assert pair.tableau is tab and pair.order == info.order
            assert info.evals_per_step == tab.stages - (1 if pair.fsal else 0)
        elif tab is not None:
            assert tab.order == info.order and tab.stages == info.evals_per_step
