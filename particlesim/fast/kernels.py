"""numba kernels: the forces on the coordinate-major (d, n) layout, summed into accelerations.

Each kernel is the compiled twin of a numpy reference in :mod:`particlesim.forces` (same
formulae, same order of operations where it matters, so results agree to round-off; the tests
compare them on random inputs). Arrays are C-contiguous float64; ``x``, ``v`` and ``out`` are
(d, B) arrays of which the first ``nb`` columns are particles ``off .. off + nb - 1`` (a block of
the state for the fused field-force kernel, or the whole state with off = 0, nb = n).

Compiled code is cached on disk (``cache=True``): the first run compiles (a few seconds, see
benchmarks/README.md), later runs load it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# error_model="numpy": float division by zero gives inf/nan as in numpy (no Python exception,
# no zero checks in the inner loops). Reassociation lets LLVM vectorize the n-body sums over j (SIMD lanes add partial sums); no
# "nnan"/"ninf" flags, so non-finite values propagate exactly as in numpy.
_REDUCE = {"reassoc", "contract"}


@njit(cache=True, error_model="numpy", fastmath=_REDUCE)
def _nbody_row3(x0, x1, x2, gm, eps2, i, lo, hi):  # pragma: no cover - compiled
    xi, yi, zi = x0[i], x1[i], x2[i]
    ax = 0.0
    ay = 0.0
    az = 0.0
    for j in range(lo, hi):
        dx = x0[j] - xi
        dy = x1[j] - yi
        dz = x2[j] - zi
        r2 = dx * dx + dy * dy + dz * dz + eps2
        w = gm[j] / (r2 * math.sqrt(r2))
        ax += w * dx
        ay += w * dy
        az += w * dz
    return ax, ay, az


@njit(cache=True, error_model="numpy", fastmath=_REDUCE)
def _nbody_row2(x0, x1, gm, eps2, i, lo, hi):  # pragma: no cover - compiled
    xi, yi = x0[i], x1[i]
    ax = 0.0
    ay = 0.0
    for j in range(lo, hi):
        dx = x0[j] - xi
        dy = x1[j] - yi
        r2 = dx * dx + dy * dy + eps2
        w = gm[j] / (r2 * math.sqrt(r2))
        ax += w * dx
        ay += w * dy
    return ax, ay


@njit(cache=True, error_model="numpy", fastmath=_REDUCE)
def _nbody_row1(x0, gm, eps2, i, lo, hi):  # pragma: no cover - compiled
    xi = x0[i]
    ax = 0.0
    for j in range(lo, hi):
        dx = x0[j] - xi
        r2 = dx * dx + eps2
        w = gm[j] / (r2 * math.sqrt(r2))
        ax += w * dx
    return ax


@njit(cache=True, error_model="numpy")
def nbody_accelerations(x, gm, eps2, acc):  # pragma: no cover - compiled
    """acc (d, n) += sum_{j != i} gm_j (x_j - x_i) / (|x_j - x_i|^2 + eps2)^(3/2).

    x (d, n) positions, gm (n,) = G m_j. The full i-j double loop (no Newton's-third-law
    halving) so the inner loop over j is a branch-free SIMD reduction over contiguous rows; j = i
    is excluded by splitting the loop, not by a mask, so coincident distinct particles give the
    same inf/nan as the reference. Memory: O(1) beyond the arrays.
    """
    d, n = x.shape
    if d == 3:
        x0, x1, x2 = x[0], x[1], x[2]
        for i in range(n):
            a0, a1, a2 = _nbody_row3(x0, x1, x2, gm, eps2, i, 0, i)
            b0, b1, b2 = _nbody_row3(x0, x1, x2, gm, eps2, i, i + 1, n)
            acc[0, i] += a0 + b0
            acc[1, i] += a1 + b1
            acc[2, i] += a2 + b2
    elif d == 2:
        x0, x1 = x[0], x[1]
        for i in range(n):
            a0, a1 = _nbody_row2(x0, x1, gm, eps2, i, 0, i)
            b0, b1 = _nbody_row2(x0, x1, gm, eps2, i, i + 1, n)
            acc[0, i] += a0 + b0
            acc[1, i] += a1 + b1
    else:
        x0 = x[0]
        for i in range(n):
            acc[0, i] += _nbody_row1(x0, gm, eps2, i, 0, i) + _nbody_row1(x0, gm, eps2, i, i + 1, n)


@njit(cache=True, error_model="numpy")
def accelerations(x, v, m, inv_m, off, nb, prog, out):  # pragma: no cover - compiled
    """out[:, :nb] = F/m for particles off .. off+nb-1, F the sum of the program's forces;
    returns the power (W) of their non-conservative parts (drag, damping) over these particles,
    as ``System.power``.

    x, v, out: (d, B) with nb <= B valid columns; m, inv_m: (n,) masses and their inverses.
    Coupled forces (listed-particle anchors, springs, n-body) need the whole state: off = 0 and
    nb = n (the caller guarantees it: see ForceProgram.local).
    """
    (
        g,
        drag,
        an_pt,
        an_k,
        an_c,
        an_r,
        ai_p,
        ai_pt,
        ai_k,
        ai_c,
        ai_r,
        sp_i,
        sp_j,
        sp_k,
        sp_c,
        sp_r,
        nb_gm,
        nb_eps2,
    ) = prog
    d = x.shape[0]
    power = 0.0
    if drag != 0.0:
        power -= drag * sumsq(v, nb)
    mm = m[off : off + nb]
    im = inv_m[off : off + nb]
    # without anchors or springs, F/m is formed in the same pass as F (one sweep of the block)
    field_only = an_k.shape[0] == 0 and ai_p.shape[0] == 0 and sp_i.shape[0] == 0
    # uniform fields and linear drag: F = m g - k v
    for c in range(d):
        gc = g[c]
        oc = out[c]
        vc = v[c]
        if field_only:
            if drag != 0.0:
                for p in range(nb):
                    oc[p] = (gc * mm[p] - drag * vc[p]) * im[p]
            else:
                for p in range(nb):
                    oc[p] = (gc * mm[p]) * im[p]
        elif drag != 0.0:
            for p in range(nb):
                oc[p] = gc * mm[p] - drag * vc[p]
        else:
            for p in range(nb):
                oc[p] = gc * mm[p]
    # anchors on every particle: F = -k (|l| - r) l/|l| - c v, l = x - point
    for a in range(an_k.shape[0]):
        k = an_k[a]
        ca = an_c[a]
        r = an_r[a]
        if ca != 0.0:
            power -= ca * sumsq(v, nb)
        if r == 0.0:
            for c in range(d):
                pc = an_pt[a, c]
                oc = out[c]
                xc = x[c]
                vc = v[c]
                if ca != 0.0:
                    for p in range(nb):
                        oc[p] += -k * (xc[p] - pc) - ca * vc[p]
                else:
                    for p in range(nb):
                        oc[p] += -k * (xc[p] - pc)
        else:
            for p in range(nb):
                s2 = 0.0
                for c in range(d):
                    lc = x[c, p] - an_pt[a, c]
                    s2 += lc * lc
                dist = math.sqrt(s2)
                q = (dist - r) / (dist if dist > 0 else 1.0)
                for c in range(d):
                    f = -k * ((x[c, p] - an_pt[a, c]) * q)
                    if ca != 0.0:
                        f -= ca * v[c, p]
                    out[c, p] += f
    # anchors on listed particles (one entry per particle)
    for e in range(ai_p.shape[0]):
        p = ai_p[e]
        k = ai_k[e]
        ca = ai_c[e]
        r = ai_r[e]
        q = 1.0
        if r != 0.0:
            s2 = 0.0
            for c in range(d):
                lc = x[c, p] - ai_pt[e, c]
                s2 += lc * lc
            dist = math.sqrt(s2)
            q = (dist - r) / (dist if dist > 0 else 1.0)
        for c in range(d):
            lc = x[c, p] - ai_pt[e, c]
            f = -k * (lc * q) if r != 0.0 else -k * lc
            if ca != 0.0:
                f -= ca * v[c, p]
                power -= ca * (v[c, p] * v[c, p])
            out[c, p] += f
    # Witkin-Baraff damped springs, pair by pair (F_i += f, F_j -= f)
    for s in range(sp_i.shape[0]):
        i = sp_i[s]
        j = sp_j[s]
        s2 = 0.0
        for c in range(d):
            lc = x[c, i] - x[c, j]
            s2 += lc * lc
        dist = math.sqrt(s2)
        safe = dist if dist > 0 else 1.0
        mag = sp_k[s] * (dist - sp_r[s])
        if sp_c[s] != 0.0:
            dot = 0.0
            for c in range(d):
                dot += (v[c, i] - v[c, j]) * (x[c, i] - x[c, j])
            mag = mag + sp_c[s] * dot / safe
            rate = dot / safe
            power -= sp_c[s] * rate * rate
        w = -(mag / safe)
        for c in range(d):
            f = w * (x[c, i] - x[c, j])
            out[c, i] += f
            out[c, j] -= f
    # F -> F/m
    if not field_only:
        for c in range(d):
            oc = out[c]
            for p in range(nb):
                oc[p] *= im[p]
    # n-body: accelerations directly (F_i / m_i = sum_j G m_j ...)
    for q in range(nb_eps2.shape[0]):
        nbody_accelerations(x, nb_gm[q], nb_eps2[q], out)
    return power


@njit(cache=True, error_model="numpy")
def derivative(y, m, inv_m, prog, out):  # pragma: no cover - compiled
    """s_dot = [v, F/m] for the whole packed state y (2, d, n) into out (2, d, n); returns the
    non-conservative power (W)."""
    out[0, :, :] = y[1]
    return accelerations(y[0], y[1], m, inv_m, 0, y.shape[2], prog, out[1])


@njit(cache=True, error_model="numpy", fastmath={"reassoc"})
def sumsq(v, nb):  # pragma: no cover - compiled
    """sum of v[c, p]^2 over the rows c of v (d, B) and its first nb columns."""
    z = 0.0
    for c in range(v.shape[0]):
        vc = v[c]
        for p in range(nb):
            z += vc[p] * vc[p]
    return z


@njit(cache=True, error_model="numpy", fastmath={"reassoc"})
def nonfinite(a):  # pragma: no cover - compiled
    """True when any entry of the 1-D array ``a`` is inf or nan.

    a * 0 is 0 for finite a and nan otherwise; summing those never overflows, unlike a plain sum.
    """
    z = 0.0
    for e in range(a.shape[0]):
        z += a[e] * 0.0
    return not (z == 0.0)


def warm_up() -> None:
    """Compile (or load from the cache) the kernels for every argument type they will see."""
    from particlesim.fast.program import ForceProgram

    for d in (1, 2, 3):
        prog = ForceProgram(d=d, n=2, g=np.zeros(d)).args()
        y = np.zeros((2, d, 2))
        derivative(y, np.ones(2), np.ones(2), prog, np.empty_like(y))
