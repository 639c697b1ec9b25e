"""Compiled fixed-step loops: N steps per call, with the finite-state check after every step.

* :func:`rk_steps`: any explicit Runge–Kutta tableau, given as float arrays ``A`` (s, s), ``b``
  (s,), ``c`` (s,): one generic compiled stepper for every method. When all forces act on each
  particle alone (``block < n``), each step is computed block by block: the stage vectors of a
  block of ``block`` particles stay in cache and only y is read and the new state written, which
  is what lets a field-force RK4 step run near the memory-bandwidth limit. Otherwise ``block = n``
  and the stages run over the whole state.
* :func:`split_steps`: drift/kick splitting methods (``kinds``: 0 drift, 1 kick; ``coefs``) with
  the acceleration cache of the numpy :class:`~particlesim.solvers.symplectic.SplittingStepper`.

Both mirror the numpy steppers' arithmetic (same operations in the same order for the state
updates) and write each step from ``y`` into ``out``, then swap the two: on a non-finite step
they stop with ``y`` still holding the last finite state and ``out`` the failed one.
"""

from __future__ import annotations

from numba import njit

from particlesim.fast.kernels import accelerations, nonfinite


@njit(cache=True, error_model="numpy")
def rk_steps(
    y, out, K, tmp, A, b, c, h, h_last, k0, k1, n_steps, m, inv_m, prog, block
):  # pragma: no cover - compiled
    """Steps k0 .. k1-1 (0-based; step n_steps-1 has length h_last) of an explicit RK method.

    y, out: (2, d, n); K: (s, 2, d, block) stage derivatives; tmp: (2, d, block) stage state.
    Returns (steps taken, failed): after an even number of taken steps the latest finite state is
    in ``y``, after an odd number in ``out`` (the buffers were swapped); when failed, the failing
    step's state is in the other buffer.
    """
    s = b.shape[0]
    d = y.shape[1]
    n = y.shape[2]
    done = 0
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        bad = False
        for b0 in range(0, n, block):
            nb = min(block, n - b0)
            for i in range(s):
                # stage state tmp = y + sum_j (h a_ij) K_j, as the numpy stepper's _combine
                for q in range(2):
                    for cc in range(d):
                        for p in range(nb):
                            tmp[q, cc, p] = y[q, cc, b0 + p]
                for j in range(i):
                    a = A[i, j]
                    if a != 0.0:
                        coef = hk * a
                        for q in range(2):
                            for cc in range(d):
                                for p in range(nb):
                                    tmp[q, cc, p] += coef * K[j, q, cc, p]
                for cc in range(d):
                    for p in range(nb):
                        K[i, 0, cc, p] = tmp[1, cc, p]
                accelerations(tmp[0], tmp[1], m, inv_m, b0, nb, prog, K[i, 1])
            # new state: tmp = y + sum_i (h b_i) K_i, then out
            for q in range(2):
                for cc in range(d):
                    for p in range(nb):
                        tmp[q, cc, p] = y[q, cc, b0 + p]
            for i in range(s):
                bi = b[i]
                if bi != 0.0:
                    coef = hk * bi
                    for q in range(2):
                        for cc in range(d):
                            for p in range(nb):
                                tmp[q, cc, p] += coef * K[i, q, cc, p]
            if nonfinite(tmp, nb):
                bad = True
            for q in range(2):
                for cc in range(d):
                    for p in range(nb):
                        out[q, cc, b0 + p] = tmp[q, cc, p]
        if bad:
            return done, True
        y, out = out, y
        done += 1
    return done, False


@njit(cache=True, error_model="numpy")
def split_steps(
    y, out, acc, acc_valid, kinds, coefs, h, h_last, k0, k1, n_steps, m, inv_m, prog
):  # pragma: no cover - compiled
    """Steps k0 .. k1-1 of a drift (kind 0) / kick (kind 1) splitting method.

    acc (d, n) caches a(x) for the positions of ``y`` when ``acc_valid``. Returns (steps taken,
    failed, force evaluations, acc_valid), with the buffer convention of :func:`rk_steps`.
    """
    n = y.shape[2]
    d = y.shape[1]
    done = 0
    evals = 0
    for k in range(k0, k1):
        hk = h_last if k == n_steps - 1 else h
        out[:, :, :] = y
        x = out[0]
        v = out[1]
        valid = acc_valid
        for o in range(kinds.shape[0]):
            ch = coefs[o] * hk
            if kinds[o] == 0:
                for cc in range(d):
                    for p in range(n):
                        x[cc, p] += ch * v[cc, p]
                valid = False
            else:
                if not valid:
                    accelerations(x, v, m, inv_m, 0, n, prog, acc)
                    evals += 1
                    valid = True
                for cc in range(d):
                    for p in range(n):
                        v[cc, p] += ch * acc[cc, p]
        if nonfinite(out, n):
            return done, True, evals, valid
        acc_valid = valid
        y, out = out, y
        done += 1
    return done, False, evals, acc_valid
