"""IAS15: the 15th-order Gauss–Radau predictor–corrector for x'' = a(x, v), adaptive.

Rein & Spiegel (2015, MNRAS 446, 1424), after Everhart's RADAU (1985). Within a step of length
dt the acceleration is a polynomial of degree 7 in the step fraction h in [0, 1] (constants and
their checks: :mod:`particlesim.solvers.gauss_radau_coefficients`):

    a(h) = a0 + b0 h + b1 h^2 + ... + b6 h^7
    x(h) = x0 + v0 dt h + dt^2 h^2 (a0 / 2 + b0 h / 6 + b1 h^2 / 12 + ... + b6 h^7 / 72)
    v(h) = v0 + dt h (a0 + b0 h / 2 + b1 h^2 / 3 + ... + b6 h^7 / 8)

One step, as in the paper's section 2:

1. a0 = a(x0, v0) (one evaluation; kept across a rejected trial, whose start state is the same).
2. Predictor: the b of the last step, shifted to the new step (Taylor shift with the step ratio
   q = dt / dt_last, ``SHIFT``), plus the correction the last step needed over its own
   prediction (Everhart's "e" terms).
3. Corrector iterations: for each sub-step n = 1..7 at the Radau spacing h_n, predict x (and v
   when a force depends on velocity) from the current b, evaluate a, update the divided
   difference g_{n-1} (Newton form) and carry its change into b via ``C``. Iterate until the
   change of b6 relative to the largest acceleration is below 1e-16, or stops shrinking (after
   the third iteration), or 12 iterations (counted in ``stats["unconverged"]``): REBOUND's rule,
   ``corrector="ias15"``. The default ``corrector="increment"`` measures instead what each
   iteration changed in the step's result, the increments x1 - x0 and v1 - v0 of every particle
   relative to their own size (|v0| dt + |a0| dt^2 / 2 and |a0| dt), and stops once the change
   still to come is below 1e-18 of them: the iteration contracts linearly, by theta = (last
   change) / (change before), so what remains is at most theta / (1 - theta) times the last
   change (the stopping rule of Hairer & Wanner, *Solving ODEs II*, IV.8, eq. (8.10)). b6 must
   settle to 1e-16 of |a| under REBOUND's rule, but its weight in x1 is dt^2 / 72: the step's
   result stops changing about one iteration earlier (2.3 instead of 3.4 iterations per step on
   Kepler e = 0.5 at epsilon 1e-9, a third fewer evaluations, the same energy error after 3000
   orbits). 1e-18, not 1e-16: a remainder of 1e-16 of every step's increment is systematic, and
   it showed (6x the energy error after 3000 orbits, growing like t^0.7). At loose epsilon the
   level is 1e-9 epsilon when that is larger (:func:`increment_tolerance`: still a million times
   below the step's truncation error; 3.4 instead of 6.4 iterations per step at epsilon 1e-5).
   At least two iterations are taken.
4. Step size (``epsilon > 0``): ``step_control="prs23"`` (REBOUND's default since 2024: Pham,
   Rein & Spiegel 2024, MNRAS 527, 11572) takes the shortest particle timescale
   tau^2 = 2 |a|^2 / (|j|^2 + |a| |s|) from the acceleration a, jerk j and snap s at the end of the
   step (in units of dt), dt_new = tau dt (5040 epsilon)^(1/7); ``"global"`` (the paper's eq. 11)
   uses dt_new = dt (epsilon / (max |b6| / max |a|))^(1/7). A dt_new below dt / 4 rejects the
   step (it is redone with dt_new); otherwise the step is accepted and the next one grows by at
   most 4x. ``epsilon = 0`` means fixed steps of the scene's h (the last one shortened to land
   on the end).
5. The update x1, v1 at h = 1, added term by term with compensated (Kahan) summation, so the
   running state keeps its low-order bits (``self.comp``): the round-off of a long run grows
   like a random walk (Brouwer's law) instead of linearly. The corrections to b are compensated
   in the same way within a step.

The scene's ``h`` is the first trial step. ``advance(n)`` takes up to n *accepted* steps
(``every: N`` counts those); ``stats`` counts accepted and rejected steps, corrector iterations
and sub-steps whose corrector did not converge. A step size asked below ``min_step`` (default
1e-12 of the duration) stops the run with a :class:`Failure`, as the other adaptive solvers do.
Dissipated energy: the 8-point Radau quadrature of the non-conservative power over the
sub-steps of the last iteration (order 15).
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from particlesim.solvers.base import Failure, SolverInfo, SolverOptions, Stepper
from particlesim.solvers.gauss_radau_coefficients import (
    NODES,
    RR,
    SHIFT,
    V_DIV,
    V_END,
    X_DIV,
    X_END,
    C,
    D,
    H,
    W,
)
from particlesim.state import FloatArray, shape_of, split_rows, velocity_rows
from particlesim.system import System

EPS = float(np.finfo(np.float64).eps)
DEFAULT_MIN_STEP_FRACTION = 1e-12  # of the duration
SAFETY = 0.25  # a step shrinking below this ratio is rejected; growth at most 1 / SAFETY
PC_TOLERANCE = 1e-16  # corrector convergence: change of b6 relative to max |a|
INCREMENT_TOLERANCE = 1e-18  # corrector="increment": what is still to come, relative ...
INCREMENT_PER_EPSILON = 1e-9  # ... or this times epsilon, if larger (see increment_tolerance)


def increment_tolerance(epsilon: float) -> float:
    """The corrector's stopping level (``corrector="increment"``) at this epsilon: 1e-18, or
    1e-9 epsilon where that is larger. The step's truncation error relative to its increment is
    about epsilon |a| dt / (72 |v|), ~1e-3 epsilon: a remainder a million times below it changes
    nothing, and at loose epsilon saves the iterations that polish below the method's error."""
    return max(INCREMENT_TOLERANCE, INCREMENT_PER_EPSILON * epsilon)


