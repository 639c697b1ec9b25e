"""Templates of the generic compiled step loops, copied into every generated kernel module.

:mod:`particlesim.fast.generate` writes, per combination of effects, a module that defines
``accel`` (one evaluation of the scene's derivative), ``post_pass`` (the post-step effects),
``nc_power`` and ``energies``, and then appends the text of this file below the ``TEMPLATE``
marker. These loops call those functions by name, so one text serves every scene; everything
above the marker only makes this file importable for linting. At run time only
:mod:`particlesim.fast.implicit_steps` imports it, for :func:`note_energy` (the energy
statistics' rule, compiled there too).

Conventions shared by every loop (the numpy steppers' contract, see solvers/base.py):

* states ``y``, ``out``: (2, d, n); a loop writes each step from ``y`` into ``out`` and swaps
  the two; on a non-finite step it stops with ``y`` holding the last finite state and ``out`` the
  failed one (after an odd number of steps taken the caller swaps its buffers);
* the post-step effects run after every (accepted) step, before the finite check;
* ``comp`` (2, d, n) is the Kahan carry of a compensated run, a (2, d, 1) dummy otherwise;
* they return the dissipated energy of the steps taken (the method's own quadrature of the
  non-conservative power) and whether a post-step effect changed the state.
"""

# ruff: noqa: F821
# mypy: ignore-errors
# fmt: off
from __future__ import annotations

import numpy as np

from particlesim.fast._lintstubs import kernel, kernel_fm  # noqa: F401 - not used at run time
from particlesim.solvers.step_control import (  # noqa: F401 - bound compiled in the modules
    accepted_factor,
    lands_on_end,
    rejected_factor,
    remembered_error,
    step_floor,
)

# TEMPLATE: everything below is copied into the generated modules.


@kernel_fm
def nonfinite(a):  # pragma: no cover - compiled
    """True when any entry of the 1-D array ``a`` is inf or nan (a * 0 is nan exactly then)."""
    z = 0.0
    for e in range(a.shape[0]):
        z += a[e] * 0.0
    return not (z == 0.0)


@kernel
def note_energy(et, ke, pe, dissipated):  # pragma: no cover - compiled
    """Fold (K, U) of the state just reached into the energy statistics ``et`` (8,): [track,
    E0, max |E - E0|, max |E + D - E0|, max |K| + |U|, K, U, D at the call's start] (the rule
    of Stepper.note_energy)."""
    e = ke + pe
    et[5] = ke
    et[6] = pe
    dev = abs(e - et[1])
    if dev > et[2]:
        et[2] = dev
    bal = abs(e + dissipated - et[1])
    if bal > et[3]:
        et[3] = bal
    sc = abs(ke) + abs(pe)
    if sc > et[4]:
        et[4] = sc


@kernel
def add_scaled(dst, src, c, carry, kahan):  # pragma: no cover - compiled
    """dst += c * src over 1-D arrays; Kahan-compensated with the carry array when ``kahan``
    (``carry`` holds minus the low parts lost so far; compiled without fastmath, which would
    reassociate the compensation away)."""
    if kahan:
        for e in range(dst.shape[0]):
            yk = c * src[e] + carry[e]
            tt = dst[e] + yk
            carry[e] = (dst[e] - tt) + yk
            dst[e] = tt
    else:
        for e in range(dst.shape[0]):
            dst[e] += c * src[e]


@kernel
def step_work(P, b_idx, b_cf, b_cnt, hk):  # pragma: no cover - compiled
    """-h sum_j b_j P_j: the method's quadrature of the stage powers P (energy removed, J)."""
    z = 0.0
    for t in range(b_cnt):
        z += b_cf[t] * P[b_idx[t]]
    return -hk * z


