"""Whole steps of the implicit solvers (compiled, numba): linearized backward Euler and implicit
midpoint (Newton or fixed point), each a loop of steps with no Python in it, on the forces of
:mod:`particlesim.fast.implicit_forces`, the operator of :mod:`particlesim.fast.implicit_operator`
and the solve of :mod:`particlesim.fast.implicit_cg`. States are (2, d, n) like the state
buffer. The steps are serial; the multigrid's solve runs over threads in fixed parts
(:mod:`particlesim.fast.implicit_parallel`), so results do not depend on the thread count.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from particlesim.fast.cycles import ASSEMBLY, ENERGY, FORCES, SOLVE, TOTAL, clock, lap
from particlesim.fast.implicit_cg import pcg
from particlesim.fast.implicit_forces import forces, potential, stiffness_forms
from particlesim.fast.implicit_operator import assemble
from particlesim.fast.loops import note_energy

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)
_jit_inline = numba.njit(
    cache=True, nogil=True, error_model="numpy", boundscheck=False, inline="always"
)


@_jit
def _prescribe(ct_i, ct_n, ct_s, ct_t, v, ct_z):  # pragma: no cover - compiled
    """The velocity changes (K, 3) the held contacts prescribe from v (d, n): to the normal
    velocity ``ct_t`` along n at a sliding one, to ct_t n at a sticking one (``ct_s`` 1)."""
    d = v.shape[0]
    for q in range(ct_i.shape[0]):
        i = ct_i[q]
        along = 0.0
        for c in range(d):
            along += ct_n[q, c] * v[c, i]
        for c in range(3):
            if ct_s[q]:
                ct_z[q, c] = ct_t[q] * ct_n[q, c] - (v[c, i] if c < d else 0.0)
            else:
                ct_z[q, c] = ct_n[q, c] * (ct_t[q] - along)


@_jit
def _push(ct_i, ct_f, scale, b):  # pragma: no cover - compiled
    """b (d, n) += scale ct_f at the held contacts: the sliding ones' friction impulses."""
    d = b.shape[0]
    for q in range(ct_i.shape[0]):
        for c in range(d):
            b[c, ct_i[q]] += scale * ct_f[q, c]


# -- whole steps ---------------------------------------------------------------------
_note_energy = _jit(note_energy)


@_jit_inline
def _track(y, m, et, energy, f_const, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_c, sp_r):
    # pragma: no cover - compiled
    """After a step, when et[0] is 1: K and U of the state reached (y) folded into the energy
    statistics ``et``, with the dissipated energy so far (et[7] at the call's start, plus
    this call's ``energy[0]``), by the rule the explicit kernels use."""
    if et[0] == 0.0:
        return
    _, d, n = y.shape
    ke = 0.0
    for c in range(d):
        for i in range(n):
            ke += m[i] * y[1, c, i] * y[1, c, i]
    pe = potential(y[0], f_const, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_c, sp_r)
    _note_energy(et, 0.5 * ke, pe, et[7] + energy[0])


