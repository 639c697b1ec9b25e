"""The derivative of the lecture: given s = [x, v], return s_dot = [v, F/m].

A :class:`System` holds only the forces the scene lists. It counts every evaluation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from particlesim.forces.base import Force
from particlesim.state import FloatArray, position_rows, split_rows, velocity_rows

if TYPE_CHECKING:
    from particlesim.profile import Profiler


class PostStep(Protocol):
    """An effect that corrects a finished step (y_old at t -> y_new at t + h), in place.

    The contract, which every stepper keeps (fixed-step ones through
    :meth:`particlesim.solvers.base.FixedStepper.advance`; an adaptive or implicit stepper that
    overrides ``advance`` must do the same):

    * call ``apply(y_old, y_new, t, h)`` once after every *accepted* step, in the order of
      ``System.post_step``, with y_old the state at t and y_new the state at t + h, both
      (2, d, n); never for a rejected trial step;
    * ``apply`` may change ``y_new`` in place and returns True when it did; the stepper must then
      drop anything it cached about ``y_new`` (e.g. the symplectic stepper's acceleration at
      the end positions; see ``Stepper.invalidate``);
    * the effect keeps its own tallies: ``collisions`` (int, impacts so far) and ``dissipated``
      (float, J of mechanical energy it removed so far), which the run records per frame.
    """

    collisions: int
    dissipated: float

    def apply(self, y_old: FloatArray, y_new: FloatArray, t: float, h: float) -> bool: ...

    def cost_class(self, n: int) -> str:
        """How the cost of one application grows with n (for ``particlesim explain``)."""
        ...


def _apply(effect: PostStep, y_old: FloatArray, y_new: FloatArray, t: float, h: float) -> bool:
    return bool(effect.apply(y_old, y_new, t, h))


class System:
    """Forces acting on n particles of masses ``m`` (n,), in d dimensions."""

    def __init__(
        self,
        forces: Sequence[Force],
        m: FloatArray,
        d: int,
        post_step: Sequence[PostStep] = (),
        fixed: FloatArray | None = None,
    ):
        self.forces: tuple[Force, ...] = tuple(forces)
        # Effects applied to a finished step (e.g. colliders); empty unless the scene lists one.
        self.post_step: tuple[PostStep, ...] = tuple(post_step)
        self.m = np.ascontiguousarray(m, dtype=np.float64)
        self.n = len(self.m)
        # Pinned particles (scene ``fixed:``) have inverse mass 0: every solver then gives them
        # zero acceleration, and with zero velocity x + h*0 keeps them exactly where they are.
        # Their mass still counts (kinetic energy 0, gravitational potential, nbody source).
        self.fixed = (
            np.zeros(self.n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool)
        )
        self.inv_m = np.where(self.fixed, 0.0, 1.0 / self.m)
        self.d = d
        self.evaluations = 0
        self.velocity_dependent = any(f.velocity_dependent for f in self.forces)
        # Forces that do non-conservative work (no potential, or a velocity-dependent part).
        # Only when there are some does an evaluation also compute their power, ``self.power``
        # (W, at the evaluated state), which steppers integrate into the dissipated energy.
        self.nonconservative: tuple[Force, ...] = tuple(f for f in self.forces if f.dissipative)
        self._terms = tuple((f, f.dissipative) for f in self.forces)
        self.power = 0.0
        self._scratch: FloatArray | None = None
        self.profiler: Profiler | None = None  # see profile(); None: nothing is timed
        # A collider books the mechanical energy its correction removes: the kinetic change
        # plus a first-order estimate of the potential one, exact for uniform fields only.
        # With other potentials (springs, anchors, nbody, coulomb) the System books instead
        # the exact change of K + U across each effect that moved something: against stiff
        # springs the estimate missed most of what a correction did (cloth on a sphere:
        # 80 J put in by the corrections, 1.5 J booked).
        self.exact_post_books = bool(self.post_step) and any(
            f.has_potential and not f.linear_potential for f in self.forces
        )

    def profile(self, profiler: Profiler | None) -> None:
        """Time each force evaluation and post-step effect into ``profiler`` (None: stop).

        Nothing about the forces, the effects or any decision made from them changes: the same
        loops run, each call between two clock reads (see :mod:`particlesim.profile`).
        """
        self.profiler = profiler

    # -- evaluation -------------------------------------------------------------------------
    def force(self, x: FloatArray, v: FloatArray, out: FloatArray) -> FloatArray:
        """Total force (d, n) into ``out``; sets :attr:`power` when some force is dissipative."""
        out.fill(0.0)
        if self.profiler is not None:
            self.power = self.profiler.accumulate(self._terms, x, v, out)
            return out
        if not self.nonconservative:
            for f in self.forces:
                f.accumulate(x, v, out)
            return out
        p = 0.0
        for f, nc in self._terms:
            if nc:
                p += f.accumulate_power(x, v, out)
            else:
                f.accumulate(x, v, out)
        self.power = p
        return out

    def after_step(self, y_old: FloatArray, y_new: FloatArray, t: float, h: float) -> bool:
        """Apply every post-step effect, in order, to the accepted step ``y_old`` (t) ->
        ``y_new`` (t + h), both (2, d, n) (the :class:`PostStep` contract); True when one of
        them changed ``y_new``, so the stepper drops what it cached about it."""
        one = self._apply_booked if self.exact_post_books else _apply
        if self.profiler is not None:
            return self.profiler.apply(self.post_step, y_old, y_new, t, h, one)
        moved = False
        for effect in self.post_step:
            moved = one(effect, y_old, y_new, t, h) or moved
        return moved

    def _apply_booked(
        self, effect: PostStep, y_old: FloatArray, y_new: FloatArray, t: float, h: float
    ) -> bool:
        """``effect.apply``, its ``dissipated`` then raised by exactly the K + U it removed."""
        before = y_new.copy()
        booked = effect.dissipated
        if not effect.apply(y_old, y_new, t, h):
            return False
        e0 = self.kinetic_energy(before) + self.potential_energy(before)
        e1 = self.kinetic_energy(y_new) + self.potential_energy(y_new)
        effect.dissipated = booked + (e0 - e1)
        return True

    def nonconservative_power(self, x: FloatArray, v: FloatArray) -> float:
        """Power (W) of the non-conservative forces alone at (x, v), each (d, n)."""
        if not self.nonconservative:
            return 0.0
        if self._scratch is None or self._scratch.shape != x.shape:
            self._scratch = np.empty_like(x)
        self._scratch.fill(0.0)
        return float(sum(f.accumulate_power(x, v, self._scratch) for f in self.nonconservative))

    def accelerate(self, x: FloatArray, v: FloatArray, out: FloatArray) -> FloatArray:
        """Accelerations F/m, shape (d, n), into ``out``; counts one evaluation."""
        self.evaluations += 1
        self.force(x, v, out)
        out *= self.inv_m
        return out

    def derive(self, t: float, y: FloatArray, out: FloatArray) -> FloatArray:
        """s_dot for the packed state ``y`` (2, d, n), written into ``out`` (2, d, n)."""
        x, v = split_rows(y)
        x_dot, v_dot = split_rows(out)
        x_dot[...] = v
        self.accelerate(x, v, v_dot)
        return out

    def __call__(self, t: float, y: FloatArray) -> FloatArray:
        """Allocating form of :meth:`derive`, for tests and interactive use."""
        return self.derive(t, y, np.empty_like(y))

    # -- energy -----------------------------------------------------------------------------
    def kinetic_energy(self, y: FloatArray) -> float:
        v = velocity_rows(y)
        return float(0.5 * np.einsum("n,dn,dn->", self.m, v, v))

    def potential_energy(self, y: FloatArray) -> float:
        return float(sum(f.potential(position_rows(y)) for f in self.forces if f.has_potential))

    def max_frequency(self) -> float:
        """Stiffest natural angular frequency of the listed forces (rad/s), 0 if none."""
        return max((f.max_frequency(self.m) for f in self.forces), default=0.0)
