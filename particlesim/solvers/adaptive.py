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
with the largest cut. These formulae are written once, in :mod:`particlesim.solvers.step_control`,
which the compiled engine's loop calls too.

FSAL ("first same as last"): when the last row of ``a`` equals ``b`` (and c_s = 1) the last stage
is f(t + h, y1), the first stage of the next step, so an accepted step costs s - 1 evaluations.

Limits: ``max_step`` caps h; the step never passes ``t_end`` (the last one lands on it exactly);
when the controller asks for h below ``min_step`` (default 1e-12 times the duration, and never
below a few units in the last place of t) the run stops with a :class:`Failure` that says at
which time, for which particles, and what to try. ``self.stats`` counts accepted and rejected
steps; ``self.steps`` is the number of accepted steps, so output ``every: N`` counts those.

New pairs are data: build an :class:`~particlesim.solvers.tableau.EmbeddedPair` from rows (exact
fractions or decimal strings) in :mod:`particlesim.solvers.coefficients` and register it with
:func:`adaptive_factory`. Exact pairs check their order conditions exactly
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
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import Field, field_validator

from particlesim.solvers.base import Failure, SolverOptions, Stepper
from particlesim.solvers.step_control import (
    accepted_factor,
    lands_on_end,
    rejected_factor,
    remembered_error,
    step_floor,
)
from particlesim.solvers.tableau import EmbeddedPair
from particlesim.state import FloatArray, components, finite_particles
from particlesim.system import System

EPS = float(np.finfo(np.float64).eps)
DEFAULT_MIN_STEP_FRACTION = 1e-12  # of the duration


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
        return step_floor(self.min_step, self.t, self.t_end)

    def _fail(self, h: float, nonfinite: bool) -> None:
        ratio = np.abs(components(self.err)).max(axis=0)  # per particle, (n,)
        if nonfinite:
            bad = ~finite_particles(self.y_new)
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
            last = lands_on_end(h, remaining, self.max_step)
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
                # the PostStep contract (system.py)
                moved = bool(self.system.post_step) and self.system.after_step(
                    self.y, self.y_new, self.t, h
                )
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
                fac = accepted_factor(
                    norm,
                    self.err_old,
                    self.rejected_last,
                    self.safety,
                    self.fac_min,
                    self.fac_max,
                    self.alpha,
                    self.beta,
                )
                self.err_old = remembered_error(norm)
                self.rejected_last = False
                if not last or h >= self.h:  # a step cut short to land on t_end sets no trend
                    self.h = h * fac
            else:
                self.stats["rejected"] += 1
                self.rejected_last = True
                self.h = h * rejected_factor(norm, self.safety, self.fac_min, self.k_exp)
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


@dataclass(frozen=True, eq=False)
class AdaptiveFactory:
    """The registry's ``make`` for ``pair``: a ``stepper`` (the numpy stepper class:
    :class:`AdaptiveRKStepper`, or :class:`CombinedEstimateStepper` for a pair with ``b_low``,
    or a subclass with another error norm). It carries both, so that the compiled engine (see
    :mod:`particlesim.implementation`) runs exactly what this factory makes, and only for the
    default steppers, which have a compiled twin."""

    pair: EmbeddedPair
    stepper: type[AdaptiveRKStepper]

    @property
    def default_stepper(self) -> bool:
        """Whether ``stepper`` is the pair's default class (which has a compiled twin)."""
        return self.stepper is (CombinedEstimateStepper if self.pair.b_low else AdaptiveRKStepper)

    def __call__(
        self,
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
        return self.stepper(self.pair, system, y0, t0, t_end, h, rtol, atol, min_step, max_step)


def adaptive_factory(
    pair: EmbeddedPair, stepper: type[AdaptiveRKStepper] | None = None
) -> AdaptiveFactory:
    """The registry's ``make`` for ``pair`` (see :class:`AdaptiveFactory`; ``stepper``: a
    subclass, e.g. another error norm; by default the pair's default class)."""
    default = CombinedEstimateStepper if pair.b_low else AdaptiveRKStepper
    return AdaptiveFactory(pair, stepper or default)
