"""The two-level preconditioner of the implicit solvers' conjugate gradients (compiled, numba):
block Jacobi (each particle's 3x3 block of A inverted) plus a coarse correction on aggregates of
spring-connected particles (piecewise-constant translations, the Galerkin coarse matrix factored
by Cholesky). Vectors are particle-major (n, 3); pinned particles (``free`` = 0) get a zero
block, so the preconditioned vectors are 0 there (see :mod:`particlesim.fast.implicit_operator`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

POWER_ITERATIONS = 2  # per linearization, from the last one's vector

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_opts = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}
_opts["fastmath"] = {"reassoc", "contract"}
_jit = numba.njit(**_opts)


@_jit
def aggregate_kernel(ptr, nbr, active):  # pragma: no cover - compiled
    """The aggregates of :func:`particlesim.fast.implicit_hierarchy.aggregate` for the graph
    in CSR (ptr (n + 1,), nbr): (agg (n,), count)."""
    n = active.shape[0]
    agg = np.full(n, -1, dtype=np.int64)
    count = 0
    for i in range(n):
        if active[i] and agg[i] < 0:
            free = True
            for e in range(ptr[i], ptr[i + 1]):
                free = free and agg[nbr[e]] < 0
            if free:
                agg[i] = count
                for e in range(ptr[i], ptr[i + 1]):
                    agg[nbr[e]] = count
                count += 1
    for i in range(n):
        if active[i] and agg[i] < 0:
            for e in range(ptr[i], ptr[i + 1]):
                if agg[nbr[e]] >= 0 and agg[i] < 0:
                    agg[i] = agg[nbr[e]]
            if agg[i] < 0:
                agg[i] = count
                count += 1
    return agg, count


@_jit
def multigrid_setup(diag, offd, hi, hb, hv, lc):  # pragma: no cover - compiled
    """The numbers of every level for the operator in (diag, offd) (see
    :mod:`particlesim.fast.implicit_hierarchy`): the fine operator's symmetric part in CSR
    blocks, then per level D^-1, w = 4 / (3 rho(D^-1 A)) (a few power iterations, started
    from the last linearization's vector), P = (I - w D^-1 A) T, W = A P, A_{l+1} = P^T W;
    the coarsest level's dense Cholesky factor into ``lc``. Returns False when that level is
    not positive definite (the V-cycle then smooths it with block Jacobi instead)."""
    meta = hi[hi[0] : hi[1]]
    levels, rows, entries, np_ = meta[0], meta[1], meta[2], meta[3]
    row_off = hi[hi[2] : hi[3]]
    a_ptr = hi[hi[4] : hi[5]]
    a_col = hi[hi[6] : hi[7]]
    e_diag = hi[hi[8] : hi[9]]
    e_ab = hi[hi[10] : hi[11]]
    e_ba = hi[hi[12] : hi[13]]
    p_ptr = hi[hi[14] : hi[15]]
    pa = hi[hi[18] : hi[19]]
    pdiag = hi[hi[20] : hi[21]]
    w_off = hi[hi[22] : hi[23]]
    w_tri = hi[hi[24] : hi[25]]
    c_off = hi[hi[26] : hi[27]]
    c_tri = hi[hi[28] : hi[29]]
    blk = hb[:entries]
    dinv = hb[entries : entries + rows]
    pb = hb[entries + rows : entries + rows + np_]
    wb = hb[entries + rows + np_ :]
    eig = hv[3 * rows :]
    tmp = hv[2 * rows : 3 * rows]
    # the fine level: the diagonal blocks and the symmetric part of each spring's coupling
    for e in range(a_ptr[row_off[1]]):
        for r in range(3):
            for c in range(3):
                blk[e, r, c] = 0.0
    n = diag.shape[0]
    for i in range(n):
        for r in range(3):
            for c in range(3):
                blk[e_diag[i], r, c] = 0.5 * (diag[i, r, c] + diag[i, c, r])
    for q in range(e_ab.shape[0]):
        ea, eb = e_ab[q], e_ba[q]
        if ea >= 0:
            for r in range(3):
                for c in range(3):
                    sym = 0.5 * (offd[q, r, c] + offd[q, c, r])
                    blk[ea, r, c] -= sym
                    blk[eb, r, c] -= sym
    for lev in range(levels):
        r0, r1 = row_off[lev], row_off[lev + 1]
        for i in range(r0, r1):  # D^-1 by cofactors
            a = blk[e_diag[i]]
            c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
            c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
            c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
            g = 1.0 / (a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02)
            d = dinv[i]
            d[0, 0] = c00 * g
            d[1, 0] = c01 * g
            d[2, 0] = c02 * g
            d[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * g
            d[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * g
            d[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * g
            d[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * g
            d[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * g
            d[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * g
        if lev == levels - 1:
            break
        # rho(D^-1 A) by power iteration (|y| / |x| of the last of a few)
        rho = 1.0
        for _ in range(POWER_ITERATIONS):
            xx = 0.0
            for i in range(r0, r1):
                for c in range(3):
                    xx += eig[i, c] * eig[i, c]
            scale = 1.0 / math.sqrt(xx) if xx > 0.0 else 1.0
            yy = 0.0
            for i in range(r0, r1):
                a0 = a1 = a2 = 0.0
                for e in range(a_ptr[i], a_ptr[i + 1]):
                    j = r0 + a_col[e]
                    x0, x1, x2 = eig[j, 0], eig[j, 1], eig[j, 2]
                    a0 += blk[e, 0, 0] * x0 + blk[e, 0, 1] * x1 + blk[e, 0, 2] * x2
                    a1 += blk[e, 1, 0] * x0 + blk[e, 1, 1] * x1 + blk[e, 1, 2] * x2
                    a2 += blk[e, 2, 0] * x0 + blk[e, 2, 1] * x1 + blk[e, 2, 2] * x2
                d = dinv[i]
                for c in range(3):
                    y = (d[c, 0] * a0 + d[c, 1] * a1 + d[c, 2] * a2) * scale
                    tmp[i, c] = y
                    yy += y * y
            rho = math.sqrt(yy)
            for i in range(r0, r1):
                for c in range(3):
                    eig[i, c] = tmp[i, c]
        if not (rho > 0.0 and math.isfinite(rho)):
            rho = 2.0
            for i in range(r0, r1):
                for c in range(3):
                    eig[i, c] = 1.0
        omega = 4.0 / (3.0 * rho)
        # P = T - w D^-1 A T
        for f in range(p_ptr[r0], p_ptr[r1]):
            for r in range(3):
                for c in range(3):
                    pb[f, r, c] = 0.0
        for i in range(r0, r1):
            fd = pdiag[i]
            if fd >= 0:
                for r in range(3):
                    pb[fd, r, r] += 1.0
            d = dinv[i]
            for e in range(a_ptr[i], a_ptr[i + 1]):
                f = pa[e]
                if f >= 0:
                    for r in range(3):
                        for c in range(3):
                            acc = d[r, 0] * blk[e, 0, c] + d[r, 1] * blk[e, 1, c]
                            pb[f, r, c] -= omega * (acc + d[r, 2] * blk[e, 2, c])
        # W = A P, then A_{l+1} = P^T W
        t0, t1 = w_off[lev], w_off[lev + 1]
        for t in range(t0, t1):
            wb[w_tri[3 * t + 2]] = 0.0
        for t in range(t0, t1):
            ae, pe, we = w_tri[3 * t], w_tri[3 * t + 1], w_tri[3 * t + 2]
            for r in range(3):
                for c in range(3):
                    acc = blk[ae, r, 0] * pb[pe, 0, c] + blk[ae, r, 1] * pb[pe, 1, c]
                    wb[we, r, c] += acc + blk[ae, r, 2] * pb[pe, 2, c]
        e0, e1 = a_ptr[r1], a_ptr[row_off[lev + 2]]
        for e in range(e0, e1):
            for r in range(3):
                for c in range(3):
                    blk[e, r, c] = 0.0
        for t in range(c_off[lev], c_off[lev + 1]):
            pe, we, ce = c_tri[3 * t], c_tri[3 * t + 1], c_tri[3 * t + 2]
            for r in range(3):
                for c in range(3):
                    acc = pb[pe, 0, r] * wb[we, 0, c] + pb[pe, 1, r] * wb[we, 1, c]
                    blk[ce, r, c] += acc + pb[pe, 2, r] * wb[we, 2, c]
    if levels == 1:
        return False  # block Jacobi
    # the coarsest level: dense, symmetrized, Cholesky (lower) in place
    r0, r1 = row_off[levels - 1], row_off[levels]
    m = lc.shape[0]
    for k in range(m):
        for q in range(m):
            lc[k, q] = 0.0
    for i in range(r0, r1):
        for e in range(a_ptr[i], a_ptr[i + 1]):
            j = a_col[e]
            for r in range(3):
                for c in range(3):
                    lc[3 * (i - r0) + r, 3 * j + c] += 0.5 * blk[e, r, c]
                    lc[3 * j + c, 3 * (i - r0) + r] += 0.5 * blk[e, r, c]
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
def _sweep(a_ptr, a_col, blk, dinv, r0, r1, x, b, forward):  # pragma: no cover - compiled
    """One block Gauss-Seidel sweep over rows r0..r1-1 (forward or backward) of x for b, in
    residual form: x_i += D_i^-1 (b_i - sum_j A_ij x_j), the diagonal block included."""
    for t in range(r1 - r0):
        i = r0 + t if forward else r1 - 1 - t
        a0, a1, a2 = b[i, 0], b[i, 1], b[i, 2]
        for e in range(a_ptr[i], a_ptr[i + 1]):
            j = r0 + a_col[e]
            x0, x1, x2 = x[j, 0], x[j, 1], x[j, 2]
            a0 -= blk[e, 0, 0] * x0 + blk[e, 0, 1] * x1 + blk[e, 0, 2] * x2
            a1 -= blk[e, 1, 0] * x0 + blk[e, 1, 1] * x1 + blk[e, 1, 2] * x2
            a2 -= blk[e, 2, 0] * x0 + blk[e, 2, 1] * x1 + blk[e, 2, 2] * x2
        d = dinv[i]
        x[i, 0] += d[0, 0] * a0 + d[0, 1] * a1 + d[0, 2] * a2
        x[i, 1] += d[1, 0] * a0 + d[1, 1] * a1 + d[1, 2] * a2
        x[i, 2] += d[2, 0] * a0 + d[2, 1] * a1 + d[2, 2] * a2


@_jit
def precondition(hi, hb, hv, lc, direct, r, s):  # pragma: no cover - compiled
    """s = B r (particle-major (n, 3) each), returns r . s: one V-cycle of the hierarchy
    (block Gauss-Seidel forward before and backward after each coarse correction; the
    coarsest level solved by its Cholesky factor when ``direct``, else by block Jacobi, which
    for a one-level hierarchy is the whole preconditioner): symmetric and positive definite
    for CG. Pinned particles have identity blocks and no couplings, and r is 0 there, so s is
    0 there too."""
    n = r.shape[0]
    meta = hi[hi[0] : hi[1]]
    levels, rows, entries, np_ = meta[0], meta[1], meta[2], meta[3]
    row_off = hi[hi[2] : hi[3]]
    a_ptr = hi[hi[4] : hi[5]]
    a_col = hi[hi[6] : hi[7]]
    e_diag = hi[hi[8] : hi[9]]
    p_ptr = hi[hi[14] : hi[15]]
    p_col = hi[hi[16] : hi[17]]
    blk = hb[:entries]
    dinv = hb[entries : entries + rows]
    pb = hb[entries + rows : entries + rows + np_]
    x = hv[:rows]
    b = hv[rows : 2 * rows]
    res = hv[2 * rows : 3 * rows]
    for i in range(n):
        for c in range(3):
            b[i, c] = r[i, c]
    forward = n > 0  # True, as a run-time bool: one compiled _sweep for both directions
    # down: smooth, restrict the residual
    for lev in range(levels - 1):
        r0, r1 = row_off[lev], row_off[lev + 1]
        n1 = row_off[lev + 1]
        for i in range(r0, r1):
            for c in range(3):
                x[i, c] = 0.0
        _sweep(a_ptr, a_col, blk, dinv, r0, r1, x, b, forward)
        for i in range(row_off[lev + 1], row_off[lev + 2]):
            for c in range(3):
                b[i, c] = 0.0
        for i in range(r0, r1):
            # the residual after a forward sweep from 0: each row was solved with the rows
            # after it still 0, so only those rows' couplings remain: r_i = -sum_{j>i} A_ij x_j
            a0 = a1 = a2 = 0.0
            for e in range(e_diag[i] + 1, a_ptr[i + 1]):
                j = r0 + a_col[e]
                x0, x1, x2 = x[j, 0], x[j, 1], x[j, 2]
                a0 -= blk[e, 0, 0] * x0 + blk[e, 0, 1] * x1 + blk[e, 0, 2] * x2
                a1 -= blk[e, 1, 0] * x0 + blk[e, 1, 1] * x1 + blk[e, 1, 2] * x2
                a2 -= blk[e, 2, 0] * x0 + blk[e, 2, 1] * x1 + blk[e, 2, 2] * x2
            for f in range(p_ptr[i], p_ptr[i + 1]):
                k = n1 + p_col[f]
                for c in range(3):
                    b[k, c] += pb[f, 0, c] * a0 + pb[f, 1, c] * a1 + pb[f, 2, c] * a2
    # the coarsest level
    r0, r1 = row_off[levels - 1], row_off[levels]
    if direct:
        m = lc.shape[0]
        for i in range(m):
            acc = b[r0 + i // 3, i % 3]
            for k in range(i):
                acc -= lc[i, k] * res[r0 + k // 3, k % 3]
            res[r0 + i // 3, i % 3] = acc / lc[i, i]
        for i in range(m - 1, -1, -1):
            acc = res[r0 + i // 3, i % 3]
            for k in range(i + 1, m):
                acc -= lc[k, i] * x[r0 + k // 3, k % 3]
            x[r0 + i // 3, i % 3] = acc / lc[i, i]
    else:
        for i in range(r0, r1):
            for c in range(3):
                x[i, c] = (
                    dinv[i, c, 0] * b[i, 0] + dinv[i, c, 1] * b[i, 1] + dinv[i, c, 2] * b[i, 2]
                )
    # up: prolong the correction, smooth backward
    for lev in range(levels - 2, -1, -1):
        r0, r1 = row_off[lev], row_off[lev + 1]
        n1 = row_off[lev + 1]
        for i in range(r0, r1):
            a0, a1, a2 = x[i, 0], x[i, 1], x[i, 2]
            for f in range(p_ptr[i], p_ptr[i + 1]):
                k = n1 + p_col[f]
                y0, y1, y2 = x[k, 0], x[k, 1], x[k, 2]
                a0 += pb[f, 0, 0] * y0 + pb[f, 0, 1] * y1 + pb[f, 0, 2] * y2
                a1 += pb[f, 1, 0] * y0 + pb[f, 1, 1] * y1 + pb[f, 1, 2] * y2
                a2 += pb[f, 2, 0] * y0 + pb[f, 2, 1] * y1 + pb[f, 2, 2] * y2
            x[i, 0], x[i, 1], x[i, 2] = a0, a1, a2
        _sweep(a_ptr, a_col, blk, dinv, r0, r1, x, b, not forward)
    rs = 0.0
    for i in range(n):
        for c in range(3):
            s[i, c] = x[i, c]
            rs += r[i, c] * x[i, c]
    return rs
