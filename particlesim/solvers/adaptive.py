"""Adaptive step size: one generic stepper for any embedded explicit Runge–Kutta pair.

An embedded pair p(q) shares the stages k_i of an explicit tableau (a, c) between two weight
vectors: ``b`` (order p, the solution that is propagated: local extrapolation) and ``b_hat``
(order q, used only for the error estimate). After a trial step of length h

    y1  = y0 + h sum b_i k_i,      err = h sum (b_i - b_hat_i) k_i      (shape (2, d, n))

the scaled error norm (Hairer, Nørsett & Wanner, *Solving ODEs I*, II.4, eq. (4.11))

    ||err|| = sqrt( mean( (err / (atol + rtol max(|y0|, |y1|)))^2 ) )

decides: the step is accepted when ||err|| <= 1. The next step comes from the PI controller of
Gustafsson (ACM TOMS 17 (1991) 533; Hairer & Wanner, *Solving ODEs II*, IV.2, eq. (2.43c)):

    h_new = h * clamp(safety * ||err_n||^(-alpha) * ||err_{n-1}||^(beta), fac_min, fac_max)

with k = min(p, q) + 1 (see :attr:`EmbeddedPair.estimate_order`), alpha = 0.7 / k, beta = 0.4 / k; after a rejection the step only shrinks,
by safety * ||err||^(-1/k) (at least fac_min). A non-finite trial step counts as a rejection
with the largest cut.

FSAL ("first same as last"): when the last row of ``a`` equals ``b`` (and c_s = 1) the last stage
is f(t + h, y1), the first stage of the next step, so an accepted step costs s - 1 evaluations.

Guards: ``max_step`` caps h; the step never passes ``t_end`` (the last one lands on it exactly);
when the controller asks for h below ``min_step`` (default 1e-12 times the duration, and never
below a few units in the last place of t) the run stops with a :class:`Failure` that says at
which time, for which particles, and what to try. ``self.stats`` counts accepted and rejected
steps; ``self.steps`` is the number of accepted steps, so output ``every: N`` counts those.

New pairs are data: build an :class:`EmbeddedPair` from rows (exact fractions or decimal strings)
and register it with :func:`adaptive_factory`. Exact pairs check their order conditions exactly
(up to order 5); pairs published as decimals (DOP853: its coefficients are irrational) give a
``tolerance`` instead, and then every rooted-tree condition up to the full order is checked in
floating point at import (:func:`particlesim.solvers.tableau.max_order_residual`).

Two estimators (DOP853, Hairer, Nørsett & Wanner, *Solving ODEs I*, II.10, and Hairer's dop853.f):
a pair may carry a second, lower-order embedded solution ``b_low`` (order q3). With the scaled
sums S5 = sum (err5 / sc)^2 of the b_hat estimate and S3 = sum (err3 / sc)^2 of the b_low one,

    ||err|| = S5 / sqrt(N (S5 + 0.01 S3))           (N = number of components)

which behaves like err5^2 / err3 ~ h^(2q - q3 + 1) (h^8 for 8(5,3)): the controller uses the
exponent 1 / (2q - q3 + 1) (see :attr:`EmbeddedPair.estimate_order`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from functools import cached_property
from typing import Any

import numpy as np
from pydantic import Field, field_validator

from particlesim.solvers.base import Failure, SolverOptions, Stepper, StepperFactory
from particlesim.solvers.tableau import (
    ButcherTableau,
    Number,
    max_order_residual,
    order_conditions,
)
from particlesim.state import FloatArray
from particlesim.system import System

EPS = float(np.finfo(np.float64).eps)
DEFAULT_MIN_STEP_FRACTION = 1e-12  # of the duration


@dataclass(frozen=True)
class EmbeddedPair:
    """An embedded explicit RK pair: ``tableau`` (a, c, b: order p) and ``b_hat`` (order q);
    optionally a second embedded solution ``b_low`` (order ``low_order``) for the combined
    estimator of DOP853 (see the module docstring)."""

    tableau: ButcherTableau
    b_hat: tuple[Fraction, ...]
    error_order: int  # q
    source: str = ""
    b_low: tuple[Fraction, ...] = ()
    low_order: int = 0

    @classmethod
    def from_rows(
        cls,
        name: str,
        order: int,
        error_order: int,
        a: Sequence[Sequence[Number | str]],
        b: Sequence[Number | str],
        b_hat: Sequence[Number | str],
        c: Sequence[Number | str],
        source: str = "",
        check: bool = True,
        b_low: Sequence[Number | str] = (),
        low_order: int = 0,
        tolerance: float | None = None,
    ) -> EmbeddedPair:
        """Build and check a pair. ``check``: the exact checks (shape, explicitness, c = row
        sums, order conditions up to 5). ``tolerance``: for coefficients published as decimals,
        instead check c = row sums and ALL order conditions of b (order p), b_hat (q) and b_low
        (q3) in float64 to within ``tolerance`` (then ``check`` must be False)."""
        if tolerance is not None and check:
            raise ValueError(f"{name}: give either exact checks or a tolerance, not both")
        # the tableau checks shape, explicitness and c = row sums; order conditions up to 5 here
        tab = ButcherTableau.from_rows(name, min(order, 5), a, b, c, source, check=check)
        if order > 5:
            tab = ButcherTableau(tab.name, order, tab.a, tab.b, tab.c, source, check=False)
        pair = cls(
            tab,
            tuple(Fraction(x) for x in b_hat),
            error_order,
            source,
            tuple(Fraction(x) for x in b_low),
            low_order,
        )
        if tolerance is not None:
            pair.check_numerically(tolerance)
        if check:
            if len(pair.b_hat) != tab.stages:
                raise ValueError(f"{name}: b_hat has {len(pair.b_hat)} entries, need {tab.stages}")
            for cond, value, required in order_conditions(
                tab.a, pair.b_hat, tab.c, min(error_order, 5)
            ):
                if value != required:
                    raise ValueError(
                        f"{name}: embedded order condition {cond} = {value}, needs {required}"
                    )
            if pair.b_hat == tab.b:
                raise ValueError(f"{name}: b_hat equals b, so there is no error estimate")
        return pair

    def check_numerically(self, tolerance: float) -> None:
        """Raise ValueError unless, in float64, the tableau is explicit with c = row sums and b,
        b_hat, b_low satisfy every rooted-tree order condition up to p, q, q3 within
        ``tolerance``."""
        tab, s = self.tableau, self.tableau.stages
        a = [[float(x) for x in row] for row in tab.a]
        if len(tab.c) != s or len(self.b_hat) != s or (self.b_low and len(self.b_low) != s):
            raise ValueError(f"{self.name}: inconsistent tableau sizes")
        for i in range(s):
            if any(a[i][j] != 0 for j in range(i, s)):
                raise ValueError(f"{self.name}: not explicit (a[{i}][j>={i}] must be 0)")
            if abs(sum(a[i]) - float(tab.c[i])) > tolerance * max(1.0, sum(map(abs, a[i]))):
                raise ValueError(f"{self.name}: c[{i}] = {float(tab.c[i])} but row sum differs")
        weights = [("b", tab.b, self.order), ("b_hat", self.b_hat, self.error_order)]
        if self.b_low:
            weights.append(("b_low", self.b_low, self.low_order))
        for label, w, p in weights:
            r = max_order_residual(a, [float(x) for x in w], p)
            if not r <= tolerance:
                raise ValueError(
                    f"{self.name}: {label} misses an order-{p} condition by {r:.3g} "
                    f"(tolerance {tolerance:g})"
                )
        if self.b_hat == tab.b or self.b_low == tab.b:
            raise ValueError(f"{self.name}: an embedded solution equals b: no error estimate")

    @cached_property
    def float_terms(
        self,
    ) -> tuple[
        list[float],
        list[list[tuple[int, float]]],
        list[tuple[int, float]],
        list[tuple[int, float]],
        list[tuple[int, float]],
    ]:
        """The nonzero coefficients as floats, in the order the steppers add them: (c, a rows
        as [(j, a_ij)], b as [(j, b_j)], e = b - b_hat, e_low = b - b_low (empty without
        b_low)). Cached: converting the Fractions would cost more than a short run."""
        tab = self.tableau

        def diff(w: tuple[Fraction, ...]) -> list[tuple[int, float]]:
            return [
                (j, float(bj - wj))
                for j, (bj, wj) in enumerate(zip(tab.b, w, strict=True))
                if bj != wj
            ]

        return (
            [float(ci) for ci in tab.c],
            [
                [(j, float(aij)) for j, aij in enumerate(row[:i]) if aij != 0]
                for i, row in enumerate(tab.a)
            ],
            [(j, float(bj)) for j, bj in enumerate(tab.b) if bj != 0],
            diff(self.b_hat),
            diff(self.b_low) if self.b_low else [],
        )

    @property
    def estimate_order(self) -> int:
        """The error estimate behaves like C h^(estimate_order + 1): min(p, q) for one
        embedded solution, min(p, 2q - q3) for the combined estimator (7 for DOP853)."""
        if self.b_low:
            return min(self.order, 2 * self.error_order - self.low_order)
        return min(self.order, self.error_order)

    @property
    def name(self) -> str:
        return self.tableau.name

    @property
    def order(self) -> int:
        return self.tableau.order

    @property
    def stages(self) -> int:
        return self.tableau.stages

    @property
    def fsal(self) -> bool:
        """Last stage evaluated at the new solution: row s of a equals b and c_s = 1."""
        t = self.tableau
        return t.a[-1][:-1] == t.b[:-1] and t.b[-1] == 0 and t.c[-1] == 1

    @property
    def evals_per_step(self) -> int:
        """Derivative evaluations per accepted step (without rejections)."""
        return self.stages - 1 if self.fsal else self.stages


# Dormand & Prince, "A family of embedded Runge-Kutta formulae", J. Comput. Appl. Math. 6 (1980)
# 19-26; Hairer, Norsett & Wanner, Solving ODEs I, Table II.5.2 (DOPRI5): 7 stages, FSAL.
DORMAND_PRINCE_54 = EmbeddedPair.from_rows(
    "rk45",
    5,
    4,
    a=[
        [],
        ["1/5"],
        ["3/40", "9/40"],
        ["44/45", "-56/15", "32/9"],
        ["19372/6561", "-25360/2187", "64448/6561", "-212/729"],
        ["9017/3168", "-355/33", "46732/5247", "49/176", "-5103/18656"],
        ["35/384", 0, "500/1113", "125/192", "-2187/6784", "11/84"],
    ],
    b=["35/384", 0, "500/1113", "125/192", "-2187/6784", "11/84", 0],
    b_hat=["5179/57600", 0, "7571/16695", "393/640", "-92097/339200", "187/2100", "1/40"],
    c=[0, "1/5", "3/10", "4/5", "8/9", 1, 1],
    source="Dormand & Prince (1980), DOPRI5; Hairer-Norsett-Wanner I, Table II.5.2",
)


# Dormand-Prince 8(5,3), "DOP853": Hairer, Norsett & Wanner, Solving ODEs I (2nd ed.), II.10
# (pp. 181-185, the coefficients of Dormand & Prince's RK8(7)13M re-derived with the 5th- and
# 3rd-order estimators), as published in Hairer's Fortran code dop853.f (the same 30-digit
# decimals are in scipy.integrate._ivp.dop853_coefficients). The coefficients are irrational
# (c2..c5 involve sqrt 6), so they are the published decimals, exact as written; the order
# conditions hold to about 1e-28 in exact arithmetic on these decimals (tests/test_dop853.py)
# and are checked at import in float64. 12 stages give the 8th-order solution (c12 = 1); stage
# 13 is f(t + h, y1), the FSAL stage that is the next step's first one: 12 evaluations per step.
_DOP853_B: list[Number | str] = [
    "5.42937341165687622380535766363e-2", 0, 0, 0, 0,
    "4.45031289275240888144113950566", "1.89151789931450038304281599044",
    "-5.8012039600105847814672114227", "3.1116436695781989440891606237e-1",
    "-1.52160949662516078556178806805e-1", "2.01365400804030348374776537501e-1",
    "4.47106157277725905176885569043e-2", 0,
]  # fmt: skip
# err5 = h sum E5_i k_i (dop853.f: ER1, ER6 .. ER12): b_hat = b - E5 is of order 5
_DOP853_E5: list[Number | str] = [
    "0.1312004499419488073250102996e-1", 0, 0, 0, 0,
    "-0.1225156446376204440720569753e1", "-0.4957589496572501915214079952",
    "0.1664377182454986536961530415e1", "-0.3503288487499736816886487290",
    "0.3341791187130174790297318841", "0.8192320648511571246570742613e-1",
    "-0.2235530786388629525884427845e-1", 0,
]  # fmt: skip
# err3 = h sum (b_i - bhh_i) k_i (dop853.f: BHH1, BHH2, BHH3 at stages 1, 9, 12): order 3
_DOP853_BHH: list[Number | str] = [
    "0.244094488188976377952755905512", 0, 0, 0, 0, 0, 0, 0,
    "0.733846688281611857341361741547", 0, 0, "0.220588235294117647058823529412e-1", 0,
]  # fmt: skip
DOP853 = EmbeddedPair.from_rows(
    "dop853",
    8,
    5,
    a=[
        [],
        ["5.26001519587677318785587544488e-2"],
        ["1.97250569845378994544595329183e-2", "5.91751709536136983633785987549e-2"],
        ["2.95875854768068491816892993775e-2", 0, "8.87627564304205475450678981324e-2"],
        [
            "2.41365134159266685502369798665e-1",
            0,
            "-8.84549479328286085344864962717e-1",
            "9.24834003261792003115737966543e-1",
        ],
        [
            "3.7037037037037037037037037037e-2",
            0,
            0,
            "1.70828608729473871279604482173e-1",
            "1.25467687566822425016691814123e-1",
        ],
        [
            "3.7109375e-2",
            0,
            0,
            "1.70252211019544039314978060272e-1",
            "6.02165389804559606850219397283e-2",
            "-1.7578125e-2",
        ],
        [
            "3.70920001185047927108779319836e-2",
            0,
            0,
            "1.70383925712239993810214054705e-1",
            "1.07262030446373284651809199168e-1",
            "-1.53194377486244017527936158236e-2",
            "8.27378916381402288758473766002e-3",
        ],
        [
            "6.24110958716075717114429577812e-1",
            0,
            0,
            "-3.36089262944694129406857109825",
            "-8.68219346841726006818189891453e-1",
            "2.75920996994467083049415600797e1",
            "2.01540675504778934086186788979e1",
            "-4.34898841810699588477366255144e1",
        ],
        [
            "4.77662536438264365890433908527e-1",
            0,
            0,
            "-2.48811461997166764192642586468",
            "-5.90290826836842996371446475743e-1",
            "2.12300514481811942347288949897e1",
            "1.52792336328824235832596922938e1",
            "-3.32882109689848629194453265587e1",
            "-2.03312017085086261358222928593e-2",
        ],
        [
            "-9.3714243008598732571704021658e-1",
            0,
            0,
            "5.18637242884406370830023853209",
            "1.09143734899672957818500254654",
            "-8.14978701074692612513997267357",
            "-1.85200656599969598641566180701e1",
            "2.27394870993505042818970056734e1",
            "2.49360555267965238987089396762",
            "-3.0467644718982195003823669022",
        ],
        [
            "2.27331014751653820792359768449",
            0,
            0,
            "-1.05344954667372501984066689879e1",
            "-2.00087205822486249909675718444",
            "-1.79589318631187989172765950534e1",
            "2.79488845294199600508499808837e1",
            "-2.85899827713502369474065508674",
            "-8.87285693353062954433549289258",
            "1.23605671757943030647266201528e1",
            "6.43392746015763530355970484046e-1",
        ],
        _DOP853_B[:12],
    ],
    b=_DOP853_B,
    b_hat=[Fraction(b) - Fraction(e) for b, e in zip(_DOP853_B, _DOP853_E5, strict=True)],
    c=[
        0,
        "0.526001519587677318785587544488e-1",
        "0.789002279381515978178381316732e-1",
        "0.118350341907227396726757197510",
        "0.281649658092772603273242802490",
        "0.333333333333333333333333333333",
        "0.25",
        "0.307692307692307692307692307692",
        "0.651282051282051282051282051282",
        "0.6",
        "0.857142857142857142857142857142",
        1,
        1,
    ],  # fmt: skip
    source="Dormand-Prince 8(5,3) (DOP853): Hairer-Norsett-Wanner I, II.10; Hairer's dop853.f",
    check=False,
    b_low=_DOP853_BHH,
    low_order=3,
    tolerance=1e-13,
)


class AdaptiveOptions(SolverOptions):
    """Scene options of an adaptive solver (``solver: {name: rk45, rtol: 1e-9, ...}``)."""

    rtol: float = Field(1e-6, gt=0, description="relative tolerance")
    atol: float = Field(1e-9, ge=0, description="absolute tolerance (m and m/s)")
    min_step: float | None = Field(
        None, ge=0, description="smallest step before the run stops (default 1e-12 x duration)"
    )
    max_step: float | None = Field(None, gt=0, description="largest step (default: no limit)")

    @field_validator("rtol")
    @classmethod
    def _reachable(cls, v: float) -> float:
        if v < 100 * EPS:
            raise ValueError(
                f"must be at least {100 * EPS:.2g} (100 x machine epsilon); below that, "
                "round-off swamps the error estimate"
            )
        return v


class AdaptiveRKStepper(Stepper):
    """Error-controlled stepping with an :class:`EmbeddedPair` (see the module docstring).

    The scene's ``h`` is the first trial step. ``advance(n)`` takes up to n *accepted* steps.
    """

    safety = 0.9
    fac_min = 0.2
    fac_max = 10.0

    def __init__(
        self,
        pair: EmbeddedPair,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        rtol: float = 1e-6,
        atol: float = 1e-9,
        min_step: float | None = None,
        max_step: float | None = None,
    ):
        super().__init__(system, y0, t0, t_end)
        if not h > 0:
            raise ValueError("the first step h must be positive")
        self.pair = pair
        self.rtol, self.atol = float(rtol), float(atol)
        duration = self.t_end - self.t0
        self.min_step = (
            DEFAULT_MIN_STEP_FRACTION * duration if min_step is None else float(min_step)
        )
        self.max_step = math.inf if max_step is None else float(max_step)
        self.h = min(float(h), self.max_step)  # the next trial step
        tab = pair.tableau
        s = tab.stages
        # float coefficients, computed once per pair (see EmbeddedPair.float_terms)
        self.c, self.a, self.b, self.e, self.e_low = pair.float_terms
        self.fsal = pair.fsal
        self.k = [np.empty_like(self.y) for _ in range(s)]
        self.y_new = np.empty_like(self.y)
        self.tmp = np.empty_like(self.y)
        self.err = np.empty_like(self.y)
        self.scale = np.empty_like(self.y)
        self.k1_valid = False  # k[0] holds f(t, y)
        self.stage_power = [0.0] * s  # non-conservative power at each stage (W)
        k = pair.estimate_order + 1
        self.alpha, self.beta, self.k_exp = 0.7 / k, 0.4 / k, 1.0 / k
        self.err_old = 1e-4  # Hairer's DOPRI5 start value: the first step is a plain I step
        self.rejected_last = False
        self.last_h = 0.0  # length of the last accepted step
        self.stats = {"accepted": 0, "rejected": 0}

    # -- one trial step ---------------------------------------------------------------------
    def _combine(self, terms: list[tuple[int, float]], h: float, out: FloatArray) -> None:
        """out = y + h sum coeff_j k_j."""
        np.copyto(out, self.y)
        for j, coeff in terms:
            out += (h * coeff) * self.k[j]

    def _trial(self, h: float) -> float:
        """Stages, y_new and the scaled error norm for a step of length h (inf if non-finite)."""
        f = self.system.derive
        t = self.t
        power = self.stage_power
        if not self.k1_valid:
            f(t, self.y, self.k[0])
            power[0] = self.system.power
            self.k1_valid = True
        last = len(self.k) - 1
        for i in range(1, len(self.k)):
            if self.fsal and i == last:
                self._combine(self.b, h, self.y_new)
                f(t + h, self.y_new, self.k[i])
            else:
                self._combine(self.a[i], h, self.tmp)
                f(t + self.c[i] * h, self.tmp, self.k[i])
            power[i] = self.system.power
        if not self.fsal:
            self._combine(self.b, h, self.y_new)
        norm = self.error_norm(h)
        return norm if math.isfinite(norm) else math.inf

    def error_norm(self, h: float) -> float:
        """Scaled RMS norm of the error estimate h sum (b_i - b_hat_i) k_i; leaves the scaled
        error in ``self.err`` (2, d, n) for the diagnosis. Pairs with another estimator (DOP853
        combines a 5th- and a 3rd-order one) override this method."""
        self.err.fill(0.0)
        for j, coeff in self.e:
            self.err += (h * coeff) * self.k[j]
        np.maximum(np.abs(self.y), np.abs(self.y_new), out=self.scale)
        self.scale *= self.rtol
        self.scale += self.atol
        self.err /= self.scale
        return math.sqrt(float(np.mean(self.err * self.err)))

    def invalidate(self) -> None:
        self.k1_valid = False  # a post-step effect moved the state: the FSAL stage is stale

    def _h_floor(self) -> float:
        """The smallest step allowed at the current time."""
        return max(self.min_step, 4 * EPS * max(abs(self.t), abs(self.t_end)))

    def _fail(self, h: float, nonfinite: bool) -> None:
        ratio = np.abs(self.err).max(axis=(0, 1))  # per particle, (n,)
        if nonfinite:
            bad = ~np.isfinite(self.y_new).all(axis=(0, 1))
            worst = [int(i) for i in np.flatnonzero(bad)[:10]]
        else:
            worst = [int(i) for i in np.argsort(-np.nan_to_num(ratio, nan=np.inf))[:3]]
        what = (
            "every trial step down to it is non-finite"
            if nonfinite
            else f"the error estimate still exceeds rtol = {self.rtol:g}, atol = {self.atol:g}"
        )
        self.failure = Failure(
            step=self.steps + 1,
            t=self.t,
            particles=worst,
            reason=(
                f"step size {h:.3g} s fell below min_step {self._h_floor():.3g} s ({what}); the "
                "scene may be singular (a collision: add softening) or stiff (try backward_euler "
                "or implicit_midpoint), or loosen the tolerances"
            ),
        )

    def advance(self, n: int) -> None:
        taken = 0
        while taken < n and not self.done:
            remaining = self.t_end - self.t
            h = min(self.h, self.max_step)
            # stretch the step by up to 1% rather than leave a sliver before t_end (as DOPRI5)
            last = 1.01 * h >= remaining and remaining <= self.max_step
            if last:
                h = remaining
            elif h < self._h_floor():
                self._fail(h, nonfinite=False)
                return
            norm = self._trial(h)
            if norm <= 1.0:
                if self.system.nonconservative:
                    # the pair's b-quadrature of D' = -P, as in ExplicitRKStepper (order p)
                    self.dissipated -= h * sum(bj * self.stage_power[j] for j, bj in self.b)
                moved = False
                for effect in self.system.post_step:  # the PostStep contract (system.py)
                    if effect.apply(self.y, self.y_new, self.t, h):
                        moved = True
                if moved:
                    self.invalidate()
                self.y, self.y_new = self.y_new, self.y
                if self.fsal and not moved:
                    self.k[0], self.k[-1] = self.k[-1], self.k[0]
                    self.stage_power[0] = self.stage_power[-1]
                else:
                    self.k1_valid = False
                self.t = self.t_end if last else self.t + h
                self.steps += 1
                self.stats["accepted"] += 1
                taken += 1
                self.last_h = h
                if self.track_energy:
                    self._track_energy()
                fac = self.safety * max(norm, 1e-10) ** (-self.alpha) * self.err_old**self.beta
                fac = min(self.fac_max, max(self.fac_min, fac))
                if self.rejected_last:
                    fac = min(fac, 1.0)
                self.err_old = max(norm, 1e-4)
                self.rejected_last = False
                if not last or h >= self.h:  # a step cut short to land on t_end sets no trend
                    self.h = h * fac
            else:
                self.stats["rejected"] += 1
                self.rejected_last = True
                fac = (
                    self.fac_min
                    if math.isinf(norm)
                    else max(self.fac_min, self.safety * norm ** (-self.k_exp))
                )
                self.h = h * fac
                if self.h < self._h_floor():
                    self._fail(self.h, nonfinite=math.isinf(norm))
                    return


class CombinedEstimateStepper(AdaptiveRKStepper):
    """:class:`AdaptiveRKStepper` with the combined 5th/3rd-order error estimator of DOP853
    (Hairer's dop853.f; see the module docstring) for pairs that carry ``b_low``."""

    def __init__(self, pair: EmbeddedPair, *args: Any, **kw: Any):
        if not pair.b_low:
            raise ValueError(f"{pair.name}: the combined estimator needs b_low")
        super().__init__(pair, *args, **kw)
        self.err_low = np.empty_like(self.y)

    def error_norm(self, h: float) -> float:
        """S5 / sqrt(N (S5 + 0.01 S3)) with S5, S3 the sums of squares of the two scaled
        estimates; ``self.err`` keeps the scaled 5th-order estimate (2, d, n)."""
        np.maximum(np.abs(self.y), np.abs(self.y_new), out=self.scale)
        self.scale *= self.rtol
        self.scale += self.atol
        sums = []
        for terms, out in ((self.e, self.err), (self.e_low, self.err_low)):
            out.fill(0.0)
            for j, coeff in terms:
                out += (h * coeff) * self.k[j]
            out /= self.scale
            sums.append(float(np.sum(out * out)))
        s5, s3 = sums
        if s5 == 0.0 and s3 == 0.0:
            return 0.0
        return s5 / math.sqrt(self.err.size * (s5 + 0.01 * s3))


def adaptive_factory(
    pair: EmbeddedPair, stepper: type[AdaptiveRKStepper] | None = None
) -> StepperFactory:
    """The registry's ``make`` for ``pair`` (``stepper``: a subclass, e.g. another error norm;
    by default :class:`AdaptiveRKStepper`, or :class:`CombinedEstimateStepper` for a pair with
    ``b_low``). The default steppers have a compiled twin (see :mod:`particlesim.implementation`)."""
    default = CombinedEstimateStepper if pair.b_low else AdaptiveRKStepper
    cls = stepper or default

    def make(
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        rtol: float = 1e-6,
        atol: float = 1e-9,
        min_step: float | None = None,
        max_step: float | None = None,
        **_: object,
    ) -> AdaptiveRKStepper:
        return cls(pair, system, y0, t0, t_end, h, rtol, atol, min_step, max_step)

    make.stepper_class = cls  # type: ignore[attr-defined]  # which stepper (the compiled engine asks)
    return make
