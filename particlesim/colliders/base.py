"""The collider contract: a post-step effect that keeps particles on the allowed side of a surface.

A collider runs after every step (``System.post_step``, see :mod:`particlesim.system`) with the
step's start state ``y_old`` (time t) and the solver's end state ``y_new`` (time t + h), both
(2, d, n). For each particle it acts on:

1. **Detection on the step's segment.** A particle is a candidate when its end point is behind
   the surface, or (for convex obstacles) when the straight segment x0 -> x1 passes through it
   although both ends are outside: a fast particle cannot tunnel through in one step.
2. **Hit time.** The path inside the step is the cubic Hermite interpolant of (x0, v0, x1, v1)
   (third order; exact for the parabola of uniform gravity). Its first crossing is found by
   regula falsi (Illinois variant) on the bracket the detection gave.
3. **Response.** At the hit, the normal velocity v_n is reversed and scaled by the restitution
   e, and Coulomb friction removes tangential velocity by at most mu times the normal impulse
   (|dv_t| <= mu (1 + e) |v_n|). The impulse dv acts at the hit time, so the end state becomes
   x1 + dv (h - tau), v1 + dv: the rest of the step keeps the acceleration history the solver
   computed. This is exact for uniform fields (a ball in gravity bounces to e^2 times its
   height to round-off) and adds a local error O(|dv| (h - tau)^2 |da/dx| + |dv| (h - tau)
   |da/dv|) otherwise (drag, springs).
4. **Resting contact.** An arrival slower than twice the normal speed that the pressing force
   gives in one step (2 |a_n| h) whose rebound would also land again within the same step
   (its flight 2 e |v_n| / |a_n| no longer than the rest of the step, h - tau) is not a bounce
   but a contact (no impulse, no count): the step cannot resolve it, and in a uniform field
   that is where the bouncing ends. (The second condition keeps a step that is long against
   the fall, an adaptive solver's in free flight, from taking a real bounce for a contact.) Whatever
   still ends behind the surface is put on it and loses its inward normal velocity, with
   Coulomb friction limited by that normal impulse. A particle resting on a plane therefore
   stays on it to round-off, with no jitter and no sinking; friction in contact acts as a
   constant force over the contact time (it also takes back the tangential creep of the step,
   so static friction holds a particle on a slope exactly).

The same algorithm for one particle, in the form numba compiles, is
:mod:`particlesim.colliders.law`; a shape gives it only its geometry (distance, normal, segment
crossing, as plain functions of a point and the shape's numbers) and :meth:`Collider.law` hands
it to :mod:`particlesim.fast`. The vectorized :meth:`Collider.apply` below is the numpy engine's
reference and the tests' oracle; the two agree to round-off (tests/test_collider_law.py).

Each collider counts impacts (``collisions``) and the mechanical energy it removed
(``dissipated``, J): the change of kinetic energy plus the change of potential energy estimated
to first order in the displacement, -m a . dx with a = (v1 - v0) / h the step's mean
acceleration (exact for uniform gravity).

**Held contacts (implicit solvers).** Against stiff springs, putting a particle back on the
surface after the step stretches its springs: the energy the correction puts in is the
implicit step's to damp, every step the contact lasts (a cloth resting on a sphere: 35 W). So
an implicit stepper *holds* the contacts inside its linear solve instead (Baraff & Witkin 1998,
sec. 5.3; :mod:`particlesim.solvers.contacts`, which also does their friction). The collider
keeps the list: a particle that the response left on the surface, not moving away faster than
the pressing acceleration brings it back in a step (2 |a_n| h), is held in the next step, and
so is one the solve held that pressed on it (normal impulse > 0); a step may also hold the
particles its solve would carry behind a surface of restitution 0 (:meth:`Collider.arrivals`).
A held particle gets no other response (one that pulled is free in the next step); round-off
that leaves it behind the surface is taken back.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from particlesim.config.strict import StrictModel
from particlesim.drawing import Drawable
from particlesim.laws import PostLaw
from particlesim.selection import Selection
from particlesim.state import FloatArray, rowdot, split_rows

_ROOT_ITERATIONS = 60


def hermite(
    x0: FloatArray, v0: FloatArray, x1: FloatArray, v1: FloatArray, h: float, th: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Cubic Hermite position and velocity at fractions ``th`` (K,) of a step of length h.

    All of x0, v0, x1, v1 are (d, K). Exact for polynomial paths up to degree three.
    """
    t2, t3 = th * th, th * th * th
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + th, -2 * t3 + 3 * t2, t3 - t2
    x = h00 * x0 + (h * h10) * v0 + h01 * x1 + (h * h11) * v1
    d00, d10, d01, d11 = 6 * t2 - 6 * th, 3 * t2 - 4 * th + 1, -6 * t2 + 6 * th, 3 * t2 - 2 * th
    v = (d00 / h) * x0 + d10 * v0 + (d01 / h) * x1 + d11 * v1
    return x, v


