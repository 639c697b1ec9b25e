"""IAS15 compiled: the whole adaptive loop of :mod:`particlesim.solvers.gauss_radau` in numba.

The same arithmetic, in the same order, as the numpy reference stepper
(:class:`particlesim.solvers.gauss_radau.GaussRadauStepper`): prediction, corrector iterations
with compensated corrections to b, the step control (prs23 or global), the compensated update.
What differs is only the force sum's order (a symmetric pair loop here), so the two agree to
round-off, not bit for bit.

Forces: softened mutual gravity between all particles (``nbody`` without ``particles`` /
``sources`` selections, any number of them: their G m_j add up) and uniform gravity on all
particles; any other scene raises :class:`Unsupported` and the numpy stepper runs. The scalar
state of the loop (time, next step, ...) lives in two small arrays (``ctl``, ``ist``) so that one
call takes many steps without coming back to Python.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from particlesim.fast.plan import Unsupported
from particlesim.solvers.base import Failure
from particlesim.solvers.gauss_radau import (
    DEFAULT_MIN_STEP_FRACTION,
    EPS,
    MAX_PREDICT_RATIO,
    PC_TOLERANCE,
    SAFETY,
    Corrector,
    GaussRadauStepper,
    StepControl,
    first_bad,
)
from particlesim.solvers.gauss_radau_coefficients import (
    RR,
    SHIFT,
    V_DIV,
    V_END,
    X_DIV,
    X_END,
    C,
    D,
    H,
)
from particlesim.state import FloatArray, split_rows
from particlesim.system import System

# ctl: float state of the loop
T, T0, T_END, H_NEXT, DT_LAST, MIN_STEP, MAX_STEP, EPSILON, INC_TOL = range(9)
# ist: integer state and statistics
STEPS, ACCEPTED, REJECTED, ITERATIONS, UNCONVERGED, EVALS, A0_VALID, STATUS = range(8)
# est: energy tracking (on when E_TRACK != 0): E0, max |E - E0|, max |K| + |U|, K and U now
E_TRACK, E_0, E_DEV, E_SCALE, E_KE, E_PE = range(6)
OK, FAIL_MIN_STEP, FAIL_NONFINITE_STEP, FAIL_NONFINITE_STATE = 0, 1, 2, 3


@njit(cache=True, error_model="numpy")
def _accelerations(x, gm, eps2, gvec, out):
    """out (d, n) = uniform g + sum_j G m_j (x_j - x_i) / (|x_j - x_i|^2 + eps2)^(3/2): each pair
    once (Newton's third law), the receiver's sum in registers; 3-D and 2-D written out."""
    d, n = x.shape
    for k in range(d):
        for i in range(n):
            out[k, i] = gvec[k]
    if gm.shape[0] == 0:
        return
    if d == 3:
        for i in range(n):
            x0, x1, x2 = x[0, i], x[1, i], x[2, i]
            s0 = s1 = s2 = 0.0
            gi = gm[i]
            for j in range(i + 1, n):
                d0 = x[0, j] - x0
                d1 = x[1, j] - x1
                d2 = x[2, j] - x2
                r2 = eps2 + d0 * d0 + d1 * d1 + d2 * d2
                inv3 = 1.0 / (r2 * math.sqrt(r2))
                d0 *= inv3
                d1 *= inv3
                d2 *= inv3
                gj = gm[j]
                s0 += gj * d0
                s1 += gj * d1
                s2 += gj * d2
                out[0, j] -= gi * d0
                out[1, j] -= gi * d1
                out[2, j] -= gi * d2
            out[0, i] += s0
            out[1, i] += s1
            out[2, i] += s2
    elif d == 2:
        for i in range(n):
            x0, x1 = x[0, i], x[1, i]
            s0 = s1 = 0.0
            gi = gm[i]
            for j in range(i + 1, n):
                d0 = x[0, j] - x0
                d1 = x[1, j] - x1
                r2 = eps2 + d0 * d0 + d1 * d1
                inv3 = 1.0 / (r2 * math.sqrt(r2))
                d0 *= inv3
                d1 *= inv3
                gj = gm[j]
                s0 += gj * d0
                s1 += gj * d1
                out[0, j] -= gi * d0
                out[1, j] -= gi * d1
            out[0, i] += s0
            out[1, i] += s1
    else:
        for i in range(n):
            for j in range(i + 1, n):
                r2 = eps2
                for k in range(d):
                    dx = x[k, j] - x[k, i]
                    r2 += dx * dx
                inv3 = 1.0 / (r2 * math.sqrt(r2))
                for k in range(d):
                    dx = (x[k, j] - x[k, i]) * inv3
                    out[k, i] += gm[j] * dx
                    out[k, j] -= gm[i] * dx


@njit(cache=True, error_model="numpy")
def _energies(x, v, m, gm, eps2, gvec):
    """(kinetic, potential) in J: 1/2 sum m v^2; -sum_pairs m_i G m_j / sqrt(r^2 + eps2) - sum m g.x."""
    d, n = x.shape
    ke = 0.0
    pe = 0.0
    for i in range(n):
        v2 = 0.0
        gx = 0.0
        for k in range(d):
            v2 += v[k, i] * v[k, i]
            gx += gvec[k] * x[k, i]
        ke += 0.5 * m[i] * v2
        pe -= m[i] * gx
    if gm.shape[0] > 0:
        for i in range(n):
            for j in range(i + 1, n):
                r2 = eps2
                for k in range(d):
                    dx = x[k, j] - x[k, i]
                    r2 += dx * dx
                pe -= m[i] * gm[j] / math.sqrt(r2)
    return ke, pe


@njit(cache=True, error_model="numpy", inline="always")
def _cs_add(s, comp, incr):
    """Kahan: returns (s + incr, new comp), comp being minus the carried low part."""
    yv = incr - comp
    tv = s + yv
    return tv, (tv - s) - yv


@njit(cache=True, error_model="numpy")
def _predict(dt, ctl, b, e, b_last, e_last, shift):
    nb, d, n = b.shape
    if ctl[DT_LAST] == 0.0 or dt / ctl[DT_LAST] > MAX_PREDICT_RATIO:
        b[:] = 0.0
        e[:] = 0.0
        return
    q = dt / ctl[DT_LAST]
    qk = np.empty(nb)
    acc = 1.0
    for k in range(nb):
        acc *= q
        qk[k] = acc
    for k in range(nb):
        for c in range(d):
            for i in range(n):
                s = 0.0
                for j in range(nb):
                    s += shift[k, j] * b_last[j, c, i]
                ek = qk[k] * s
                e[k, c, i] = ek
                b[k, c, i] = (b_last[k, c, i] - e_last[k, c, i]) + ek


@njit(cache=True, error_model="numpy")
def _trial(
    dt, y, comp, a0, at, xs, b, g, csb, ist, gm, eps2, gvec, hh, rr, cc, dd, fixed, prs23, eps,
    by_increment, bb, sx, sv, xe, ve, inc_tol,
):  # fmt: skip
    """Corrector iterations for a step of length dt; the proposed next step (nan: non-finite)."""
    nb, d, n = b.shape
    x0 = y[0]
    csx = comp[0]
    if ist[A0_VALID] == 0:
        _accelerations(x0, gm, eps2, gvec, a0)
        ist[EVALS] += 1
        ist[A0_VALID] = 1
    for k in range(nb):  # g = D b
        for c in range(d):
            for i in range(n):
                s = 0.0
                for j in range(nb):
                    s += dd[k, j] * b[j, c, i]
                g[k, c, i] = s
    csb[:] = 0.0
    err = 1e300
    err_last = 2.0
    change = math.inf
    change_last = math.inf
    iterations = 0
    if by_increment:  # the size of each particle's increments (as _increment_scales)
        for i in range(n):
            v2 = 0.0
            a2 = 0.0
            for c in range(d):
                v2 += y[1, c, i] * y[1, c, i]
                a2 += a0[c, i] * a0[c, i]
            va = math.sqrt(v2)
            aa = math.sqrt(a2)
            sx[i] = va * dt + 0.5 * aa * dt * dt
            sv[i] = aa * dt
    while True:
        if err < PC_TOLERANCE:
            break
        if iterations > 2 and err_last <= err:
            break
        if by_increment and iterations >= 2:
            if change == 0.0 or (
                change < change_last and change * change / (change_last - change) < inc_tol
            ):
                break
        if iterations >= 12:
            ist[UNCONVERGED] += 1
            break
        err_last = err
        iterations += 1
        if by_increment:
            bb[:] = b
        for nn in range(1, nb + 1):
            hn = hh[nn]
            for c in range(d):  # predicted positions (Horner form, as the numpy stepper)
                for i in range(n):
                    v = b[6, c, i] * (7.0 * hn / 9.0)
                    v = (v + b[5, c, i]) * (3.0 / 4.0 * hn)
                    v = (v + b[4, c, i]) * (5.0 / 7.0 * hn)
                    v = (v + b[3, c, i]) * (2.0 / 3.0 * hn)
                    v = (v + b[2, c, i]) * (3.0 / 5.0 * hn)
                    v = (v + b[1, c, i]) * (0.5 * hn)
                    v = (v + b[0, c, i]) * (hn / 3.0)
                    v = (v + a0[c, i]) * (dt * hn / 2.0)
                    v = (v + y[1, c, i]) * (dt * hn)
                    xs[c, i] = (v - csx[c, i]) + x0[c, i]
            _accelerations(xs, gm, eps2, gvec, at)
            ist[EVALS] += 1
            j = nn - 1
            maxa = 0.0
            maxd = 0.0
            for c in range(d):
                for i in range(n):
                    gk = (at[c, i] - a0[c, i]) / rr[nn, 0]
                    for m in range(1, nn):
                        gk = (gk - g[m - 1, c, i]) / rr[nn, m]
                    tmp = gk - g[j, c, i]
                    g[j, c, i] = gk
                    for k in range(j):
                        b[k, c, i], csb[k, c, i] = _cs_add(b[k, c, i], csb[k, c, i], tmp * cc[k, j])
                    b[j, c, i], csb[j, c, i] = _cs_add(b[j, c, i], csb[j, c, i], tmp)
                    aa = abs(at[c, i])
                    if aa > maxa:
                        maxa = aa
                    dv = abs(tmp)
                    if dv > maxd:
                        maxd = dv
            if nn == nb:
                if not (math.isfinite(maxa) and math.isfinite(maxd)):
                    ist[ITERATIONS] += iterations
                    return math.nan
                err = maxd / maxa if maxa > 0 else 0.0
        if by_increment:  # what this iteration changed in the increments (as _increment_change)
            change_last = change
            change = 0.0
            for i in range(n):
                cx = 0.0
                cv = 0.0
                for c in range(d):
                    px = 0.0
                    pv = 0.0
                    for k in range(nb):
                        dbk = b[k, c, i] - bb[k, c, i]
                        px += xe[k] * dbk
                        pv += ve[k] * dbk
                    px *= dt * dt
                    pv *= dt
                    cx += px * px
                    cv += pv * pv
                if sx[i] > 0:
                    r = math.sqrt(cx) / sx[i]
                    if r > change:
                        change = r
                if sv[i] > 0:
                    r = math.sqrt(cv) / sv[i]
                    if r > change:
                        change = r
            if not math.isfinite(change):
                change = math.inf
    ist[ITERATIONS] += iterations
    for c in range(d):
        for i in range(n):
            if not math.isfinite(b[nb - 1, c, i]):
                return math.nan
    if fixed:
        return dt
    if prs23:
        tau2_min = math.inf
        for i in range(n):
            a2 = 0.0
            y2 = 0.0
            y3 = 0.0
            y4 = 0.0
            for c in range(d):
                a2 += a0[c, i] * a0[c, i]
                ae = a0[c, i]
                jk = 0.0
                sk = 0.0
                for k in range(nb):
                    ae += b[k, c, i]
                    jk += (k + 1.0) * b[k, c, i]
                    sk += ((k + 1.0) * k) * b[k, c, i]
                y2 += ae * ae
                y3 += jk * jk
                y4 += sk * sk
            tau2 = 2.0 * y2 / (y3 + math.sqrt(y4 * y2))
            if a2 > 0 and math.isfinite(a2) and tau2 > 0 and math.isfinite(tau2):
                if tau2 < tau2_min:
                    tau2_min = tau2
        if math.isfinite(tau2_min):
            return math.sqrt(tau2_min) * dt * (eps * 5040.0) ** (1.0 / 7.0)
        return dt / SAFETY
    maxa = 0.0
    maxb = 0.0
    any_kept = False
    for i in range(n):
        v2 = 0.0
        x2 = 0.0
        for c in range(d):
            v2 += y[1, c, i] * y[1, c, i]
            x2 += xs[c, i] * xs[c, i]
        if abs(v2 * dt * dt / x2) < 1e-16:
            continue
        any_kept = True
        for c in range(d):
            aa = abs(at[c, i])
            if math.isfinite(aa) and aa > maxa:
                maxa = aa
            bb = abs(b[nb - 1, c, i])
            if math.isfinite(bb) and bb > maxb:
                maxb = bb
    if any_kept and maxa > 0:
        error = maxb / maxa
        if math.isfinite(error) and error > 0:
            return dt * (eps / error) ** (1.0 / 7.0)
    return dt / SAFETY


@njit(cache=True, error_model="numpy")
def _finish(dt, y, y_new, comp, a0, b, xd, vd):
    """y_new = the series at h = 1, added term by term with compensation (as the numpy one;
    quotients by the divisors xd, vd, see X_DIV)."""
    nb, d, n = b.shape
    for c in range(d):
        for i in range(n):
            x = y[0, c, i]
            cx = comp[0, c, i]
            for k in range(nb - 1, -1, -1):
                x, cx = _cs_add(x, cx, b[k, c, i] / xd[k] * dt * dt)
            x, cx = _cs_add(x, cx, a0[c, i] * 0.5 * dt * dt)
            x, cx = _cs_add(x, cx, y[1, c, i] * dt)
            v = y[1, c, i]
            cv = comp[1, c, i]
            for k in range(nb - 1, -1, -1):
                v, cv = _cs_add(v, cv, b[k, c, i] / vd[k] * dt)
            v, cv = _cs_add(v, cv, a0[c, i] * dt)
            y_new[0, c, i] = x
            y_new[1, c, i] = v
            comp[0, c, i] = cx
            comp[1, c, i] = cv


@njit(cache=True, error_model="numpy")
def _advance(
    n_max, y, y_new, comp, comp_new, a0, at, xs, b, g, e, csb, b_last, e_last,
    ctl, ist, gm, eps2, gvec, hh, rr, cc, dd, shift, xe, ve, xd, vd, fixed, prs23, by_increment,
    bb, sx, sv,
    est, m,
):  # fmt: skip
    """Up to n_max accepted steps; swaps y / y_new itself (the caller's y holds the result).
    Returns the number taken; ist[STATUS] says why it stopped early."""
    taken = 0
    eps = ctl[EPSILON]
    while taken < n_max:
        t = ctl[T]
        t_end = ctl[T_END]
        if t >= t_end:
            break
        remaining = t_end - t
        dt = min(ctl[H_NEXT], ctl[MAX_STEP])
        floor = max(ctl[MIN_STEP], 4.0 * EPS * max(abs(t), abs(t_end)))
        last = (1.0 + 1e-9 if fixed else 1.01) * dt >= remaining
        if last:
            dt = remaining
        elif dt < floor:
            ist[STATUS] = FAIL_MIN_STEP
            ctl[H_NEXT] = dt
            return taken
        _predict(dt, ctl, b, e, b_last, e_last, shift)
        dt_new = _trial(
            dt, y, comp, a0, at, xs, b, g, csb, ist, gm, eps2, gvec, hh, rr, cc, dd, fixed, prs23,
            eps, by_increment, bb, sx, sv, xe, ve, ctl[INC_TOL],
        )  # fmt: skip
        if not math.isfinite(dt_new):
            ist[REJECTED] += 1
            ctl[H_NEXT] = SAFETY * dt
            if fixed or ctl[H_NEXT] < floor:
                ist[STATUS] = FAIL_NONFINITE_STEP
                return taken
            continue
        if not fixed and dt_new < SAFETY * dt:
            ist[REJECTED] += 1
            ctl[H_NEXT] = dt_new
            continue
        comp_new[:] = comp
        _finish(dt, y, y_new, comp_new, a0, b, xd, vd)
        finite = True
        for v in y_new.ravel():
            if not math.isfinite(v):
                finite = False
                break
        if not finite:
            ist[STATUS] = FAIL_NONFINITE_STATE
            return taken
        y[:] = y_new
        comp[:] = comp_new
        b_last[:] = b
        e_last[:] = e
        ctl[DT_LAST] = dt
        ist[A0_VALID] = 0
        ist[STEPS] += 1
        ist[ACCEPTED] += 1
        if est[E_TRACK] != 0.0:  # the energy statistics of every step (Stepper.note_energy)
            ke, pe = _energies(y[0], y[1], m, gm, eps2, gvec)
            est[E_KE] = ke
            est[E_PE] = pe
            dev = abs(ke + pe - est[E_0])
            if dev > est[E_DEV]:
                est[E_DEV] = dev
            scale = abs(ke) + abs(pe)
            if scale > est[E_SCALE]:
                est[E_SCALE] = scale
        taken += 1
        if last:
            ctl[T] = t_end
        elif fixed:
            ctl[T] = ctl[T0] + ist[STEPS] * dt
        else:
            ctl[T] = t + dt
        if not fixed and (not last or dt >= ctl[H_NEXT]):
            ctl[H_NEXT] = min(dt_new, dt / SAFETY)
    return taken


def force_terms(system: System) -> tuple[FloatArray, float, FloatArray]:
    """(G m (n,) or empty, eps^2, uniform g (d,)) for the compiled loop, or Unsupported."""
    from particlesim.forces.gravity import UniformGravity
    from particlesim.forces.nbody import NBodyGravity

    if system.post_step:
        raise Unsupported("ias15: post-step effects (colliders) have no compiled path")
    gvec = np.zeros(system.d)
    gm = np.zeros(0)
    eps2: float | None = None
    for f in system.forces:
        if isinstance(f, UniformGravity) and f.idx is None:
            gvec += f.g
        elif isinstance(f, NBodyGravity) and (
            f.kernel.receivers is None and f.kernel.sources is None
        ):
            if eps2 is not None and f.eps2 != eps2:
                raise Unsupported("ias15: nbody forces with different softenings")
            eps2 = f.eps2
            gm = (gm if gm.size else np.zeros(system.n)) + f.G * system.m
        else:
            raise Unsupported(
                f"ias15: the compiled loop runs nbody (all particles) and uniform gravity only, "
                f"not {getattr(f, 'kind', type(f).__name__)!r}"
            )
    return np.ascontiguousarray(gm), float(eps2 or 0.0), gvec


class CompiledGaussRadauStepper(GaussRadauStepper):
    """:class:`GaussRadauStepper` whose ``advance`` runs :func:`_advance` (see the module)."""

    compiled = True

    def __init__(self, system: System, y0: FloatArray, t0: float, t_end: float, h: float,
                 epsilon: float = 1e-9, min_step: float | None = None,
                 max_step: float | None = None, step_control: StepControl = "prs23",
                 corrector: Corrector = "increment"):  # fmt: skip
        self.gm, self.eps2, self.gvec = force_terms(system)  # Unsupported before any work
        super().__init__(
            system, y0, t0, t_end, h, epsilon, min_step, max_step, step_control, corrector
        )
        duration = self.t_end - self.t0
        self.ctl = np.array(
            [
                self.t,
                self.t0,
                self.t_end,
                self.h,
                0.0,
                DEFAULT_MIN_STEP_FRACTION * duration if min_step is None else float(min_step),
                self.max_step,
                self.epsilon,
                self.increment_tol,
            ]
        )
        self.ist = np.zeros(8, dtype=np.int64)
        self.comp_new = np.zeros_like(self.comp)
        self.sx, self.sv = np.zeros(system.n), np.zeros(system.n)
        self.est = np.zeros(6)
        self._tables = (H, RR, C, D, SHIFT, X_END, V_END, X_DIV, V_DIV)
        self._run(0)  # compile (or load the cache) now, not in the first timed advance

    def _run(self, n: int) -> int:
        ist = self.ist
        before = int(ist[EVALS])
        taken = _advance(
            n, self.y, self.y_new, self.comp, self.comp_new, self.a0, self.at, self.xs, self.b,
            self.g, self.e, self.csb, self.b_last, self.e_last, self.ctl, ist, self.gm, self.eps2,
            self.gvec, *self._tables, self.fixed, self.step_control == "prs23", self.by_increment,
            self.b_before, self.sx, self.sv, self.est, self.system.m,
        )  # fmt: skip
        self.system.evaluations += int(ist[EVALS]) - before
        if self.est[E_TRACK] != 0.0:  # no dissipation here: the balance is the deviation
            est = self.est
            self.energy_now = (float(est[E_KE]), float(est[E_PE]))
            self.energy_max_deviation = float(est[E_DEV])
            self.energy_max_balance_deviation = float(est[E_DEV])
            self.energy_max_scale = float(est[E_SCALE])
        return int(taken)

    def energies(self) -> tuple[float, float]:
        ke, pe = _energies(*split_rows(self.y), self.system.m, self.gm, self.eps2, self.gvec)
        return float(ke), float(pe)

    def start_energy_tracking(self) -> tuple[float, float]:
        ke, pe = super().start_energy_tracking()
        self.est[:] = (1.0, self.energy_e0, 0.0, self.energy_max_scale, ke, pe)
        return ke, pe

    def invalidate(self) -> None:
        super().invalidate()
        if hasattr(self, "ist"):
            self.ist[A0_VALID] = 0
            self.ctl[DT_LAST] = 0.0

    def advance(self, n: int) -> None:
        if self.done:
            return
        self._run(n)
        ist, ctl = self.ist, self.ctl
        self.t = float(ctl[T])
        self.h = float(ctl[H_NEXT])
        self.dt_last = float(ctl[DT_LAST])
        self.steps = int(ist[STEPS])
        self.stats = {
            "accepted": int(ist[ACCEPTED]),
            "rejected": int(ist[REJECTED]),
            "iterations": int(ist[ITERATIONS]),
            "unconverged": int(ist[UNCONVERGED]),
        }
        status = int(ist[STATUS])
        if status == FAIL_MIN_STEP:
            self._fail(self.h, nonfinite=False)
        elif status == FAIL_NONFINITE_STEP:
            if self.fixed:
                self.failure = Failure(self.steps + 1, self.t, first_bad(self.b))
            else:
                self._fail(self.h, nonfinite=True)
        elif status == FAIL_NONFINITE_STATE:
            self.failure = Failure(self.steps + 1, self.t, first_bad(self.y_new))


def compiled_gauss_radau(
    system: System, y0: FloatArray, t0: float, t_end: float, h: float, options: dict[str, Any]
) -> CompiledGaussRadauStepper:
    """The compiled IAS15 stepper for this scene (same options as the registry's ``make``),
    or :class:`Unsupported`."""
    known = {"epsilon", "min_step", "max_step", "step_control", "corrector"}
    extra = sorted(set(options) - known)
    if extra:
        raise Unsupported(f"ias15: options {', '.join(extra)} have no compiled path")
    return CompiledGaussRadauStepper(system, y0, t0, t_end, h, **options)
