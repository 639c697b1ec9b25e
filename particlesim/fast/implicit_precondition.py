"""The multigrid preconditioner of the implicit solvers' conjugate gradients (compiled, numba): per
linearization, the numbers of every level of the hierarchy built once per run by
:mod:`particlesim.fast.implicit_hierarchy` (the fine operator's symmetric part, block-diagonal
inverses, smoothed prolongators, Galerkin coarse operators, the coarsest level's Cholesky factor),
and one V-cycle per CG iteration, its fine level over threads
(:mod:`particlesim.fast.implicit_parallel`), its coarse levels serial. Vectors are
particle-major (n, 3); pinned particles
(``free`` = 0) have identity blocks and no couplings, and every CG vector is 0 there (see
:mod:`particlesim.fast.implicit_operator`).
"""

from __future__ import annotations

from typing import Any

import numba
from numba.extending import overload

from particlesim.fast.implicit_parallel import (
    fine_down,
    fine_up,
    pack_couplings,
    prolong,
    put_column,
)
from particlesim.fast.implicit_prolongator import a_times, fine_prolongator
from particlesim.fast.implicit_twolevel import cholesky_in_place, coarse_setup, invert_blocks
from particlesim.fast.implicit_twolevel import precondition as two_level_apply

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_opts = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}
# fused multiply-adds, but no reassociation: with it LLVM turns a -= (p + q + r) into a chain of
# three dependent fused subtractions on a, which made a V-cycle twice as slow (64 x 64 cloth:
# 1.0 ms against 0.5 ms per V-cycle)
_opts["fastmath"] = {"contract"}
_njit: Any = numba.njit  # its stubs do not list the wrapper options
_jit = _njit(**_opts)
# kernels only called from compiled code: no CPython or C wrappers to compile
_inner = _njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, **_opts)


@_jit
def aggregate_kernel(ptr, nbr, active, agg):  # pragma: no cover - compiled
    """The aggregates of :func:`particlesim.fast.implicit_hierarchy.aggregate` for the graph
    in CSR (ptr (n + 1,), nbr) into agg (n,) (given all -1); returns their number."""
    n = active.shape[0]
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
    return count


@_inner
def _held_inverse(n0, n1, n2, stick, d):  # pragma: no cover - compiled
    """d, given a^-1 (a symmetric positive definite), becomes the inverse of a on the
    directions a held contact leaves free, 0 on the held ones: (S a S)^+ with S = I - n n^T,
    which is a^-1 - g g^T / (n . g), g = a^-1 n (sliding); d = 0 (sticking)."""
    if stick:
        for r in range(3):
            for c in range(3):
                d[r, c] = 0.0
        return
    g0 = d[0, 0] * n0 + d[0, 1] * n1 + d[0, 2] * n2
    g1 = d[1, 0] * n0 + d[1, 1] * n1 + d[1, 2] * n2
    g2 = d[2, 0] * n0 + d[2, 1] * n1 + d[2, 2] * n2
    w = 1.0 / (g0 * n0 + g1 * n1 + g2 * n2)
    g = (g0, g1, g2)
    for r in range(3):
        for c in range(3):
            d[r, c] -= g[r] * g[c] * w


