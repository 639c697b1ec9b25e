"""The collider algorithm for one particle, written once, in the form numba compiles.

:mod:`particlesim.colliders.base` documents the algorithm (detection on the step's segment, the
first crossing of the cubic Hermite path by Illinois regula falsi, the impulse with restitution
and Coulomb friction at the hit time, resting contact, the contact projection with friction,
the impact count and the dissipated energy) and implements it vectorized over particles with
numpy: that is the ``--engine numpy`` reference and the tests' oracle. This module states the
same algorithm for a single particle, as plain functions of floats (vectors as three scalars,
or tuples of three; a 2-D scene passes 0.0 for the third component, a 1-D one for the last
two), following the compiled-effect convention of :mod:`particlesim.laws`. The same code

* runs as it is in Python (the debugging path), and
* is compiled and fused into the steppers' loops by :mod:`particlesim.fast` (which rebinds
  the functions' globals to compiled twins); nothing here imports numba or numpy.

A shape supplies only its geometry, three plain functions of a point and of its numbers ``geo``
(a tuple of floats, the shape's parameters in the order the shape defines):

* ``distance(x0, x1, x2, geo) -> float``: signed distance, >= 0 on the allowed side;
* ``normal(x0, x1, x2, geo) -> (n0, n1, n2)``: unit normal toward the allowed side at (or
  nearest to) the point;
* ``crossing(a0, a1, a2, b0, b1, b2, geo) -> float``: for a step from a to b with both ends
  allowed, the fraction of the straight segment nearest the shape when the segment passes
  through it (convex obstacles), else -1.0 (:func:`never_crosses`).

:func:`specialize` binds them into copies of :func:`is_candidate` and :func:`respond_shape` (as
their globals ``distance``, ``normal``, ``crossing``: no function is passed as a value, so the
compiled code is static and numba caches it), and the shape's ``candidate`` and ``respond``
(the :class:`particlesim.laws.PostLaw` functions) are one call each to those copies.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import Any

ITERATIONS = 60  # regula falsi iterations at most (as the numpy reference)

Vec = tuple[float, float, float]


# -- the geometry a shape binds (see specialize); unbound here ---------------------------------
def distance(x0, x1, x2, geo):
    """Signed distance of the point to the shape's surface (>= 0 allowed); bound per shape."""
    raise NotImplementedError("bound by specialize()")


def normal(x0, x1, x2, geo):
    """Unit normal (3-tuple) toward the allowed side; bound per shape."""
    raise NotImplementedError("bound by specialize()")


def crossing(a0, a1, a2, b0, b1, b2, geo):
    """Fraction where the segment a -> b passes through the shape, or -1.0; bound per shape."""
    raise NotImplementedError("bound by specialize()")


def never_crosses(a0, a1, a2, b0, b1, b2, geo):
    """``crossing`` of a shape that a segment with both ends allowed cannot pass through."""
    return -1.0


def is_candidate(geo, a0, a1, a2, b0, b1, b2):
    """True when the step from a to b needs a response: b behind the surface, or the segment
    through a convex obstacle although both ends are outside (1. of the algorithm)."""
    return distance(b0, b1, b2, geo) < 0 or crossing(a0, a1, a2, b0, b1, b2, geo) >= 0