@kernel
def rk_steps(y, out, K, xs, a_idx, a_cf, a_cnt, b_idx, b_cf, b_cnt, h, h_last, k0, k1,
             n_steps, m, inv_m, prm, comp, et):  # pragma: no cover - compiled
    """Steps k0 .. k1-1 of an explicit RK tableau on whole stage arrays (coupled scenes).

    K: (s, 2, d, n) stage derivatives (K[i, 0] is also stage i's velocity), xs: (d, n) stage
    positions. The tableau as its nonzero coefficients: stage i uses a_cnt[i] terms a_cf[i, t]
    on stages a_idx[i, t]; the update b_cnt terms b_cf[t] on stages b_idx[t]. Stage states are
    y + sum_j (h a_ij) K_j added left to right, the update y + delta with delta = sum_j (h b_j)
    K_j, as the numpy stepper forms them. Returns (steps taken, failed, work, changed).
    """
    s = a_cnt.shape[0]
    d = y.shape[1]
    n = y.shape[2]
    kahan = comp.shape[2] == n and n > 0
    done = 0
    work = 0.0
    changed = False
    P = np.zeros(s)
    delta = np.empty(n)
    # every sum runs term after term over whole contiguous rows (loops over p innermost, which
    # LLVM vectorizes), in the same order per entry as one entry's loop over its terms
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        for i in range(s):
            cnt = a_cnt[i]
            for cc in range(d):
                xr = xs[cc]
                vr = K[i, 0, cc]
                y0r = y[0, cc]
                y1r = y[1, cc]
                for p in range(n):
                    xr[p] = y0r[p]
                    vr[p] = y1r[p]
                for t in range(cnt):
                    j = a_idx[i, t]
                    coef = hk * a_cf[i, t]
                    kx = K[j, 0, cc]
                    kv = K[j, 1, cc]
                    for p in range(n):
                        xr[p] += coef * kx[p]
                        vr[p] += coef * kv[p]
            P[i] = accel(xs, K[i, 0], m, inv_m, prm, K[i, 1])
        for q in range(2):
            for cc in range(d):
                for p in range(n):
                    delta[p] = 0.0
                for t in range(b_cnt):
                    coef = hk * b_cf[t]
                    kr = K[b_idx[t], q, cc]
                    for p in range(n):
                        delta[p] += coef * kr[p]
                yr = y[q, cc]
                orow = out[q, cc]
                if kahan:
                    cr = comp[q, cc]
                    for p in range(n):
                        yk = delta[p] + cr[p]
                        tt = yr[p] + yk
                        cr[p] = (yr[p] - tt) + yk
                        orow[p] = tt
                else:
                    for p in range(n):
                        orow[p] = yr[p] + delta[p]
        w = step_work(P, b_idx, b_cf, b_cnt, hk)
        if post_pass(y, out, hk, m, prm, comp):
            changed = True
        if nonfinite(out.reshape(-1)):
            return done, True, work, changed
        work += w
        if et[0] != 0.0:
            ke, pe = energies(out, m, prm, True)
            note_energy(et, ke, pe, et[7] + work + post_dissipated(prm))
        y, out = out, y
        done += 1
    return done, False, work, changed