@_inner
def multigrid_setup(diag, offd, hi, hb, hv, lc, ct_i, ct_n, ct_s):  # pragma: no cover - compiled
    """The numbers of every level for the operator in (diag, offd) (see
    :mod:`particlesim.fast.implicit_hierarchy`): the fine operator's symmetric part in CSR
    blocks, then per level D^-1, P (the fine level's energy-minimized one of
    :mod:`particlesim.fast.implicit_prolongator`, the coarser levels'
    P = (I - w D^-1 A) T), W = A P, A_{l+1} = P^T W (its upper
    triangle of blocks, the lower one their transposes: exactly symmetric); the coarsest
    level's dense Cholesky factor into ``lc``. Returns False when there is one level, or the
    coarsest is not positive definite (the V-cycle then applies block Jacobi there
    instead).

    Held contacts (particles ``ct_i``, unit normals ``ct_n``, sticking ``ct_s``; at most one
    per particle) make it the preconditioner of the filtered operator S A S that CG solves
    with (S_i = I - n n^T sliding, 0 sticking): their fine D^-1 blocks are (S A_ii S)^+, so a
    sweep keeps x_i in the free directions, and their rows of P are filtered, P' = S P, so
    the coarse operators are P'^T A P' (the Galerkin ones of S A S). A coarse diagonal block
    then may lose a direction (an aggregate that lies on a plane, or is held still): each
    gets 1e-6 of its mean eigenvalue added (the identity where it is 0)."""
    o_meta = hi[0]
    levels, rows, entries = hi[o_meta], hi[o_meta + 1], hi[o_meta + 2]
    np_ = hi[o_meta + 3]
    o_row_off = hi[2]
    o_a_ptr = hi[4]
    o_a_col = hi[6]
    o_e_diag = hi[8]
    o_e_ab = hi[10]
    o_e_ba = hi[12]
    o_p_ptr = hi[14]
    o_pa = hi[18]
    o_pdiag = hi[20]
    o_w_ptr = hi[26]
    o_c_off = hi[28]
    o_c_idx = hi[30]
    o_mirror = hi[32]
    o_sp_first = hi[34]
    o_dinv = entries
    o_pb = entries + rows
    o_wb = entries + rows + np_
    contacts = ct_i.shape[0]
    # the fine level: the diagonal blocks and the symmetric part of each spring's coupling
    # (every off-diagonal entry is some spring's: written by its first, no zeroing)
    n = diag.shape[0]
    for i in range(n):
        for r in range(3):
            for c in range(3):
                hb[hi[o_e_diag + i], r, c] = 0.5 * (diag[i, r, c] + diag[i, c, r])
    for q in range(hi[11] - hi[10]):
        ea, eb = hi[o_e_ab + q], hi[o_e_ba + q]
        if ea >= 0:
            first = hi[o_sp_first + q] != 0
            for r in range(3):
                for c in range(3):
                    sym = -0.5 * (offd[q, r, c] + offd[q, c, r])
                    if first:
                        hb[ea, r, c] = sym
                        hb[eb, r, c] = sym
                    else:
                        hb[ea, r, c] += sym
                        hb[eb, r, c] += sym
    pack_couplings(hi, hb, 0, hi[o_a_ptr + n])  # the copy the fine sweeps read
    for lev in range(levels):
        r0, r1 = hi[o_row_off + lev], hi[o_row_off + lev + 1]
        for i in range(r0, r1):  # D^-1 by cofactors
            a = hb[hi[o_e_diag + i]]
            c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
            c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
            c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
            g = 1.0 / (a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02)
            d = hb[o_dinv + i]
            d[0, 0] = c00 * g
            d[1, 0] = c01 * g
            d[2, 0] = c02 * g
            d[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * g
            d[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * g
            d[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * g
            d[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * g
            d[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * g
            d[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * g
        if lev == 0:
            for k in range(contacts):
                d = hb[o_dinv + ct_i[k]]
                _held_inverse(ct_n[k, 0], ct_n[k, 1], ct_n[k, 2], ct_s[k] != 0, d)
        if lev == levels - 1:
            break
        if lev == 0:  # energy-minimized, kept between linearizations, filtered at contacts
            fine_prolongator(hi, hb, ct_i, ct_n, ct_s)
        else:
            # w = 4 / (3 rho(D^-1 A)) with rho = 2, a bound where every spring block is positive
            # semi-definite (A <= 2 D): [S, -S; -S, S] <= 2 diag(S, S)
            omega = 2.0 / 3.0
            # P = T - w D^-1 (A T): row by row, the blocks of A summed per aggregate (A T), then
            # one product by D^-1 per entry of P
            for i in range(r0, r1):
                f0, f1 = hi[o_p_ptr + i], hi[o_p_ptr + i + 1]
                for f in range(f0, f1):
                    for r in range(3):
                        for c in range(3):
                            hb[o_pb + f, r, c] = 0.0
                for e in range(hi[o_a_ptr + i], hi[o_a_ptr + i + 1]):
                    f = hi[o_pa + e]
                    if f >= 0:
                        for r in range(3):
                            for c in range(3):
                                hb[o_pb + f, r, c] += hb[e, r, c]
                d = hb[o_dinv + i]
                fd = hi[o_pdiag + i]
                for f in range(f0, f1):
                    pf = hb[o_pb + f]
                    for c in range(3):
                        q0, q1, q2 = pf[0, c], pf[1, c], pf[2, c]
                        for r in range(3):
                            acc = d[r, 0] * q0 + d[r, 1] * q1 + d[r, 2] * q2
                            pf[r, c] = (1.0 if f == fd and r == c else 0.0) - omega * acc
        # W = A P
        a_times(hi, hb, lev, hb[o_pb:], hb[o_wb:])
        # A_{l+1} = P^T W: the upper triangle of blocks (J >= I), then their transposes
        t = hi[o_c_off + lev]
        for i in range(r0, r1):
            g0, g1 = hi[o_w_ptr + i], hi[o_w_ptr + i + 1]
            for f in range(hi[o_p_ptr + i], hi[o_p_ptr + i + 1]):
                pf = hb[o_pb + f]
                p00, p01, p02 = pf[0, 0], pf[0, 1], pf[0, 2]
                p10, p11, p12 = pf[1, 0], pf[1, 1], pf[1, 2]
                p20, p21, p22 = pf[2, 0], pf[2, 1], pf[2, 2]
                for g in range(g0, g1):
                    ce = hi[o_c_idx + t]
                    t += 1
                    if ce == -1:
                        continue
                    wg = hb[o_wb + g]
                    cb = hb[ce if ce >= 0 else -2 - ce]
                    for c in range(3):
                        q0, q1, q2 = wg[0, c], wg[1, c], wg[2, c]
                        y0 = p00 * q0 + p10 * q1 + p20 * q2
                        y1 = p01 * q0 + p11 * q1 + p21 * q2
                        y2 = p02 * q0 + p12 * q1 + p22 * q2
                        put_column(cb, c, y0, y1, y2, ce < 0)
        for k in range(hi[o_row_off + lev + 1], hi[o_row_off + lev + 2]):
            for e in range(hi[o_a_ptr + k], hi[o_e_diag + k]):
                m = hi[o_mirror + e]
                for r in range(3):
                    for c in range(3):
                        hb[e, r, c] = hb[m, c, r]
        if contacts:  # the coarse diagonal blocks kept definite (see above)
            for k in range(hi[o_row_off + lev + 1], hi[o_row_off + lev + 2]):
                cb = hb[hi[o_e_diag + k]]
                t = (cb[0, 0] + cb[1, 1] + cb[2, 2]) / 3.0
                for r in range(3):
                    cb[r, r] += 1e-6 * t if t > 0.0 else 1.0
    if levels == 1:
        return False  # block Jacobi
    # the coarsest level: dense, symmetrized, Cholesky (lower) in place
    r0, r1 = hi[o_row_off + levels - 1], hi[o_row_off + levels]
    m = lc.shape[0]
    for k in range(m):
        for q in range(m):
            lc[k, q] = 0.0
    for i in range(r0, r1):
        for e in range(hi[o_a_ptr + i], hi[o_a_ptr + i + 1]):
            j = hi[o_a_col + e]
            for r in range(3):
                for c in range(3):
                    lc[3 * (i - r0) + r, 3 * j + c] += 0.5 * hb[e, r, c]
                    lc[3 * j + c, 3 * (i - r0) + r] += 0.5 * hb[e, r, c]
    return cholesky_in_place(lc, m)


@_inner
def _sweep(
    hi, hb, x, b, xo, bo, o_ptr, o_col, o_dinv, r0, r1, forward, zero, o_diag
):  # pragma: no cover - compiled
    """One block Gauss-Seidel sweep over rows r0..r1-1 (forward or backward) of a coarse level
    whose unknowns are x[xo + i - r0] for b[bo + i - r0]:
    x_i = D_i^-1 (b_i - sum_{j != i} A_ij x_j). ``zero``: a forward sweep from x = 0, where
    the columns after the diagonal are still 0 (half the blocks), and x need not be zeroed
    first."""
    for t in range(r1 - r0):
        i = r0 + t if forward else r1 - 1 - t
        a0, a1, a2 = b[bo + i - r0, 0], b[bo + i - r0, 1], b[bo + i - r0, 2]
        ed = hi[o_diag + i]
        stop = ed if zero else hi[o_ptr + i + 1]
        for e in range(hi[o_ptr + i], stop):
            if e == ed:
                continue
            j = xo + hi[o_col + e]
            x0, x1, x2 = x[j, 0], x[j, 1], x[j, 2]
            a0 -= hb[e, 0, 0] * x0 + hb[e, 0, 1] * x1 + hb[e, 0, 2] * x2
            a1 -= hb[e, 1, 0] * x0 + hb[e, 1, 1] * x1 + hb[e, 1, 2] * x2
            a2 -= hb[e, 2, 0] * x0 + hb[e, 2, 1] * x1 + hb[e, 2, 2] * x2
        d = o_dinv + i
        k = xo + i - r0
        x[k, 0] = hb[d, 0, 0] * a0 + hb[d, 0, 1] * a1 + hb[d, 0, 2] * a2
        x[k, 1] = hb[d, 1, 0] * a0 + hb[d, 1, 1] * a1 + hb[d, 1, 2] * a2
        x[k, 2] = hb[d, 2, 0] * a0 + hb[d, 2, 1] * a1 + hb[d, 2, 2] * a2


@_inner
def _restrict(
    hi, hb, x, xo, cb, o_ptr, o_col, o_diag, o_p_ptr, o_p_col, o_pb, r0, r1, n1
):  # pragma: no cover - compiled
    """After a forward sweep from 0 over rows r0..r1-1 of a coarse level (unknowns
    x[xo + i - r0]): the residual, whose row i is -sum_{j>i} A_ij x_j (each row was solved
    with the rows after it still 0, so only those rows' couplings remain), restricted by P^T
    into cb[n1 + K] (the next level's right-hand side, given 0)."""
    for i in range(r0, r1):
        a0 = a1 = a2 = 0.0
        for e in range(hi[o_diag + i] + 1, hi[o_ptr + i + 1]):
            j = xo + hi[o_col + e]
            x0, x1, x2 = x[j, 0], x[j, 1], x[j, 2]
            s00, s01, s02 = hb[e, 0, 0], hb[e, 0, 1], hb[e, 0, 2]
            s11, s12, s22 = hb[e, 1, 1], hb[e, 1, 2], hb[e, 2, 2]
            s10, s20, s21 = hb[e, 1, 0], hb[e, 2, 0], hb[e, 2, 1]
            a0 -= s00 * x0 + s01 * x1 + s02 * x2
            a1 -= s10 * x0 + s11 * x1 + s12 * x2
            a2 -= s20 * x0 + s21 * x1 + s22 * x2
        for f in range(hi[o_p_ptr + i], hi[o_p_ptr + i + 1]):
            k = n1 + hi[o_p_col + f]
            for c in range(3):
                cb[k, c] += (
                    hb[o_pb + f, 0, c] * a0 + hb[o_pb + f, 1, c] * a1 + hb[o_pb + f, 2, c] * a2
                )


@_inner
def precondition(hi, hb, hv, lc, direct, r, s):  # pragma: no cover - compiled
    """s = B r (particle-major (n, 3) each), returns r . s: one V-cycle of the hierarchy
    (block Gauss-Seidel forward before and backward after each coarse correction, the fine
    level's in the order of :func:`~particlesim.fast.implicit_parallel.fine_down`; the
    coarsest level solved by its Cholesky factor when ``direct``, else by block Jacobi, which
    for a one-level hierarchy is the whole preconditioner): symmetric and positive definite
    for CG. The fine level works in r and s themselves (no copies); the coarser levels in
    ``hv``. Pinned particles have identity blocks and no couplings, and r is 0 there, so s is
    0 there too."""
    n = r.shape[0]
    o_meta = hi[0]
    levels, rows, entries = hi[o_meta], hi[o_meta + 1], hi[o_meta + 2]
    o_row_off = hi[2]
    o_a_ptr = hi[4]
    o_a_col = hi[6]
    o_e_diag = hi[8]
    o_p_ptr = hi[14]
    o_p_col = hi[16]
    o_dinv = entries
    o_pb = entries + rows
    o_b = rows
    o_res = 2 * rows
    forward = n > 0  # True, as a run-time bool: one compiled _sweep for both directions
    # down: smooth from 0, restrict the residual (level 0: x in s, b in r; level l > 0: x in
    # hv[r0:r1], b in hv[rows + r0:rows + r1])
    for lev in range(levels - 1):
        r0, r1 = hi[o_row_off + lev], hi[o_row_off + lev + 1]
        n1 = hi[o_row_off + lev + 1]
        if lev == 0:  # over threads
            fine_down(hi, hb, hv, r, s, o_dinv, o_pb, o_b, o_res, n1)
        else:
            for i in range(n1, hi[o_row_off + lev + 2]):
                for c in range(3):
                    hv[o_b + i, c] = 0.0
            _sweep(
                hi, hb, hv, hv, r0, o_b + r0, o_a_ptr, o_a_col, o_dinv, r0, r1, forward, forward,
                o_e_diag,
            )  # fmt: skip
            _restrict(
                hi, hb, hv, r0, hv[o_b:], o_a_ptr, o_a_col, o_e_diag, o_p_ptr, o_p_col, o_pb, r0,
                r1, n1,
            )  # fmt: skip
    # the coarsest level
    r0, r1 = hi[o_row_off + levels - 1], hi[o_row_off + levels]
    if levels == 1:
        for i in range(r0, r1):
            for c in range(3):
                s[i, c] = (
                    hb[o_dinv + i, c, 0] * r[i, 0]
                    + hb[o_dinv + i, c, 1] * r[i, 1]
                    + hb[o_dinv + i, c, 2] * r[i, 2]
                )
    elif direct:
        m = lc.shape[0]
        for i in range(m):
            acc = hv[o_b + r0 + i // 3, i % 3]
            for k in range(i):
                acc -= lc[i, k] * hv[o_res + r0 + k // 3, k % 3]
            hv[o_res + r0 + i // 3, i % 3] = acc / lc[i, i]
        for i in range(m - 1, -1, -1):
            acc = hv[o_res + r0 + i // 3, i % 3]
            for k in range(i + 1, m):
                acc -= lc[k, i] * hv[r0 + k // 3, k % 3]
            hv[r0 + i // 3, i % 3] = acc / lc[i, i]
    else:
        for i in range(r0, r1):
            for c in range(3):
                hv[i, c] = (
                    hb[o_dinv + i, c, 0] * hv[o_b + i, 0]
                    + hb[o_dinv + i, c, 1] * hv[o_b + i, 1]
                    + hb[o_dinv + i, c, 2] * hv[o_b + i, 2]
                )
    # up: prolong the correction, smooth backward
    for lev in range(levels - 2, -1, -1):
        r0, r1 = hi[o_row_off + lev], hi[o_row_off + lev + 1]
        n1 = hi[o_row_off + lev + 1]
        if lev == 0:  # over threads; returns r . s
            return fine_up(hi, hb, hv, r, s, o_dinv, o_pb, n1)
        else:
            prolong(hi, hb, hv, r0, hv, o_p_ptr, o_p_col, o_pb, r0, r1, n1)
            _sweep(
                hi, hb, hv, hv, r0, o_b + r0, o_a_ptr, o_a_col, o_dinv, r0, r1, not forward,
                not forward, o_e_diag,
            )  # fmt: skip
    rs = 0.0
    for i in range(n):
        rs += r[i, 0] * s[i, 0] + r[i, 1] * s[i, 1] + r[i, 2] * s[i, 2]
    return rs


# The preconditioner a scene compiles is chosen by type: a 1-D ``hv`` is the two-level block
# Jacobi of :mod:`particlesim.fast.implicit_twolevel` (the small scenes), a 2-D one multigrid.
# numba picks the overload while typing, so a scene compiles only the one it runs (multigrid
# is most of the solve's code).
def prepare(diag, offd, sp_i, sp_j, free, hi, hb, hv, lc, ct_i, ct_n, ct_s):  # pragma: no cover
    """The preconditioner of A in (diag, offd), filtered at the held contacts (ct_i, ct_n,
    ct_s: see :func:`multigrid_setup`; the two-level one takes them out of their aggregates
    in ``hi``, see :func:`~particlesim.fast.implicit_cg.held_aggregates`); returns ``direct``
    for :func:`apply`."""
    raise NotImplementedError("compiled only")


def apply(hi, hb, hv, lc, direct, r, s):  # pragma: no cover - resolved by numba
    """s = B r (particle-major (n, 3)); returns r . s."""
    raise NotImplementedError("compiled only")


@overload(prepare)
def _prepare(
    diag, offd, sp_i, sp_j, free, hi, hb, hv, lc, ct_i, ct_n, ct_s
):  # pragma: no cover - compiled
    if hv.ndim == 1:  # hi: the aggregates, hb: the inverse blocks, lc: the coarse factor

        def two_level(diag, offd, sp_i, sp_j, free, hi, hb, hv, lc, ct_i, ct_n, ct_s):
            invert_blocks(diag, free, hb)
            return lc.shape[0] > 0 and coarse_setup(diag, offd, sp_i, sp_j, free, hi, lc)

        return two_level

    def multigrid(diag, offd, sp_i, sp_j, free, hi, hb, hv, lc, ct_i, ct_n, ct_s):
        return multigrid_setup(diag, offd, hi, hb, hv, lc, ct_i, ct_n, ct_s)

    return multigrid


@overload(apply)
def _apply(hi, hb, hv, lc, direct, r, s):  # pragma: no cover - compiled
    if hv.ndim == 1:

        def two_level(hi, hb, hv, lc, direct, r, s):
            return two_level_apply(hb, hi, lc, direct, r, s, hv)

        return two_level

    def multigrid(hi, hb, hv, lc, direct, r, s):
        return precondition(hi, hb, hv, lc, direct, r, s)

    return multigrid
