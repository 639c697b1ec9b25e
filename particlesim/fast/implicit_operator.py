"""The assembled block-sparse operator of the implicit solvers, A(tau) = M - tau D - tau^2 K
(compiled, numba), and its product with a vector.

The compiled implicit solvers are written in five files: the forces
(:mod:`particlesim.fast.implicit_forces`), this operator, its preconditioner
(:mod:`particlesim.fast.implicit_precondition`), the conjugate-gradient solve
(:mod:`particlesim.fast.implicit_cg`) and whole backward Euler / implicit midpoint steps
(:mod:`particlesim.fast.implicit_steps`).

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
from typing import Any

import numba
import numpy as np
from numba import prange
from numba.extending import overload

from particlesim.fast.implicit_parallel import PRANGE_ONLY, spring_chunks

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_njit: Any = numba.njit  # its stubs do not list the wrapper options
_opts = {"cache": True, "nogil": True, "error_model": "numpy", "boundscheck": False}
_jit = _njit(
    no_cpython_wrapper=True,  # called from compiled code only: no CPython or C wrappers
    no_cfunc_wrapper=True,
    **_opts,
)
# the springs over threads (the multigrid scenes): see springs_threaded
_inline = _njit(inline="always", **_opts)
_par = _njit(parallel=dict(PRANGE_ONLY), **_opts)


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
    hi,
    hv,
):  # pragma: no cover
    """The blocks of A(tau) at (x, v) into ``diag`` (n, 3, 3) and ``offd`` (P, 3, 3), and with
    ``want_k`` kout (d, n) = K kin with the same K (the right-hand side of backward Euler).
    ``hi``, ``hv``: the preconditioner's arrays; with the multigrid's (2-D ``hv``) the springs'
    blocks are computed over threads (see :func:`springs`).

    Callers pass ``definite`` and ``want_k`` as run-time bools, never as the literals True or
    False: numba compiles a separate copy of this function for each literal pattern (three
    copies, seconds of a first compile each)."""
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
    springs(
        x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd, hi, hv
    )
    # pinned particles: identity rows (never used: the vectors are filtered)
    for i in range(n):
        if free[i] == 0.0:
            for r in range(3):
                for s in range(3):
                    diag[i, r, s] = 1.0 if r == s else 0.0


@_inline
def _spring_blocks(
    p, x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd, kb
):  # fmt: skip  # pragma: no cover - compiled
    """Spring p's block S_p into offd[p], added to the diagonal blocks of both its ends, and
    with ``want_k`` its K_p (kin_a - kin_b) into kout (``kb`` (3, 3): scratch). In three
    components whatever d (the missing ones 0: their rows and columns of every block stay
    0); straight-line code, 3 x 3 loops of known length, so the block arithmetic stays in
    registers."""
    d = x.shape[0]
    t2 = tau * tau
    eye_d = (1.0, 1.0 if d > 1 else 0.0, 1.0 if d > 2 else 0.0)  # the identity's diagonal
    a, b = sp_i[p], sp_j[p]
    l0 = x[0, a] - x[0, b]
    w0 = v[0, a] - v[0, b]
    l1 = x[1, a] - x[1, b] if d > 1 else 0.0
    w1 = v[1, a] - v[1, b] if d > 1 else 0.0
    l2 = x[2, a] - x[2, b] if d > 2 else 0.0
    w2 = v[2, a] - v[2, b] if d > 2 else 0.0
    dist = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
    safe = dist if dist > 0 else 1.0
    u = (l0 / safe, l1 / safe, l2 / safe)
    rate = u[0] * w0 + u[1] * w1 + u[2] * w2
    t = 1.0 - sp_r[p] / safe
    if definite and t < 0.0:
        t = 0.0
    k, cc = sp_k[p], sp_c[p]
    # the damping's position derivative (exact Jacobian only), with
    # lp = l_dot^T (I - u u^T) / |l|
    cx = cc if cc != 0.0 and not definite else 0.0
    lp = ((w0 - u[0] * rate) / safe, (w1 - u[1] * rate) / safe, (w2 - u[2] * rate) / safe)
    for r in range(3):
        for s in range(3):
            uu = u[r] * u[s]
            eye = eye_d[r] if r == s else 0.0
            kop = -k * (t * eye + (1.0 - t) * uu)
            kop -= cx * (rate * (eye - uu) / safe + u[r] * lp[s])
            kb[r, s] = kop
            blk = tau * cc * uu - t2 * kop
            offd[p, r, s] = blk
            diag[a, r, s] += blk
            diag[b, r, s] += blk
    if want_k:
        q0 = kin[0, a] - kin[0, b]
        q1 = kin[1, a] - kin[1, b] if d > 1 else 0.0
        q2 = kin[2, a] - kin[2, b] if d > 2 else 0.0
        for r in range(d):
            acc = kb[r, 0] * q0 + kb[r, 1] * q1 + kb[r, 2] * q2
            kout[r, a] += acc
            kout[r, b] -= acc


@_jit
def _spring_range(
    p0, p1, x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd, kb
):  # fmt: skip  # pragma: no cover - compiled
    """:func:`_spring_blocks` of the springs p0..p1-1 (one call per range: the block code
    inlined once, no call per spring)."""
    for p in range(p0, p1):
        _spring_blocks(
            p, x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd,
            kb,
        )  # fmt: skip


def springs(
    x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd, hi, hv
):  # fmt: skip  # pragma: no cover - resolved by numba
    """Every spring's :func:`_spring_blocks`: over threads with the multigrid (2-D ``hv``),
    serially with the small scenes' two-level preconditioner."""
    raise NotImplementedError("compiled only")


@overload(springs)
def _springs(
    x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd, hi, hv
):  # fmt: skip  # pragma: no cover - compiled
    if hv.ndim == 2:

        def threads(
            x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd,
            hi, hv,
        ):  # fmt: skip
            springs_threaded(
                x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag,
                offd, hi,
            )  # fmt: skip

        return threads

    def serial(
        x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd, hi, hv
    ):  # fmt: skip
        _spring_range(
            0, sp_i.shape[0], x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin,
            kout, diag, offd, np.zeros((3, 3)),
        )  # fmt: skip

    return serial


@_par
def springs_threaded(
    x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r, want_k, kin, kout, diag, offd, hi
):  # fmt: skip  # pragma: no cover - compiled
    """:func:`_spring_blocks` of the springs inside each chunk of particles over threads (each
    writes its own chunk's rows), then of the rest (the hierarchy's spring chunks, see
    :func:`~particlesim.fast.implicit_hierarchy.spring_order`)."""
    o_ptr, chunks = spring_chunks(hi)
    kb = np.zeros((chunks + 1, 3, 3))
    for q in prange(chunks):  # the chunks over threads; the rest once they are done
        _spring_range(
            hi[o_ptr + q], hi[o_ptr + q + 1], x, v, tau, definite, sp_i, sp_j, sp_k, sp_c, sp_r,
            want_k, kin, kout, diag, offd, kb[q],
        )  # fmt: skip
    _spring_range(
        hi[o_ptr + chunks], hi[o_ptr + chunks + 1], x, v, tau, definite, sp_i, sp_j, sp_k, sp_c,
        sp_r, want_k, kin, kout, diag, offd, kb[chunks],
    )  # fmt: skip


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
