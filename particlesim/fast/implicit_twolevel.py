"""The preconditioner of the implicit solvers' CG for scenes below
:data:`~particlesim.fast.implicit_hierarchy.MULTIGRID_MIN` particles with springs (compiled,
numba): block Jacobi (each particle's 3x3 block of A inverted) plus an additive coarse
correction on about :data:`COARSE_AGGREGATES` aggregates of spring-connected particles
(piecewise-constant translations, the Galerkin coarse matrix factored by Cholesky). Vectors are
particle-major (n, 3); pinned particles (``free`` = 0) get a zero block, so the preconditioned
vectors are 0 there (see :mod:`particlesim.fast.implicit_operator`). It compiles in a fraction
of the multigrid's time, and below about a thousand particles its solves cost about as much.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

COARSE_AGGREGATES = 48  # about this many aggregates in the coarse space
COARSE_MIN_PARTICLES = 64  # fewer particles joined by springs: block Jacobi alone

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_njit: Any = numba.njit  # its stubs do not list the wrapper options
_jit = _njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)
# kernels only called from compiled code: no CPython or C wrappers to compile
_inner = _njit(
    cache=True,
    nogil=True,
    error_model="numpy",
    boundscheck=False,
    no_cpython_wrapper=True,
    no_cfunc_wrapper=True,
)


def coarse_space(
    n: int, sp_i: np.ndarray, sp_j: np.ndarray, free: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arrays of the two-level preconditioner, built once per run from the spring graph:
    (agg (n,), inv (n, 3, 3), rc (3G,), the coarse factor's storage (3G, 3G)); G = 0 (block
    Jacobi alone) below :data:`COARSE_MIN_PARTICLES` free particles with springs."""
    springy = np.zeros(n, dtype=bool)
    springy[sp_i] = True
    springy[sp_j] = True
    count = int(np.count_nonzero(springy & (free != 0)))
    groups = 0
    agg = np.full(n, -1, dtype=np.int64)
    if count >= COARSE_MIN_PARTICLES:
        size = max(8, -(-count // COARSE_AGGREGATES))
        agg, g = aggregate(n, sp_i, sp_j, free, size)
        groups = int(g)
    m = 3 * groups
    return agg, np.zeros((n, 3, 3)), np.zeros(m), np.zeros((m, m))


@_inner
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


def aggregate(n, sp_i, sp_j, free, size):
    """Group the free particles that springs join into connected aggregates of about ``size``
    particles (breadth-first from the lowest unassigned index; remnants smaller than size/2
    join a neighbouring aggregate). Returns agg (n,) int64: each particle's aggregate, -1 for
    pinned particles and those without springs; and the number of aggregates.

    Plain Python, once per run, for the scenes below MULTIGRID_MIN particles this
    preconditioner serves (a few ms at 1000 particles): compiled, it cost 1.5 s of the
    scene's first compile."""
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


@_inner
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
    # an aggregate left without members (all of them held by contacts: agg -1 there, see
    # implicit_cg.pcg) gets the identity, so the factor exists
    for a in range(m):
        if lc[a, a] == 0.0:
            lc[a, a] = 1.0
    # symmetrize (the exact damping Jacobian is not symmetric), then Cholesky
    for a in range(m):
        for b in range(a):
            avg = 0.5 * (lc[a, b] + lc[b, a])
            lc[a, b] = avg
            lc[b, a] = avg
    return cholesky_in_place(lc, m)


@_inner
def cholesky_in_place(lc, m):  # pragma: no cover - compiled
    """The lower Cholesky factor of the symmetric lc[:m, :m], in place; False when it is not
    positive definite (a pivot <= 0 or nan). Both coarse solves use it (two-level, multigrid)."""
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


@_inner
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


@_inner
def precondition(inv, agg, lc, coarse, r, s, rc):  # pragma: no cover - compiled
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
