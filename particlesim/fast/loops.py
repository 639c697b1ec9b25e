"""Compiled fixed-step loops: N steps per call, with the finite-state check after every step.

* :func:`rk_steps`: any explicit Runge–Kutta tableau, given as float arrays ``A`` (s, s), ``b``
  (s,), ``c`` (s,): one generic compiled stepper for every method. When all forces act on each
  particle alone (``block < n``), each step is computed block by block: the stage vectors of a
  block of ``block`` particles stay in cache and only y is read and the new state written, which
  is what lets a field-force RK4 step run near the memory-bandwidth limit. Otherwise ``block = n``
  and the stages run over the whole state.
* :func:`split_steps`: drift/kick splitting methods (``kinds``: 0 drift, 1 kick; ``coefs``) with
  the acceleration cache of the numpy :class:`~particlesim.solvers.symplectic.SplittingStepper`.

Both mirror the numpy steppers' arithmetic (same operations in the same order for the state
updates) and write each step from ``y`` into ``out``, then swap the two: on a non-finite step
they stop with ``y`` still holding the last finite state and ``out`` the failed one.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from particlesim.fast.kernels import accelerations, nonfinite, sumsq


@njit(cache=True, error_model="numpy")
def combine(dst, base, K, col, idx, cf, cnt, hk):  # pragma: no cover - compiled
    """dst = base + sum_t (hk cf[t]) K[idx[t], col:col+len(dst)], summed left to right.

    The numpy stepper's ``_combine`` (copy, then one axpy per nonzero coefficient) in as few
    sweeps as possible: up to four terms are fused into one stride-1 loop (same association,
    so the same rounding), further terms are added one sweep each.
    """
    nb = dst.shape[0]
    if cnt == 0:
        dst[:] = base
        return
    r0 = K[idx[0], col : col + nb]
    c0 = hk * cf[0]
    if cnt == 1:
        for p in range(nb):
            dst[p] = base[p] + c0 * r0[p]
        return
    r1 = K[idx[1], col : col + nb]
    c1 = hk * cf[1]
    if cnt == 2:
        for p in range(nb):
            dst[p] = base[p] + c0 * r0[p] + c1 * r1[p]
        return
    r2 = K[idx[2], col : col + nb]
    c2 = hk * cf[2]
    if cnt == 3:
        for p in range(nb):
            dst[p] = base[p] + c0 * r0[p] + c1 * r1[p] + c2 * r2[p]
        return
    r3 = K[idx[3], col : col + nb]
    c3 = hk * cf[3]
    for p in range(nb):
        dst[p] = base[p] + c0 * r0[p] + c1 * r1[p] + c2 * r2[p] + c3 * r3[p]
    for t in range(4, cnt):
        rt = K[idx[t], col : col + nb]
        ct = hk * cf[t]
        for p in range(nb):
            dst[p] += ct * rt[p]


@njit(cache=True, error_model="numpy")
def rk_steps(
    y,
    out,
    K,
    xs,
    a_idx,
    a_cf,
    a_cnt,
    b_idx,
    b_cf,
    b_cnt,
    h,
    h_last,
    k0,
    k1,
    n_steps,
    m,
    inv_m,
    prog,
    block,
):  # pragma: no cover - compiled
    """Steps k0 .. k1-1 (0-based; step n_steps-1 has length h_last) of an explicit RK method.

    y, out: (2, d, n) states. The tableau comes as its nonzero coefficients: stage i uses
    ``a_cnt[i]`` terms ``a_cf[i, t]`` on stages ``a_idx[i, t]``; the update ``b_cnt`` terms
    ``b_cf[t]`` on stages ``b_idx[t]``. Workspaces, per block of nb <= block particles: K (s,
    2 d block) holds each stage's derivative [v_i, a_i] as a contiguous (2, d, nb) block (its
    velocity half *is* the stage state's velocity, so it is written there directly), xs (d block,)
    the stage positions. Returns (steps taken, failed): after an even number of taken steps the
    latest finite state is in ``y``, after an odd number in ``out`` (the buffers are swapped
    after every good step); when failed, the failing step's state is in the other buffer.
    """
    s = a_cnt.shape[0]
    d = y.shape[1]
    n = y.shape[2]
    done = 0
    work = 0.0
    P = np.zeros(s)
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        bad = False
        P[:] = 0.0
        for b0 in range(0, n, block):
            nb = min(block, n - b0)
            half = d * nb
            x_stage = xs[:half].reshape((d, nb))
            for i in range(s):
                # stage state y + sum_j (h a_ij) K_j: positions into xs, velocities into K_i[0]
                for cc in range(d):
                    combine(
                        xs[cc * nb : (cc + 1) * nb],
                        y[0, cc, b0 : b0 + nb],
                        K,
                        cc * nb,
                        a_idx[i],
                        a_cf[i],
                        a_cnt[i],
                        hk,
                    )
                    combine(
                        K[i, cc * nb : (cc + 1) * nb],
                        y[1, cc, b0 : b0 + nb],
                        K,
                        (d + cc) * nb,
                        a_idx[i],
                        a_cf[i],
                        a_cnt[i],
                        hk,
                    )
                P[i] += accelerations(
                    x_stage,
                    K[i, :half].reshape((d, nb)),
                    m,
                    inv_m,
                    b0,
                    nb,
                    prog,
                    K[i, half : 2 * half].reshape((d, nb)),
                )
            # new state y + sum_i (h b_i) K_i, straight into out, then checked while in cache
            for q in range(2):
                for cc in range(d):
                    row = out[q, cc, b0 : b0 + nb]
                    combine(
                        row, y[q, cc, b0 : b0 + nb], K, (q * d + cc) * nb, b_idx, b_cf, b_cnt, hk
                    )
                    if nonfinite(row):
                        bad = True
        if bad:
            return done, True, work
        work += step_work(P, b_idx, b_cf, b_cnt, hk)
        y, out = out, y
        done += 1
    return done, False, work


@njit(cache=True, error_model="numpy")
def step_work(P, b_idx, b_cf, b_cnt, hk):  # pragma: no cover - compiled
    """Energy the non-conservative forces removed in a step: -h sum_j b_j P_j, the method's own
    quadrature of the stage powers P (as ExplicitRKStepper._dissipated_in_step)."""
    z = 0.0
    for t in range(b_cnt):
        z += b_cf[t] * P[b_idx[t]]
    return -hk * z


@njit(cache=True, error_model="numpy")
def split_steps(
    y, out, acc, acc_valid, kinds, coefs, h, h_last, k0, k1, n_steps, m, inv_m, prog
):  # pragma: no cover - compiled
    """Steps k0 .. k1-1 of a drift (kind 0) / kick (kind 1) splitting method.

    acc (d, n) caches a(x) for the positions of ``y`` when ``acc_valid``. Returns (steps taken,
    failed, force evaluations, acc_valid), with the buffer convention of :func:`rk_steps`.
    """
    n = y.shape[2]
    d = y.shape[1]
    done = 0
    evals = 0
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        out[:, :, :] = y
        x = out[0]
        v = out[1]
        xf = x.reshape(-1)
        vf = v.reshape(-1)
        af = acc.reshape(-1)
        valid = acc_valid
        for o in range(kinds.shape[0]):
            ch = coefs[o] * hk
            if kinds[o] == 0:
                for e in range(d * n):
                    xf[e] += ch * vf[e]
                valid = False
            else:
                if not valid:
                    accelerations(x, v, m, inv_m, 0, n, prog, acc)
                    evals += 1
                    valid = True
                for e in range(d * n):
                    vf[e] += ch * af[e]
        if nonfinite(out.reshape(-1)):
            return done, True, evals, valid
        acc_valid = valid
        y, out = out, y
        done += 1
    return done, False, evals, acc_valid


@njit(cache=True, error_model="numpy")
def _terms(dst, do, base, bo, K, col, j, cf, t0, hk, nb):  # pragma: no cover - compiled
    """dst[do+p] = base[bo+p] + sum of the four terms (hk cf[t]) K[j[t], col+p], t = t0..t0+3,
    left to right (padding terms point at K's zero row with coefficient 0 and change nothing)."""
    # views, so that every index below is the bare loop counter: numba then knows it is not
    # negative (no wrap-around select) and LLVM vectorizes the loop
    out = dst[do : do + nb]
    src = base[bo : bo + nb]
    r0 = K[j[t0], col : col + nb]
    r1 = K[j[t0 + 1], col : col + nb]
    r2 = K[j[t0 + 2], col : col + nb]
    r3 = K[j[t0 + 3], col : col + nb]
    c0, c1, c2, c3 = hk * cf[t0], hk * cf[t0 + 1], hk * cf[t0 + 2], hk * cf[t0 + 3]
    for p in range(nb):
        out[p] = src[p] + c0 * r0[p] + c1 * r1[p] + c2 * r2[p] + c3 * r3[p]


@njit(cache=True, error_model="numpy")
def _combine_rows(dst, do, base, bo, K, col, j, cf, cnt, hk, nb):  # pragma: no cover - compiled
    """dst = base + sum_t (hk cf[t]) K[j[t]] over one row segment, in sweeps of four terms."""
    _terms(dst, do, base, bo, K, col, j, cf, 0, hk, nb)
    for t0 in range(4, cnt, 4):
        _terms(dst, do, dst, do, K, col, j, cf, t0, hk, nb)


@njit(cache=True, error_model="numpy")
def _field_stage(
    vi, ai, bx, bv, K, j, cf, t0, cnt, hk, mb, ib, gc, kc, stiff, damp, block
):  # pragma: no cover - compiled
    """One stage of one coordinate row block, fused into a single sweep: the stage state
    x = bx + sum_t (hk cf[t]) K[j[t], x-part], v likewise from the v-parts, for the (at most
    four) terms t0 .. cnt-1, then vi = v and ai = F_c(x, v)/m. x itself is never stored."""
    nb = vi.shape[0]
    nt = cnt - t0
    if nt <= 0:
        for p in range(nb):
            v = bv[p]
            vi[p] = v
            ai[p] = (gc * mb[p] + kc - stiff * bx[p] - damp * v) * ib[p]
        return
    x0 = K[j[t0], :nb]
    v0 = K[j[t0], block : block + nb]
    c0 = hk * cf[t0]
    if nt == 1:
        for p in range(nb):
            x = bx[p] + c0 * x0[p]
            v = bv[p] + c0 * v0[p]
            vi[p] = v
            ai[p] = (gc * mb[p] + kc - stiff * x - damp * v) * ib[p]
        return
    x1 = K[j[t0 + 1], :nb]
    v1 = K[j[t0 + 1], block : block + nb]
    c1 = hk * cf[t0 + 1]
    if nt == 2:
        for p in range(nb):
            x = bx[p] + c0 * x0[p] + c1 * x1[p]
            v = bv[p] + c0 * v0[p] + c1 * v1[p]
            vi[p] = v
            ai[p] = (gc * mb[p] + kc - stiff * x - damp * v) * ib[p]
        return
    x2 = K[j[t0 + 2], :nb]
    v2 = K[j[t0 + 2], block : block + nb]
    c2 = hk * cf[t0 + 2]
    if nt == 3:
        for p in range(nb):
            x = bx[p] + c0 * x0[p] + c1 * x1[p] + c2 * x2[p]
            v = bv[p] + c0 * v0[p] + c1 * v1[p] + c2 * v2[p]
            vi[p] = v
            ai[p] = (gc * mb[p] + kc - stiff * x - damp * v) * ib[p]
        return
    x3 = K[j[t0 + 3], :nb]
    v3 = K[j[t0 + 3], block : block + nb]
    c3 = hk * cf[t0 + 3]
    for p in range(nb):
        x = bx[p] + c0 * x0[p] + c1 * x1[p] + c2 * x2[p] + c3 * x3[p]
        v = bv[p] + c0 * v0[p] + c1 * v1[p] + c2 * v2[p] + c3 * v3[p]
        vi[p] = v
        ai[p] = (gc * mb[p] + kc - stiff * x - damp * v) * ib[p]


@njit(cache=True, error_model="numpy")
def _sum_terms(dst, base, K, col, j, cf, t0, t1, hk):  # pragma: no cover - compiled
    """dst = base + sum_{t0 <= t < t1} (hk cf[t]) K[j[t], col:], left to right, sweeps of <= 4."""
    nb = dst.shape[0]
    src = base
    for ta in range(t0, t1, 4):
        nt = min(4, t1 - ta)
        r0 = K[j[ta], col : col + nb]
        c0 = hk * cf[ta]
        r1 = K[j[ta + 1 if nt > 1 else ta], col : col + nb]
        c1 = hk * cf[ta + 1] if nt > 1 else 0.0
        r2 = K[j[ta + 2 if nt > 2 else ta], col : col + nb]
        c2 = hk * cf[ta + 2] if nt > 2 else 0.0
        r3 = K[j[ta + 3 if nt > 3 else ta], col : col + nb]
        c3 = hk * cf[ta + 3] if nt > 3 else 0.0
        if nt == 1:
            for p in range(nb):
                dst[p] = src[p] + c0 * r0[p]
        elif nt == 2:
            for p in range(nb):
                dst[p] = src[p] + c0 * r0[p] + c1 * r1[p]
        elif nt == 3:
            for p in range(nb):
                dst[p] = src[p] + c0 * r0[p] + c1 * r1[p] + c2 * r2[p]
        else:
            for p in range(nb):
                dst[p] = src[p] + c0 * r0[p] + c1 * r1[p] + c2 * r2[p] + c3 * r3[p]
        src = dst
    if t1 <= t0:
        dst[:] = base


@njit(cache=True, error_model="numpy")
def rk_field_steps(
    y,
    out,
    K,
    xs,
    a_idx,
    a_cf,
    a_cnt,
    b_idx,
    b_cf,
    b_cnt,
    h,
    h_last,
    k0,
    k1,
    n_steps,
    m,
    inv_m,
    g,
    kp,
    damp,
    stiff,
    block,
):  # pragma: no cover - compiled
    """The fused field-force kernel: RK steps for forces that act on each coordinate of each
    particle alone, F_c = m g_c + kp_c - stiff x_c - damp v_c (uniform fields, linear drag,
    anchors of rest length 0 on every particle, summed).

    The coordinates and the particles are then independent, so each step runs coordinate row by
    coordinate row and block by block with the s stage derivatives of one row block in cache
    (K: (s, 2 block): [dx/dt | dv/dt] of each stage); each stage is one sweep (stage state and
    force fused, terms beyond the last four summed first into xs: (2 block,)), and memory sees
    one read of y and m and one write of the new state per step. Coefficients and return
    convention as in :func:`rk_steps`.
    """
    s = a_cnt.shape[0]
    d = y.shape[1]
    n = y.shape[2]
    yf = y.reshape(-1)
    of = out.reshape(-1)
    done = 0
    work = 0.0
    P = np.zeros(s)
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        bad = False
        P[:] = 0.0
        for b0 in range(0, n, block):
            nb = min(block, n - b0)
            mb = m[b0 : b0 + nb]
            ib = inv_m[b0 : b0 + nb]
            sx = xs[:nb]
            sv = xs[block : block + nb]
            for c in range(d):
                yx = yf[c * n + b0 : c * n + b0 + nb]
                yv = yf[(d + c) * n + b0 : (d + c) * n + b0 + nb]
                gc = g[c]
                kc = kp[c]
                for i in range(s):
                    cnt = a_cnt[i]
                    bx, bv, t0 = yx, yv, 0
                    if cnt > 4:  # all but the last four terms first, in order
                        _sum_terms(sx, yx, K, 0, a_idx[i], a_cf[i], 0, cnt - 4, hk)
                        _sum_terms(sv, yv, K, block, a_idx[i], a_cf[i], 0, cnt - 4, hk)
                        bx, bv, t0 = sx, sv, cnt - 4
                    _field_stage(
                        K[i, :nb],
                        K[i, block : block + nb],
                        bx,
                        bv,
                        K,
                        a_idx[i],
                        a_cf[i],
                        t0,
                        cnt,
                        hk,
                        mb,
                        ib,
                        gc,
                        kc,
                        stiff,
                        damp,
                        block,
                    )
                    if damp != 0.0:  # the damping's power, -damp |v|^2, for the energy balance
                        P[i] -= damp * sumsq(K[i : i + 1, :nb], nb)
                ox = of[c * n + b0 : c * n + b0 + nb]
                ov = of[(d + c) * n + b0 : (d + c) * n + b0 + nb]
                _sum_terms(ox, yx, K, 0, b_idx, b_cf, 0, b_cnt, hk)
                _sum_terms(ov, yv, K, block, b_idx, b_cf, 0, b_cnt, hk)
                if nonfinite(ox) or nonfinite(ov):
                    bad = True
        if bad:
            return done, True, work
        work += step_work(P, b_idx, b_cf, b_cnt, hk)
        y, out = out, y
        yf, of = of, yf
        done += 1
    return done, False, work
