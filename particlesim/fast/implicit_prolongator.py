"""The fine level's prolongator of the implicit solvers' multigrid (compiled, numba), by energy
minimization (Mandel, Brezina & Vanek 1999; Olson, Schroder & Tuminaro 2011, the method of
pyamg's ``energy_prolongation_smoother``): of all P with the pattern of the smoothed
aggregation one (row i: the aggregates of i and of its neighbours, see
:mod:`particlesim.fast.implicit_hierarchy`) that keep the rigid translations (the blocks of
every aggregated row sum to I, as the tentative T's do), conjugate gradients from T toward
the one of least energy, the trace of P^T A P (every coarse basis function's energy), for
:data:`ITERATIONS` steps, preconditioned by the rows' Gershgorin bounds.

It adapts the coarse space to the operator. Where a hanging cloth is stretched (along its
pinned edge, under the weight below), the Jacobi-smoothed P = (I - w D^-1 A) T of the coarser
levels leaves the slowest modes of the preconditioned operator there: on the 64 x 64 cloth of
``benchmarks/bench_cloth.py``, swinging, CG took 57 iterations a step with it, 40 with this one
(measured over 300 steps). The minimization costs about :data:`ITERATIONS` products with A,
so it runs every :data:`REFRESH` linearizations and its P is kept in between (the coarse
operators P^T A P are recomputed at every one): a P some steps old costs iterations while the
cloth moves fast (30 a step just after a refresh, up to 50 eight steps later, in the cloth's
fall), which the iterations saved outweigh (REFRESH 4, 6, 8, 12 and ITERATIONS 4, 6, 8, 12
measured; see benchmarks/README.md). The coarser levels, about a tenth of the work, keep
the Jacobi-smoothed prolongators.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba import prange

from particlesim.fast.implicit_parallel import (
    CHUNKS,
    PRANGE_ONLY,
    a_times_range,
    chunk_total,
    fine_a_times,
)

# as implicit_precondition: cached, IEEE division, fused multiply-adds without reassociation
_opts = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}
_opts["fastmath"] = {"contract"}
_njit: Any = numba.njit
_inner = _njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, **_opts)
# the minimization's steps over threads by chunks of rows, sums added chunk by chunk in order
# (the same results for every thread count; see implicit_parallel)
_par = _njit(parallel=dict(PRANGE_ONLY), **_opts)

ITERATIONS = 8  # CG steps of the minimization (measured: see benchmarks/README.md)
REFRESH = 8  # linearizations that share one minimized prolongator


@_inner
def a_times(hi, hb, lev, src, dst):  # pragma: no cover - compiled
    """W = A_lev X for X with P's pattern (blocks ``src[f]`` for every P entry f of the level)
    into ``dst[w]`` for every W entry w (see
    :func:`~particlesim.fast.implicit_parallel.a_times_range`); the fine level's over
    threads."""
    if lev == 0:
        fine_a_times(hi, hb, src, dst)
        return
    o_row_off = hi[2]
    o_a_ptr = hi[4]
    r0, r1 = hi[o_row_off + lev], hi[o_row_off + lev + 1]
    a_times_range(hi, hb, src, dst, hi[o_a_ptr + r0], hi[o_a_ptr + r1], hi[hi[22] + lev], r0)


@_inner
def _rows(hi, q):  # pragma: no cover - compiled
    """Chunk q of the fine rows: (first row, row after its last)."""
    n = hi[hi[2] + 1]
    return (q * n) // CHUNKS, ((q + 1) * n) // CHUNKS


@_inner
def _scale_rows(hi, gw, res, z, q):  # pragma: no cover - compiled
    """z = G^-1 res on chunk q's rows (gw: 1 / each scalar row's Gershgorin bound); returns
    res . z there."""
    o_p_ptr = hi[14]
    i0, i1 = _rows(hi, q)
    acc = 0.0
    for i in range(i0, i1):
        g0, g1, g2 = gw[i, 0], gw[i, 1], gw[i, 2]
        for f in range(hi[o_p_ptr + i], hi[o_p_ptr + i + 1]):
            for c in range(3):
                a0, a1, a2 = res[f, 0, c], res[f, 1, c], res[f, 2, c]
                z[f, 0, c], z[f, 1, c], z[f, 2, c] = g0 * a0, g1 * a1, g2 * a2
                acc += g0 * a0 * a0 + g1 * a1 * a1 + g2 * a2 * a2
    return acc


@_inner
def _direction_rows(hi, z, d, beta, first, q):  # pragma: no cover - compiled
    """d = z (the first direction) or z + beta d on chunk q's rows."""
    o_p_ptr = hi[14]
    i0, i1 = _rows(hi, q)
    for f in range(hi[o_p_ptr + i0], hi[o_p_ptr + i1]):
        for r in range(3):
            for c in range(3):
                d[f, r, c] = z[f, r, c] if first else z[f, r, c] + beta * d[f, r, c]


