"""The structure of the implicit solvers' multigrid preconditioner (numpy, once per run): the
aggregates of every level, the sparsity patterns of the operators A_l, the prolongators P_l and
the products A_l P_l, and the index lists that let the compiled kernels of
:mod:`particlesim.fast.implicit_precondition` recompute every level's numbers for each new
linearization with straight loops (no searching, no allocation).

Smoothed aggregation (Vanek, Mandel & Brezina 1996): the free particles that springs join are
grouped into aggregates (:func:`aggregate`); the tentative prolongator T maps an aggregate's
three translations (the rigid translations, the near-null space of a spring network) onto its
members; P = (I - w D^-1 A) T with D the 3x3 block diagonal and w = 2/3 on the coarser levels,
the energy-minimized P of :mod:`particlesim.fast.implicit_prolongator` (the same pattern) on
the fine one, and A_{l+1} = P^T A_l P (Galerkin). Levels are built until about
:data:`COARSEST` aggregates remain, whose operator is factored densely.

Everything is packed into one int64 array (:class:`Hierarchy`): a header of (start, stop)
slots, then the arrays; the float work arrays are sized from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COARSEST = 40  # at most this many aggregates on the coarsest (densely factored) level
MAX_LEVELS = 8
MIN_PARTICLES = 64  # fewer free particles joined by springs: one level (block Jacobi)
# fewer free particles joined by springs: the two-level block Jacobi, and the scene compiles
# no multigrid (whose kernels add seconds to a first compile); measured
# (benchmarks/bench_cloth.py, CPU ms per step): 32 x 32 cloth (1024 particles) 6.5 with the
# two-level method, 5.0 with multigrid; 64 x 64 (4096) 53 against 34
MULTIGRID_MIN = 1024

# the int slots (each an int64 array in the packed ``hi``; see the kernels for their use)
(
    META,  # [levels, rows, entries, p entries, w entries]
    ROW_OFF,  # (L + 1,) first block row of each level in the concatenated levels
    A_PTR,  # (rows + 1,) CSR pointers of every level's operator (global entry indices)
    A_COL,  # (entries,) column inside its level
    E_DIAG,  # (rows,) the diagonal entry of each row
    E_AB,  # (P,) the fine entry (a, b) of spring p (-1: a pinned end)
    E_BA,  # (P,) the fine entry (b, a)
    P_PTR,  # (rows + 1,) CSR pointers of the prolongators (the coarsest level's rows empty)
    P_COL,  # (p entries,) column: the aggregate in the next level
    PA,  # (entries,) the P entry (i, agg(j)) that operator entry (i, j) smooths into, or -1
    PDIAG,  # (rows,) the P entry (i, agg(i)), or -1
    W_OFF,  # (L,) first pair of each level's product W = A P
    W_IDX,  # (T,) for every operator entry a = (i, j) in order and every P entry p of row j
    # in order: the W entry w of W[w] += A[a] P[p], as -1 - w for the first term of w
    # (written, not added: W is not zeroed)
    W_PTR,  # (rows + 1,) CSR pointers of W (the coarsest level's rows empty)
    C_OFF,  # (L,) first pair of each level's coarse product A_{l+1} = P^T W
    C_IDX,  # (T,) for every P entry p = (i, I) in order and every W entry w = (i, J) of row i
    # in order: the coarse entry c = (I, J) of A[c] += P[p]^T W[w] where J >= I (the upper
    # triangle; -2 - c for the first term of c), -1 where J < I (the mirror of (J, I))
    MIRROR,  # (entries,) the entry (j, i) of every entry (i, j) of each level
    SP_FIRST,  # (P,) 1 for the first spring of each fine coupling (written, not added)
    BOUNDS,  # (2 parts,) the fine level's parts (see :func:`split_rows`)
    PT_PTR,  # (aggregates + 1,) CSR pointers of the fine prolongator's transpose
    PT_F,  # (2 p entries of the fine level,) its P entries and their rows (pairs), aggregate
    # by aggregate, by fine row
    SPR_PTR,  # (CHUNKS + 2,) the springs of each chunk of particles, then the rest
    P_W,  # (fine p entries,) the W entry (i, J) of every fine P entry (i, J) (W's pattern
    # holds P's): A times a matrix of P's pattern, restricted to it, gathered from W
    W_CHUNK,  # (CHUNKS,) where in W_IDX each chunk of the fine rows starts (their W = A P
    # over threads)
) = range(24)
SLOTS = 24
PARTS = 4  # the fine level's parts (threads share them; the results do not depend on threads)
CHUNKS = 4  # the chunks of particles whose springs a product with A takes over threads


@dataclass
class Hierarchy:
    """The packed structure: ``hi`` int64 (header of SLOTS (start, stop) pairs, then the
    arrays); ``levels`` (1: the particles alone, the preconditioner is block Jacobi), ``rows``
    (block rows of all levels), ``entries``, ``p_entries``, ``w_entries`` (3x3 blocks of A, P
    and W), ``coarse`` (block rows of the densely factored coarsest level, 0 for one level)."""

    hi: np.ndarray
    levels: int
    rows: int
    entries: int
    p_entries: int
    w_entries: int
    coarse: int

    def work(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Float work arrays: blocks hb (entries + rows + p + w + fine p + 1 + packed, 3, 3)
        (A, D^-1, P, W, then the fine level's energy-minimized prolongator kept between
        linearizations and its age, see :mod:`particlesim.fast.implicit_prolongator`, then
        the fine blocks of A packed six numbers each, see
        :func:`~particlesim.fast.implicit_parallel.packed_couplings`), vectors hv (3 rows,
        3) (x, b, a residual) and the coarsest level's dense factor (3 coarse, 3 coarse)."""
        fine_p = int(self.hi[2 * P_W + 1] - self.hi[2 * P_W])
        n = int(self.hi[self.hi[2 * ROW_OFF] + 1])
        fine_e = int(self.hi[self.hi[2 * A_PTR] + n])
        packed = (6 * fine_e + 8) // 9
        nb = self.entries + self.rows + self.p_entries + self.w_entries + fine_p + 1 + packed
        m = 3 * self.coarse
        return np.zeros((nb, 3, 3)), np.zeros((3 * self.rows, 3)), np.zeros((m, m))