@kernel
def split_steps(y, out, acc, acc_valid, kinds, coefs, h, h_last, k0, k1, n_steps, m, inv_m,
                prm, comp, track, et):  # pragma: no cover - compiled
    """Steps k0 .. k1-1 of a drift (kind 0) / kick (kind 1) splitting method.

    acc (d, n) caches a(x) for the positions of ``y`` when ``acc_valid`` (a kick right after a
    kick reuses it). ``track``: add the trapezoidal rule of the non-conservative power over each
    step to the work (as FixedStepper._dissipated_in_step). Returns (steps taken, failed, force
    evaluations, acc_valid, work, changed).
    """
    d = y.shape[1]
    n = y.shape[2]
    L = d * n
    kahan = comp.shape[2] == n and n > 0
    done = 0
    evals = 0
    work = 0.0
    changed = False
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        yf = y.reshape(-1)
        of = out.reshape(-1)
        for e in range(2 * L):  # (a plain loop: an array assignment costs seconds to compile)
            of[e] = yf[e]
        x = out[0]
        v = out[1]
        xf = x.reshape(-1)
        vf = v.reshape(-1)
        af = acc.reshape(-1)
        cx = comp[0].reshape(-1)
        cv = comp[1].reshape(-1)
        valid = acc_valid
        for o in range(kinds.shape[0]):
            ch = coefs[o] * hk
            if kinds[o] == 0:
                add_scaled(xf, vf, ch, cx, kahan)
                valid = False
            else:
                if not valid:
                    accel(x, v, m, inv_m, prm, acc)
                    evals += 1
                    valid = True
                add_scaled(vf, af, ch, cv, kahan)
        w = 0.0
        if track:
            w = -0.5 * hk * (nc_power(y[0], y[1], m, prm) + nc_power(out[0], out[1], m, prm))
        if post_pass(y, out, hk, m, prm, comp):
            valid = False
            changed = True
        if nonfinite(out.reshape(-1)):
            return done, True, evals, valid, work, changed
        work += w
        acc_valid = valid
        if et[0] != 0.0:  # the pair potentials of the last kick's evaluation, when it was here
            ke, pe = energies(out, m, prm, not valid)
            note_energy(et, ke, pe, et[7] + work + post_dissipated(prm))
        y, out = out, y
        done += 1
    return done, False, evals, acc_valid, work, changed