MAX_PREDICT_RATIO = 20.0  # beyond this step ratio the shifted polynomial is no guess at all
StepControl = Literal["prs23", "global"]
Corrector = Literal["increment", "ias15"]


class GaussRadauOptions(SolverOptions):
    """Scene options of ``ias15`` (``solver: {name: ias15, epsilon: 1e-10}``)."""

    # the option the convergence study sweeps, and the absolute one it keeps (none here)
    TOLERANCE: ClassVar[str] = "epsilon"
    ABSOLUTE_TOLERANCE: ClassVar[str | None] = None

    epsilon: float = Field(
        1e-9,
        ge=0,
        description="accuracy parameter (relative size of the last series term); 0: fixed step h",
    )
    min_step: float | None = Field(
        None, ge=0, description="smallest step before the run stops (default 1e-12 x duration)"
    )
    max_step: float | None = Field(None, gt=0, description="largest step (default: no limit)")
    step_control: StepControl = Field(
        "prs23",
        description="prs23: per-particle timescale (Pham, Rein & Spiegel 2024); global: b6 / a",
    )
    corrector: Corrector = Field(
        "increment",
        description=(
            "when the corrector stops: increment (what is still to come in the step's x and v "
            "increments is below 1e-18 of them) or ias15 (REBOUND's rule on b6)"
        ),
    )


def compensated_add(s: FloatArray, comp: FloatArray, incr: FloatArray, tmp: FloatArray) -> None:
    """s += incr with Kahan summation; ``comp`` holds minus the carried low part (REBOUND's sign:
    the exact sum is s - comp). ``incr`` is overwritten; ``tmp`` is scratch; same shapes."""
    incr -= comp  # y = incr - comp
    np.add(s, incr, out=tmp)  # t = s + y
    np.subtract(tmp, s, out=comp)  # comp = (t - s) - y
    comp -= incr
    np.copyto(s, tmp)


def timescale_prs23(a0: FloatArray, b: FloatArray) -> float:
    """Shortest squared particle timescale (in units of dt^2) at the end of the step, from the
    acceleration polynomial (a0 (d, n), b (7, d, n)); inf when no particle is accelerated."""
    k = np.arange(1, NODES)  # 1..7
    a_end = a0 + b.sum(axis=0)
    jerk = np.einsum("k,kdn->dn", k.astype(float), b)
    snap = np.einsum("k,kdn->dn", (k * (k - 1)).astype(float), b)
    a2 = np.einsum("dn,dn->n", a0, a0)
    y2 = np.einsum("dn,dn->n", a_end, a_end)
    y3 = np.einsum("dn,dn->n", jerk, jerk)
    y4 = np.einsum("dn,dn->n", snap, snap)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau2 = 2.0 * y2 / (y3 + np.sqrt(y4 * y2))
    ok = (a2 > 0) & np.isfinite(a2) & (tau2 > 0) & np.isfinite(tau2)
    return float(tau2[ok].min()) if ok.any() else math.inf