def preconditioner_arrays(
    n: int, sp_i: np.ndarray, sp_j: np.ndarray, free: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arrays (hi, hb, hv, lc) the compiled solve takes: a multigrid hierarchy and its work
    arrays from :data:`MULTIGRID_MIN` free particles joined by springs on, else those of the
    two-level block Jacobi of :mod:`particlesim.fast.implicit_twolevel` (hv 1-D: the kernels
    choose by it)."""
    springy = np.zeros(n, dtype=bool)
    ok = (free[sp_i] != 0) & (free[sp_j] != 0)
    springy[sp_i[ok]] = True
    springy[sp_j[ok]] = True
    if int(springy.sum()) < MULTIGRID_MIN:
        from particlesim.fast.implicit_twolevel import coarse_space

        return coarse_space(n, sp_i, sp_j, free)
    h = build_hierarchy(n, sp_i, sp_j, free)
    return (h.hi, *h.work())


def _pack(arrays: list[np.ndarray]) -> np.ndarray:
    head = np.zeros(2 * SLOTS, dtype=np.int64)
    pos = 2 * SLOTS
    for k, a in enumerate(arrays):
        head[2 * k], head[2 * k + 1] = pos, pos + len(a)
        pos += len(a)
    return np.concatenate([head, *[np.asarray(a, dtype=np.int64) for a in arrays]])


def split_rows(ptr: np.ndarray, col: np.ndarray, parts: int = PARTS) -> np.ndarray:
    """The fine level's rows (CSR pattern ptr, col with sorted columns, symmetric) split for
    threads: ``bounds`` (2 k,) for k parts, interior q the rows bounds[2q] .. bounds[2q + 1] - 1
    and separator q (q >= 1) the rows bounds[2q - 1] .. bounds[2q] - 1. The interiors couple
    only to themselves and their neighbouring separators, the separators to no other
    separator, so a Gauss-Seidel sweep in the order (interiors, then separators) runs the
    interiors at once, then the separators at once: the same sweep for any thread count. Cut
    near equal row counts, each separator the rows after its cut that rows before it reach
    (one lattice row on a lattice); fewer parts where that fails (k = 1: one part)."""
    n = len(ptr) - 1
    reach = np.maximum.accumulate(
        np.where(np.diff(ptr) > 0, col[np.maximum(ptr[1:] - 1, 0)], 0).astype(np.int64)
    )
    for k in range(min(parts, max(n // 64, 1)), 1, -1):
        cuts = [(q * n) // k for q in range(1, k)]
        bounds = [0]
        for c in cuts:
            bounds += [c, max(int(reach[c - 1]) + 1, c)]
        bounds.append(n)
        b = np.array(bounds, dtype=np.int64)
        # every interior has rows; a separator's rows reach no further than the next cut (no
        # separator couples to another)
        clear = all(int(reach[b[2 * q] - 1]) < b[2 * q + 1] for q in range(1, k - 1))
        if (b[1::2] > b[0::2]).all() and clear:
            return b
    return np.array([0, n], dtype=np.int64)


def chunk_range(q: int, n: int, chunks: int = CHUNKS) -> tuple[int, int]:
    """The rows of chunk q of n rows in ``chunks`` equal chunks (the kernels' own rule)."""
    return (q * n) // chunks, ((q + 1) * n) // chunks


def _chunk_keys(n: int, sp_i: np.ndarray, sp_j: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Each spring's chunk q of particles, when both its ends are free in chunk q, else
    CHUNKS (across chunks, or at a pinned particle)."""
    chunk = np.zeros(n, dtype=np.int64)
    for q in range(CHUNKS):
        lo, up = chunk_range(q, n)
        chunk[lo:up] = q
    ci, cj = chunk[sp_i], chunk[sp_j]
    inside = (ci == cj) & (free[sp_i] != 0) & (free[sp_j] != 0)
    return np.where(inside, ci, CHUNKS)


def spring_order(n: int, sp_i: np.ndarray, sp_j: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The order of the springs that lets a product with the operator run over threads: those
    inside chunk 0 of the particles, chunk 1, ..., then the rest (across chunks or at a pinned
    particle), each group in its given order (the compiled steppers keep their springs so)."""
    return np.argsort(_chunk_keys(n, sp_i, sp_j, free), kind="stable").astype(np.int64)


def _spring_chunks(n: int, sp_i: np.ndarray, sp_j: np.ndarray, free: np.ndarray) -> np.ndarray:
    """SPR_PTR: chunk q's springs are q = ptr[q] .. ptr[q + 1] - 1, the rest ptr[CHUNKS] ..
    P - 1. Springs not in :func:`spring_order` are all "the rest" (a serial product)."""
    key = _chunk_keys(n, sp_i, sp_j, free)
    ptr = np.zeros(CHUNKS + 2, dtype=np.int64)
    if len(key) and (np.diff(key) < 0).any():
        ptr[-1] = len(key)
        return ptr
    np.add.at(ptr, key + 1, 1)
    return np.cumsum(ptr)


def aggregate(n: int, u: np.ndarray, v: np.ndarray, active: np.ndarray) -> tuple[np.ndarray, int]:
    """Aggregates of the ``active`` nodes of the graph with directed edges (u, v) (both ways
    listed), the standard way of smoothed aggregation (Vanek, Mandel & Brezina 1996, sec. 4):
    in index order, a node whose neighbours are all unaggregated becomes a root with them; a
    node left over joins the aggregate of its first aggregated neighbour (or is its own).
    On a lattice the aggregates are 3 x 3 patches. Returns agg (n,) (-1 for inactive nodes)
    and the number of aggregates (compiled: :func:`~particlesim.fast.implicit_precondition.
    aggregate_kernel`)."""
    from particlesim.fast.implicit_precondition import aggregate_kernel

    keep = active[u] & active[v]
    u, v = u[keep], v[keep]
    order = np.argsort(u * n + v, kind="stable")
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(ptr, u + 1, 1)
    agg = np.full(n, -1, dtype=np.int64)
    count = aggregate_kernel(np.cumsum(ptr), np.ascontiguousarray(v[order]), active, agg)
    return agg, int(count)


def _csr(rows: np.ndarray, cols: np.ndarray, n_rows: int, n_cols: int):
    """Unique (row, col) pairs sorted row-major: (ptr, col, inverse index of every input
    pair)."""
    key = rows * n_cols + cols
    uniq, inv = np.unique(key, return_inverse=True)
    r, c = uniq // n_cols, uniq % n_cols
    ptr = np.zeros(n_rows + 1, dtype=np.int64)
    np.add.at(ptr, r + 1, 1)
    return np.cumsum(ptr), c, inv.reshape(-1), r


def _first_negated(idx: np.ndarray, shift: int, keep: np.ndarray | None = None) -> np.ndarray:
    """idx with the first occurrence of each value (among ``keep``) as shift - value (the
    kernels write those terms and add the others, so nothing needs zeroing first)."""
    out = idx.copy()
    pos = np.flatnonzero(keep) if keep is not None else np.arange(len(idx))
    _, first = np.unique(idx[pos], return_index=True)
    out[pos[first]] = shift - idx[pos[first]]
    return out


def _expand(counts: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every item k, the indices starts[k] .. starts[k] + counts[k] - 1: (item, index)."""
    item = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    return item, starts[item] + np.arange(len(item)) - first[item]


def build_hierarchy(n: int, sp_i: np.ndarray, sp_j: np.ndarray, free: np.ndarray) -> Hierarchy:
    """The multigrid structure for n particles joined by springs (sp_i, sp_j), ``free`` (n,)
    1.0 / 0.0 (pinned); one level (block Jacobi) when fewer than :data:`MIN_PARTICLES` free
    particles have springs or the first aggregation does not coarsen."""
    freeb = free != 0
    ok = freeb[sp_i] & freeb[sp_j] & (sp_i != sp_j)
    active = np.zeros(n, dtype=bool)
    active[sp_i[ok]] = True
    active[sp_j[ok]] = True
    # the fine operator's pattern: the diagonal and both couplings of every free spring
    idx = np.arange(n, dtype=np.int64)
    a_i, b_i = sp_i[ok].astype(np.int64), sp_j[ok].astype(np.int64)
    rows = np.concatenate([idx, a_i, b_i])
    cols = np.concatenate([idx, b_i, a_i])
    ptr, col, inv, _ = _csr(rows, cols, n, n)
    e_diag = inv[:n]
    e_ab = np.full(len(sp_i), -1, dtype=np.int64)
    e_ba = np.full(len(sp_i), -1, dtype=np.int64)
    e_ab[ok] = inv[n : n + len(a_i)]
    e_ba[ok] = inv[n + len(a_i) :]
    graph_u, graph_v = np.concatenate([a_i, b_i]), np.concatenate([b_i, a_i])

    level_rows = [n]
    a_ptrs, a_cols, e_diags = [ptr], [col], [e_diag]
    bounds = split_rows(ptr, col)
    pt_ptr, pt_f = np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64)
    p_w = np.zeros(0, dtype=np.int64)
    w_chunk = np.zeros(CHUNKS, dtype=np.int64)
    spr_ptr = _spring_chunks(n, sp_i, sp_j, free)
    p_ptrs: list[np.ndarray] = []
    p_cols, pas, pdiags = [], [], []
    w_idx, w_ptrs, c_idx = [], [], []
    n_l, entry0, p0, w0 = n, 0, 0, 0
    for _ in range(MAX_LEVELS - 1 if int(active.sum()) >= MIN_PARTICLES else 0):
        if n_l <= COARSEST:
            break
        agg, count = aggregate(n_l, graph_u, graph_v, active)
        if count == 0 or count > 0.8 * n_l:
            break
        # P's pattern: (i, agg(j)) for every operator entry (i, j) with j aggregated
        ptr, col = a_ptrs[-1], a_cols[-1]
        a_row = np.repeat(np.arange(n_l), np.diff(ptr))
        has = agg[col] >= 0
        p_ptr, p_col, p_inv, p_row = _csr(a_row[has], agg[col[has]], n_l, count)
        pa = np.full(len(col), -1, dtype=np.int64)
        pa[has] = p_inv + p0
        pdiag = np.where(agg >= 0, pa[e_diags[-1]], -1)
        # W = A P: operator entry e = (i, j) times every P entry of row j
        p_count = np.diff(p_ptr)
        e, f = _expand(p_count[col], p_ptr[col])
        w_ptr, w_col, w_inv, w_row = _csr(a_row[e], p_col[f], n_l, count)
        w_idx.append(_first_negated(w_inv + w0, -1))
        w_ptrs.append(w_ptr + w0)
        # A_c = P^T W: P entry f = (i, I) with every W entry g = (i, J) of row i
        w_count = np.diff(w_ptr)
        f2, g = _expand(w_count[p_row], w_ptr[p_row])
        c_ptr, c_col, c_inv, c_row = _csr(p_col[f2], w_col[g], count, count)
        entry1 = entry0 + len(col)
        upper = c_col[c_inv] >= c_row[c_inv]
        c_full = _first_negated(c_inv + entry1, -2, upper)
        c_idx.append(np.where(upper, c_full, -1))
        c_diag = np.searchsorted(c_row * count + c_col, np.arange(count) * (count + 1))
        if not p_ptrs:  # the fine prolongator's transpose (the restriction, gathered)
            p_w = np.searchsorted(w_row * count + w_col, p_row * count + p_col)
            pairs = np.concatenate([[0], np.cumsum(np.bincount(a_row[e], minlength=n_l))])
            w_chunk = pairs[[chunk_range(q, n_l)[0] for q in range(CHUNKS)]]
            pt_ptr = np.zeros(count + 1, dtype=np.int64)
            np.add.at(pt_ptr, p_col + 1, 1)
            pt_ptr = np.cumsum(pt_ptr)
            by_agg = np.lexsort((p_row, p_col))
            pt_f = np.stack([by_agg, p_row[by_agg]], axis=1).ravel().astype(np.int64)
        p_ptrs.append(p_ptr + p0)
        p_cols.append(p_col)
        pas.append(pa)
        pdiags.append(pdiag)
        a_ptrs.append(c_ptr)
        a_cols.append(c_col)
        e_diags.append(c_diag)
        p0 += len(p_col)
        w0 += len(w_col)
        entry0 = entry1
        # the next level's graph: aggregates joined by a fine edge
        gu, gv = agg[graph_u], agg[graph_v]
        keep = (gu >= 0) & (gv >= 0) & (gu != gv)
        pair = np.unique(gu[keep] * count + gv[keep])
        graph_u, graph_v = pair // count, pair % count
        active = np.ones(count, dtype=bool)
        n_l = count
        level_rows.append(n_l)
    levels = len(level_rows)
    row_off = np.concatenate([[0], np.cumsum(level_rows)])
    rows_total = int(row_off[-1])
    # global CSR pointers over the concatenated levels
    a_ptr_g, base = [], 0
    for p in a_ptrs:
        a_ptr_g.append(p[:-1] + base)
        base += int(p[-1])
    a_ptr_g.append(np.array([base]))
    entries = base
    starts = np.cumsum([0] + [int(a[-1]) for a in a_ptrs[:-1]])
    e_diag_g = np.concatenate([e + starts[k] for k, e in enumerate(e_diags)])
    p_ptr_g = [p[:-1] for p in p_ptrs] + [np.full(level_rows[-1] + 1, p0, dtype=np.int64)]
    w_ptr_g = [p[:-1] for p in w_ptrs] + [np.full(level_rows[-1] + 1, w0, dtype=np.int64)]
    # every entry's transpose, level by level (the patterns are symmetric)
    mirrors = []
    for k, (p, c) in enumerate(zip(a_ptrs, a_cols, strict=True)):
        m = len(p) - 1
        row = np.repeat(np.arange(m), np.diff(p))
        key = row * m + c  # sorted: the CSR order
        mirrors.append(np.searchsorted(key, c * m + row) + starts[k])
    mirror = np.concatenate(mirrors)
    # the first free spring of each fine coupling (a pair joined twice adds the second)
    sp_first = np.zeros(len(sp_i), dtype=np.int64)
    q_ok = np.flatnonzero(ok)
    _, first = np.unique(np.minimum(e_ab[q_ok], e_ba[q_ok]), return_index=True)
    sp_first[q_ok[first]] = 1
    hi = _pack(
        [
            np.array([levels, rows_total, entries, p0, w0]),
            row_off,
            np.concatenate(a_ptr_g),
            np.concatenate(a_cols),
            e_diag_g,
            e_ab,
            e_ba,
            np.concatenate(p_ptr_g),
            np.concatenate([np.zeros(0, dtype=np.int64), *p_cols]),
            np.concatenate([*pas, np.full(entries - sum(len(a) for a in pas), -1)]),
            np.concatenate([*pdiags, np.full(level_rows[-1], -1)]),
            np.cumsum([0] + [len(t) for t in w_idx]),
            np.concatenate([np.zeros(0, dtype=np.int64), *w_idx]),
            np.concatenate(w_ptr_g),
            np.cumsum([0] + [len(t) for t in c_idx]),
            np.concatenate([np.zeros(0, dtype=np.int64), *c_idx]),
            mirror,
            sp_first,
            bounds,
            pt_ptr,
            pt_f,
            spr_ptr,
            p_w,
            w_chunk,
        ]
    )
    return Hierarchy(hi, levels, rows_total, entries, p0, w0, level_rows[-1] if levels > 1 else 0)
