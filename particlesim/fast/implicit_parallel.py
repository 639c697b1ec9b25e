"""The multigrid solve's fine level over threads (compiled, numba, ``parallel``): the two
smoothing sweeps, the restriction and the prolongation of the fine level, the operator product
and the vector updates of conjugate gradients, the product A X of the set-up and of the
prolongator's minimization (:mod:`particlesim.fast.implicit_prolongator`), for the scenes the multigrid runs (from
:data:`~particlesim.fast.implicit_hierarchy.MULTIGRID_MIN` particles; the small scenes keep
the serial code, where starting threads would cost more than it saves).

The work is cut into a fixed number of parts, not one per thread: the fine rows into the
interiors and separators of :func:`~particlesim.fast.implicit_hierarchy.split_rows`, the
vectors and the coarse rows into :data:`CHUNKS` equal ranges. A Gauss-Seidel sweep visits the
interiors (at once), then the separators (at once); sums add each part's partial sum in part
order. So the results are the same for every thread count, a thread count of 1 included.
Vectors are particle-major (n, 3), like the serial kernels'.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba import prange

CHUNKS = 4  # the vectors' and the coarse rows' parts
# numba's parallel passes for explicit prange loops only (no array expressions to convert, no
# fusing of one phase's loop into the next)
PRANGE_ONLY = {
    "prange": True,
    "fusion": False,
    "comprehension": False,
    "reduction": False,
    "inplace_binop": False,
    "setitem": False,
    "numpy": False,
    "stencil": False,
}

_njit: Any = numba.njit  # its stubs do not list the wrapper options
# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions), fused
# multiply-adds but no reassociation (see implicit_precondition)
_opts = {
    "cache": True,
    "nogil": True,
    "error_model": "numpy",
    "boundscheck": False,
    "fastmath": {"contract"},
}


def _par() -> Any:
    # parfors not fused: each prange is one phase, all of it done before the next starts
    return _njit(parallel=dict(PRANGE_ONLY), **_opts)


_inner = _njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, **_opts)
_inline = _njit(inline="always", **_opts)


@_inline
def packed_couplings(hi, hb):  # pragma: no cover - compiled
    """The fine operator's blocks packed (their upper triangles, six numbers each: entry e's
    (00, 01, 02, 11, 12, 22) at 6 e .. 6 e + 5), a flat view of the last blocks of ``hb``
    (see :meth:`~particlesim.fast.implicit_hierarchy.Hierarchy.work`). The blocks are
    symmetric; the sweeps read these, a third fewer bytes than the 3x3 blocks (a fine sweep
    pair of the 64 x 64 cloth 0.25 ms with 3x3 blocks, 0.20 packed, one thread)."""
    o_meta = hi[0]
    rows, entries, np_, nw = hi[o_meta + 1], hi[o_meta + 2], hi[o_meta + 3], hi[o_meta + 4]
    n = hi[hi[2] + 1]
    o = entries + rows + np_ + nw + hi[hi[14] + n] + 1  # after the kept prolongator, its age
    k = (6 * hi[hi[4] + n] + 8) // 9
    return hb[o : o + k].reshape(9 * k)


@_inline
def pack_couplings(hi, hb, e0, e1):  # pragma: no cover - compiled
    """Entries e0..e1-1 of the fine operator (blocks in ``hb``) into their packed copies."""
    hs = packed_couplings(hi, hb)
    for e in range(e0, e1):
        hs[6 * e], hs[6 * e + 1], hs[6 * e + 2] = hb[e, 0, 0], hb[e, 0, 1], hb[e, 0, 2]
        hs[6 * e + 3], hs[6 * e + 4], hs[6 * e + 5] = hb[e, 1, 1], hb[e, 1, 2], hb[e, 2, 2]


@_inline
def _minus_couplings(hi, hs, x, o_col, e0, e1, a0, a1, a2):  # pragma: no cover - compiled
    """(a0, a1, a2) - sum over the fine entries e0..e1-1 of A_ij x_j, the blocks symmetric,
    packed (see :func:`packed_couplings`)."""
    for e in range(e0, e1):
        j = hi[o_col + e]
        x0, x1, x2 = x[j, 0], x[j, 1], x[j, 2]
        s00, s01, s02 = hs[6 * e], hs[6 * e + 1], hs[6 * e + 2]
        s11, s12, s22 = hs[6 * e + 3], hs[6 * e + 4], hs[6 * e + 5]
        a0 -= s00 * x0 + s01 * x1 + s02 * x2
        a1 -= s01 * x0 + s11 * x1 + s12 * x2
        a2 -= s02 * x0 + s12 * x1 + s22 * x2
    return a0, a1, a2


@_inline
def _row(hi, hb, hs, x, b, o_ptr, o_col, o_dinv, o_diag, i, zero):  # pragma: no cover
    """Row i of a block Gauss-Seidel sweep of the fine level,
    x_i = D_i^-1 (b_i - sum_{j != i} A_ij x_j), whose blocks are symmetric (the symmetric part
    of each spring's coupling), read packed from ``hs``. The diagonal entry splits the
    row: the columns before it, then (unless ``zero``: a forward sweep from x = 0, where the
    columns after the diagonal are still 0) those after it."""
    ed = hi[o_diag + i]
    a0, a1, a2 = _minus_couplings(hi, hs, x, o_col, hi[o_ptr + i], ed, b[i, 0], b[i, 1], b[i, 2])
    a0, a1, a2 = _minus_couplings(
        hi, hs, x, o_col, ed + 1, ed + 1 if zero else hi[o_ptr + i + 1], a0, a1, a2
    )
    d = o_dinv + i
    x[i, 0] = hb[d, 0, 0] * a0 + hb[d, 0, 1] * a1 + hb[d, 0, 2] * a2
    x[i, 1] = hb[d, 1, 0] * a0 + hb[d, 1, 1] * a1 + hb[d, 1, 2] * a2
    x[i, 2] = hb[d, 2, 0] * a0 + hb[d, 2, 1] * a1 + hb[d, 2, 2] * a2


@_inner
def _sweep(hi, hb, hs, x, b, o_dinv, lo, up, forward, zero):  # pragma: no cover - compiled
    """One block Gauss-Seidel sweep of the fine rows lo..up-1, forward or backward (see
    :func:`_row`)."""
    o_ptr, o_col, o_diag = hi[4], hi[6], hi[8]
    for t in range(up - lo):
        i = lo + t if forward else up - 1 - t
        _row(hi, hb, hs, x, b, o_ptr, o_col, o_dinv, o_diag, i, zero)


@_inner
def _range(q, parts, n):  # pragma: no cover - compiled
    """Rows of chunk q of ``parts`` equal chunks of n."""
    return (q * n) // parts, ((q + 1) * n) // parts


@_inner
def _residual_rows(hi, hs, s, res, lo, up, low, top):  # pragma: no cover - compiled
    """After the forward sweep from 0: the residual of rows lo..up-1 into res, -sum A_ij s_j
    over the columns j visited after row i: those after the diagonal and below ``top`` (a
    separator's own rows: the interior above it was visited before it), and those before
    ``low`` (an interior's separator below it, visited after it). Columns are sorted."""
    o_ptr, o_col, o_diag = hi[4], hi[6], hi[8]
    for i in range(lo, up):
        ed = hi[o_diag + i]
        first = hi[o_ptr + i]
        below = first  # the columns before ``low``
        while below < ed and hi[o_col + below] < low:
            below += 1
        above = ed + 1  # the columns after the diagonal, before ``top``
        while above < hi[o_ptr + i + 1] and hi[o_col + above] < top:
            above += 1
        a0, a1, a2 = _minus_couplings(hi, hs, s, o_col, first, below, 0.0, 0.0, 0.0)
        a0, a1, a2 = _minus_couplings(hi, hs, s, o_col, ed + 1, above, a0, a1, a2)
        res[i, 0], res[i, 1], res[i, 2] = a0, a1, a2


# Each phase over threads is one prange whose body calls one serial kernel on its part:
# numba's parallel passes then see small loop bodies (a first compile seconds shorter).
@_inner
def _down_interior(hi, hb, r, s, o_dinv, q):  # pragma: no cover - compiled
    """Interior q's forward sweep from 0, after its separator below (which it reads before
    its diagonal; the interior below that separator does not read it in this sweep) is set
    to 0."""
    o_bounds = hi[36]
    for i in range(hi[o_bounds + 2 * q - 1] if q > 0 else 0, hi[o_bounds + 2 * q]):
        s[i, 0] = s[i, 1] = s[i, 2] = 0.0
    fw = q >= 0  # True, as a run-time bool
    hs = packed_couplings(hi, hb)
    _sweep(hi, hb, hs, s, r, o_dinv, hi[o_bounds + 2 * q], hi[o_bounds + 2 * q + 1], fw, fw)


@_inner
def _down_separator(hi, hb, r, s, res, o_dinv, q):  # pragma: no cover - compiled
    """Separator q + 1's forward sweep, then its residual (its own later rows only)."""
    o_bounds = hi[36]
    lo, up = hi[o_bounds + 2 * q + 1], hi[o_bounds + 2 * q + 2]
    fw = q >= 0  # True, as a run-time bool
    hs = packed_couplings(hi, hb)
    _sweep(hi, hb, hs, s, r, o_dinv, lo, up, fw, not fw)
    _residual_rows(hi, hs, s, res, lo, up, 0, up)


@_inner
def _gather(hi, hb, res, hv, o_pb, o_b, n1, q):  # pragma: no cover - compiled
    """Chunk q of the restriction, gathered: hv[o_b + n1 + K] = sum_i P_iK^T res_i, each
    coarse row K its own sum (the fine prolongator's transpose)."""
    o_pt_ptr, o_pt_f = hi[38], hi[40]
    k0, k1 = _range(q, CHUNKS, hi[39] - o_pt_ptr - 1)
    for k in range(k0, k1):
        a0 = a1 = a2 = 0.0
        for t in range(hi[o_pt_ptr + k], hi[o_pt_ptr + k + 1]):
            f, i = hi[o_pt_f + 2 * t], hi[o_pt_f + 2 * t + 1]
            y0, y1, y2 = res[i, 0], res[i, 1], res[i, 2]
            a0 += hb[o_pb + f, 0, 0] * y0 + hb[o_pb + f, 1, 0] * y1 + hb[o_pb + f, 2, 0] * y2
            a1 += hb[o_pb + f, 0, 1] * y0 + hb[o_pb + f, 1, 1] * y1 + hb[o_pb + f, 2, 1] * y2
            a2 += hb[o_pb + f, 0, 2] * y0 + hb[o_pb + f, 1, 2] * y1 + hb[o_pb + f, 2, 2] * y2
        hv[o_b + n1 + k, 0], hv[o_b + n1 + k, 1], hv[o_b + n1 + k, 2] = a0, a1, a2


@_par()
def fine_down(hi, hb, hv, r, s, o_dinv, o_pb, o_b, o_res, n1):  # pragma: no cover - compiled
    """The fine level's half of the V-cycle before the coarse correction: s = the forward
    block Gauss-Seidel sweep from 0 on r (interiors, then separators), then the next level's
    right-hand side hv[o_b + n1 + K] = (P^T (r - A s))_K, the residual kept in
    hv[o_res + i]."""
    n = s.shape[0]
    o_bounds = hi[36]
    parts = (hi[37] - o_bounds) // 2
    res = hv[o_res:]
    for q in prange(parts):
        _down_interior(hi, hb, r, s, o_dinv, q)
    for q in prange(parts - 1):
        _down_separator(hi, hb, r, s, res, o_dinv, q)
    for q in prange(parts):  # interior q's residual: its separator below was visited after it
        lo, up = hi[o_bounds + 2 * q], hi[o_bounds + 2 * q + 1]
        _residual_rows(hi, packed_couplings(hi, hb), s, res, lo, up, lo if q > 0 else 0, n)
    for q in prange(CHUNKS):
        _gather(hi, hb, res, hv, o_pb, o_b, n1, q)


@_inner
def prolong(hi, hb, x, xo, y, o_p_ptr, o_p_col, o_pb, r0, r1, n1):  # pragma: no cover
    """x[xo + i - r0] += sum_K P_iK y[n1 + K] for the rows r0..r1-1 of a level (every level's
    prolongation; the fine level's by chunks over threads)."""
    for i in range(r0, r1):
        k0 = xo + i - r0
        a0, a1, a2 = x[k0, 0], x[k0, 1], x[k0, 2]
        for f in range(hi[o_p_ptr + i], hi[o_p_ptr + i + 1]):
            k = n1 + hi[o_p_col + f]
            y0, y1, y2 = y[k, 0], y[k, 1], y[k, 2]
            a0 += hb[o_pb + f, 0, 0] * y0 + hb[o_pb + f, 0, 1] * y1 + hb[o_pb + f, 0, 2] * y2
            a1 += hb[o_pb + f, 1, 0] * y0 + hb[o_pb + f, 1, 1] * y1 + hb[o_pb + f, 1, 2] * y2
            a2 += hb[o_pb + f, 2, 0] * y0 + hb[o_pb + f, 2, 1] * y1 + hb[o_pb + f, 2, 2] * y2
        x[k0, 0], x[k0, 1], x[k0, 2] = a0, a1, a2


@_inner
def _up_interior(hi, hb, r, s, o_dinv, q):  # pragma: no cover - compiled
    """Interior q's backward sweep; returns r . s over it and its separator below."""
    o_bounds = hi[36]
    bw = q < 0  # False, as a run-time bool
    lo, up = hi[o_bounds + 2 * q], hi[o_bounds + 2 * q + 1]
    _sweep(hi, hb, packed_couplings(hi, hb), s, r, o_dinv, lo, up, bw, bw)
    acc = 0.0
    for i in range(hi[o_bounds + 2 * q - 1] if q > 0 else 0, up):
        acc += r[i, 0] * s[i, 0] + r[i, 1] * s[i, 1] + r[i, 2] * s[i, 2]
    return acc


@_par()
def fine_up(hi, hb, hv, r, s, o_dinv, o_pb, n1):  # pragma: no cover - compiled
    """The fine level's half after the coarse correction: s += P y (y the next level's
    solution in hv[n1:]), then the backward sweep (separators, then interiors: the forward
    sweep's adjoint, so the V-cycle stays symmetric); returns r . s."""
    o_bounds = hi[36]
    parts = (hi[37] - o_bounds) // 2
    bw = parts < 0  # False, as a run-time bool
    for q in prange(CHUNKS):
        i0, i1 = _range(q, CHUNKS, s.shape[0])
        prolong(hi, hb, s, i0, hv, hi[14], hi[16], o_pb, i0, i1, n1)
    for q in prange(parts - 1):  # the separators
        lo, up = hi[o_bounds + 2 * q + 1], hi[o_bounds + 2 * q + 2]
        _sweep(hi, hb, packed_couplings(hi, hb), s, r, o_dinv, lo, up, bw, bw)
    part = np.zeros(parts)
    for q in prange(parts):
        part[q] = _up_interior(hi, hb, r, s, o_dinv, q)
    return chunk_total(part)


@_inner
def chunk_total(part):  # pragma: no cover - compiled
    """The sum of the parts' partial sums, in part order (the same for every thread count)."""
    total = 0.0
    for q in range(part.shape[0]):
        total += part[q]
    return total


@_inner
def _dot_rows(a, b, i0, i1):  # pragma: no cover - compiled
    acc = 0.0
    for i in range(i0, i1):
        acc += a[i, 0] * b[i, 0] + a[i, 1] * b[i, 1] + a[i, 2] * b[i, 2]
    return acc


@_par()
def dot(a, b):  # pragma: no cover - compiled
    """a . b over (n, 3) vectors, by chunks added in order."""
    n = a.shape[0]
    part = np.zeros(CHUNKS)
    for q in prange(CHUNKS):
        i0, i1 = _range(q, CHUNKS, n)
        part[q] = _dot_rows(a, b, i0, i1)
    return chunk_total(part)


@_inner
def _advance_rows(zz, r, p, ap, alpha, i0, i1):  # pragma: no cover - compiled
    acc = 0.0
    for i in range(i0, i1):
        for c in range(3):
            zz[i, c] += alpha * p[i, c]
            r[i, c] -= alpha * ap[i, c]
        acc += r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1] + r[i, 2] * r[i, 2]
    return acc


@_par()
def advance(zz, r, p, ap, alpha):  # pragma: no cover - compiled
    """zz += alpha p, r -= alpha ap; returns r . r."""
    n = r.shape[0]
    part = np.zeros(CHUNKS)
    for q in prange(CHUNKS):
        i0, i1 = _range(q, CHUNKS, n)
        part[q] = _advance_rows(zz, r, p, ap, alpha, i0, i1)
    return chunk_total(part)


@_inline
def spring_chunks(hi):  # pragma: no cover - compiled
    """Where the hierarchy's spring chunks are (its SPR_PTR slot): (offset of the pointers,
    the number of chunks); chunk q's springs are hi[o + q] .. hi[o + q + 1] - 1, the rest
    (across chunks or at a pinned particle) hi[o + chunks] .. hi[o + chunks + 1] - 1."""
    return hi[42], hi[43] - hi[42] - 2


@_inner
def _chunk_product(
    diag, offd, sp_i, sp_j, free, hi, s, p, beta, first, out, q, chunks
):  # fmt: skip  # pragma: no cover - compiled
    """Chunk q of the particles: p = s free (the first direction) or s + beta p there, then
    its diagonal blocks' and inside springs' terms of A p (which read p of this chunk
    only)."""
    o_ptr = spring_chunks(hi)[0]
    i0, i1 = _range(q, chunks, p.shape[0])
    for i in range(i0, i1):
        w = free[i]
        for c in range(3):
            p[i, c] = s[i, c] * w if first else s[i, c] + beta * p[i, c]
        p0, p1, p2 = p[i, 0], p[i, 1], p[i, 2]
        out[i, 0] = w * (diag[i, 0, 0] * p0 + diag[i, 0, 1] * p1 + diag[i, 0, 2] * p2)
        out[i, 1] = w * (diag[i, 1, 0] * p0 + diag[i, 1, 1] * p1 + diag[i, 1, 2] * p2)
        out[i, 2] = w * (diag[i, 2, 0] * p0 + diag[i, 2, 1] * p1 + diag[i, 2, 2] * p2)
    for e in range(hi[o_ptr + q], hi[o_ptr + q + 1]):
        _spring(offd, sp_i, sp_j, e, p, out, 1.0, 1.0)


@_par()
def direction_product(
    diag, offd, sp_i, sp_j, free, hi, s, p, beta, first, out
):  # fmt: skip  # pragma: no cover - compiled
    """CG's search direction p = s free (the first) or s + beta p, and out = A p (see
    :func:`particlesim.fast.implicit_operator.matvec`): each chunk of particles its part of p,
    its diagonal blocks and the springs inside it (over threads), then the springs across
    chunks or at a pinned particle (the hierarchy's spring chunks: the springs in
    :func:`~particlesim.fast.implicit_hierarchy.spring_order`); 0 on pinned particles."""
    o_ptr, chunks = spring_chunks(hi)
    for q in prange(chunks):
        _chunk_product(diag, offd, sp_i, sp_j, free, hi, s, p, beta, first, out, q, chunks)
    for e in range(hi[o_ptr + chunks], hi[o_ptr + chunks + 1]):
        _spring(offd, sp_i, sp_j, e, p, out, free[sp_i[e]], free[sp_j[e]])


@_inline
def _spring(offd, sp_i, sp_j, e, p, out, wa, wb):  # pragma: no cover - compiled
    """Spring e's two terms of A p, weighted wa at its first end, wb at its second."""
    a, b = sp_i[e], sp_j[e]
    pa0, pa1, pa2 = p[a, 0], p[a, 1], p[a, 2]
    pb0, pb1, pb2 = p[b, 0], p[b, 1], p[b, 2]
    for r in range(3):
        o0, o1, o2 = offd[e, r, 0], offd[e, r, 1], offd[e, r, 2]
        out[a, r] -= wa * (o0 * pb0 + o1 * pb1 + o2 * pb2)
        out[b, r] -= wb * (o0 * pa0 + o1 * pa1 + o2 * pa2)


@_inline
def put_column(blk, c, y0, y1, y2, first):  # pragma: no cover - compiled
    """Column c of the 3x3 block ``blk``: (y0, y1, y2) written when ``first`` (a sum's first
    term: nothing is zeroed before), else added."""
    if first:
        blk[0, c], blk[1, c], blk[2, c] = y0, y1, y2
    else:
        blk[0, c] += y0
        blk[1, c] += y1
        blk[2, c] += y2


@_inner
def a_times_range(hi, hb, src, dst, e0, e1, t, r0):  # pragma: no cover - compiled
    """W = A X for the operator entries e0..e1-1 (whole rows) of the level whose first row is
    r0, X with P's pattern
    (blocks ``src[f]`` for every P entry f), into ``dst[w]`` for every W entry w those rows
    have; ``t``: the position in W_IDX of entry e0's first pair (see the W_* slots of
    :mod:`particlesim.fast.implicit_hierarchy`). Each block of A once, times every entry of
    X in its column's row."""
    o_a_col = hi[6]
    o_p_ptr = hi[14]
    o_w_idx = hi[24]
    for e in range(e0, e1):
        j = r0 + hi[o_a_col + e]
        a00, a01, a02 = hb[e, 0, 0], hb[e, 0, 1], hb[e, 0, 2]
        a10, a11, a12 = hb[e, 1, 0], hb[e, 1, 1], hb[e, 1, 2]
        a20, a21, a22 = hb[e, 2, 0], hb[e, 2, 1], hb[e, 2, 2]
        for f in range(hi[o_p_ptr + j], hi[o_p_ptr + j + 1]):
            w = hi[o_w_idx + t]
            t += 1
            pf = src[f]
            wb = dst[w if w >= 0 else -1 - w]
            for c in range(3):
                q0, q1, q2 = pf[0, c], pf[1, c], pf[2, c]
                y0 = a00 * q0 + a01 * q1 + a02 * q2
                y1 = a10 * q0 + a11 * q1 + a12 * q2
                y2 = a20 * q0 + a21 * q1 + a22 * q2
                put_column(wb, c, y0, y1, y2, w < 0)


@_inner
def _a_times_chunk(hi, hb, src, dst, q):  # pragma: no cover - compiled
    """Chunk q of the fine rows of W = A X (see :func:`a_times_range`)."""
    o_a_ptr = hi[4]
    n = hi[hi[2] + 1]
    i0, i1 = _range(q, CHUNKS, n)
    t = hi[hi[22]] + hi[hi[46] + q]  # W_OFF of the fine level, then the chunk's W_CHUNK
    a_times_range(hi, hb, src, dst, hi[o_a_ptr + i0], hi[o_a_ptr + i1], t, 0)


@_par()
def fine_a_times(hi, hb, src, dst):  # pragma: no cover - compiled
    """W = A X on the fine level by chunks of rows (each W entry written by its row's
    chunk alone: the same results for every thread count)."""
    for q in prange(CHUNKS):
        _a_times_chunk(hi, hb, src, dst, q)