@_jit
def backward_euler_steps(
    y,
    out,
    h,
    h_last,
    k0,
    n_total,
    n_steps,
    mode,
    tol,
    max_iter,
    track,
    m,
    inv_m,
    free,
    f_const,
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
    hi,
    hb,
    hv,
    lc,
    ct_i,
    ct_n,
    ct_s,
    ct_t,
    ct_f,
    ct_l,
    stats,
    energy,
    hist,
    known,
    et,
    prof,
):  # pragma: no cover - compiled
    """Up to ``n_steps`` linearized backward Euler steps from step index k0 (``n_total`` steps
    in the run, the last of length ``h_last``), each from ``y`` into ``out`` and copied back.

    Returns (steps done, status): 0 fine, 1 a non-finite state (in ``out``), 2 negative
    curvature in the linear solve, 3 CG did not converge in ``max_iter``. Held contacts
    (particles ``ct_i`` (K,), unit normals ``ct_n`` (K, 3), one step per call; see
    :mod:`particlesim.solvers.contacts`): n . v1 = ``ct_t`` there, and v1 = ct_t n where
    ``ct_s`` (K,) is 1 (sticking); the sliding ones' friction impulses ``ct_f`` (K, 3) join
    the right-hand side; their constraint impulses go into ``ct_l`` (K, 3). ``energy`` (2,)
    accumulates the dissipated energy [0] (-h P_nc at the end state, when ``track``) and the
    numerical damping [1], 1/2 dv^T M dv - 1/2 h^2 v1^T K_el v1, plus h^2 v1^T (K - K_def) v1
    when the step used the definite Jacobian K_def. ``stats`` (4,): CG iterations,
    Jacobian products, definite retries, Newton iterations (one per step).

    Each solve starts from the last two steps' dv extrapolated linearly (2 dv_1 - dv_2; dv_1
    after one step; 0 at the first), the stopping rule unchanged (relative to the residual of
    0): ``hist`` (4, d, n) holds dv_1, dv_2 of the steps before this call, and [2], [3] are
    kept up to date with this call's steps (the caller keeps that pair once it accepts the
    steps); ``known`` (2,) how many of them there are (0, 1, 2), before [0] and after [1].
    ``et`` (8,): the per-step energy statistics, updated after every step when et[0] is 1
    (packed by :meth:`~particlesim.solvers.base.Stepper._energy_in`); ``prof``: empty,
    or the phases' cycles (see :mod:`particlesim.fast.cycles`).
    """
    _, d, n = y.shape
    dv1, dv2 = hist[2], hist[3]  # the last two steps' dv, this call's once it stepped
    dv1[...] = hist[0]
    dv2[...] = hist[1]
    kn = known[0]
    known[1] = 0
    F = np.empty((d, n))
    b = np.empty((d, n))
    kin = np.empty((d, n))
    kout = np.empty((d, n))
    z = np.empty((d, n))
    r = np.empty((n, 3))
    s = np.empty((n, 3))
    p = np.empty((n, 3))
    ap = np.empty((n, 3))
    diag = np.empty((n, 3, 3))
    offd = np.empty((sp_i.shape[0], 3, 3))
    ct_z = np.empty((ct_i.shape[0], 3))
    start = clock(prof)
    for step in range(n_steps):
        k = k0 + step
        hk = h_last if k == n_total - 1 else h
        x0 = y[0]
        v0 = y[1]
        _prescribe(ct_i, ct_n, ct_s, ct_t, v0, ct_z)
        t0 = clock(prof)
        forces(
            x0,
            v0,
            f_const,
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
            F,
        )
        lap(prof, FORCES, t0)
        for c in range(d):
            for i in range(n):
                kin[c, i] = hk * v0[c, i]
        for c in range(d):  # the guess
            for i in range(n):
                z[c, i] = 2.0 * dv1[c, i] - dv2[c, i] if kn > 1 else dv1[c, i]
        # A(h) and, in the same pass, K (h v0) with the same Jacobian; after negative
        # curvature (jacobian auto) once more with the definite Jacobian, the same b
        for attempt in range(2):
            first = attempt == 0  # run-time bools (see implicit_operator.assemble)
            t0 = clock(prof)
            assemble(
                x0, v0, hk, mode == 2 or not first, m, free, fl_on, fl_k, fl_c, fl_w, an_i,
                an_p, an_k, an_c, an_r, sp_i, sp_j, sp_k, sp_c, sp_r, first, kin, kout, diag,
                offd, hi, hv,
            )  # fmt: skip
            t0 = lap(prof, ASSEMBLY, t0)
            if first:
                stats[1] += 1
                for c in range(d):
                    for i in range(n):
                        # m (F / m) with 1/m = 0 on pinned particles, like the numpy stepper
                        b[c, i] = hk * (m[i] * (F[c, i] * inv_m[i]) + kout[c, i])
                _push(ct_i, ct_f, 1.0, b)
            status = pcg(
                diag, offd, hi, hb, hv, lc, sp_i, sp_j, free, ct_i, ct_n, ct_s, ct_z, ct_l, b,
                tol, max_iter, kn > 0, z, r, s, p, ap, stats, prof,
            )  # fmt: skip
            lap(prof, SOLVE, t0)
            definite = mode == 2 or not first
            if status != 1 or mode != 0 or not first:
                break
            stats[2] += 1
        stats[3] += 1
        if status != 0:
            lap(prof, TOTAL, start)
            return step, 1 + status
        # v1 = v0 + dv, x1 = x0 + h v1
        kinetic = 0.0
        total = 0.0  # the finite-state check
        for c in range(d):
            for i in range(n):
                v1 = v0[c, i] + z[c, i]
                x1 = x0[c, i] + hk * v1
                out[1, c, i] = v1
                out[0, c, i] = x1
                kinetic += m[i] * z[c, i] * z[c, i]
                total += x1 + v1
        if not math.isfinite(total):
            lap(prof, TOTAL, start)
            return step, 1
        # v1^T K_el v1, and (definite) what the definite Jacobian's step lost beyond the
        # exact one's
        t0 = clock(prof)
        v1k, excess = stiffness_forms(
            x0, v0, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_c, sp_r, out[1], definite
        )
        lost = 0.5 * kinetic - 0.5 * hk * hk * v1k + hk * hk * excess
        if math.isfinite(lost):
            energy[1] += lost
        if track:  # the dissipative power at the end state (F is scratch here)
            energy[0] -= hk * forces(
                out[0], out[1], f_const, fl_on, fl_k, fl_c, fl_w, an_i, an_p, an_k, an_c, an_r,
                sp_i, sp_j, sp_k, sp_c, sp_r, F,
            )  # fmt: skip
        lap(prof, ENERGY, t0)
        for a in range(2):
            for c in range(d):
                for i in range(n):
                    y[a, c, i] = out[a, c, i]
        t0 = clock(prof)
        _track(y, m, et, energy, f_const, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_c, sp_r)
        lap(prof, ENERGY, t0)
        for c in range(d):
            for i in range(n):
                dv2[c, i] = dv1[c, i]
                dv1[c, i] = z[c, i]
        kn = min(kn + 1, 2)
        known[1] = kn
    lap(prof, TOTAL, start)
    return n_steps, 0