class Collider(ABC):
    """A surface that particles (all, or the ones named) may not cross."""

    kind: ClassVar[str]

    def __init__(self, m: FloatArray, idx: np.ndarray | None, restitution: float, friction: float):
        self.idx = idx  # (p,) particles it acts on, or None for all
        self.m_all = m  # (n,) every particle's mass
        self.m = m if idx is None else m[idx]
        self.e = restitution
        self.mu = friction
        self.collisions = 0  # impacts so far
        self.dissipated = 0.0  # mechanical energy removed so far (J)
        self.calls = 0
        # held contacts (implicit steppers only; see the module docstring)
        self.holding = False
        self.held = np.zeros(0, dtype=np.int64)  # positions in the selection held next step
        self._step = self.held  # the ones the step being finished held
        self._pressed = self.held  # and those of them it pressed on
        self._position = self.held  # particle -> position in the selection (-1: not in it)

    def cost_class(self, n: int) -> str:
        """How the cost of one application grows (for ``particlesim explain``)."""
        return "O(n)"

    # -- geometry (the shapes implement these) ----------------------------------------------
    @abstractmethod
    def distance(self, x: FloatArray, sel: np.ndarray | slice) -> FloatArray:
        """Signed distance (K,) of points x (d, K) to the surface, >= 0 on the allowed side.

        ``sel`` says which of the collider's particles the points belong to (for per-particle
        sides).
        """

    @abstractmethod
    def normal(self, x: FloatArray, sel: np.ndarray | slice) -> FloatArray:
        """Unit normals (d, K) at (or nearest to) points x (d, K), toward the allowed side."""

    @abstractmethod
    def law(self) -> PostLaw:
        """The compiled form of this collider (the convention of :mod:`particlesim.laws`):
        the shape's ``candidate`` and ``respond`` (see :mod:`particlesim.colliders.law`) and
        their parameters for this scene."""

    def passes_through(self, x0: FloatArray, x1: FloatArray) -> tuple[np.ndarray, FloatArray]:
        """For segments with both ends allowed: (mask (K,), fraction inside where they cross).

        Only convex obstacles can be crossed that way; the default is never.
        """
        k = x0.shape[1]
        return np.zeros(k, dtype=bool), np.ones(k)

    # -- held contacts (implicit steppers; see the module docstring) ------------------------
    def start_holding(self) -> None:
        """From now on an implicit stepper holds this collider's contacts in its solve (a new
        stepper starts with none held: a convergence study runs several on one System)."""
        self.holding = True
        self.held = self._step = self._pressed = np.zeros(0, dtype=np.int64)
        self._position = np.full(len(self.m_all), -1, dtype=np.int64)
        self._position[self._members()] = np.arange(len(self.m))

    def _members(self) -> np.ndarray:
        return np.arange(len(self.m_all)) if self.idx is None else self.idx

    def contacts(self, y: FloatArray, h: float) -> tuple[np.ndarray, FloatArray, FloatArray]:
        """The contacts it holds in the step of length h from ``y``: (particles (K,), unit
        normals (d, K) at their positions, the normal velocities (K,) that put them on the
        surface at the step's end, -s0 / h)."""
        return self._contact_rows(y, h, self.held)

    def arrivals(
        self, y: FloatArray, h: float, x1: FloatArray
    ) -> tuple[np.ndarray, FloatArray, FloatArray]:
        """Like :meth:`contacts`, for the particles whose step from ``y`` ends at x1 (d, n)
        behind the surface, when restitution is 0 (a plastic contact the step can hold; with
        restitution the response after the step makes the bounce)."""
        if self.e != 0.0:
            return self._contact_rows(y, h, np.zeros(0, dtype=np.int64))
        ends = x1 if self.idx is None else x1[:, self.idx]
        return self._contact_rows(y, h, np.flatnonzero(self.distance(ends, slice(None)) < 0))

    def _contact_rows(
        self, y: FloatArray, h: float, k: np.ndarray
    ) -> tuple[np.ndarray, FloatArray, FloatArray]:
        x = split_rows(y)[0]
        g = self._members()[k]
        xk = x[:, g]
        return np.asarray(g, dtype=np.int64), self.normal(xk, k), -self.distance(xk, k) / h

    def take_impulses(self, g: np.ndarray, impulse: FloatArray, removed: float) -> None:
        """The solve's normal impulses (K,) on the contacts it held, particles g (K,), and
        the mechanical energy (J) they removed in the step (friction included)."""
        self._step = self._position[g]
        self._pressed = self._position[g[impulse > 0]]
        self.dissipated += float(removed)

    def _hold(
        self, y_old: FloatArray, y_new: FloatArray, h: float
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """The contacts the step held and those it pressed on (positions in the selection),
        each put on the surface if round-off left it behind; and whether ``y_new`` changed."""
        k, pressed = self._step, self._pressed
        self._step = self._pressed = np.zeros(0, dtype=np.int64)
        if not len(k):
            return k, pressed, False
        g = self._members()[k]
        new_x, new_v = split_rows(y_new)
        x1 = new_x[:, g]
        s = self.distance(x1, k)
        under = s < 0
        if not under.any():
            return k, pressed, False
        nx1 = x1.copy()
        nx1[:, under] -= self.normal(x1[:, under], k[under]) * s[under]
        v1 = new_v[:, g]
        acc = (v1 - split_rows(y_old)[1][:, g]) / h
        self._book(self.m[k], x1, v1, nx1, v1, acc, y_new, g)
        return k, pressed, True

    def _book(
        self,
        m: FloatArray,
        x1: FloatArray,
        v1: FloatArray,
        nx1: FloatArray,
        nv1: FloatArray,
        acc: FloatArray,
        y_new: FloatArray,
        g: np.ndarray,
    ) -> None:
        """Write the corrected particles g into ``y_new`` and book the energy removed: the
        kinetic change and -m a . dx, ``acc`` (d, K) the step's mean acceleration."""
        ke = 0.5 * np.einsum("k,dk,dk->", m, nv1, nv1) - 0.5 * np.einsum("k,dk,dk->", m, v1, v1)
        pe = -np.einsum("k,dk,dk->", m, acc, nx1 - x1)
        self.dissipated -= float(ke + pe)
        new_x, new_v = split_rows(y_new)
        new_x[:, g] = nx1
        new_v[:, g] = nv1

    # -- the post-step effect ---------------------------------------------------------------
    def apply(self, y_old: FloatArray, y_new: FloatArray, t: float, h: float) -> bool:
        """Correct the finished step in place; True when ``y_new`` was changed."""
        self.calls += 1
        empty = np.zeros(0, dtype=np.int64)
        held, pressed, moved = (
            self._hold(y_old, y_new, h) if self.holding else (empty, empty, False)
        )
        settled, changed = self._respond(y_old, y_new, h, held)
        if self.holding:
            self.held = np.union1d(pressed, settled).astype(np.int64)
        return moved or changed

    def _respond(
        self, y_old: FloatArray, y_new: FloatArray, h: float, skip: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """The response to every particle but those at positions ``skip`` (held in the
        step); returns the positions it left resting on the surface (for holding) and
        whether ``y_new`` changed."""
        old_x, old_v = split_rows(y_old)
        new_x, new_v = split_rows(y_new)
        if self.idx is None:
            x0_all, x1_all = old_x, new_x
        else:
            x0_all, x1_all = old_x[:, self.idx], new_x[:, self.idx]
        s1 = self.distance(x1_all, slice(None))
        behind = s1 < 0
        cand = behind.copy()
        hi = np.ones(len(s1))
        ok = ~behind
        if ok.any():
            where = np.flatnonzero(ok)
            through, frac = self.passes_through(x0_all[:, where], x1_all[:, where])
            cand[where[through]] = True
            hi[where[through]] = frac[through]
        if self.holding and len(skip):
            cand[skip] = False
        if not cand.any():
            return np.zeros(0, dtype=np.int64), False
        k = np.flatnonzero(cand)  # positions in the collider's selection
        g = k if self.idx is None else self.idx[k]  # particle indices
        x0, v0 = old_x[:, g], old_v[:, g]
        x1, v1 = new_x[:, g], new_v[:, g]
        m = self.m[k]
        th = self._hit_fraction(x0, v0, x1, v1, h, hi[k], k)
        xs, vs = hermite(x0, v0, x1, v1, h, th)
        n = self.normal(xs, k)
        vn = rowdot(n, vs)
        acc = (v1 - v0) / h  # the step's mean acceleration (d, K)
        a_n = rowdot(n, acc)
        press = np.maximum(-a_n, 0.0)  # the normal acceleration into the surface
        rest = h * (1.0 - th)
        # a bounce unless slow (below 2 |a_n| h) AND its rebound would land within the step
        impact = (vn < 0) & ((-vn > 2.0 * press * h) | (2.0 * self.e * (-vn) > press * rest))
        dv = np.zeros_like(vs)
        if impact.any():
            jn = -(1.0 + self.e) * vn * impact  # normal velocity change (>= 0)
            dv = n * jn
            if self.mu:
                vt = vs - n * vn
                dv -= vt * _friction_factor(vt, self.mu * jn)
        nx1 = x1 + dv * rest
        nv1 = v1 + dv
        # contact: anything still behind goes onto the surface and loses its inward velocity
        s_end = self.distance(nx1, k)
        under = s_end < 0
        if under.any():
            ne = self.normal(nx1[:, under], k[under])
            nx1[:, under] -= ne * s_end[under]
            vin = rowdot(ne, nv1[:, under])
            inward = np.minimum(vin, 0.0)
            cv = nv1[:, under] - ne * inward
            if self.mu:
                vt = cv - ne * rowdot(ne, cv)
                dvt = vt * _friction_factor(vt, -self.mu * inward)
                cv -= dvt
                # friction acts through the contact time r like a constant force: dx = dv r / 2
                nx1[:, under] -= dvt * (0.5 * rest[under])
            nv1[:, under] = cv
        self._book(m, x1, v1, nx1, nv1, acc, y_new, g)
        self.collisions += int(impact.sum())
        if not self.holding:
            return k, True
        # resting: not leaving faster than the pressing acceleration brings back in a step
        leaving = rowdot(self.normal(nx1, k), nv1)
        return k[leaving <= 2.0 * press * h], True

    def _hit_fraction(
        self,
        x0: FloatArray,
        v0: FloatArray,
        x1: FloatArray,
        v1: FloatArray,
        h: float,
        hi: FloatArray,
        sel: np.ndarray,
    ) -> FloatArray:
        """First crossing (fraction of the step, (K,)) of the Hermite path in [0, hi].

        Where the path is already behind at the start, 0; where the Hermite path does not dip
        behind at ``hi`` although the straight segment does, the segment's own fraction.
        """
        lo = np.zeros_like(hi)
        f_lo = self.distance(x0, sel)
        f_hi = self.distance(hermite(x0, v0, x1, v1, h, hi)[0], sel)
        th = hi.copy()
        # distances are computed to a few ulps of the coordinates: stop there
        tol = 8e-16 * (1.0 + np.max(np.abs(x0), axis=0) + np.max(np.abs(x1), axis=0))
        active = (f_lo > tol) & (f_hi < 0)
        th[f_lo <= tol] = 0.0  # already on (or behind) the surface: resting contact
        b = hi.copy()
        side = np.zeros(len(hi), dtype=np.int8)  # which end was kept last: -1 lo, +1 hi
        for _ in range(_ROOT_ITERATIONS):  # Illinois regula falsi, vectorized
            if not active.any():
                break
            a_idx = np.flatnonzero(active)
            fa, fb = f_lo[a_idx], f_hi[a_idx]
            la, bb = lo[a_idx], b[a_idx]
            c = np.clip(bb - fb * (bb - la) / (fb - fa), la, bb)
            fc = self.distance(
                hermite(x0[:, a_idx], v0[:, a_idx], x1[:, a_idx], v1[:, a_idx], h, c)[0],
                sel[a_idx],
            )
            th[a_idx] = c
            left = fc < 0  # the root is in [lo, c]: c replaces hi
            kept = side[a_idx]
            i_left, i_right = a_idx[left], a_idx[~left]
            b[i_left], f_hi[i_left] = c[left], fc[left]
            f_lo[i_left] *= np.where(kept[left] == -1, 0.5, 1.0)  # lo kept twice: Illinois
            side[i_left] = -1
            lo[i_right], f_lo[i_right] = c[~left], fc[~left]
            f_hi[i_right] *= np.where(kept[~left] == 1, 0.5, 1.0)
            side[i_right] = 1
            done = (np.abs(fc) <= tol[a_idx]) | (b[a_idx] - lo[a_idx] <= 1e-15)
            active[a_idx[done]] = False
        return th


def _friction_factor(vt: FloatArray, limit: FloatArray) -> FloatArray:
    """Fraction (K,) of the tangential velocity vt (d, K) that Coulomb friction removes."""
    speed = np.sqrt(rowdot(vt, vt))
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(speed > limit, limit / np.where(speed > 0, speed, 1.0), 1.0)
    return np.asarray(factor)


class ColliderParams(StrictModel):
    """Keys every collider has: ``restitution`` e in [0, 1], ``friction`` mu >= 0, ``particles``.

    (Unknown keys, ``.nan``/``.inf`` and ``true``/``false`` for numbers are errors.)
    """

    type: str
    restitution: float = Field(1.0, ge=0, le=1)
    friction: float = Field(0.0, ge=0)
    particles: Selection = None

    def build(self, ctx: Any) -> Collider:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- what a collider tells the rest of particlesim about itself -------------------------
    # Read through the registry (COLLIDER_PARAMS), never by name: the README's colliders table
    # (``readme``: its "keys" and "surface" cells), the registry-walking tests (``example``: a
    # valid entry for the 2-D, three-particle scene of particlesim.registry.EXAMPLE_SCENE),
    # ``particlesim explain`` (:meth:`acts_on`, :meth:`nature`) and ``particlesim animate``
    # (:meth:`drawing`). A collider that declares no ``readme`` or ``example`` fails the tests.
    readme: ClassVar[dict[str, str]] = {}
    example: ClassVar[dict[str, Any]] = {}

    def acts_on(self, who: Callable[[Selection], str], ctx: Any) -> str:
        """The "acts on" column of ``explain``; ``who`` renders a ``particles:`` selection."""
        return who(self.particles)

    def nature(self) -> str:
        """The "kind" column of ``explain``: elastic, or its restitution and friction."""
        if self.restitution == 1 and self.friction == 0:
            return "elastic"
        return f"e = {self.restitution:g}, mu = {self.friction:g}"

    def drawing(self, ctx: Any) -> list[Drawable]:
        """What ``particlesim animate`` draws for it (:mod:`particlesim.drawing`)."""
        return []
