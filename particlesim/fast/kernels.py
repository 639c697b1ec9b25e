"""numba kernels: the forces on the coordinate-major (d, n) layout, summed into accelerations.

Each kernel is the compiled twin of a numpy reference in :mod:`particlesim.forces` (same
formulae, same order of operations where it matters, so results agree to round-off; the tests
compare them on random inputs). Arrays are C-contiguous float64; ``x``, ``v`` and ``out`` are
(d, B) arrays of which the first ``nb`` columns are particles ``off .. off + nb - 1`` (a block of
the state for the fused field-force kernel, or the whole state with off = 0, nb = n).

Compiled code is cached on disk (``cache=True``): the first run compiles (a few seconds, see
benchmarks/README.md), later runs load it. All compiled code lives in this one file on purpose:
numba invalidates a cached function when *its own* source file changes, not when a function it
calls (in another file) does, so splitting the kernels across files could run stale code.

The fixed-step loops (below the force kernels) take N steps per call, with the finite-state
check after every step:

* :func:`rk_steps_direct` (one block holding the whole state), :func:`rk_steps` (blocks of
  particles, when every force acts on each particle alone) and :func:`rk_field_steps` (the fused
  field-force kernel): any explicit Runge–Kutta tableau, given as its nonzero coefficients in
  arrays, so one generic compiled stepper runs every method;
* :func:`split_steps`: drift/kick splitting methods (``kinds``: 0 drift, 1 kick; ``coefs``) with
  the acceleration cache of the numpy :class:`~particlesim.solvers.symplectic.SplittingStepper`.

They compute what the numpy steppers compute (the stage states as y + sum_j (h a_ij) k_j added
left to right, the update as y + sum_i (h b_i) k_i, which the numpy stepper forms as y + delta:
the two agree to round-off) and write each step from ``y`` into ``out``, then swap the two: on a non-finite step they stop
with ``y`` still holding the last finite state and ``out`` the failed one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# error_model="numpy": float division by zero gives inf/nan as in numpy (no Python exception,
# no zero checks in the inner loops). Reassociation lets LLVM vectorize the n-body sums over j
# (SIMD lanes add partial sums); no "nnan"/"ninf" flags, so non-finite values propagate exactly
# as in numpy.
_REDUCE = {"reassoc", "contract"}
SMALL_N = 16  # up to this many bodies the n-body kernel runs plain scalar loops


@njit(cache=True, error_model="numpy", fastmath=_REDUCE)
def _nbody_row3(x0, x1, x2, gm, eps2, i, lo, hi):  # pragma: no cover - compiled
    xi, yi, zi = x0[i], x1[i], x2[i]
    ax = 0.0
    ay = 0.0
    az = 0.0
    for j in range(lo, hi):
        dx = x0[j] - xi
        dy = x1[j] - yi
        dz = x2[j] - zi
        r2 = dx * dx + dy * dy + dz * dz + eps2
        w = gm[j] / (r2 * math.sqrt(r2))
        ax += w * dx
        ay += w * dy
        az += w * dz
    return ax, ay, az


@njit(cache=True, error_model="numpy", fastmath=_REDUCE)
def _nbody_row2(x0, x1, gm, eps2, i, lo, hi):  # pragma: no cover - compiled
    xi, yi = x0[i], x1[i]
    ax = 0.0
    ay = 0.0
    for j in range(lo, hi):
        dx = x0[j] - xi
        dy = x1[j] - yi
        r2 = dx * dx + dy * dy + eps2
        w = gm[j] / (r2 * math.sqrt(r2))
        ax += w * dx
        ay += w * dy
    return ax, ay


@njit(cache=True, error_model="numpy", fastmath=_REDUCE)
def _nbody_row1(x0, gm, eps2, i, lo, hi):  # pragma: no cover - compiled
    xi = x0[i]
    ax = 0.0
    for j in range(lo, hi):
        dx = x0[j] - xi
        r2 = dx * dx + eps2
        w = gm[j] / (r2 * math.sqrt(r2))
        ax += w * dx
    return ax


@njit(cache=True, error_model="numpy")
def nbody_accelerations(x, gm, eps2, acc):  # pragma: no cover - compiled
    """acc (d, n) += sum_{j != i} gm_j (x_j - x_i) / (|x_j - x_i|^2 + eps2)^(3/2).

    x (d, n) positions, gm (n,) = G m_j. The full i-j double loop (no Newton's-third-law
    halving) so the inner loop over j is a branch-free SIMD reduction over contiguous rows; j = i
    is excluded by splitting the loop, not by a mask, so coincident distinct particles give the
    same inf/nan as the reference. Memory: O(1) beyond the arrays.
    """
    d, n = x.shape
    if n <= SMALL_N:  # a few bodies: plain loops, no views or row calls (their cost dominates)
        for i in range(n):
            for j in range(n):
                if j != i:
                    r2 = 0.0
                    for c in range(d):
                        dx = x[c, j] - x[c, i]
                        r2 += dx * dx
                    r2 += eps2
                    w = gm[j] / (r2 * math.sqrt(r2))
                    for c in range(d):
                        acc[c, i] += w * (x[c, j] - x[c, i])
        return
    if d == 3:
        x0, x1, x2 = x[0], x[1], x[2]
        for i in range(n):
            a0, a1, a2 = _nbody_row3(x0, x1, x2, gm, eps2, i, 0, i)
            b0, b1, b2 = _nbody_row3(x0, x1, x2, gm, eps2, i, i + 1, n)
            acc[0, i] += a0 + b0
            acc[1, i] += a1 + b1
            acc[2, i] += a2 + b2
    elif d == 2:
        x0, x1 = x[0], x[1]
        for i in range(n):
            a0, a1 = _nbody_row2(x0, x1, gm, eps2, i, 0, i)
            b0, b1 = _nbody_row2(x0, x1, gm, eps2, i, i + 1, n)
            acc[0, i] += a0 + b0
            acc[1, i] += a1 + b1
    else:
        x0 = x[0]
        for i in range(n):
            acc[0, i] += _nbody_row1(x0, gm, eps2, i, 0, i) + _nbody_row1(x0, gm, eps2, i, i + 1, n)


@njit(cache=True, error_model="numpy")
def accelerations(x, v, m, inv_m, off, nb, prog, out):  # pragma: no cover - compiled
    """out[:, :nb] = F/m for particles off .. off+nb-1, F the sum of the program's forces;
    returns the power (W) of their non-conservative parts (drag, damping) over these particles,
    as ``System.power``.

    x, v, out: (d, B) with nb <= B valid columns; m, inv_m: (n,) masses and their inverses.
    Coupled forces (listed-particle anchors, springs, n-body) need the whole state: off = 0 and
    nb = n (the caller guarantees it: see ForceProgram.local).
    """
    (
        g,
        drag,
        an_pt,
        an_k,
        an_c,
        an_r,
        ai_p,
        ai_pt,
        ai_k,
        ai_c,
        ai_r,
        sp_i,
        sp_j,
        sp_k,
        sp_c,
        sp_r,
        nb_gm,
        nb_eps2,
    ) = prog
    # small per-kind functions, each called only when its force is listed: the dispatcher
    # itself stays small enough for LLVM to inline into the stepping loops
    alone = not (an_k.shape[0] or ai_p.shape[0] or sp_i.shape[0])
    power = _fields(x, v, m, inv_m, off, nb, g, drag, alone, out)
    if an_k.shape[0]:
        power += _anchors_all(x, v, nb, an_pt, an_k, an_c, an_r, out)
    if ai_p.shape[0]:
        power += _anchors_listed(x, v, ai_p, ai_pt, ai_k, ai_c, ai_r, out)
    if sp_i.shape[0]:
        power += _springs(x, v, sp_i, sp_j, sp_k, sp_c, sp_r, out)
    if not alone:
        _divide(inv_m, off, nb, out)
    for q in range(nb_eps2.shape[0]):
        nbody_accelerations(x, nb_gm[q], nb_eps2[q], out)
    return power


@njit(cache=True, error_model="numpy")
def _fields(x, v, m, inv_m, off, nb, g, drag, alone, out):  # pragma: no cover - compiled
    """out = m g - drag v (uniform fields, linear drag), divided by m at once when ``alone``
    (nothing else is added before the division). Returns the drag power."""
    d = x.shape[0]
    for c in range(d):
        gc = g[c]
        if alone:
            for p in range(nb):
                out[c, p] = (gc * m[off + p] - drag * v[c, p]) * inv_m[off + p]
        else:
            for p in range(nb):
                out[c, p] = gc * m[off + p] - drag * v[c, p]
    return -drag * sumsq(v, nb) if drag != 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def _divide(inv_m, off, nb, out):  # pragma: no cover - compiled
    for c in range(out.shape[0]):
        for p in range(nb):
            out[c, p] *= inv_m[off + p]


@njit(cache=True, error_model="numpy")
def _anchors_all(x, v, nb, an_pt, an_k, an_c, an_r, out):  # pragma: no cover - compiled
    """Anchors on every particle: F += -k (|l| - r) l/|l| - c v, l = x - point; their power."""
    d = x.shape[0]
    power = 0.0
    for a in range(an_k.shape[0]):
        k = an_k[a]
        ca = an_c[a]
        r = an_r[a]
        if ca != 0.0:
            power -= ca * sumsq(v, nb)
        if r == 0.0:
            for c in range(d):
                pc = an_pt[a, c]
                for p in range(nb):
                    out[c, p] += -k * (x[c, p] - pc) - ca * v[c, p]
        else:
            for p in range(nb):
                s2 = 0.0
                for c in range(d):
                    lc = x[c, p] - an_pt[a, c]
                    s2 += lc * lc
                dist = math.sqrt(s2)
                q = (dist - r) / (dist if dist > 0 else 1.0)
                for c in range(d):
                    f = -k * ((x[c, p] - an_pt[a, c]) * q)
                    if ca != 0.0:
                        f -= ca * v[c, p]
                    out[c, p] += f
    return power


@njit(cache=True, error_model="numpy")
def _anchors_listed(x, v, ai_p, ai_pt, ai_k, ai_c, ai_r, out):  # pragma: no cover - compiled
    """Anchors on listed particles (one entry per particle and anchor); their damping power."""
    d = x.shape[0]
    power = 0.0
    for e in range(ai_p.shape[0]):
        p = ai_p[e]
        k = ai_k[e]
        ca = ai_c[e]
        r = ai_r[e]
        q = 1.0
        if r != 0.0:
            s2 = 0.0
            for c in range(d):
                lc = x[c, p] - ai_pt[e, c]
                s2 += lc * lc
            dist = math.sqrt(s2)
            q = (dist - r) / (dist if dist > 0 else 1.0)
        for c in range(d):
            lc = x[c, p] - ai_pt[e, c]
            f = -k * (lc * q) if r != 0.0 else -k * lc
            if ca != 0.0:
                f -= ca * v[c, p]
                power -= ca * (v[c, p] * v[c, p])
            out[c, p] += f
    return power


@njit(cache=True, error_model="numpy")
def _springs(x, v, sp_i, sp_j, sp_k, sp_c, sp_r, out):  # pragma: no cover - compiled
    """Witkin-Baraff damped springs, pair by pair (F_i += f, F_j -= f); their damping power."""
    d = x.shape[0]
    power = 0.0
    for s in range(sp_i.shape[0]):
        i = sp_i[s]
        j = sp_j[s]
        s2 = 0.0
        for c in range(d):
            lc = x[c, i] - x[c, j]
            s2 += lc * lc
        dist = math.sqrt(s2)
        safe = dist if dist > 0 else 1.0
        mag = sp_k[s] * (dist - sp_r[s])
        if sp_c[s] != 0.0:
            dot = 0.0
            for c in range(d):
                dot += (v[c, i] - v[c, j]) * (x[c, i] - x[c, j])
            mag = mag + sp_c[s] * dot / safe
            rate = dot / safe
            power -= sp_c[s] * rate * rate
        w = -(mag / safe)
        for c in range(d):
            f = w * (x[c, i] - x[c, j])
            out[c, i] += f
            out[c, j] -= f
    return power


@njit(cache=True, error_model="numpy")
def derivative(y, m, inv_m, prog, out):  # pragma: no cover - compiled
    """s_dot = [v, F/m] for the whole packed state y (2, d, n) into out (2, d, n); returns the
    non-conservative power (W)."""
    out[0, :, :] = y[1]
    return accelerations(y[0], y[1], m, inv_m, 0, y.shape[2], prog, out[1])


@njit(cache=True, error_model="numpy", fastmath={"reassoc"})
def sumsq(v, nb):  # pragma: no cover - compiled
    """sum of v[c, p]^2 over the rows c of v (d, B) and its first nb columns."""
    z = 0.0
    for c in range(v.shape[0]):
        vc = v[c]
        for p in range(nb):
            z += vc[p] * vc[p]
    return z


@njit(cache=True, error_model="numpy", fastmath={"reassoc"})
def nonfinite(a):  # pragma: no cover - compiled
    """True when any entry of the 1-D array ``a`` is inf or nan.

    a * 0 is 0 for finite a and nan otherwise; summing those never overflows, unlike a plain sum.
    """
    z = 0.0
    for e in range(a.shape[0]):
        z += a[e] * 0.0
    return not (z == 0.0)


# -- the fixed-step loops ----------------------------------------------------------------------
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


@njit(cache=True, error_model="numpy")
def rk_steps_direct(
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
):  # pragma: no cover - compiled
    """:func:`rk_steps` for one block holding the whole state, with no array views inside the
    step (small systems: a view costs as much as the arithmetic of a few particles).

    K: (s, 2, d, n) stage derivatives, xs: (d, n) stage positions. Same coefficients, same
    order of additions, same return convention.
    """
    s = a_cnt.shape[0]
    d = y.shape[1]
    n = y.shape[2]
    done = 0
    work = 0.0
    P = np.zeros(s)
    # the program unpacked once: passing the whole tuple per evaluation copies ~1 kB
    (
        g,
        drag,
        an_pt,
        an_k,
        an_c,
        an_r,
        ai_p,
        ai_pt,
        ai_k,
        ai_c,
        ai_r,
        sp_i,
        sp_j,
        sp_k,
        sp_c,
        sp_r,
        nb_gm,
        nb_eps2,
    ) = prog
    alone = not (an_k.shape[0] or ai_p.shape[0] or sp_i.shape[0])
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        for i in range(s):
            cnt = a_cnt[i]
            for cc in range(d):
                for p in range(n):
                    xv = y[0, cc, p]
                    vv = y[1, cc, p]
                    for t in range(cnt):
                        j = a_idx[i, t]
                        coef = hk * a_cf[i, t]
                        xv += coef * K[j, 0, cc, p]
                        vv += coef * K[j, 1, cc, p]
                    xs[cc, p] = xv
                    K[i, 0, cc, p] = vv
            # accelerations(xs, K[i, 0], ...) spelled out (see kernels.accelerations)
            vi = K[i, 0]
            ai = K[i, 1]
            pw = _fields(xs, vi, m, inv_m, 0, n, g, drag, alone, ai)
            if an_k.shape[0]:
                pw += _anchors_all(xs, vi, n, an_pt, an_k, an_c, an_r, ai)
            if ai_p.shape[0]:
                pw += _anchors_listed(xs, vi, ai_p, ai_pt, ai_k, ai_c, ai_r, ai)
            if sp_i.shape[0]:
                pw += _springs(xs, vi, sp_i, sp_j, sp_k, sp_c, sp_r, ai)
            if not alone:
                _divide(inv_m, 0, n, ai)
            for q in range(nb_eps2.shape[0]):
                nbody_accelerations(xs, nb_gm[q], nb_eps2[q], ai)
            P[i] = pw
        z = 0.0
        for q in range(2):
            for cc in range(d):
                for p in range(n):
                    val = y[q, cc, p]
                    for t in range(b_cnt):
                        val += (hk * b_cf[t]) * K[b_idx[t], q, cc, p]
                    out[q, cc, p] = val
                    z += val * 0.0
        if not (z == 0.0):
            return done, True, work
        work += step_work(P, b_idx, b_cf, b_cnt, hk)
        y, out = out, y
        done += 1
    return done, False, work


@njit(cache=True, error_model="numpy")
def adaptive_steps(
    y,
    y_new,
    K,
    xs,
    err,
    a_idx,
    a_cf,
    a_cnt,
    c,
    b_idx,
    b_cf,
    b_cnt,
    e_idx,
    e_cf,
    e_cnt,
    e3_idx,
    e3_cf,
    e3_cnt,
    fsal,
    t,
    t_end,
    h_next,
    max_step,
    min_step,
    rtol,
    atol,
    err_old,
    rejected_last,
    k1_valid,
    P,
    n_max,
    safety,
    fac_min,
    fac_max,
    alpha,
    beta,
    k_exp,
    m,
    inv_m,
    prog,
):  # pragma: no cover - compiled
    """Up to n_max accepted steps of an embedded pair: the controller of
    :class:`particlesim.solvers.adaptive.AdaptiveRKStepper` (same formulae, same order), compiled.

    K: (s, 2, d, n) stages (K[0] = f(t, y) when k1_valid), xs: (d, n), err: (2, d, n) receives
    the scaled error of the last trial, P: (s,) stage powers. ``e3_cnt`` > 0 selects the
    combined estimator of DOP853 (:class:`~particlesim.solvers.adaptive.CombinedEstimateStepper`:
    S5 / sqrt(N (S5 + 0.01 S3)) with the second estimate's terms in e3_idx, e3_cf; err then
    holds the scaled first estimate). Returns a tuple: (accepted steps
    taken, t, next h, err_old, rejected_last, k1_valid, last accepted h (0 if none), rejections,
    evaluations, dissipated energy, swaps (parity of y <-> y_new exchanges), status (0 ok,
    1 below min_step), h at the failure, whether the failing trials were non-finite).
    """
    EPS = 2.220446049250313e-16
    s = a_cnt.shape[0]
    d = y.shape[1]
    n = y.shape[2]
    taken = 0
    rejected = 0
    evals = 0
    work = 0.0
    swaps = 0
    last_h = 0.0
    h = h_next
    # the program unpacked once: passing the whole tuple per evaluation copies ~1 kB
    (
        g, drag, an_pt, an_k, an_c, an_r, ai_p, ai_pt, ai_k, ai_c, ai_r,
        sp_i, sp_j, sp_k, sp_c, sp_r, nb_gm, nb_eps2,
    ) = prog  # fmt: skip
    alone = not (an_k.shape[0] or ai_p.shape[0] or sp_i.shape[0])
    half = d * n
    L = 2 * half
    Kf = K.reshape((s, L))  # flat views (all arrays C-contiguous)
    xsf = xs.reshape(half)
    errf = err.reshape(L)
    st = np.empty(L)
    e3f = np.empty(L)
    while taken < n_max and t < t_end:
        remaining = t_end - t
        h = min(h_next, max_step)
        last = 1.01 * h >= remaining and remaining <= max_step
        floor = max(min_step, 4 * EPS * max(abs(t), abs(t_end)))
        if last:
            h = remaining
        elif h < floor:
            return (taken, t, h_next, err_old, rejected_last, k1_valid, last_h, rejected, evals,
                    work, swaps, 1, h, False)  # fmt: skip
        # -- trial step: stage i's state into (xs, K[i, 0]), then its accelerations into K[i, 1].
        # One evaluation site, written out without the program tuple, as in rk_steps_direct.
        # The combinations run over the flat (2 d n) rows, one term at a time (the same
        # additions per element, in the same order, as the numpy stepper), so each term is one
        # short contiguous axpy rather than a strided gather per component.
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
            vi = K[i, 0]
            ai = K[i, 1]
            pw = _fields(xs, vi, m, inv_m, 0, n, g, drag, alone, ai)
            if an_k.shape[0]:
                pw += _anchors_all(xs, vi, n, an_pt, an_k, an_c, an_r, ai)
            if ai_p.shape[0]:
                pw += _anchors_listed(xs, vi, ai_p, ai_pt, ai_k, ai_c, ai_r, ai)
            if sp_i.shape[0]:
                pw += _springs(xs, vi, sp_i, sp_j, sp_k, sp_c, sp_r, ai)
            if not alone:
                _divide(inv_m, 0, n, ai)
            for q in range(nb_eps2.shape[0]):
                nbody_accelerations(xs, nb_gm[q], nb_eps2[q], ai)
            P[i] = pw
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
        # the scaled error estimate(s), summed in the same element order as the numpy stepper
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
            y, y_new = y_new, y
            swaps += 1
            if fsal:
                for q in range(2):
                    for cc in range(d):
                        for p in range(n):
                            K[0, q, cc, p] = K[s - 1, q, cc, p]
                P[0] = P[s - 1]
            else:
                k1_valid = False
            t = t_end if last else t + h
            taken += 1
            last_h = h
            fac = safety * max(norm, 1e-10) ** (-alpha) * err_old**beta
            fac = min(fac_max, max(fac_min, fac))
            if rejected_last:
                fac = min(fac, 1.0)
            err_old = max(norm, 1e-4)
            rejected_last = False
            if not last or h >= h_next:
                h_next = h * fac
        else:
            rejected += 1
            rejected_last = True
            if np.isinf(norm):
                fac = fac_min
            else:
                fac = max(fac_min, safety * norm ** (-k_exp))
            h_next = h * fac
            if h_next < max(min_step, 4 * EPS * max(abs(t), abs(t_end))):
                return (taken, t, h_next, err_old, rejected_last, k1_valid, last_h, rejected,
                        evals, work, swaps, 1, h_next, bool(np.isinf(norm)))  # fmt: skip
    return (taken, t, h_next, err_old, rejected_last, k1_valid, last_h, rejected, evals, work,
            swaps, 0, 0.0, False)  # fmt: skip
