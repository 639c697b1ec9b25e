"""The order fit on synthetic error data: round-off floor, pre-asymptotic steps, exactness,
reference-limited and diverged points."""

import math

import numpy as np
import pytest

from particlesim.analysis.order import (
    ASYMPTOTIC,
    DIVERGED,
    FLOOR,
    PRE_ASYMPTOTIC,
    REFERENCE_LIMITED,
    fit_order,
)

H = [2.0**-k for k in range(4, 18)]  # 14 halvings
STEPS = [2**k for k in range(4, 18)]


def naive(h, e):
    return float(np.polyfit(np.log(h), np.log(e), 1)[0])


@pytest.mark.parametrize("p", [1, 2, 3, 4, 5])
def test_floor_is_detected_and_excluded(p):
    rng = np.random.default_rng(p)
    # truncation C h^p plus a round-off floor growing like sqrt(steps), jittered
    trunc = 0.3 * np.asarray(H) ** p
    floor = 3e-16 * np.sqrt(STEPS) * rng.uniform(0.3, 3.0, len(H))
    e = trunc + floor
    fit = fit_order(H, e, steps=STEPS, scale=1.0)
    assert fit.order == pytest.approx(p, abs=0.1)
    on_floor = [i for i, r in enumerate(fit.roles) if r == FLOOR]
    if p >= 3:  # the floor is reached within the sweep: detected, and the fit ignores it
        assert on_floor and on_floor == list(range(on_floor[0], len(H)))
        # every point that round-off bends by more than 10 % is excluded
        assert all(fit.roles[i] == FLOOR for i in range(len(H)) if trunc[i] < 10 * floor[i])
        assert len(fit.fitted) >= 3
        assert abs(naive(H, e) - p) > 0.2  # fitting every point would fail
    else:
        assert not on_floor
    assert fit.best_index == int(np.argmin(e))


def test_pre_asymptotic_coarse_steps_are_excluded():
    # error saturates at coarse h (like Euler on an orbit), order 1 only for small h
    h = np.asarray(H[:10])
    e = 1.4 * h / (h + 0.02)
    fit = fit_order(h, e, steps=STEPS[:10])
    assert fit.roles[0] == PRE_ASYMPTOTIC and fit.roles[-1] == ASYMPTOTIC
    assert fit.order == pytest.approx(1.0, abs=0.1)
    assert abs(naive(h, e) - 1.0) > 0.2


def test_a_lower_order_is_reported_not_snapped():
    # a method whose error is order 3 must not be reported as 4
    e = 0.2 * np.asarray(H[:8]) ** 3
    assert fit_order(H[:8], e, steps=STEPS[:8]).order == pytest.approx(3.0, abs=1e-9)


def test_exact_methods_are_recognised():
    e = [2e-16, 0.0, 4e-16, 1e-16]
    fit = fit_order(H[:4], e, steps=STEPS[:4])
    assert fit.exact and fit.order is None and set(fit.roles) == {FLOOR}


def test_diverged_and_reference_limited_points():
    e = [math.inf, None, 1e-2, 1.25e-3, 1.6e-4, 2e-5, 2.6e-6, 1e-6, 1.1e-6]
    h = H[: len(e)]
    fit = fit_order(h, e, steps=STEPS[: len(e)], reference_error=[2e-7] * len(e))
    assert fit.roles[:2] == [DIVERGED, DIVERGED]
    assert fit.roles[-2:] == [REFERENCE_LIMITED, REFERENCE_LIMITED]
    assert fit.order == pytest.approx(3.0, abs=0.05)


def test_too_few_points_gives_no_order():
    fit = fit_order(H[:3], [1e-3, 1e-16, 1e-16], steps=STEPS[:3])
    assert fit.order is None and "fewer than two" in fit.note


def test_fit_on_the_committed_kepler_sweep_down_to_round_off():
    # the README's sweep (docs/convergence, 256 ... 131072 steps): RK4 is on its round-off floor
    # for the finest steps; refitting the recorded errors finds the floor and still gives 4
    import json
    from pathlib import Path

    data = json.loads(
        (Path(__file__).resolve().parents[1] / "docs/convergence/convergence.json").read_text()
    )
    rk4 = next(s for s in data["solvers"] if s["solver"] == "rk4")
    rows = rk4["rows"]
    assert rows[-1]["steps"] >= 2**15
    h = [r["h"] for r in rows]
    e = [r["error"] for r in rows]
    fit = fit_order(h, e, steps=[r["steps"] for r in rows], scale=0.75)
    assert fit.roles[-1] == FLOOR and fit.roles.count(FLOOR) >= 3
    assert fit.order == pytest.approx(4, abs=0.2)
    assert abs(naive(h, e) - 4) > 1  # without the floor detection the fit is useless