@_jit
def midpoint_steps(
    y,
    out,
    h,
    h_last,
    k0,
    n_total,
    n_steps,
    mode,
    tol,
    max_iter,
    newton,
    newton_tol,
    newton_max,
    track,
    m,
    inv_m,
    free,
    f_const,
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
    hi,
    hb,
    hv,
    lc,
    ct_i,
    ct_n,
    ct_s,
    ct_t,
    ct_f,
    ct_l,
    stats,
    energy,
    et,
    prof,
):  # pragma: no cover - compiled
    """Up to ``n_steps`` implicit midpoint steps (Newton, or fixed-point when not ``newton``),
    like :func:`backward_euler_steps`. The midpoint velocity v_m solves
    M (v_m - v0) - h/2 F(x0 + h/2 v_m, v_m) = 0, iterated until max |delta v_m| <=
    newton_tol * max(|v_m|, |v0|); then x1 = x0 + h v_m, v1 = 2 v_m - v0. Status 4: the
    iteration did not converge in ``newton_max``. Held contacts as there, on v_m, with
    ``ct_l`` the constraint impulses over the step, 2 G(v_m) - f. ``energy[0]`` accumulates
    -h P_nc at the
    midpoint state ((y + out)/2) when ``track``; ``stats[3]`` counts Newton iterations;
    ``et``, ``prof`` as there.
    """
    _, d, n = y.shape
    F = np.empty((d, n))
    b = np.empty((d, n))
    xm = np.empty((d, n))
    vm = np.empty((d, n))
    z = np.empty((d, n))
    r = np.empty((n, 3))
    s = np.empty((n, 3))
    p = np.empty((n, 3))
    ap = np.empty((n, 3))
    diag = np.empty((n, 3, 3))
    offd = np.empty((sp_i.shape[0], 3, 3))
    ct_z = np.empty((ct_i.shape[0], 3))
    start = clock(prof)
    for step in range(n_steps):
        k = k0 + step
        hk = h_last if k == n_total - 1 else h
        half = 0.5 * hk
        x0 = y[0]
        v0 = y[1]
        v_scale = 0.0
        for c in range(d):
            for i in range(n):
                vm[c, i] = v0[c, i]
                v_scale = max(v_scale, abs(v0[c, i]))
        converged = False
        for _ in range(newton_max):
            for c in range(d):
                for i in range(n):
                    xm[c, i] = x0[c, i] + half * vm[c, i]
            t0 = clock(prof)
            forces(
                xm,
                vm,
                f_const,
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
                F,
            )
            stats[3] += 1
            for c in range(d):
                for i in range(n):
                    acc = F[c, i] * inv_m[i]
                    b[c, i] = -(m[i] * (vm[c, i] - v0[c, i]) - half * (m[i] * acc))
            lap(prof, FORCES, t0)
            if newton:
                _prescribe(ct_i, ct_n, ct_s, ct_t, vm, ct_z)
                _push(ct_i, ct_f, 0.5, b)
                # after negative curvature (jacobian auto) once more, definite, the same b
                for attempt in range(2):
                    first = attempt == 0  # run-time bools (see implicit_operator.assemble)
                    t0 = clock(prof)
                    assemble(
                        xm, vm, half, mode == 2 or not first, m, free, fl_on, fl_k, fl_c,
                        fl_w, an_i, an_p, an_k, an_c, an_r, sp_i, sp_j, sp_k, sp_c, sp_r,
                        d < 0, b, b, diag, offd, hi, hv,
                    )  # fmt: skip
                    t0 = lap(prof, ASSEMBLY, t0)
                    status = pcg(
                        diag, offd, hi, hb, hv, lc, sp_i, sp_j, free, ct_i, ct_n, ct_s, ct_z,
                        ct_l, b, tol, max_iter, d < 0, z, r, s, p, ap, stats, prof,
                    )  # fmt: skip
                    lap(prof, SOLVE, t0)
                    if status != 1 or mode != 0 or not first:
                        break
                    stats[2] += 1
                if status != 0:
                    lap(prof, TOTAL, start)
                    return step, 1 + status
                for q in range(ct_i.shape[0]):
                    for c in range(3):
                        ct_l[q, c] *= 2.0  # the impulse over the step: (A z - b) / (1/2)
            else:
                for c in range(d):
                    for i in range(n):
                        z[c, i] = v0[c, i] + half * (F[c, i] * inv_m[i]) - vm[c, i]
                for q in range(ct_i.shape[0]):  # friction, then the held directions
                    i = ct_i[q]
                    for c in range(d):
                        z[c, i] += 0.5 * ct_f[q, c] * inv_m[i]
                        xm[c, i] = vm[c, i] + z[c, i]  # scratch: the new v_m
                        ct_l[q, c] = -2.0 * b[c, i] - ct_f[q, c]  # 2 G(v_m) - f
                _prescribe(ct_i, ct_n, ct_s, ct_t, xm, ct_z)
                for q in range(ct_i.shape[0]):
                    for c in range(d):
                        z[c, ct_i[q]] += ct_z[q, c]
            size = 0.0
            scale = v_scale
            for c in range(d):
                for i in range(n):
                    vm[c, i] += z[c, i]
                    size = max(size, abs(z[c, i]))
                    scale = max(scale, abs(vm[c, i]))
            if not math.isfinite(size):
                break
            if size <= newton_tol * scale or size == 0.0:
                converged = True
                break
        if not converged:
            lap(prof, TOTAL, start)
            return step, 4
        total = 0.0  # the finite-state check
        for c in range(d):
            for i in range(n):
                x1 = x0[c, i] + hk * vm[c, i]
                v1 = 2.0 * vm[c, i] - v0[c, i]
                out[0, c, i] = x1
                out[1, c, i] = v1
                total += x1 + v1
        if not math.isfinite(total):
            lap(prof, TOTAL, start)
            return step, 1
        t0 = clock(prof)
        if track:  # the dissipative power at the midpoint state (F is scratch here)
            for c in range(d):
                for i in range(n):
                    xm[c, i] = 0.5 * (x0[c, i] + out[0, c, i])
                    vm[c, i] = 0.5 * (v0[c, i] + out[1, c, i])
            energy[0] -= hk * forces(
                xm, vm, f_const, fl_on, fl_k, fl_c, fl_w, an_i, an_p, an_k, an_c, an_r, sp_i,
                sp_j, sp_k, sp_c, sp_r, F,
            )  # fmt: skip
        lap(prof, ENERGY, t0)
        for a in range(2):
            for c in range(d):
                for i in range(n):
                    y[a, c, i] = out[a, c, i]
        t0 = clock(prof)
        _track(y, m, et, energy, f_const, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_c, sp_r)
        lap(prof, ENERGY, t0)
    lap(prof, TOTAL, start)
    return n_steps, 0
