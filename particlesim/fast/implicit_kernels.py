"""Compiled (numba) kernels of the implicit solvers: forces, the assembled block-sparse operator
A(tau) = M - tau D - tau^2 K, block-Jacobi preconditioned conjugate gradients, and whole
backward Euler / implicit midpoint steps.

Layout (see :mod:`particlesim.fast.implicit` for how the arrays are built from a System):

* states ``x``, ``v`` and every CG vector are coordinate-major (d, n), like the state buffer;
* A is stored as one 3x3 block per particle (``diag`` (n, 3, 3): the mass, the per-particle
  Jacobians of anchors and fluids, and the two diagonal contributions of every spring) and one
  3x3 block per spring (``offd`` (P, 3, 3)): S_p = -(tau D_p + tau^2 K_p), with A_aa += S_p,
  A_bb += S_p, A_ab = A_ba = -S_p. In fewer than 3 dimensions the unused rows of a diagonal
  block are the identity, so every block inverts as a 3x3;
* pinned particles (``free`` = 0) are filtered out (Baraff & Witkin 1998, sec. 5.3): their rows
  of A are never used, their preconditioner block is 0, so every CG vector is 0 there.

Spring Jacobian (u = l/|l|, l = x_a - x_b, r the rest length; Baraff & Witkin 1998, sec. 5):
K_p = -k [(1 - r/|l|) I + (r/|l|) u u^T] - c/|l| [(u . l_dot)(I - u u^T) + u l_dot^T (I - u u^T)],
D_p = -c u u^T. ``definite``: 1 - r/|l| clamped at 0 and the damping's position derivative (the
second bracket) dropped, which makes every block symmetric negative semi-definite.

Everything is serial and in a fixed order, so results do not depend on the thread count.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


# -- forces ------------------------------------------------------------------------------
@_jit
def forces(
    x,
    v,
    f_const,
    fl_on,
    fl_k,
    fl_c,
    fl_w,
    an_i,
    an_p,
    an_k,
    an_c,
    an_r,
    sp_i,
    sp_j,
    sp_k,
    sp_c,
    sp_r,
    F,
):  # pragma: no cover - compiled
    """F (d, n) = the total force at (x, v); returns the non-conservative power (W)."""
    d, n = x.shape
    power = 0.0
    for c in range(d):
        for i in range(n):
            F[c, i] = f_const[c, i]
    # fluids: drag, quadratic drag, wind: F = -(k + c |v - w|) (v - w)
    for e in range(fl_on.shape[0]):
        for i in range(n):
            if fl_on[e, i]:
                s2 = 0.0
                for c in range(d):
                    u = v[c, i] - fl_w[e, c]
                    s2 += u * u
                coef = fl_k[e] + fl_c[e] * math.sqrt(s2)
                for c in range(d):
                    f = -coef * (v[c, i] - fl_w[e, c])
                    F[c, i] += f
                    power += f * v[c, i]
    # anchors: -k (|l| - r) l/|l| - c v
    for a in range(an_i.shape[0]):
        i = an_i[a]
        s2 = 0.0
        for c in range(d):
            l = x[c, i] - an_p[c, a]
            s2 += l * l
        dist = math.sqrt(s2)
        scale = 1.0
        if an_r[a] != 0.0:
            scale = (dist - an_r[a]) / dist if dist > 0 else 0.0
        for c in range(d):
            F[c, i] -= an_k[a] * scale * (x[c, i] - an_p[c, a]) + an_c[a] * v[c, i]
            power -= an_c[a] * v[c, i] * v[c, i]
    # springs
    for p in range(sp_i.shape[0]):
        a, b = sp_i[p], sp_j[p]
        s2 = 0.0
        rate = 0.0
        for c in range(d):
            l = x[c, a] - x[c, b]
            s2 += l * l
            rate += (v[c, a] - v[c, b]) * l
        dist = math.sqrt(s2)
        safe = dist if dist > 0 else 1.0
        rate /= safe
        mag = (sp_k[p] * (dist - sp_r[p]) + sp_c[p] * rate) / safe
        for c in range(d):
            f = -mag * (x[c, a] - x[c, b])
            F[c, a] += f
            F[c, b] -= f
        power -= sp_c[p] * rate * rate
    return power


@_jit
def nc_power(x, v, fl_on, fl_k, fl_c, fl_w, an_i, an_c, sp_i, sp_j, sp_c):  # pragma: no cover
    """Power (W) of the non-conservative forces alone at (x, v)."""
    d, n = x.shape
    power = 0.0
    for e in range(fl_on.shape[0]):
        for i in range(n):
            if fl_on[e, i]:
                s2 = 0.0
                uv = 0.0
                for c in range(d):
                    u = v[c, i] - fl_w[e, c]
                    s2 += u * u
                    uv += u * v[c, i]
                power -= (fl_k[e] + fl_c[e] * math.sqrt(s2)) * uv
    for a in range(an_i.shape[0]):
        i = an_i[a]
        for c in range(d):
            power -= an_c[a] * v[c, i] * v[c, i]
    for p in range(sp_i.shape[0]):
        if sp_c[p] != 0.0:
            a, b = sp_i[p], sp_j[p]
            s2 = 0.0
            rate = 0.0
            for c in range(d):
                l = x[c, a] - x[c, b]
                s2 += l * l
                rate += (v[c, a] - v[c, b]) * l
            dist = math.sqrt(s2)
            rate /= dist if dist > 0 else 1.0
            power -= sp_c[p] * rate * rate
    return power


@_jit
def elastic_product(x, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_r, dx, out):  # pragma: no cover
    """out (d, n) = K_el dx: the conservative stiffness alone (exact), for the numerical
    damping of backward Euler."""
    d, n = x.shape
    for c in range(d):
        for i in range(n):
            out[c, i] = 0.0
    for a in range(an_i.shape[0]):
        i = an_i[a]
        s2 = 0.0
        ud = 0.0
        for c in range(d):
            l = x[c, i] - an_p[c, a]
            s2 += l * l
            ud += l * dx[c, i]
        dist = math.sqrt(s2)
        if an_r[a] == 0.0 or dist == 0.0:
            for c in range(d):
                out[c, i] -= an_k[a] * dx[c, i]
        else:
            t = 1.0 - an_r[a] / dist
            ud /= dist
            for c in range(d):
                u = (x[c, i] - an_p[c, a]) / dist
                out[c, i] -= an_k[a] * (t * dx[c, i] + (1.0 - t) * u * ud)
    for p in range(sp_i.shape[0]):
        a, b = sp_i[p], sp_j[p]
        s2 = 0.0
        for c in range(d):
            l = x[c, a] - x[c, b]
            s2 += l * l
        dist = math.sqrt(s2)
        safe = dist if dist > 0 else 1.0
        t = 1.0 - sp_r[p] / safe
        ud = 0.0
        for c in range(d):
            ud += (x[c, a] - x[c, b]) / safe * (dx[c, a] - dx[c, b])
        for c in range(d):
            u = (x[c, a] - x[c, b]) / safe
            f = -sp_k[p] * (t * (dx[c, a] - dx[c, b]) + (1.0 - t) * u * ud)
            out[c, a] += f
            out[c, b] -= f


# -- the operator ------------------------------------------------------------------------
@_jit
def assemble(
    x,
    v,
    tau,
    definite,
    m,
    free,
    fl_on,
    fl_k,
    fl_c,
    fl_w,
    an_i,
    an_p,
    an_k,
    an_c,
    an_r,
    sp_i,
    sp_j,
    sp_k,
    sp_c,
    sp_r,
    want_k,
    kin,
    kout,
    diag,
    offd,
):  # pragma: no cover
    """The blocks of A(tau) at (x, v) into ``diag`` (n, 3, 3) and ``offd`` (P, 3, 3), and with
    ``want_k`` kout (d, n) = K kin with the same K (the right-hand side of backward Euler)."""
    d, n = x.shape
    t2 = tau * tau
    for i in range(n):
        for r in range(3):
            for s in range(3):
                diag[i, r, s] = 0.0
            diag[i, r, r] = m[i] if r < d else 1.0
        if want_k:
            for c in range(d):
                kout[c, i] = 0.0
    ub = np.zeros(3)
    ldot = np.zeros(3)
    kb = np.zeros((3, 3))
    db = np.zeros((3, 3))
    lp = np.zeros(3)
    for e in range(fl_on.shape[0]):
        for i in range(n):
            if fl_on[e, i]:
                s2 = 0.0
                for c in range(d):
                    ub[c] = v[c, i] - fl_w[e, c]
                    s2 += ub[c] * ub[c]
                speed = math.sqrt(s2)
                lin = fl_k[e] + fl_c[e] * speed
                for r in range(d):
                    diag[i, r, r] += tau * lin
                    if speed > 0:
                        for s in range(d):
                            diag[i, r, s] += tau * fl_c[e] * ub[r] * ub[s] / speed
    for a in range(an_i.shape[0]):
        i = an_i[a]
        s2 = 0.0
        for c in range(d):
            ub[c] = x[c, i] - an_p[c, a]
            s2 += ub[c] * ub[c]
        dist = math.sqrt(s2)
        t = 1.0
        if an_r[a] != 0.0 and dist > 0:
            t = 1.0 - an_r[a] / dist
            for c in range(d):
                ub[c] /= dist
        if definite and t < 0.0:
            t = 0.0
        for r in range(d):
            kx = 0.0
            for s in range(d):
                kd = -an_k[a] * ((1.0 - t) * ub[r] * ub[s] if an_r[a] != 0.0 else 0.0)
                if r == s:
                    kd -= an_k[a] * t
                if want_k:
                    kx += kd * kin[s, i]
                diag[i, r, s] -= t2 * kd
            diag[i, r, r] += tau * an_c[a]
            if want_k:
                kout[r, i] += kx
    for p in range(sp_i.shape[0]):
        a, b = sp_i[p], sp_j[p]
        if d < 3:  # the unused rows and columns of a block stay 0
            for r in range(3):
                for c in range(3):
                    offd[p, r, c] = 0.0
        s2 = 0.0
        for c in range(d):
            ub[c] = x[c, a] - x[c, b]
            ldot[c] = v[c, a] - v[c, b]
            s2 += ub[c] * ub[c]
        dist = math.sqrt(s2)
        safe = dist if dist > 0 else 1.0
        rate = 0.0
        for c in range(d):
            ub[c] /= safe
            rate += ub[c] * ldot[c]
        texact = 1.0 - sp_r[p] / safe
        t = texact
        if definite and t < 0.0:
            t = 0.0
        k, cc = sp_k[p], sp_c[p]
        # the exact K_p (for kout) and the operator's K_p (definite or exact);
        # lp = l_dot^T (I - u u^T) / |l|
        for s in range(d):
            acc = ldot[s]
            for c in range(d):
                acc -= ldot[c] * ub[c] * ub[s]
            lp[s] = acc / safe
        for r in range(d):
            for s in range(d):
                uu = ub[r] * ub[s]
                eye = 1.0 if r == s else 0.0
                ke = -k * (texact * eye + (1.0 - texact) * uu)
                kdamp = 0.0
                if cc != 0.0:
                    kdamp = -cc * (rate * (eye - uu) / safe + ub[r] * lp[s])
                ke += kdamp
                kop = ke if not definite else -k * (t * eye + (1.0 - t) * uu)
                kb[r, s] = kop
                db[r, s] = -cc * uu
                blk = -(tau * db[r, s] + t2 * kop)
                offd[p, r, s] = blk
                diag[a, r, s] += blk
                diag[b, r, s] += blk
        if want_k:
            for r in range(d):
                acc = 0.0
                for s in range(d):
                    acc += kb[r, s] * (kin[s, a] - kin[s, b])
                kout[r, a] += acc
                kout[r, b] -= acc
    # pinned particles: identity rows (never used: the vectors are filtered)
    for i in range(n):
        if free[i] == 0.0:
            for r in range(3):
                for s in range(3):
                    diag[i, r, s] = 1.0 if r == s else 0.0


@_jit
def matvec(diag, offd, sp_i, sp_j, free, p, out):  # pragma: no cover - compiled
    """out = A p for particle-major 3-vectors p, out (n, 3) (filtered: 0 on pinned ones)."""
    n = p.shape[0]
    for i in range(n):
        p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
        out[i, 0] = diag[i, 0, 0] * p0 + diag[i, 0, 1] * p1 + diag[i, 0, 2] * p2
        out[i, 1] = diag[i, 1, 0] * p0 + diag[i, 1, 1] * p1 + diag[i, 1, 2] * p2
        out[i, 2] = diag[i, 2, 0] * p0 + diag[i, 2, 1] * p1 + diag[i, 2, 2] * p2
    for q in range(sp_i.shape[0]):
        a, b = sp_i[q], sp_j[q]
        pa0, pa1, pa2 = p[a, 0], p[a, 1], p[a, 2]
        pb0, pb1, pb2 = p[b, 0], p[b, 1], p[b, 2]
        for r in range(3):
            o0, o1, o2 = offd[q, r, 0], offd[q, r, 1], offd[q, r, 2]
            out[a, r] -= o0 * pb0 + o1 * pb1 + o2 * pb2
            out[b, r] -= o0 * pa0 + o1 * pa1 + o2 * pa2
    for i in range(n):
        if free[i] == 0.0:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0


@_jit
def invert_blocks(diag, free, inv):  # pragma: no cover - compiled
    """inv[i] = diag[i]^-1 (3x3 by cofactors), 0 for pinned particles (the filter)."""
    n = diag.shape[0]
    for i in range(n):
        if free[i] == 0.0:
            for r in range(3):
                for s in range(3):
                    inv[i, r, s] = 0.0
            continue
        a = diag[i]
        c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
        c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
        c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
        det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
        g = 1.0 / det
        inv[i, 0, 0] = c00 * g
        inv[i, 1, 0] = c01 * g
        inv[i, 2, 0] = c02 * g
        inv[i, 0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * g
        inv[i, 1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * g
        inv[i, 2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * g
        inv[i, 0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * g
        inv[i, 1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * g
        inv[i, 2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * g


@_jit
def _dot(a, b):  # pragma: no cover - compiled
    d, n = a.shape
    acc = 0.0
    for c in range(d):
        for i in range(n):
            acc += a[c, i] * b[c, i]
    return acc


@_jit
def aggregate(n, sp_i, sp_j, free, size):  # pragma: no cover - compiled
    """Group the free particles that springs join into connected aggregates of about ``size``
    particles (breadth-first from the lowest unassigned index; remnants smaller than size/2
    join a neighbouring aggregate). Returns agg (n,) int64: each particle's aggregate, -1 for
    pinned particles and those without springs; and the number of aggregates."""
    deg = np.zeros(n + 1, dtype=np.int64)
    for q in range(sp_i.shape[0]):
        deg[sp_i[q] + 1] += 1
        deg[sp_j[q] + 1] += 1
    for i in range(n):
        deg[i + 1] += deg[i]
    nbr = np.empty(deg[n], dtype=np.int64)
    fill = deg[:n].copy()
    for q in range(sp_i.shape[0]):
        a, b = sp_i[q], sp_j[q]
        nbr[fill[a]] = b
        fill[a] += 1
        nbr[fill[b]] = a
        fill[b] += 1
    agg = np.full(n, -1, dtype=np.int64)
    members = np.zeros(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    count = 0
    for root in range(n):
        if agg[root] >= 0 or free[root] == 0.0 or deg[root + 1] == deg[root]:
            continue
        head, tail = 0, 1
        queue[0] = root
        agg[root] = count
        got = 1
        while head < tail and got < size:
            i = queue[head]
            head += 1
            for e in range(deg[i], deg[i + 1]):
                j = nbr[e]
                if agg[j] < 0 and free[j] != 0.0 and got < size:
                    agg[j] = count
                    queue[tail] = j
                    tail += 1
                    got += 1
        members[count] = got
        count += 1
    # merge small remnants into a neighbouring aggregate
    target = np.arange(count)
    for i in range(n):
        g = agg[i]
        if g >= 0 and 2 * members[g] < size and target[g] == g:
            for e in range(deg[i], deg[i + 1]):
                h = agg[nbr[e]]
                if h >= 0 and h != g and 2 * members[h] >= size:
                    target[g] = h
                    break
    renum = np.full(count, -1, dtype=np.int64)
    kept = 0
    for g in range(count):
        if target[g] == g:
            renum[g] = kept
            kept += 1
    for i in range(n):
        if agg[i] >= 0:
            agg[i] = renum[target[agg[i]]]
    return agg, kept


@_jit
def coarse_setup(diag, offd, sp_i, sp_j, free, agg, lc):  # pragma: no cover - compiled
    """The Galerkin coarse operator P^T A P of piecewise-constant aggregates (3 translations
    each) into ``lc`` (3G, 3G), then its Cholesky factor (lower) in place. False when the
    coarse matrix is not positive definite (the coarse correction is then skipped)."""
    m = lc.shape[0]
    for a in range(m):
        for b in range(m):
            lc[a, b] = 0.0
    for i in range(diag.shape[0]):
        g = agg[i]
        if g >= 0:
            for r in range(3):
                for c in range(3):
                    lc[3 * g + r, 3 * g + c] += diag[i, r, c]
    for q in range(sp_i.shape[0]):
        ga, gb = agg[sp_i[q]], agg[sp_j[q]]
        if ga >= 0 and gb >= 0:
            for r in range(3):
                for c in range(3):
                    lc[3 * ga + r, 3 * gb + c] -= offd[q, r, c]
                    lc[3 * gb + r, 3 * ga + c] -= offd[q, r, c]
    # symmetrize (the exact damping Jacobian is not symmetric), then Cholesky
    for a in range(m):
        for b in range(a):
            avg = 0.5 * (lc[a, b] + lc[b, a])
            lc[a, b] = avg
            lc[b, a] = avg
    for j in range(m):
        acc = lc[j, j]
        for k in range(j):
            acc -= lc[j, k] * lc[j, k]
        if not (acc > 0.0):
            return False
        piv = math.sqrt(acc)
        lc[j, j] = piv
        for i in range(j + 1, m):
            acc = lc[i, j]
            for k in range(j):
                acc -= lc[i, k] * lc[j, k]
            lc[i, j] = acc / piv
    return True


@_jit
def _coarse_solve(lc, rc):  # pragma: no cover - compiled
    """rc <- (L L^T)^-1 rc with the factor from :func:`coarse_setup`."""
    m = lc.shape[0]
    for i in range(m):
        acc = rc[i]
        for k in range(i):
            acc -= lc[i, k] * rc[k]
        rc[i] = acc / lc[i, i]
    for i in range(m - 1, -1, -1):
        acc = rc[i]
        for k in range(i + 1, m):
            acc -= lc[k, i] * rc[k]
        rc[i] = acc / lc[i, i]


@_jit
def _precondition(inv, agg, lc, coarse, r, s, rc):  # pragma: no cover - compiled
    """s = B r for the two-level additive preconditioner B = blockdiag(A)^-1 + P A_c^-1 P^T
    (just the block-Jacobi part when ``coarse`` is off); returns r . s."""
    n = r.shape[0]
    if coarse:
        for k in range(rc.shape[0]):
            rc[k] = 0.0
        for i in range(n):
            g = agg[i]
            if g >= 0:
                rc[3 * g] += r[i, 0]
                rc[3 * g + 1] += r[i, 1]
                rc[3 * g + 2] += r[i, 2]
        _coarse_solve(lc, rc)
    rs = 0.0
    for i in range(n):
        r0, r1, r2 = r[i, 0], r[i, 1], r[i, 2]
        s0 = inv[i, 0, 0] * r0 + inv[i, 0, 1] * r1 + inv[i, 0, 2] * r2
        s1 = inv[i, 1, 0] * r0 + inv[i, 1, 1] * r1 + inv[i, 1, 2] * r2
        s2 = inv[i, 2, 0] * r0 + inv[i, 2, 1] * r1 + inv[i, 2, 2] * r2
        g = agg[i]
        if coarse and g >= 0:
            s0 += rc[3 * g]
            s1 += rc[3 * g + 1]
            s2 += rc[3 * g + 2]
        s[i, 0], s[i, 1], s[i, 2] = s0, s1, s2
        rs += r0 * s0 + r1 * s1 + r2 * s2
    return rs


@_jit
def pcg(
    diag, offd, inv, agg, lc, coarse, sp_i, sp_j, free, b, tol, max_iter, z, r, s, p, ap
):  # pragma: no cover - compiled
    """Solve A z = b ((d, n) each; b filtered in place) by preconditioned CG from z = 0 (see
    :func:`_precondition`). ``r``, ``s``, ``p``, ``ap`` are (n, 3) particle-major work vectors.

    Returns (status, iterations, products): status 0 converged (|r| <= tol |b|), 1 negative
    curvature (p.Ap <= 0: A not positive definite), 2 no convergence in ``max_iter``.
    """
    d, n = b.shape
    rc = np.zeros(lc.shape[0])
    bb = 0.0
    for i in range(n):
        for c in range(3):
            r[i, c] = 0.0
        for c in range(d):
            b[c, i] *= free[i]
            z[c, i] = 0.0
            r[i, c] = b[c, i]
            bb += b[c, i] * b[c, i]
    b_norm = math.sqrt(bb)
    if b_norm == 0.0:
        return 0, 0, 0
    rs = _precondition(inv, agg, lc, coarse, r, s, rc)
    for i in range(n):
        for c in range(3):
            p[i, c] = s[i, c] * free[i]
    zz = np.zeros((n, 3))
    its = 0
    for _ in range(max_iter):
        matvec(diag, offd, sp_i, sp_j, free, p, ap)
        pap = 0.0
        for i in range(n):
            pap += p[i, 0] * ap[i, 0] + p[i, 1] * ap[i, 1] + p[i, 2] * ap[i, 2]
        if not (pap > 0.0 and math.isfinite(pap)):
            return 1, its, its + 1
        alpha = rs / pap
        rr = 0.0
        for i in range(n):
            for c in range(3):
                zz[i, c] += alpha * p[i, c]
                r[i, c] -= alpha * ap[i, c]
            rr += r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1] + r[i, 2] * r[i, 2]
        its += 1
        if math.sqrt(rr) <= tol * b_norm:
            for c in range(d):
                for i in range(n):
                    z[c, i] = zz[i, c]
            return 0, its, its
        rs_new = _precondition(inv, agg, lc, coarse, r, s, rc)
        beta = rs_new / rs
        for i in range(n):
            for c in range(3):
                p[i, c] = s[i, c] + beta * p[i, c]
        rs = rs_new
    return 2, its, its


@_jit
def solve(
    x,
    v,
    tau,
    mode,
    m,
    free,
    fl_on,
    fl_k,
    fl_c,
    fl_w,
    an_i,
    an_p,
    an_k,
    an_c,
    an_r,
    sp_i,
    sp_j,
    sp_k,
    sp_c,
    sp_r,
    b,
    tol,
    max_iter,
    diag,
    offd,
    inv,
    agg,
    lc,
    z,
    r,
    s,
    p,
    ap,
    stats,
):  # pragma: no cover - compiled
    """Solve A(tau) z = b at (x, v), A already assembled in (diag, offd) with the Jacobian of
    ``mode`` (0 auto: exact, then definite after negative curvature; 1 exact; 2 definite).

    ``stats`` (4,) int64 accumulates CG iterations [0], Jacobian products [1] and definite
    retries [2]. Returns the status of :func:`pcg`.
    """
    invert_blocks(diag, free, inv)
    coarse = lc.shape[0] > 0 and coarse_setup(diag, offd, sp_i, sp_j, free, agg, lc)
    bb = b.copy()
    status, its, prods = pcg(
        diag, offd, inv, agg, lc, coarse, sp_i, sp_j, free, b, tol, max_iter, z, r, s, p, ap
    )
    stats[0] += its
    stats[1] += prods
    if status == 1 and mode == 0:
        stats[2] += 1
        assemble(
            x,
            v,
            tau,
            True,
            m,
            free,
            fl_on,
            fl_k,
            fl_c,
            fl_w,
            an_i,
            an_p,
            an_k,
            an_c,
            an_r,
            sp_i,
            sp_j,
            sp_k,
            sp_c,
            sp_r,
            False,
            ap,
            ap,
            diag,
            offd,
        )
        invert_blocks(diag, free, inv)
        coarse = lc.shape[0] > 0 and coarse_setup(diag, offd, sp_i, sp_j, free, agg, lc)
        b[:, :] = bb
        status, its, prods = pcg(
            diag, offd, inv, agg, lc, coarse, sp_i, sp_j, free, b, tol, max_iter, z, r, s, p, ap
        )
        stats[0] += its
        stats[1] += prods
    return status


# -- whole steps -------------------------------------------------------------------------
@_jit
def _finite(y):  # pragma: no cover - compiled
    acc = 0.0
    for a in range(y.shape[0]):
        for c in range(y.shape[1]):
            for i in range(y.shape[2]):
                acc += y[a, c, i]
    return math.isfinite(acc)


@_jit
def _copy_state(src, dst):  # pragma: no cover - compiled
    for a in range(src.shape[0]):
        for c in range(src.shape[1]):
            for i in range(src.shape[2]):
                dst[a, c, i] = src[a, c, i]


@_jit
def backward_euler_steps(
    y,
    out,
    h,
    h_last,
    k0,
    n_total,
    n_steps,
    mode,
    tol,
    max_iter,
    track,
    m,
    inv_m,
    free,
    f_const,
    fl_on,
    fl_k,
    fl_c,
    fl_w,
    an_i,
    an_p,
    an_k,
    an_c,
    an_r,
    sp_i,
    sp_j,
    sp_k,
    sp_c,
    sp_r,
    agg,
    lc,
    stats,
    energy,
):  # pragma: no cover - compiled
    """Up to ``n_steps`` linearized backward Euler steps from step index k0 (``n_total`` steps
    in the run, the last of length ``h_last``), each from ``y`` into ``out`` and copied back.

    Returns (steps done, status): 0 fine, 1 a non-finite state (in ``out``), 2 negative
    curvature in the linear solve, 3 CG did not converge in ``max_iter``. ``energy`` (2,)
    accumulates the dissipated energy [0] (-h P_nc at the end state, when ``track``) and the
    numerical damping [1], 1/2 dv^T M dv - 1/2 h^2 v1^T K_el v1. ``stats`` (4,): CG iterations,
    Jacobian products, definite retries, Newton iterations (one per step).
    """
    _, d, n = y.shape
    F = np.empty((d, n))
    b = np.empty((d, n))
    kin = np.empty((d, n))
    kout = np.empty((d, n))
    z = np.empty((d, n))
    r = np.empty((n, 3))
    s = np.empty((n, 3))
    p = np.empty((n, 3))
    ap = np.empty((n, 3))
    diag = np.empty((n, 3, 3))
    offd = np.empty((sp_i.shape[0], 3, 3))
    inv = np.empty((n, 3, 3))
    for step in range(n_steps):
        k = k0 + step
        hk = h_last if k == n_total - 1 else h
        x0 = y[0]
        v0 = y[1]
        forces(
            x0,
            v0,
            f_const,
            fl_on,
            fl_k,
            fl_c,
            fl_w,
            an_i,
            an_p,
            an_k,
            an_c,
            an_r,
            sp_i,
            sp_j,
            sp_k,
            sp_c,
            sp_r,
            F,
        )
        for c in range(d):
            for i in range(n):
                kin[c, i] = hk * v0[c, i]
        # A(h) and, in the same pass, K (h v0) with the same Jacobian
        assemble(
            x0,
            v0,
            hk,
            mode == 2,
            m,
            free,
            fl_on,
            fl_k,
            fl_c,
            fl_w,
            an_i,
            an_p,
            an_k,
            an_c,
            an_r,
            sp_i,
            sp_j,
            sp_k,
            sp_c,
            sp_r,
            True,
            kin,
            kout,
            diag,
            offd,
        )
        stats[1] += 1
        for c in range(d):
            for i in range(n):
                # m (F / m) with 1/m = 0 on pinned particles, like the numpy stepper
                b[c, i] = hk * (m[i] * (F[c, i] * inv_m[i]) + kout[c, i])
        status = solve(
            x0,
            v0,
            hk,
            mode,
            m,
            free,
            fl_on,
            fl_k,
            fl_c,
            fl_w,
            an_i,
            an_p,
            an_k,
            an_c,
            an_r,
            sp_i,
            sp_j,
            sp_k,
            sp_c,
            sp_r,
            b,
            tol,
            max_iter,
            diag,
            offd,
            inv,
            agg,
            lc,
            z,
            r,
            s,
            p,
            ap,
            stats,
        )
        stats[3] += 1
        if status != 0:
            return step, 1 + status
        # v1 = v0 + dv, x1 = x0 + h v1
        kinetic = 0.0
        for c in range(d):
            for i in range(n):
                v1 = v0[c, i] + z[c, i]
                out[1, c, i] = v1
                out[0, c, i] = x0[c, i] + hk * v1
                kinetic += m[i] * z[c, i] * z[c, i]
        if not _finite(out):
            return step, 1
        elastic_product(x0, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_r, out[1], kin)
        lost = 0.5 * kinetic - 0.5 * hk * hk * _dot(out[1], kin)
        if math.isfinite(lost):
            energy[1] += lost
        if track:
            energy[0] -= hk * nc_power(
                out[0], out[1], fl_on, fl_k, fl_c, fl_w, an_i, an_c, sp_i, sp_j, sp_c
            )
        _copy_state(out, y)
    return n_steps, 0


@_jit
def midpoint_steps(
    y,
    out,
    h,
    h_last,
    k0,
    n_total,
    n_steps,
    mode,
    tol,
    max_iter,
    newton,
    newton_tol,
    newton_max,
    track,
    m,
    inv_m,
    free,
    f_const,
    fl_on,
    fl_k,
    fl_c,
    fl_w,
    an_i,
    an_p,
    an_k,
    an_c,
    an_r,
    sp_i,
    sp_j,
    sp_k,
    sp_c,
    sp_r,
    agg,
    lc,
    stats,
    energy,
):  # pragma: no cover - compiled
    """Up to ``n_steps`` implicit midpoint steps (Newton, or fixed-point when not ``newton``),
    like :func:`backward_euler_steps`. The midpoint velocity v_m solves
    M (v_m - v0) - h/2 F(x0 + h/2 v_m, v_m) = 0, iterated until max |delta v_m| <=
    newton_tol * max(|v_m|, |v0|); then x1 = x0 + h v_m, v1 = 2 v_m - v0. Status 4: the
    iteration did not converge in ``newton_max``. ``energy[0]`` accumulates -h P_nc at the
    midpoint state ((y + out)/2) when ``track``; ``stats[3]`` counts Newton iterations.
    """
    _, d, n = y.shape
    F = np.empty((d, n))
    b = np.empty((d, n))
    xm = np.empty((d, n))
    vm = np.empty((d, n))
    z = np.empty((d, n))
    r = np.empty((n, 3))
    s = np.empty((n, 3))
    p = np.empty((n, 3))
    ap = np.empty((n, 3))
    diag = np.empty((n, 3, 3))
    offd = np.empty((sp_i.shape[0], 3, 3))
    inv = np.empty((n, 3, 3))
    for step in range(n_steps):
        k = k0 + step
        hk = h_last if k == n_total - 1 else h
        half = 0.5 * hk
        x0 = y[0]
        v0 = y[1]
        v_scale = 0.0
        for c in range(d):
            for i in range(n):
                vm[c, i] = v0[c, i]
                v_scale = max(v_scale, abs(v0[c, i]))
        converged = False
        for _ in range(newton_max):
            for c in range(d):
                for i in range(n):
                    xm[c, i] = x0[c, i] + half * vm[c, i]
            forces(
                xm,
                vm,
                f_const,
                fl_on,
                fl_k,
                fl_c,
                fl_w,
                an_i,
                an_p,
                an_k,
                an_c,
                an_r,
                sp_i,
                sp_j,
                sp_k,
                sp_c,
                sp_r,
                F,
            )
            stats[3] += 1
            if newton:
                for c in range(d):
                    for i in range(n):
                        acc = F[c, i] * inv_m[i]
                        b[c, i] = -(m[i] * (vm[c, i] - v0[c, i]) - half * (m[i] * acc))
                assemble(
                    xm,
                    vm,
                    half,
                    mode == 2,
                    m,
                    free,
                    fl_on,
                    fl_k,
                    fl_c,
                    fl_w,
                    an_i,
                    an_p,
                    an_k,
                    an_c,
                    an_r,
                    sp_i,
                    sp_j,
                    sp_k,
                    sp_c,
                    sp_r,
                    False,
                    b,
                    b,
                    diag,
                    offd,
                )
                status = solve(
                    xm,
                    vm,
                    half,
                    mode,
                    m,
                    free,
                    fl_on,
                    fl_k,
                    fl_c,
                    fl_w,
                    an_i,
                    an_p,
                    an_k,
                    an_c,
                    an_r,
                    sp_i,
                    sp_j,
                    sp_k,
                    sp_c,
                    sp_r,
                    b,
                    tol,
                    max_iter,
                    diag,
                    offd,
                    inv,
                    agg,
                    lc,
                    z,
                    r,
                    s,
                    p,
                    ap,
                    stats,
                )
                if status != 0:
                    return step, 1 + status
            else:
                for c in range(d):
                    for i in range(n):
                        z[c, i] = v0[c, i] + half * (F[c, i] * inv_m[i]) - vm[c, i]
            size = 0.0
            scale = v_scale
            for c in range(d):
                for i in range(n):
                    vm[c, i] += z[c, i]
                    size = max(size, abs(z[c, i]))
                    scale = max(scale, abs(vm[c, i]))
            if not math.isfinite(size):
                break
            if size <= newton_tol * scale or size == 0.0:
                converged = True
                break
        if not converged:
            return step, 4
        for c in range(d):
            for i in range(n):
                out[0, c, i] = x0[c, i] + hk * vm[c, i]
                out[1, c, i] = 2.0 * vm[c, i] - v0[c, i]
        if not _finite(out):
            return step, 1
        if track:
            for c in range(d):
                for i in range(n):
                    xm[c, i] = 0.5 * (x0[c, i] + out[0, c, i])
                    vm[c, i] = 0.5 * (v0[c, i] + out[1, c, i])
            energy[0] -= hk * nc_power(
                xm, vm, fl_on, fl_k, fl_c, fl_w, an_i, an_c, sp_i, sp_j, sp_c
            )
        _copy_state(out, y)
    return n_steps, 0