@kernel
def adaptive_steps(y, y_new, K, xs, err, a_idx, a_cf, a_cnt, c, b_idx, b_cf, b_cnt, e_idx,
                   e_cf, e_cnt, e3_idx, e3_cf, e3_cnt, fsal, t, t_end, h_next, max_step,
                   min_step, rtol, atol, err_old, rejected_last, k1_valid, P, n_max, safety,
                   fac_min, fac_max, alpha, beta, k_exp, m, inv_m, prm, comp, et):  # pragma: no cover
    """Up to n_max accepted steps of an embedded pair: the controller of
    :class:`particlesim.solvers.adaptive.AdaptiveRKStepper` (same formulae, same order).

    K: (s, 2, d, n) stages (K[0] = f(t, y) when k1_valid), xs: (d, n), err: (2, d, n) receives
    the scaled error of the last trial, P: (s,) stage powers. ``e3_cnt`` > 0 selects DOP853's
    combined estimator (S5 / sqrt(N (S5 + 0.01 S3))). The post-step effects run after every
    accepted step; when they change the state the FSAL stage is dropped. Returns (accepted
    steps, t, next h, err_old, rejected_last, k1_valid, last accepted h (0 if none),
    rejections, evaluations, dissipated energy, swaps (parity of y <-> y_new exchanges), status
    (0 ok, 1 below min_step), h at the failure, whether the failing trials were non-finite,
    changed).
    """
    s = a_cnt.shape[0]
    d = y.shape[1]
    n = y.shape[2]
    taken = 0
    rejected = 0
    evals = 0
    work = 0.0
    swaps = 0
    last_h = 0.0
    changed = False
    h = h_next
    half = d * n
    L = 2 * half
    Kf = K.reshape((s, L))
    xsf = xs.reshape(half)
    errf = err.reshape(L)
    st = np.empty(L)
    e3f = np.empty(L)
    while taken < n_max and t < t_end:
        remaining = t_end - t
        h = min(h_next, max_step)
        last = lands_on_end(h, remaining, max_step)
        floor = step_floor(min_step, t, t_end)
        if last:
            h = remaining
        elif h < floor:
            return (taken, t, h_next, err_old, rejected_last, k1_valid, last_h, rejected, evals,
                    work, swaps, 1, h, False, changed)
        yf = y.reshape(L)
        ynf = y_new.reshape(L)
        for i in range(0 if not k1_valid else 1, s):
            if i > 0:
                last_stage = fsal and i == s - 1
                for e_ in range(L):
                    st[e_] = yf[e_]
                cnt = b_cnt if last_stage else a_cnt[i]
                for t_ in range(cnt):
                    if last_stage:
                        j = b_idx[t_]
                        coef = h * b_cf[t_]
                    else:
                        j = a_idx[i, t_]
                        coef = h * a_cf[i, t_]
                    for e_ in range(L):
                        st[e_] += coef * Kf[j, e_]
                if last_stage:
                    for e_ in range(L):
                        ynf[e_] = st[e_]
            else:
                for e_ in range(L):
                    st[e_] = yf[e_]
            for e_ in range(half):
                xsf[e_] = st[e_]
                Kf[i, e_] = st[half + e_]
            P[i] = accel(xs, K[i, 0], m, inv_m, prm, K[i, 1])
            evals += 1
        k1_valid = True
        if not fsal:
            for e_ in range(L):
                ynf[e_] = yf[e_]
            for t_ in range(b_cnt):
                coef = h * b_cf[t_]
                j = b_idx[t_]
                for e_ in range(L):
                    ynf[e_] += coef * Kf[j, e_]
        for e_ in range(L):
            errf[e_] = 0.0
            e3f[e_] = 0.0
        for t_ in range(e_cnt):
            coef = h * e_cf[t_]
            j = e_idx[t_]
            for e_ in range(L):
                errf[e_] += coef * Kf[j, e_]
        for t_ in range(e3_cnt):
            coef = h * e3_cf[t_]
            j = e3_idx[t_]
            for e_ in range(L):
                e3f[e_] += coef * Kf[j, e_]
        acc = 0.0
        acc3 = 0.0
        for e_ in range(L):
            sc = max(abs(yf[e_]), abs(ynf[e_])) * rtol + atol
            ev = errf[e_] / sc
            errf[e_] = ev
            acc += ev * ev
            if e3_cnt:
                e3 = e3f[e_] / sc
                acc3 += e3 * e3
        if e3_cnt == 0:
            norm = np.sqrt(acc / (2 * d * n))
        elif acc == 0.0 and acc3 == 0.0:
            norm = 0.0
        else:
            norm = acc / np.sqrt((2 * d * n) * (acc + 0.01 * acc3))
        if not np.isfinite(norm):
            norm = np.inf
        if norm <= 1.0:
            z = 0.0
            for t_ in range(b_cnt):
                z += b_cf[t_] * P[b_idx[t_]]
            work -= h * z
            moved = post_pass(y, y_new, h, m, prm, comp)
            if moved:
                changed = True
            y, y_new = y_new, y
            swaps += 1
            if fsal and not moved:
                for e_ in range(L):
                    Kf[0, e_] = Kf[s - 1, e_]
                P[0] = P[s - 1]
            else:
                k1_valid = False
            if et[0] != 0.0:  # FSAL: the last stage was evaluated at y_new
                ke, pe = energies(y, m, prm, not (fsal and not moved))
                note_energy(et, ke, pe, et[7] + work + post_dissipated(prm))
            t = t_end if last else t + h
            taken += 1
            last_h = h
            fac = accepted_factor(norm, err_old, rejected_last, safety, fac_min, fac_max, alpha,
                                  beta)
            err_old = remembered_error(norm)
            rejected_last = False
            if not last or h >= h_next:
                h_next = h * fac
        else:
            rejected += 1
            rejected_last = True
            h_next = h * rejected_factor(norm, safety, fac_min, k_exp)
            if h_next < step_floor(min_step, t, t_end):
                return (taken, t, h_next, err_old, rejected_last, k1_valid, last_h, rejected,
                        evals, work, swaps, 1, h_next, bool(np.isinf(norm)), changed)
    return (taken, t, h_next, err_old, rejected_last, k1_valid, last_h, rejected, evals, work,
            swaps, 0, 0.0, False, changed)