def dot(a, b):
    """a . b of two 3-tuples, summed in coordinate order."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def hermite_point(x0, v0, x1, v1, h, th):
    """Position (3-tuple) of the cubic Hermite path of (x0, v0, x1, v1) at fraction ``th`` of a
    step of length h; exact for polynomial paths up to degree three."""
    t2 = th * th
    t3 = th * th * th
    h00 = 2 * t3 - 3 * t2 + 1
    h10 = h * (t3 - 2 * t2 + th)
    h01 = -2 * t3 + 3 * t2
    h11 = h * (t3 - t2)
    return (
        h00 * x0[0] + h10 * v0[0] + h01 * x1[0] + h11 * v1[0],
        h00 * x0[1] + h10 * v0[1] + h01 * x1[1] + h11 * v1[1],
        h00 * x0[2] + h10 * v0[2] + h01 * x1[2] + h11 * v1[2],
    )


def hermite_velocity(x0, v0, x1, v1, h, th):
    """Velocity (3-tuple) of the cubic Hermite path at fraction ``th``."""
    t2 = th * th
    d00 = (6 * t2 - 6 * th) / h
    d10 = 3 * t2 - 4 * th + 1
    d01 = (-6 * t2 + 6 * th) / h
    d11 = 3 * t2 - 2 * th
    return (
        d00 * x0[0] + d10 * v0[0] + d01 * x1[0] + d11 * v1[0],
        d00 * x0[1] + d10 * v0[1] + d01 * x1[1] + d11 * v1[1],
        d00 * x0[2] + d10 * v0[2] + d01 * x1[2] + d11 * v1[2],
    )


def friction_factor(vt, limit):
    """Fraction of the tangential velocity vt (3-tuple) that Coulomb friction removes when the
    tangential impulse is limited to ``limit`` (>= 0): all of it below the limit (sticking)."""
    speed = math.sqrt(dot(vt, vt))
    if speed > limit:
        return limit / speed
    return 1.0


def hit_fraction(geo, x0, v0, x1, v1, h, hi):
    """First crossing (fraction of the step) of the Hermite path in [0, hi] (2.).

    Illinois regula falsi on the bracket the detection gave; 0 where the start is already on
    (or behind) the surface; where the Hermite path does not dip behind at ``hi`` although the
    straight segment does, ``hi`` itself.
    """
    lo = 0.0
    f_lo = distance(x0[0], x0[1], x0[2], geo)
    xh = hermite_point(x0, v0, x1, v1, h, hi)
    f_hi = distance(xh[0], xh[1], xh[2], geo)
    th = hi
    big0 = max(abs(x0[0]), max(abs(x0[1]), abs(x0[2])))
    big1 = max(abs(x1[0]), max(abs(x1[1]), abs(x1[2])))
    # distances are computed to a few ulps of the coordinates: stop there
    tol = 8e-16 * (1.0 + big0 + big1)
    if f_lo <= tol:
        return 0.0  # already on (or behind) the surface: resting contact
    if not (f_lo > tol and f_hi < 0):
        return th  # no sign change on the Hermite path (or a non-finite state)
    b = hi
    side = 0  # which end was kept last: -1 lo, +1 hi
    for _ in range(ITERATIONS):
        c = b - f_hi * (b - lo) / (f_hi - f_lo)
        if c < lo:
            c = lo
        elif c > b:
            c = b
        xc = hermite_point(x0, v0, x1, v1, h, c)
        fc = distance(xc[0], xc[1], xc[2], geo)
        th = c
        if fc < 0:  # the root is in [lo, c]: c replaces hi
            b = c
            f_hi = fc
            if side == -1:
                f_lo *= 0.5  # lo kept twice: Illinois
            side = -1
        else:
            lo = c
            f_lo = fc
            if side == 1:
                f_hi *= 0.5
            side = 1
        if abs(fc) <= tol or b - lo <= 1e-15:
            break
    return th


def respond_shape(
    geo, e, mu,
    x00, x01, x02, v00, v01, v02, x10, x11, x12, v10, v11, v12, h, m,
):  # fmt: skip
    """The response of one particle to one collider (2. to 4. of the algorithm).

    Takes the shape's numbers ``geo``, restitution e and friction mu, the step's start (x0, v0)
    and end (x1, v1), the step length h (s) and the particle's mass m (kg). Returns the corrected end state (x1, v1 as six floats), the impacts (1 or 0)
    and the mechanical energy removed (J). Call it only where :func:`is_candidate` is True.
    """
    x0 = (x00, x01, x02)
    v0 = (v00, v01, v02)
    x1 = (x10, x11, x12)
    v1 = (v10, v11, v12)
    # 1. the detection's bracket: the whole step, or the segment's entry into an obstacle
    hi = 1.0
    if not (distance(x10, x11, x12, geo) < 0):
        hi = crossing(x00, x01, x02, x10, x11, x12, geo)
        if not (hi >= 0):
            return x10, x11, x12, v10, v11, v12, 0, 0.0  # not a candidate
    # 2. the hit on the Hermite path
    th = hit_fraction(geo, x0, v0, x1, v1, h, hi)
    xs = hermite_point(x0, v0, x1, v1, h, th)
    vs = hermite_velocity(x0, v0, x1, v1, h, th)
    n = normal(xs[0], xs[1], xs[2], geo)
    vn = dot(n, vs)
    acc = ((v10 - v00) / h, (v11 - v01) / h, (v12 - v02) / h)  # the step's mean acceleration
    a_n = dot(n, acc)
    # 3. an impact unless slow (below 2 |a_n| h) and its rebound would land within the step
    press = 0.0 if -a_n <= 0.0 else -a_n  # max(-a_n, 0), nan kept as numpy's maximum
    rest = h * (1.0 - th)
    impact = vn < 0 and (-vn > 2.0 * press * h or 2.0 * e * (-vn) > press * rest)
    dv0 = 0.0
    dv1 = 0.0
    dv2 = 0.0
    if impact:
        jn = -(1.0 + e) * vn  # normal velocity change (>= 0)
        dv0 = n[0] * jn
        dv1 = n[1] * jn
        dv2 = n[2] * jn
        if mu:
            vt = (vs[0] - n[0] * vn, vs[1] - n[1] * vn, vs[2] - n[2] * vn)
            f = friction_factor(vt, mu * jn)
            dv0 -= vt[0] * f
            dv1 -= vt[1] * f
            dv2 -= vt[2] * f
    # the impulse acts at the hit and carries through the rest of the step
    y0 = x10 + dv0 * rest
    y1 = x11 + dv1 * rest
    y2 = x12 + dv2 * rest
    w0 = v10 + dv0
    w1 = v11 + dv1
    w2 = v12 + dv2
    # 4. contact: anything still behind goes onto the surface and loses its inward velocity
    s_end = distance(y0, y1, y2, geo)
    if s_end < 0:
        ne = normal(y0, y1, y2, geo)
        y0 -= ne[0] * s_end
        y1 -= ne[1] * s_end
        y2 -= ne[2] * s_end
        vin = ne[0] * w0 + ne[1] * w1 + ne[2] * w2
        inward = 0.0 if vin >= 0.0 else vin
        w0 -= ne[0] * inward
        w1 -= ne[1] * inward
        w2 -= ne[2] * inward
        if mu:
            vnc = ne[0] * w0 + ne[1] * w1 + ne[2] * w2
            vt = (w0 - ne[0] * vnc, w1 - ne[1] * vnc, w2 - ne[2] * vnc)
            f = friction_factor(vt, -mu * inward)
            # friction acts through the contact time like a constant force: dx = dv rest / 2
            half = 0.5 * rest
            w0 -= vt[0] * f
            w1 -= vt[1] * f
            w2 -= vt[2] * f
            y0 -= (vt[0] * f) * half
            y1 -= (vt[1] * f) * half
            y2 -= (vt[2] * f) * half
    # the kinetic energy removed plus the potential energy gained to first order in the
    # displacement (-m a . dx; exact in uniform gravity)
    ke = 0.5 * m * (w0 * w0 + w1 * w1 + w2 * w2) - 0.5 * m * (v10 * v10 + v11 * v11 + v12 * v12)
    pe = -m * (acc[0] * (y0 - x10) + acc[1] * (y1 - x11) + acc[2] * (y2 - x12))
    return y0, y1, y2, w0, w1, w2, (1 if impact else 0), -(ke + pe)


def specialize(
    distance: Callable[..., Any], normal: Callable[..., Any], crossing: Callable[..., Any]
) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """(candidate, respond) for a shape: copies of :func:`is_candidate` and
    :func:`respond_shape` (and of :func:`hit_fraction`, which they call) whose globals
    ``distance``, ``normal`` and ``crossing`` are the shape's geometry functions.

    ``candidate(geo, a0, a1, a2, b0, b1, b2)``, ``respond(geo, e, mu, x00, .., v12, h, m)``.
    Plain Python: the copies run as they are and compile like any law.
    """
    glb = dict(globals())
    glb.update(distance=distance, normal=normal, crossing=crossing)

    def bound(fn: Callable[..., Any]) -> Callable[..., Any]:
        assert isinstance(fn, types.FunctionType)
        copy = types.FunctionType(fn.__code__, glb, fn.__name__, fn.__defaults__)
        copy.__doc__ = fn.__doc__
        copy.__qualname__ = f"{fn.__qualname__}[{getattr(distance, '__name__', '?')}]"
        return copy

    glb["hit_fraction"] = bound(hit_fraction)
    return bound(is_candidate), bound(respond_shape)