@_inner
def _project_rows(hi, wb, ad, d, q):  # pragma: no cover - compiled
    """ad = (A d) on P's pattern (gathered from W = A d in ``wb``), projected onto the
    matrices whose blocks sum to 0 in every row (the constraint's tangent space: each row's
    mean block subtracted; a row of one aggregate is T's, fixed: 0), on chunk q's rows;
    returns d . ad there."""
    o_p_ptr = hi[14]
    o_pw = hi[44]
    i0, i1 = _rows(hi, q)
    acc = 0.0
    for i in range(i0, i1):
        f0, f1 = hi[o_p_ptr + i], hi[o_p_ptr + i + 1]
        if f1 - f0 < 2:
            for f in range(f0, f1):
                for r in range(3):
                    for c in range(3):
                        ad[f, r, c] = 0.0
            continue
        g = 1.0 / (f1 - f0)
        for r in range(3):
            for c in range(3):
                mean = 0.0
                for f in range(f0, f1):
                    mean += wb[hi[o_pw + f], r, c]
                mean *= g
                for f in range(f0, f1):
                    v = wb[hi[o_pw + f], r, c] - mean
                    ad[f, r, c] = v
                    acc += d[f, r, c] * v
    return acc


@_inner
def _update_rows(hi, p, res, d, ad, alpha, q):  # pragma: no cover - compiled
    """p += alpha d, res -= alpha ad on chunk q's rows."""
    o_p_ptr = hi[14]
    i0, i1 = _rows(hi, q)
    for f in range(hi[o_p_ptr + i0], hi[o_p_ptr + i1]):
        for r in range(3):
            for c in range(3):
                p[f, r, c] += alpha * d[f, r, c]
                res[f, r, c] -= alpha * ad[f, r, c]


@_par
def _scaled(hi, gw, res, z):  # pragma: no cover - compiled
    part = np.zeros(CHUNKS)
    for q in prange(CHUNKS):
        part[q] = _scale_rows(hi, gw, res, z, q)
    return chunk_total(part)


@_par
def _direction(hi, z, d, beta, first):  # pragma: no cover - compiled
    for q in prange(CHUNKS):
        _direction_rows(hi, z, d, beta, first, q)


@_par
def _projected(hi, wb, ad, d):  # pragma: no cover - compiled
    part = np.zeros(CHUNKS)
    for q in prange(CHUNKS):
        part[q] = _project_rows(hi, wb, ad, d, q)
    return chunk_total(part)


@_par
def _update(hi, p, res, d, ad, alpha):  # pragma: no cover - compiled
    for q in prange(CHUNKS):
        _update_rows(hi, p, res, d, ad, alpha, q)