def error_global(x: FloatArray, v: FloatArray, at: FloatArray, b6: FloatArray, dt: float) -> float:
    """The paper's estimate max |b6| / max |a| (over particles whose acceleration changes
    noticeably during the step); nan when nothing is accelerated."""
    v2 = np.einsum("dn,dn->n", v, v)
    x2 = np.einsum("dn,dn->n", x, x)
    with np.errstate(divide="ignore", invalid="ignore"):
        slow = np.abs(v2 * dt * dt / x2) < 1e-16
    keep = ~slow
    if not keep.any():
        return math.nan
    a = np.abs(at[:, keep])
    bb = np.abs(b6[:, keep])
    maxa = float(a[np.isfinite(a)].max(initial=0.0))
    maxb = float(bb[np.isfinite(bb)].max(initial=0.0))
    return maxb / maxa if maxa > 0 else math.nan


class GaussRadauStepper(Stepper):
    """IAS15 on numpy arrays: the readable reference (see the module docstring).

    State (2, d, n) in ``self.y``; the acceleration polynomial's coefficients ``b`` (7, d, n).
    """

    def __init__(
        self,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        epsilon: float = 1e-9,
        min_step: float | None = None,
        max_step: float | None = None,
        step_control: StepControl = "prs23",
        corrector: Corrector = "increment",
    ):
        super().__init__(system, y0, t0, t_end)
        if not h > 0:
            raise ValueError("the first step h must be positive")
        if step_control not in ("prs23", "global"):
            raise ValueError(f"unknown step_control {step_control!r}")
        if corrector not in ("increment", "ias15"):
            raise ValueError(f"unknown corrector {corrector!r}")
        self.by_increment = corrector == "increment"
        self.increment_tol = increment_tolerance(float(epsilon))
        self.epsilon = float(epsilon)
        self.step_control = step_control
        duration = self.t_end - self.t0
        self.min_step = (
            DEFAULT_MIN_STEP_FRACTION * duration if min_step is None else float(min_step)
        )
        self.max_step = math.inf if max_step is None else float(max_step)
        self.h = min(float(h), self.max_step)  # the next trial step
        shape = shape_of(self.y)  # (d, n)
        z7 = (NODES - 1, *shape)
        self.comp = np.zeros_like(self.y)  # compensation of x and v (the state's layout)
        self.a0 = np.empty(shape)
        self.a0_valid = False
        self.power0 = 0.0
        self.at = np.empty(shape)
        self.b, self.g, self.e = np.zeros(z7), np.zeros(z7), np.zeros(z7)
        self.csb = np.zeros(z7)
        self.b_before = np.zeros(z7)  # b at the start of the current corrector iteration
        self.b_last, self.e_last = np.zeros(z7), np.zeros(z7)  # last accepted step's b, e
        self.dt_last = 0.0  # length of the last accepted step; 0: no prediction
        self.y_new = np.empty_like(self.y)
        self.xs, self.vs = np.empty(shape), np.empty(shape)
        self.tmp, self.tmp2 = np.empty(shape), np.empty(shape)
        self.power = np.zeros(NODES)  # non-conservative power at the nodes (W)
        self.fixed = self.epsilon == 0.0
        self.stats = {"accepted": 0, "rejected": 0, "iterations": 0, "unconverged": 0}

    # -- prediction -------------------------------------------------------------------------
    def _predict(self, dt: float) -> None:
        """b (and e) for a trial step of length dt from the last accepted step (step 2)."""
        if self.dt_last == 0.0:
            self.b.fill(0.0)
            self.e.fill(0.0)
            return
        q = dt / self.dt_last
        if q > MAX_PREDICT_RATIO:
            self.b.fill(0.0)
            self.e.fill(0.0)
            return
        shift = SHIFT * (q ** np.arange(1, NODES))[:, None]  # (7, 7)
        np.einsum("kj,jdn->kdn", shift, self.b_last, out=self.e)
        np.subtract(self.b_last, self.e_last, out=self.b)
        self.b += self.e

    def invalidate(self) -> None:
        """A post-step effect moved the state: a0, the prediction and the carried bits are stale."""
        self.a0_valid = False
        self.dt_last = 0.0
        self.comp.fill(0.0)

    # -- one trial step ---------------------------------------------------------------------
    def _evaluate_start(self) -> None:
        if not self.a0_valid:
            self.system.accelerate(*split_rows(self.y), self.a0)
            self.power0 = self.system.power
            self.a0_valid = True

    def _substate(self, n: int, dt: float) -> None:
        """Predicted x (and v) at sub-step n into xs, vs (Horner form of the series)."""
        hn = H[n]
        b = self.b
        x0, v0 = split_rows(self.y)
        csx, csv = split_rows(self.comp)
        xs = self.xs
        np.multiply(b[6], 7.0 * hn / 9.0, out=xs)
        for k, f in ((5, 3.0 / 4.0), (4, 5.0 / 7.0), (3, 2.0 / 3.0), (2, 3.0 / 5.0), (1, 0.5)):
            xs += b[k]
            xs *= f * hn
        xs += b[0]
        xs *= hn / 3.0
        xs += self.a0
        xs *= dt * hn / 2.0
        xs += v0
        xs *= dt * hn
        xs -= csx
        xs += x0
        if self.system.velocity_dependent:
            vs = self.vs
            np.multiply(b[6], 7.0 * hn / 8.0, out=vs)
            for k, f in (
                (5, 6.0 / 7.0),
                (4, 5.0 / 6.0),
                (3, 4.0 / 5.0),
                (2, 3.0 / 4.0),
                (1, 2.0 / 3.0),
                (0, 1.0 / 2.0),
            ):
                vs += b[k]
                vs *= f * hn
            vs += self.a0
            vs *= dt * hn
            vs -= csv
            vs += v0

    def _increment_scales(self, dt: float) -> tuple[FloatArray, FloatArray]:
        """Per particle (n,): the size of the step's increments, |v0| dt + |a0| dt^2 / 2 for x
        and |a0| dt for v (Euclidean norms over the d components)."""
        v0 = velocity_rows(self.y)
        v = np.sqrt(np.einsum("dn,dn->n", v0, v0))
        a = np.sqrt(np.einsum("dn,dn->n", self.a0, self.a0))
        return v * dt + 0.5 * a * dt * dt, a * dt

    def _increment_change(self, dt: float, sx: FloatArray, sv: FloatArray) -> float:
        """How much the last iteration changed x1 - x0 and v1 - v0, relative to ``sx``, ``sv``
        (largest over particles; particles with a zero scale are skipped)."""
        db = self.b - self.b_before  # (7, d, n)
        dx = np.einsum("k,kdn->dn", X_END, db) * (dt * dt)
        dv = np.einsum("k,kdn->dn", V_END, db) * dt
        cx = np.sqrt(np.einsum("dn,dn->n", dx, dx))
        cv = np.sqrt(np.einsum("dn,dn->n", dv, dv))
        with np.errstate(divide="ignore", invalid="ignore"):
            rx = np.where(sx > 0, cx / sx, 0.0)
            rv = np.where(sv > 0, cv / sv, 0.0)
        out = float(max(rx.max(initial=0.0), rv.max(initial=0.0)))
        return out if math.isfinite(out) else math.inf

    def _trial(self, dt: float) -> float:
        """Corrector iterations for a step of length dt; returns the proposed next step (nan
        when the iteration produced a non-finite state)."""
        self._evaluate_start()
        b, g, csb = self.b, self.g, self.csb
        np.einsum("kj,jdn->kdn", D, b, out=g)
        csb.fill(0.0)
        err, err_last = 1e300, 2.0
        change, change_last = math.inf, math.inf
        iterations = 0
        tracks = bool(self.system.nonconservative)
        at, gk, tmp = self.at, self.tmp, self.tmp2
        if self.by_increment:
            sx, sv = self._increment_scales(dt)
        while True:
            if err < PC_TOLERANCE:
                break
            if iterations > 2 and err_last <= err:
                break
            if self.by_increment and iterations >= 2:
                if change == 0.0 or (
                    change < change_last
                    and change * change / (change_last - change) < self.increment_tol
                ):  # theta / (1 - theta) * change, theta = change / change_last
                    break
            if iterations >= 12:
                self.stats["unconverged"] += 1
                break
            err_last = err
            iterations += 1
            if self.by_increment:
                np.copyto(self.b_before, b)
            for n in range(1, NODES):
                self._substate(n, dt)
                self.system.accelerate(self.xs, self.vs, at)
                if tracks:
                    self.power[n] = self.system.power
                np.subtract(at, self.a0, out=gk)
                # the new divided difference g_{n-1}
                gk /= RR[n, 0]
                for j in range(1, n):
                    gk -= g[j - 1]
                    gk /= RR[n, j]
                j = n - 1
                np.subtract(gk, g[j], out=tmp)  # its change ...
                np.copyto(g[j], gk)
                for k in range(j):  # ... carried into b
                    incr = tmp * C[k, j]
                    compensated_add(b[k], csb[k], incr, gk)
                if n == NODES - 1:
                    maxa = np.abs(at).max()
                    maxd = np.abs(tmp).max()
                    err = float(maxd / maxa) if maxa > 0 else 0.0
                    if not math.isfinite(err):
                        self.stats["iterations"] += iterations
                        return math.nan
                compensated_add(b[j], csb[j], tmp.copy(), gk)
            if self.by_increment:
                change_last, change = change, self._increment_change(dt, sx, sv)
        self.stats["iterations"] += iterations
        if not np.isfinite(b[NODES - 2]).all():
            return math.nan
        if self.fixed:
            return dt
        if self.step_control == "prs23":
            tau2 = timescale_prs23(self.a0, b)
            if math.isfinite(tau2):
                return math.sqrt(tau2) * dt * (self.epsilon * 5040.0) ** (1.0 / 7.0)
            return dt / SAFETY
        error = error_global(self.xs, velocity_rows(self.y), at, b[NODES - 2], dt)
        if math.isfinite(error) and error > 0:
            return dt * (self.epsilon / error) ** (1.0 / 7.0)
        return dt / SAFETY

    def _finish(self, dt: float) -> None:
        """y_new = the series at h = 1 (compensated, step 5); comp updated."""
        y_new = self.y_new
        np.copyto(y_new, self.y)
        x, v = split_rows(y_new)
        csx, csv = split_rows(self.comp)
        incr, tmp = self.tmp, self.tmp2
        b = self.b
        for k in range(NODES - 2, -1, -1):  # ((b_k / X_DIV_k) dt) dt: see X_DIV
            np.divide(b[k], X_DIV[k], out=incr)
            incr *= dt
            incr *= dt
            compensated_add(x, csx, incr, tmp)
        np.multiply(self.a0, 0.5, out=incr)
        incr *= dt
        incr *= dt
        compensated_add(x, csx, incr, tmp)
        np.multiply(velocity_rows(self.y), dt, out=incr)
        compensated_add(x, csx, incr, tmp)
        for k in range(NODES - 2, -1, -1):
            np.divide(b[k], V_DIV[k], out=incr)
            incr *= dt
            compensated_add(v, csv, incr, tmp)
        np.multiply(self.a0, dt, out=incr)
        compensated_add(v, csv, incr, tmp)

    # -- the loop ---------------------------------------------------------------------------
    def _h_floor(self) -> float:
        return max(self.min_step, 4 * EPS * max(abs(self.t), abs(self.t_end)))

    def _fail(self, h: float, nonfinite: bool) -> None:
        what = (
            "every trial step down to it is non-finite"
            if nonfinite
            else f"the step control asks for it at epsilon = {self.epsilon:g}"
        )
        if nonfinite:
            bad = ~np.isfinite(self.b).all(axis=(0, 1))
            worst = [int(i) for i in np.flatnonzero(bad)[:10]]
        else:
            a = np.linalg.norm(self.a0, axis=0)
            worst = [int(i) for i in np.argsort(-np.nan_to_num(a, nan=np.inf))[:3]]
        self.failure = Failure(
            step=self.steps + 1,
            t=self.t,
            particles=worst,
            reason=(
                f"step size {h:.3g} s fell below min_step {self._h_floor():.3g} s ({what}); the "
                "scene may be singular (a collision: add softening), or loosen epsilon"
            ),
        )

    def advance(self, n: int) -> None:
        taken = 0
        while taken < n and not self.done:
            remaining = self.t_end - self.t
            dt = min(self.h, self.max_step)
            last = (1.0 + 1e-9 if self.fixed else 1.01) * dt >= remaining
            if last:
                dt = remaining
            elif dt < self._h_floor():
                self._fail(dt, nonfinite=False)
                return
            self._predict(dt)
            dt_new = self._trial(dt)
            if not math.isfinite(dt_new):
                self.stats["rejected"] += 1
                self.h = SAFETY * dt
                if self.fixed or self.h < self._h_floor():
                    if self.fixed:
                        self.failure = Failure(
                            self.steps + 1, self.t, first_bad(self.b), "non-finite state"
                        )
                    else:
                        self._fail(self.h, nonfinite=True)
                    return
                continue
            if not self.fixed and dt_new < SAFETY * dt:
                self.stats["rejected"] += 1
                self.h = dt_new
                continue
            self._finish(dt)
            if not np.isfinite(self.y_new).all():
                self.failure = Failure(self.steps + 1, self.t, first_bad(self.y_new))
                return
            if self.system.nonconservative:
                self.power[0] = self.power0
                self.dissipated -= dt * float(np.dot(W, self.power))
            np.copyto(self.b_last, self.b)
            np.copyto(self.e_last, self.e)
            self.dt_last = dt
            self.a0_valid = False
            moved = False
            for effect in self.system.post_step:  # the PostStep contract (system.py)
                if effect.apply(self.y, self.y_new, self.t, dt):
                    moved = True
            self.y, self.y_new = self.y_new, self.y
            if moved:
                self.invalidate()
            self.steps += 1
            if self.track_energy:
                self._track_energy()
            if last:
                self.t = self.t_end
            else:  # fixed steps: the time from the count, no accumulated round-off
                self.t = self.t0 + self.steps * dt if self.fixed else self.t + dt
            self.stats["accepted"] += 1
            taken += 1
            if not self.fixed and (not last or dt >= self.h):
                self.h = min(dt_new, dt / SAFETY)


