"""The linear solve of the implicit solvers (compiled, numba): A(tau) z = b by conjugate
gradients with the multigrid preconditioner of :mod:`particlesim.fast.implicit_precondition`.
The retry on the definite Jacobian after negative curvature is the steps' (see
:mod:`particlesim.fast.implicit_steps`): one call site of ``assemble`` and of :func:`pcg` per
step kernel, because numba re-optimizes a callee's code inside every caller it is linked into.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import overload

import particlesim.fast.implicit_parallel as par
from particlesim.fast.cycles import SETUP, clock, lap
from particlesim.fast.implicit_operator import assemble, matvec
from particlesim.fast.implicit_precondition import apply, prepare

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)
_inline = numba.njit(
    cache=True, nogil=True, error_model="numpy", boundscheck=False, inline="always"
)


@_inline
def hold(ct_i, ct_n, ct_s, vec):  # pragma: no cover - compiled
    """Filter the held contacts' directions out of vec (n, 3): vec -= n (n . vec) at a sliding
    one, vec = 0 at a sticking one (``ct_s`` 1)."""
    for k in range(ct_i.shape[0]):
        i = ct_i[k]
        if ct_s[k]:
            vec[i, 0] = 0.0
            vec[i, 1] = 0.0
            vec[i, 2] = 0.0
            continue
        n0, n1, n2 = ct_n[k, 0], ct_n[k, 1], ct_n[k, 2]
        a = vec[i, 0] * n0 + vec[i, 1] * n1 + vec[i, 2] * n2
        vec[i, 0] -= a * n0
        vec[i, 1] -= a * n1
        vec[i, 2] -= a * n2


@_inline
def held_aggregates(hi, hv, ct_i, ct_s):  # pragma: no cover - compiled
    """The hierarchy the preconditioner of the filtered system takes: for the two-level one
    (a 1-D ``hv``; ``hi``: the aggregates) sticking contacts, held still like pinned
    particles, leave their aggregates (a copy); the multigrid filters its own set-up (see
    :func:`~particlesim.fast.implicit_precondition.multigrid_setup`)."""
    if ct_i.shape[0] == 0 or hv.ndim != 1:
        return hi
    agg = hi.copy()
    for k in range(ct_i.shape[0]):
        if ct_s[k]:
            agg[ct_i[k]] = -1
    return agg


@_inline
def pcg(
    diag, offd, hi, hb, hv, lc, sp_i, sp_j, free, ct_i, ct_n, ct_s, ct_z, ct_l, b, tol,
    max_iter, warm, z, r, s, p, ap, stats, prof,
):  # fmt: skip  # pragma: no cover - compiled
    """Solve A z = b ((d, n) each; b filtered in place, which is idempotent) by preconditioned
    CG from z = 0, or from the guess in z when ``warm`` (the stopping rule the same:
    relative to the residual of z = 0), A assembled in (diag, offd); first the
    preconditioner of ``diag`` / ``offd``
    (see :func:`~particlesim.fast.implicit_precondition.precondition`). ``r``, ``s``, ``p``,
    ``ap`` are (n, 3) particle-major work vectors; ``stats`` (4,) int64 accumulates the CG
    iterations [0] and Jacobian products [1]; ``prof`` (empty, or see
    :mod:`particlesim.fast.cycles`) the preconditioner set-up's cycles.

    Held contacts (see :mod:`particlesim.solvers.contacts`): particles ``ct_i`` (K,) with unit
    normals ``ct_n`` (K, 3), sticking where ``ct_s`` is 1, get z = ``ct_z`` (K, 3) in their
    held directions, and CG runs on the filtered rest (from the residual of that start, its
    norm the reference of ``tol``); ``ct_l`` (K, 3) receives A z - b there.

    Returns the status: 0 converged (|r| <= tol |r0|), 1 negative curvature (p.Ap <= 0: A not
    positive definite), 2 no convergence in ``max_iter``.
    """
    d, n = b.shape
    contacts = ct_i.shape[0]
    agg = held_aggregates(hi, hv, ct_i, ct_s)
    t0 = clock(prof)
    direct = prepare(diag, offd, sp_i, sp_j, free, agg, hb, hv, lc, ct_i, ct_n, ct_s)
    lap(prof, SETUP, t0)
    zz = np.zeros((n, 3))
    bb = 0.0
    for i in range(n):
        for c in range(3):
            r[i, c] = 0.0
        for c in range(d):
            b[c, i] *= free[i]
            r[i, c] = b[c, i]
            bb += b[c, i] * b[c, i]
    if contacts:  # the prescribed normal parts, then the residual of that start, filtered
        for k in range(contacts):
            for c in range(3):
                zz[ct_i[k], c] = ct_z[k, c]
        matvec(diag, offd, sp_i, sp_j, free, zz, ap)
        stats[1] += 1
        bb = 0.0
        for i in range(n):
            for c in range(3):
                r[i, c] -= ap[i, c]
        hold(ct_i, ct_n, ct_s, r)
        for i in range(n):
            bb += r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1] + r[i, 2] * r[i, 2]
    b_norm = math.sqrt(bb)
    if b_norm == 0.0:
        return _held_end(diag, offd, sp_i, sp_j, free, ct_i, ct_l, b, zz, z, ap, stats)
    if warm:  # start from the guess (its held directions the prescribed ones): r = b - A zz
        for i in range(n):
            for c in range(3):
                ap[i, c] = 0.0
            for c in range(d):
                ap[i, c] = z[c, i] * free[i]
        hold(ct_i, ct_n, ct_s, ap)
        for i in range(n):
            for c in range(3):
                zz[i, c] += ap[i, c]
                r[i, c] = b[c, i] if c < d else 0.0
        matvec(diag, offd, sp_i, sp_j, free, zz, ap)
        stats[1] += 1
        for i in range(n):
            for c in range(3):
                r[i, c] -= ap[i, c]
        hold(ct_i, ct_n, ct_s, r)
        if math.sqrt(dot(r, r, hv)) <= tol * b_norm:  # the guess is a solution already
            return _held_end(diag, offd, sp_i, sp_j, free, ct_i, ct_l, b, zz, z, ap, stats)
    rs = 1.0
    for it in range(max_iter):
        # s = B r, p = s + beta p (one call site of the preconditioner: see the module doc)
        rs_new = apply(agg, hb, hv, lc, direct, r, s)
        hold(ct_i, ct_n, ct_s, s)  # r is filtered, so r . s is the filtered one's
        beta = rs_new / rs if it > 0 else 0.0
        rs = rs_new
        direction_product(diag, offd, sp_i, sp_j, free, hi, hv, s, p, beta, it == 0, ap)
        hold(ct_i, ct_n, ct_s, ap)
        stats[1] += 1
        pap = dot(p, ap, hv)
        if not (pap > 0.0 and math.isfinite(pap)):
            return 1
        alpha = rs / pap
        rr = advance(zz, r, p, ap, alpha, hv)
        stats[0] += 1
        if math.sqrt(rr) <= tol * b_norm:
            return _held_end(diag, offd, sp_i, sp_j, free, ct_i, ct_l, b, zz, z, ap, stats)
    return 2


# The vector steps of CG, chosen by the preconditioner's type like it (see
# :mod:`particlesim.fast.implicit_precondition`): over threads with the multigrid (2-D ``hv``,
# the large scenes), serial loops with the two-level block Jacobi (the small ones, where a
# thread start costs more than the loop).
def direction_product(
    diag, offd, sp_i, sp_j, free, hi, hv, s, p, beta, first, out
):  # fmt: skip  # pragma: no cover - resolved by numba
    """p = s free (the first direction), else p = s + beta p; then out = A p."""
    raise NotImplementedError("compiled only")


def dot(a, b, hv):  # pragma: no cover - resolved by numba
    """a . b of (n, 3) vectors."""
    raise NotImplementedError("compiled only")


def advance(zz, r, p, ap, alpha, hv):  # pragma: no cover - resolved by numba
    """zz += alpha p, r -= alpha ap; returns r . r."""
    raise NotImplementedError("compiled only")


@overload(direction_product)
def _direction_product(
    diag, offd, sp_i, sp_j, free, hi, hv, s, p, beta, first, out
):  # fmt: skip  # pragma: no cover - compiled
    if hv.ndim == 2:

        def threads(diag, offd, sp_i, sp_j, free, hi, hv, s, p, beta, first, out):
            par.direction_product(diag, offd, sp_i, sp_j, free, hi, s, p, beta, first, out)

        return threads

    def serial(diag, offd, sp_i, sp_j, free, hi, hv, s, p, beta, first, out):
        for i in range(s.shape[0]):
            for c in range(3):
                p[i, c] = s[i, c] * free[i] if first else s[i, c] + beta * p[i, c]
        matvec(diag, offd, sp_i, sp_j, free, p, out)

    return serial


@overload(dot)
def _dot(a, b, hv):  # pragma: no cover - compiled
    if hv.ndim == 2:
        return lambda a, b, hv: par.dot(a, b)

    def serial(a, b, hv):
        acc = 0.0
        for i in range(a.shape[0]):
            acc += a[i, 0] * b[i, 0] + a[i, 1] * b[i, 1] + a[i, 2] * b[i, 2]
        return acc

    return serial


@overload(advance)
def _advance(zz, r, p, ap, alpha, hv):  # pragma: no cover - compiled
    if hv.ndim == 2:
        return lambda zz, r, p, ap, alpha, hv: par.advance(zz, r, p, ap, alpha)

    def serial(zz, r, p, ap, alpha, hv):
        rr = 0.0
        for i in range(r.shape[0]):
            for c in range(3):
                zz[i, c] += alpha * p[i, c]
                r[i, c] -= alpha * ap[i, c]
            rr += r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1] + r[i, 2] * r[i, 2]
        return rr

    return serial


@_inline
def _held_end(
    diag, offd, sp_i, sp_j, free, ct_i, ct_l, b, zz, z, ap, stats
):  # pragma: no cover - compiled
    """z (d, n) = zz (n, 3), and A z - b at the held contacts into ct_l (K, 3); returns 0
    (converged)."""
    d, n = z.shape
    for c in range(d):
        for i in range(n):
            z[c, i] = zz[i, c]
    if ct_i.shape[0]:
        matvec(diag, offd, sp_i, sp_j, free, zz, ap)
        stats[1] += 1
        for k in range(ct_i.shape[0]):
            i = ct_i[k]
            for c in range(d):
                ct_l[k, c] = ap[i, c] - b[c, i]
    return 0


@_jit
def operator_products(
    x, v, tau, definite, m, free, fl_on, fl_k, fl_c, fl_w, an_i, an_p, an_k, an_c, an_r, sp_i,
    sp_j, sp_k, sp_c, sp_r, hi, hb, hv, lc, ct_i, ct_n, ct_s, vecs, out_a, out_b,
):  # fmt: skip  # pragma: no cover - compiled
    """For tests and diagnostics (compiled only when called): A(tau) assembled at (x, v) (the
    ``definite`` Jacobian, else the exact one) and its preconditioner B (of the system
    filtered at the held contacts ct_i, ct_n, ct_s, as CG sets it up) applied to each of
    ``vecs`` (k, n, 3) particle-major: out_a[k] = A vecs[k], out_b[k] = B vecs[k]. Returns
    whether the coarsest level was factored."""
    d, n = x.shape
    diag = np.empty((n, 3, 3))
    offd = np.empty((sp_i.shape[0], 3, 3))
    none = d < 0  # False, as a run-time bool (see implicit_operator.assemble)
    assemble(
        x, v, tau, definite, m, free, fl_on, fl_k, fl_c, fl_w, an_i, an_p, an_k, an_c, an_r,
        sp_i, sp_j, sp_k, sp_c, sp_r, none, x, x, diag, offd, hi, hv,
    )  # fmt: skip
    agg = held_aggregates(hi, hv, ct_i, ct_s)
    direct = prepare(diag, offd, sp_i, sp_j, free, agg, hb, hv, lc, ct_i, ct_n, ct_s)
    for k in range(vecs.shape[0]):
        matvec(diag, offd, sp_i, sp_j, free, vecs[k], out_a[k])
        apply(agg, hb, hv, lc, direct, vecs[k], out_b[k])
    return direct