@_inner
def energy_prolongator(hi, hb, out, iterations):  # pragma: no cover - compiled
    """The fine level's prolongator into ``out`` (the fine P entries' blocks) from the fine
    operator's blocks in ``hb`` (A's symmetric part, written by the set-up); the W blocks of
    ``hb`` are overwritten (the set-up writes them afterwards)."""
    o_meta = hi[0]
    rows, entries, np_ = hi[o_meta + 1], hi[o_meta + 2], hi[o_meta + 3]
    o_row_off = hi[2]
    o_a_ptr = hi[4]
    o_p_ptr = hi[14]
    o_pdiag = hi[20]
    o_wb = entries + rows + np_
    n = hi[o_row_off + 1]
    m = hi[o_p_ptr + n]
    p = np.empty((m, 3, 3))
    res = np.empty((m, 3, 3))
    z = np.empty((m, 3, 3))
    d = np.empty((m, 3, 3))
    ad = np.empty((m, 3, 3))
    wb = hb[o_wb:]
    gw = np.empty((n, 3))  # 1 / each scalar row's Gershgorin bound sum_j |A_rj|
    for i in range(n):
        for r in range(3):
            g = 0.0
            for e in range(hi[o_a_ptr + i], hi[o_a_ptr + i + 1]):
                g += abs(hb[e, r, 0]) + abs(hb[e, r, 1]) + abs(hb[e, r, 2])
            gw[i, r] = 1.0 / g if g > 0.0 else 0.0
    # P = T; the residual -A T on the pattern, projected
    for i in range(n):
        fd = hi[o_pdiag + i]
        for f in range(hi[o_p_ptr + i], hi[o_p_ptr + i + 1]):
            for r in range(3):
                for c in range(3):
                    p[f, r, c] = 1.0 if f == fd and r == c else 0.0
    a_times(hi, hb, 0, p, wb)
    _projected(hi, wb, res, p)
    for f in range(m):
        for r in range(3):
            for c in range(3):
                res[f, r, c] = -res[f, r, c]
    rz_old = 1.0
    for it in range(iterations):
        # z = G^-1 res (a row scaling keeps the constraint), then the direction d = z + beta d
        rz = _scaled(hi, gw, res, z)
        if not rz > 0.0:
            break
        beta = rz / rz_old if it > 0 else 0.0
        rz_old = rz
        _direction(hi, z, d, beta, it == 0)
        # A d restricted to the pattern (gathered from W = A d), projected
        a_times(hi, hb, 0, d, wb)
        dad = _projected(hi, wb, ad, d)
        if not dad > 0.0:
            break
        _update(hi, p, res, d, ad, rz / dad)
    for f in range(m):
        for r in range(3):
            for c in range(3):
                out[f, r, c] = p[f, r, c]


@_inner
def fine_prolongator(hi, hb, ct_i, ct_n, ct_s):  # pragma: no cover - compiled
    """The fine level's P blocks for this linearization (the operator's blocks written): the
    kept energy-minimized prolongator, computed anew when it has served :data:`REFRESH`
    linearizations (or never was), filtered at the held contacts (particles ``ct_i``, unit
    normals ``ct_n``, sticking ``ct_s``): P' = S P, S = I - n n^T sliding, 0 sticking, so
    the coarse operators are the Galerkin ones of the filtered system S A S."""
    o_meta = hi[0]
    rows, entries, np_, nw = hi[o_meta + 1], hi[o_meta + 2], hi[o_meta + 3], hi[o_meta + 4]
    o_p_ptr = hi[14]
    o_pb = entries + rows
    o_ps = entries + rows + np_ + nw  # the kept prolongator, then its age
    n = hi[hi[2] + 1]
    m = hi[o_p_ptr + n]
    kept = hb[o_ps : o_ps + m]
    if hb[o_ps + m, 0, 0] <= 0.0:
        energy_prolongator(hi, hb, kept, ITERATIONS)
        hb[o_ps + m, 0, 0] = REFRESH
    hb[o_ps + m, 0, 0] -= 1.0
    for f in range(m):
        for r in range(3):
            for c in range(3):
                hb[o_pb + f, r, c] = kept[f, r, c]
    for k in range(ct_i.shape[0]):
        i = ct_i[k]
        n0, n1, n2 = ct_n[k, 0], ct_n[k, 1], ct_n[k, 2]
        for f in range(hi[o_p_ptr + i], hi[o_p_ptr + i + 1]):
            pf = hb[o_pb + f]
            for c in range(3):
                if ct_s[k]:
                    pf[0, c] = pf[1, c] = pf[2, c] = 0.0
                    continue
                a = n0 * pf[0, c] + n1 * pf[1, c] + n2 * pf[2, c]
                pf[0, c] -= a * n0
                pf[1, c] -= a * n1
                pf[2, c] -= a * n2


def kept(hi: np.ndarray, hb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For tests and diagnostics: the fine level's kept prolongator in the work blocks ``hb``
    of hierarchy ``hi`` as CSR of 3x3 blocks: (pointers (n + 1,), aggregate of each entry,
    its blocks, the age slot (1, 3, 3), whose [0, 0, 0] is how many more linearizations it
    serves: 0 computes it anew at the next one); the last two are views into hb."""
    meta = hi[0]  # the slots META, ROW_OFF, P_PTR, P_COL, read as the kernels do
    rows, entries, np_, nw = (int(hi[meta + k]) for k in range(1, 5))
    n = int(hi[hi[2] + 1])
    ptr = hi[hi[14] : hi[14] + n + 1]
    m = int(ptr[-1])
    col = hi[hi[16] : hi[16] + m]
    start = entries + rows + np_ + nw
    return ptr.copy(), col.copy(), hb[start : start + m], hb[start + m : start + m + 1]
