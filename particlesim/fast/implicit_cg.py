"""The linear solve of the implicit solvers (compiled, numba): A(tau) z = b by conjugate
gradients with the two-level preconditioner of :mod:`particlesim.fast.implicit_precondition`,
with a retry on the definite Jacobian after negative curvature.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from particlesim.fast.implicit_operator import assemble, matvec
from particlesim.fast.implicit_precondition import coarse_setup, invert_blocks, precondition

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def pcg(
    diag, offd, inv, agg, lc, coarse, sp_i, sp_j, free, b, tol, max_iter, z, r, s, p, ap
):  # pragma: no cover - compiled
    """Solve A z = b ((d, n) each; b filtered in place) by preconditioned CG from z = 0 (see
    :func:`~particlesim.fast.implicit_precondition.precondition`). ``r``, ``s``, ``p``, ``ap``
    are (n, 3) particle-major work vectors.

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
    rs = precondition(inv, agg, lc, coarse, r, s, rc)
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
        rs_new = precondition(inv, agg, lc, coarse, r, s, rc)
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
        yes = b.shape[0] > 0  # run-time bools (see implicit_operator.assemble)
        assemble(
            x,
            v,
            tau,
            yes,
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
            not yes,
            ap,
            ap,
            diag,
            offd,
        )
        invert_blocks(diag, free, inv)
        coarse = lc.shape[0] > 0 and coarse_setup(diag, offd, sp_i, sp_j, free, agg, lc)
        for c in range(b.shape[0]):  # a loop: an array assignment compiles numba's shape-error
            for i in range(b.shape[1]):  # message formatting (about 7 s of a first compile)
                b[c, i] = bb[c, i]
        status, its, prods = pcg(
            diag, offd, inv, agg, lc, coarse, sp_i, sp_j, free, b, tol, max_iter, z, r, s, p, ap
        )
        stats[0] += its
        stats[1] += prods
    return status
