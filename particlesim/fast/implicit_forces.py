"""Compiled (numba) forces of the implicit solvers' scenes (gravity and constant fields, drag,
quadratic drag, wind, anchors, springs) on coordinate-major (d, n) arrays: the total force with
the non-conservative power, the conservative stiffness product K_el dx, and the potential
energy.

The arrays are built from a System by :mod:`particlesim.fast.implicit`; the layout is described
in :mod:`particlesim.fast.implicit_operator`. Everything is serial and in a fixed order, so
results do not depend on the thread count. The springs' forces are the spring force's own
compiled law (:func:`particlesim.forces.spring.springs_force`, the explicit kernels' too), so
the law is written once; :mod:`particlesim.fast.cache` drops this machine code when that file
changes.
"""

from __future__ import annotations

import math
from typing import Any

import numba

from particlesim.forces.anchor import _anchor_stretch
from particlesim.forces.spring import springs_force, springs_potential

# every kernel: cached on disk, no bounds checks, IEEE division (inf/nan, no exceptions)
_njit: Any = numba.njit  # its stubs do not list the wrapper options
_jit = _njit(
    cache=True,
    nogil=True,
    error_model="numpy",
    boundscheck=False,
    no_cpython_wrapper=True,  # called from compiled code only: no CPython or C wrappers
    no_cfunc_wrapper=True,
)
_springs_force = _jit(springs_force)
_springs_potential = _jit(springs_potential)
_anchor_stretch_c = _jit(_anchor_stretch)


@_jit
def potential(x, f_const, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_c, sp_r):
    # pragma: no cover - compiled
    """The potential energy U (J) at x (d, n): the constant fields' -f . x (gravity's -m g .
    x), the anchors' and the springs' k/2 (|l| - r)^2 (the anchors' stretch by their own
    compiled law, the springs' energy by :func:`particlesim.forces.spring.springs_potential`);
    the drags and wind have none."""
    d, n = x.shape
    u = 0.0
    for c in range(d):
        for i in range(n):
            u -= f_const[c, i] * x[c, i]
    for a in range(an_i.shape[0]):
        i = an_i[a]
        x1 = x[1, i] if d > 1 else 0.0
        x2 = x[2, i] if d > 2 else 0.0
        p1 = an_p[1, a] if d > 1 else 0.0
        p2 = an_p[2, a] if d > 2 else 0.0
        s0, s1, s2 = _anchor_stretch_c(x[0, i], x1, x2, an_p[0, a], p1, p2, an_r[a])
        u += 0.5 * an_k[a] * (s0 * s0 + s1 * s1 + s2 * s2)
    return u + _springs_potential(x, sp_i, sp_j, sp_k, sp_c, sp_r, True)


@_jit
def forces(
    x,
    v,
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
):  # pragma: no cover - compiled
    """F (d, n) = the total force at (x, v); returns the non-conservative power (W)."""
    d, n = x.shape
    power = 0.0
    for c in range(d):
        for i in range(n):
            F[c, i] = f_const[c, i]
    # fluids: drag, quadratic drag, wind: F = -(k + c |v - w|) (v - w)
    for e in range(fl_on.shape[0]):
        for i in range(n):
            if fl_on[e, i]:
                s2 = 0.0
                for c in range(d):
                    u = v[c, i] - fl_w[e, c]
                    s2 += u * u
                coef = fl_k[e] + fl_c[e] * math.sqrt(s2)
                for c in range(d):
                    f = -coef * (v[c, i] - fl_w[e, c])
                    F[c, i] += f
                    power += f * v[c, i]
    # anchors: -k (|l| - r) l/|l| - c v
    for a in range(an_i.shape[0]):
        i = an_i[a]
        s2 = 0.0
        for c in range(d):
            l = x[c, i] - an_p[c, a]
            s2 += l * l
        dist = math.sqrt(s2)
        scale = 1.0
        if an_r[a] != 0.0:
            scale = (dist - an_r[a]) / dist if dist > 0 else 0.0
        for c in range(d):
            F[c, i] -= an_k[a] * scale * (x[c, i] - an_p[c, a]) + an_c[a] * v[c, i]
            power -= an_c[a] * v[c, i] * v[c, i]
    # springs: their compiled law (damping power included: 0 where c = 0)
    power += _springs_force(x, v, F, sp_i, sp_j, sp_k, sp_c, sp_r, True)
    return power


@_jit
def stiffness_forms(x, v, an_i, an_p, an_k, an_r, sp_i, sp_j, sp_k, sp_c, sp_r, w, definite):
    # pragma: no cover - compiled
    """(w^T K_el w, w^T (K - K_def) w) for w (d, n) at (x, v), in one pass over the anchors
    and springs: the conservative stiffness alone (exact), for backward Euler's numerical
    damping, and, when ``definite``, how much the definite Jacobian (see
    :func:`~particlesim.fast.implicit_operator.assemble`) leaves out of the exact position
    Jacobian K (the transverse stiffness of compressed springs and anchors, and the dampers'
    position derivative), else 0. Backward Euler books h^2 times the second, at w = v1, as
    numerical dissipation: its step with the definite Jacobian loses that energy beyond the
    exact linearization's."""
    d, n = x.shape
    elastic = 0.0
    excess = 0.0
    for a in range(an_i.shape[0]):
        i = an_i[a]
        s2 = 0.0
        ud = 0.0
        ww = 0.0
        for c in range(d):
            l = x[c, i] - an_p[c, a]
            s2 += l * l
            ud += l * w[c, i]
            ww += w[c, i] * w[c, i]
        dist = math.sqrt(s2)
        if an_r[a] == 0.0 or dist == 0.0:
            elastic -= an_k[a] * ww
            continue
        t = 1.0 - an_r[a] / dist
        ud /= dist
        elastic -= an_k[a] * (t * ww + (1.0 - t) * ud * ud)
        if definite and t < 0.0:
            excess -= an_k[a] * t * (ww - ud * ud)
    # springs, in three components whatever d (the missing ones 0), straight-line code
    for p in range(sp_i.shape[0]):
        a, b = sp_i[p], sp_j[p]
        l0 = x[0, a] - x[0, b]
        l1 = x[1, a] - x[1, b] if d > 1 else 0.0
        l2 = x[2, a] - x[2, b] if d > 2 else 0.0
        q0 = w[0, a] - w[0, b]
        q1 = w[1, a] - w[1, b] if d > 1 else 0.0
        q2 = w[2, a] - w[2, b] if d > 2 else 0.0
        dist = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        safe = dist if dist > 0 else 1.0
        u0, u1, u2 = l0 / safe, l1 / safe, l2 / safe
        uq = u0 * q0 + u1 * q1 + u2 * q2
        qq = q0 * q0 + q1 * q1 + q2 * q2
        t = 1.0 - sp_r[p] / safe
        elastic -= sp_k[p] * (t * qq + (1.0 - t) * uq * uq)
        if not definite:
            continue
        perp = qq - uq * uq  # |q_perp|^2
        if t < 0.0:
            excess -= sp_k[p] * t * perp
        cc = sp_c[p]
        if cc != 0.0:
            r0 = v[0, a] - v[0, b]
            r1 = v[1, a] - v[1, b] if d > 1 else 0.0
            r2 = v[2, a] - v[2, b] if d > 2 else 0.0
            rate = u0 * r0 + u1 * r1 + u2 * r2
            # l_dot . q_perp
            lq = r0 * (q0 - u0 * uq) + r1 * (q1 - u1 * uq) + r2 * (q2 - u2 * uq)
            excess -= cc / safe * (rate * perp + uq * lq)
    return elastic, excess