def first_bad(a: FloatArray, limit: int = 10) -> list[int]:
    """Particles (last axis) with a non-finite entry anywhere in ``a``."""
    bad = ~np.isfinite(a.reshape(-1, a.shape[-1])).all(axis=0)
    return [int(i) for i in np.flatnonzero(bad)[:limit]]


def make(
    system: System,
    y0: FloatArray,
    t0: float,
    t_end: float,
    h: float,
    epsilon: float = 1e-9,
    min_step: float | None = None,
    max_step: float | None = None,
    step_control: StepControl = "prs23",
    corrector: Corrector = "increment",
    **_: object,
) -> GaussRadauStepper:
    """The registry's ``make`` (numpy reference stepper)."""
    return GaussRadauStepper(
        system, y0, t0, t_end, h, epsilon, min_step, max_step, step_control, corrector
    )


INFO = SolverInfo(
    name="ias15",
    order=15,
    evals_per_step=15,  # 1 + 7 per corrector iteration; two iterations once the predictor settles
    family="adaptive",
    description=(
        "IAS15 (Rein & Spiegel 2015): 15th-order Gauss-Radau predictor-corrector for x'' = a, "
        "step from the last series term (epsilon), compensated summation"
    ),
    make=make,
    adaptive=True,
    # fixed steps on x'' = -omega^2 x: the corrector converges (and the method is IAS15) up to
    # h omega ~ 1.6; beyond, it stops at 12 iterations, still bounded up to ~4.7 (measured)
    stability_limit_imag=1.6,
    method={"gauss_radau": {"H": H, "C": C, "D": D, "W": W}},
    params=GaussRadauOptions,
    # its row of the README's solvers table (generated: python -m particlesim.readme_tables)
    evals_label="1 + 7 per corrector iteration (~15–25)",
    notes=(
        "IAS15's design (Rein & Spiegel 2015): Gauss–Radau predictor–corrector on x'' = a(x, v), "
        "step from the last series term (`epsilon`), compensated summation; for gravitational "
        "work at tight tolerances: round-off-level error on Kepler e = 0.5 at the default "
        "`epsilon` 1e-9; every error from 1e-7 to 1e-14 in 0.5–0.8× REBOUND IAS15's time on "
        "Kepler e = 0.5 and a 7-body cluster (benchmarks/bench_precision.py)"
    ),
)
