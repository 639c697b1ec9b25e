"""Implicit solvers for stiff scenes: backward Euler (Baraff–Witkin) and the implicit midpoint rule.

Both reduce each step to linear systems with the same matrix-free operator

    A(tau) p = M p - tau D p - tau^2 K p,      K = dF/dx, D = dF/dv at the linearization point

(M the diagonal mass matrix), applied through the forces' Jacobian–vector products
(:meth:`Force.jvp`: analytic for the built-in forces, a central difference otherwise) as
A(tau) p = M p - tau J(tau p, p) with J(dx, dv) = K dx + D dv. For conservative forces K is
symmetric (minus a Hessian), and the spring and drag dampers give a symmetric D, so A is
symmetric and, for a stable linearization, positive definite: it is solved by conjugate gradients
preconditioned with M^-1 (Hestenes & Stiefel 1952; Saad, *Iterative Methods*, alg. 9.1), to a
relative residual ``cg_tol``. No matrix is stored; no scipy.

* ``backward_euler``: the linearized implicit Euler step of Baraff & Witkin, "Large steps in cloth
  simulation", SIGGRAPH 1998, eq. (6)-(7):

      (M - h D - h^2 K) dv = h (F0 + h K v0),   v1 = v0 + dv,   x1 = x0 + h v1

  Exact backward Euler for linear forces, one Newton step of it otherwise; order 1. It is
  L-stable and damps numerically: an undamped oscillator's amplitude shrinks by
  1/sqrt(1 + (h omega)^2) per step (energy by 1/(1 + (h omega)^2)), so stiff modes die out
  and slow ones lose energy at a rate ~ h omega^2. Use it to stay stable, not to conserve energy.

* ``implicit_midpoint``: y1 = y0 + h f((y0 + y1)/2), symplectic, symmetric (time-reversible),
  A-stable, order 2, no numerical damping (|R(i w)| = 1). In (x, v) form the unknown is the
  midpoint velocity v_m, with x_m = x0 + h/2 v_m:

      G(v_m) = M (v_m - v0) - h/2 F(x_m, v_m) = 0,   x1 = x0 + h v_m,   v1 = 2 v_m - v0

  solved by Newton's method (Jacobian A(h/2) at the current iterate, via CG) or, with
  ``iteration: fixed_point``, by v_m <- v0 + h/2 a(x_m, v_m) (converges only for h omega < 2).
  The iteration stops when max |delta v_m| <= tol * max(|v_m|, |v0|) (default tol = 1e-12), or
  fails the step after ``max_iter`` iterations with a diagnosis.

Contacts with colliders are held inside the solve (Baraff & Witkin sec. 5.3,
:mod:`particlesim.solvers.contacts`): a resting particle's normal velocity is prescribed and
that direction filtered out of CG like a pinned particle's three, so the springs answer the
contact in the same step; the unfiltered residual there is the contact's normal impulse, and a
contact that pulls is released and the step solved again without it.

A step whose linear or nonlinear solve does not converge stops the run like a non-finite state
(status "diverged", the last good state kept). ``self.stats`` counts Newton iterations,
CG iterations and Jacobian–vector products.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from pydantic import Field

from particlesim.solvers.base import Failure, FixedStepOptions, FixedStepper, StepperFactory
from particlesim.solvers.contacts import PASSES, Contacts, Held
from particlesim.state import FloatArray, position_rows, shape_of, split_rows, velocity_rows
from particlesim.system import System

Solved = tuple[Any, FloatArray, FloatArray]  # see ImplicitStepper.held_step


class SolveError(RuntimeError):
    """A linear or nonlinear solve inside a step did not converge."""


class IndefiniteError(SolveError):
    """Conjugate gradients met p.Ap <= 0: the operator is not positive definite."""


class ImplicitOptions(FixedStepOptions):
    """Options of the implicit solvers."""

    cg_tol: float = Field(1e-10, gt=0, lt=1, description="CG relative residual tolerance")
    cg_max_iter: int | None = Field(
        None, gt=0, description="CG iteration limit (default 2 d n + 20)"
    )
    jacobian: Literal["auto", "exact", "definite"] = Field(
        "auto",
        description=(
            "force Jacobian in the linear solves: exact, definite (transverse stiffness of "
            "compressed springs clamped at 0, damping position derivative dropped: symmetric, "
            "always solvable, Baraff-Witkin's choice for cloth), or auto (exact, definite "
            "after CG meets negative curvature)"
        ),
    )


class MidpointOptions(ImplicitOptions):
    tol: float = Field(
        1e-12, ge=1e-14, lt=1, description="Newton / fixed-point tolerance (relative)"
    )
    max_iter: int = Field(50, gt=0, description="Newton / fixed-point iteration limit")
    iteration: Literal["newton", "fixed_point"] = "newton"


class ImplicitStepper(FixedStepper):
    """Shared machinery: the operator A(tau), preconditioned CG, failure bookkeeping."""

    # a step's impulse J enters the linear systems as impulse_scale J (backward Euler's
    # M dv = h F + J; the midpoint rule's G(v_m) = J / 2), and whether a step holds the
    # contacts it is about to make (restitution 0)
    impulse_scale = 1.0
    predict_contacts = True

    def __init__(
        self,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool = False,
        cg_tol: float = 1e-10,
        cg_max_iter: int | None = None,
        jacobian: str = "auto",
    ):
        super().__init__(system, y0, t0, t_end, h, compensated)
        self.jacobian = jacobian
        d, n = shape_of(self.y)
        self.m = system.m[None, :]  # (1, n) broadcasts over coordinates
        # Baraff–Witkin's filter: pinned particles' velocity changes are held at 0, so every
        # CG vector is zero there (1 for free particles, 0 for pinned ones; (1, n))
        self.free = (~system.fixed).astype(np.float64)[None, :]
        self.pinned = bool(system.fixed.any())
        self.cg_tol = float(cg_tol)
        self.cg_max_iter = int(cg_max_iter) if cg_max_iter is not None else 2 * d * n + 20
        self.acc = np.empty((d, n))
        self.delta = np.empty_like(self.y)
        self.stats = {"newton_iterations": 0, "cg_iterations": 0, "jacobian_products": 0}
        self.contacts = Contacts(system, self.predict_contacts)
        self._definite = False  # the Jacobian the last solve used

    # -- linear algebra ---------------------------------------------------------------------
    def jvp(
        self, x: FloatArray, v: FloatArray, dx: FloatArray, dv: FloatArray, definite: bool = False
    ) -> FloatArray:
        """J(dx, dv) = K dx + D dv summed over the forces, (d, n) in N (``definite``: the forces'
        semi-definite approximation, :meth:`Force.definite_jvp`)."""
        out = np.zeros_like(dx)
        for f in self.system.forces:
            (f.definite_jvp if definite else f.jvp)(x, v, dx, dv, out)
        self.stats["jacobian_products"] += 1
        return out

    def apply_A(
        self, x: FloatArray, v: FloatArray, tau: float, p: FloatArray, definite: bool = False
    ) -> FloatArray:
        """A(tau) p = M p - tau (K tau p + D p), zero on pinned particles (not filtered at
        held contacts)."""
        out: FloatArray = self.m * p - tau * self.jvp(x, v, tau * p, p, definite)
        if self.pinned:
            out *= self.free
        return out

    def _rhs(self, b: FloatArray, held: Held | None) -> FloatArray:
        """b with the sliding contacts' friction impulses added (their share of a step's
        impulse in this method's equation: ``impulse_scale``)."""
        if held is None or not len(held) or not held.push.any():
            return b
        out = b.copy()
        out[:, held.idx] += self.impulse_scale * held.push
        return out

    def impulses(
        self, x: FloatArray, v: FloatArray, tau: float, z: FloatArray, b: FloatArray, held: Held
    ) -> FloatArray:
        """The held contacts' constraint impulses over the step (d, K), N s: the unfiltered
        residual A z - b there (friction included in b), over ``impulse_scale``, with the
        Jacobian the solve of z used."""
        r = self.apply_A(x, v, tau, z, self._definite) - self._rhs(b, held)
        return np.asarray(r[:, held.idx] / self.impulse_scale)

    def held_step(
        self, y: FloatArray, h: float, run: Callable[[Held | None], Solved]
    ) -> tuple[Any, Held | None, FloatArray, FloatArray]:
        """One step with the colliders' contacts held (see :mod:`particlesim.solvers.contacts`):
        ``run(held)`` solves the step with them and returns (its result, the contacts'
        impulses (d, K), the velocity of the method's quadrature (d, n)); solved again while
        :meth:`Contacts.revise` changes the contacts, at most PASSES times. Returns the last
        (result, contacts, impulses, velocity); contacts None when the scene has none."""
        if not self.contacts:
            result, impulse, vel = run(None)
            return result, None, impulse, vel
        held = self.contacts.gather(y, h)
        for attempt in range(PASSES):
            result, impulse, vel = run(held)
            if attempt == PASSES - 1:
                break
            ends = split_rows(y)[0] + h * vel  # x1 = x0 + h v (v1, or v_m)
            held, changed = self.contacts.revise(held, impulse, y, h, ends)
            if not changed:
                break
        return result, held, impulse, vel

    def solve(
        self,
        x: FloatArray,
        v: FloatArray,
        tau: float,
        b: FloatArray,
        held: Held | None = None,
        base: FloatArray | None = None,
    ) -> FloatArray:
        """Solve A(tau) z = b by CG preconditioned with M^-1; raise SolveError if it fails.
        With ``held`` contacts, z there is what they prescribe from velocity ``base`` in their
        held directions, their friction is added to b, and CG runs on the filtered rest.

        ``jacobian`` "auto": when CG meets negative curvature (A not positive definite:
        compressed springs at a large h), the solve is repeated once with the forces' definite
        Jacobian approximation (:meth:`Force.definite_jvp`); ``stats["definite_retries"]``
        counts those. "definite" uses that approximation from the start, "exact" never.
        """
        if held is not None and len(held):
            assert base is not None
            b = self._rhs(b, held)
            fixed = held.prescribed(base)
        else:
            held, fixed = None, None
        self._definite = self.jacobian == "definite"
        if self._definite:
            return self._cg(x, v, tau, b, True, held, fixed)
        try:
            return self._cg(x, v, tau, b, False, held, fixed)
        except IndefiniteError:
            if self.jacobian == "exact":
                raise
            self.stats["definite_retries"] = self.stats.get("definite_retries", 0) + 1
            self._definite = True
            return self._cg(x, v, tau, b, True, held, fixed)

    def _cg(
        self,
        x: FloatArray,
        v: FloatArray,
        tau: float,
        b: FloatArray,
        definite: bool,
        held: Held | None,
        fixed: FloatArray | None,
    ) -> FloatArray:
        z = np.zeros_like(b)
        if self.pinned:  # the filtered system: no velocity change of a pinned particle
            b = b * self.free
        if held is not None:  # the prescribed parts, then the residual of that start
            z[:, held.idx] = fixed
            r = b - self.apply_A(x, v, tau, z, definite)
            held.filter(r)
        else:
            r = b.copy()
        b_norm = math.sqrt(float(np.vdot(r, r)))
        if b_norm == 0.0:
            return z
        s = r / self.m
        p = s.copy()
        rs = float(np.vdot(r, s))
        for _ in range(self.cg_max_iter):
            Ap = self.apply_A(x, v, tau, p, definite)
            if held is not None:
                held.filter(Ap)
            pAp = float(np.vdot(p, Ap))
            if not (pAp > 0 and math.isfinite(pAp)):
                raise IndefiniteError(
                    f"conjugate gradients broke down (p.Ap = {pAp:.3g}): the linearized system "
                    "is not positive definite (a strongly compressed spring, or a non-symmetric "
                    "force Jacobian)"
                )
            alpha = rs / pAp
            z += alpha * p
            r -= alpha * Ap
            self.stats["cg_iterations"] += 1
            if math.sqrt(float(np.vdot(r, r))) <= self.cg_tol * b_norm:
                return z
            s = r / self.m
            rs_new = float(np.vdot(r, s))
            p *= rs_new / rs
            p += s
            rs = rs_new
        raise SolveError(
            f"conjugate gradients did not reach the relative residual {self.cg_tol:g} in "
            f"{self.cg_max_iter} iterations"
        )

    # -- bookkeeping ------------------------------------------------------------------------
    def advance(self, n: int) -> None:
        try:
            super().advance(n)
        except SolveError as exc:
            k = self.steps
            self.failure = Failure(
                k + 1,
                self.t,
                [],
                reason=f"{exc} at h = {self.step_size(k):g} s; try a smaller h",
            )

    def _finish(self, y: FloatArray, out: FloatArray, h: float, v_new: FloatArray) -> None:
        """out = y + (dx, v_new - v0): the caller has put the position increment dx in the
        position rows of ``self.delta``; one (optionally compensated) update writes the new
        state."""
        velocity_rows(self.delta)[...] = v_new - velocity_rows(y)
        self._update(y, self.delta, out)


class BackwardEulerStepper(ImplicitStepper):
    """Linearized implicit Euler (Baraff & Witkin 1998); see the module docstring.

    Energy bookkeeping with the method's own quadrature: the physical dissipation of a step is
    -h P_nc(x1, v1), the non-conservative power at the *end* state; the numerical damping of the
    step, 1/2 dv^T M dv + 1/2 h^2 v1^T (-K) v1 (K the conservative stiffness at x0), is
    ``numerical_dissipation``. For linear forces K + U + dissipated + numerical_dissipation is
    constant to round-off: with M dv = h F(x1, v1), the kinetic change is
    h F(x1, v1).v1 - 1/2 dv^T M dv and the (quadratic) potential's is -h F_c(x1).v1
    - 1/2 h^2 v1^T (-K) v1. A step solved with the definite Jacobian K_def adds
    h^2 v1^T (K - K_def) v1 (K the exact position Jacobian), the energy that approximation
    takes beyond the exact linearization (a crumpled cloth's compressed springs), so the balance
    error stays the method's own and shrinks with h. Held contacts book -(lambda + f) . v1 and
    the inelastic 1/2 m |P dv|^2 of what they prescribed, which leaves numerical_dissipation
    (:meth:`settle`).
    """

    damps_numerically = True

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        x0, v0 = split_rows(y)
        self.system.accelerate(x0, v0, self.acc)
        f0 = self.m * self.acc
        zero = np.zeros_like(v0)
        # the right-hand side with the Jacobian the solve starts with (definite or exact)
        b = h * (f0 + self.jvp(x0, v0, h * v0, zero, self.jacobian == "definite"))

        def run(held: Held | None) -> Solved:
            dv = self.solve(x0, v0, h, b, held, v0)
            if held is None or not len(held):
                return dv, np.zeros((len(v0), 0)), v0 + dv
            return dv, self.impulses(x0, v0, h, dv, b, held), v0 + dv

        dv, held, impulse, v1 = self.held_step(y, h, run)
        self.stats["newton_iterations"] += 1
        # numerical damping: the conservative stiffness alone (at v = 0 the dampers' position
        # derivatives vanish and velocity terms get dv = 0)
        kv = self.jvp(x0, zero, v1, zero)
        lost = 0.5 * float(np.einsum("dn,dn->", self.m * dv, dv)) - 0.5 * h * h * float(
            np.vdot(v1, kv)
        )
        if self._definite:  # what the definite Jacobian's step lost beyond the exact one's
            excess = self.jvp(x0, v0, v1, zero) - self.jvp(x0, v0, v1, zero, True)
            lost += h * h * float(np.vdot(v1, excess))
        if held is not None:
            lost -= self.settle(held, impulse, v1, dv)
        if math.isfinite(lost):
            self.numerical_dissipation += lost
        position_rows(self.delta)[...] = h * v1
        self._finish(y, out, h, v1)

    def settle(self, held: Held, impulse: FloatArray, v1: FloatArray, dv: FloatArray) -> float:
        """Book the held contacts (:meth:`Contacts.settle`) with the end velocity v1 and the
        inelastic loss 1/2 m |P dv|^2 of what they prescribed, a part of 1/2 dv^T M dv that
        the contacts, not the method, decided; returns that part (J)."""
        part = held.constrained(dv)
        inelastic = 0.5 * self.system.m[held.idx] * np.einsum("dk,dk->k", part, part)
        self.contacts.settle(held, impulse, v1, inelastic)
        return float(np.sum(inelastic))

    def _dissipated_in_step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> float:
        """-h P_nc at the end state (x1, v1): backward Euler's own quadrature (order 1)."""
        return -h * self.system.nonconservative_power(*split_rows(out))


class ImplicitMidpointStepper(ImplicitStepper):
    """The implicit midpoint rule with Newton (or fixed-point) iteration; see the module docstring.

    Energy bookkeeping with the method's own quadrature: the dissipation of a step is
    -h P_nc(x_m, v_m), the non-conservative power at the midpoint state. Then
    K1 - K0 = h F(x_m, v_m).v_m exactly, and for a quadratic potential U1 - U0 = -h F_c(x_m).v_m,
    so K + U + dissipated closes to round-off for linear forces and to the method's own
    conservative energy error otherwise (the trapezoid rule on the step's ends does not: at
    h omega = 4 its error is of the order of the energy itself). A held contact removes
    -lambda (n . v_m), its impulse's work with the midpoint velocity.
    """

    impulse_scale = 0.5  # G(v_m) = M (v_m - v0) - h/2 F = J / 2
    predict_contacts = False  # a prescribed v_m . n of an arrival would reverse its v1 . n

    def __init__(
        self,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool = False,
        cg_tol: float = 1e-10,
        cg_max_iter: int | None = None,
        jacobian: str = "auto",
        tol: float = 1e-12,
        max_iter: int = 50,
        iteration: str = "newton",
    ):
        super().__init__(system, y0, t0, t_end, h, compensated, cg_tol, cg_max_iter, jacobian)
        self.tol, self.max_iter, self.iteration = float(tol), int(max_iter), iteration

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        x0, v0 = split_rows(y)
        half = 0.5 * h

        def run(held: Held | None) -> Solved:
            vm, impulse = self._iterate(x0, v0, half, held)
            return vm, impulse, vm

        vm, held, impulse, _ = self.held_step(y, h, run)
        if held is not None:
            self.settle(held, impulse, vm, vm - v0)
        position_rows(self.delta)[...] = h * vm
        self._finish(y, out, h, 2.0 * vm - v0)

    def settle(self, held: Held, impulse: FloatArray, vm: FloatArray, dv: FloatArray) -> float:
        """Book the held contacts (:meth:`Contacts.settle`) with the midpoint velocity, the
        midpoint rule's quadrature; it has no numerical damping to take a part of."""
        self.contacts.settle(held, impulse, vm, np.zeros(len(held)))
        return 0.0

    def _iterate(
        self, x0: FloatArray, v0: FloatArray, half: float, held: Held | None
    ) -> tuple[FloatArray, FloatArray]:
        """The midpoint velocity v_m of the step, with the contacts ``held`` (v_m prescribed
        in their held directions), and the contacts' impulses over the step, 2 G(v_m) - f
        (d, K), from the last iteration; SolveError if it does not converge."""
        impulse = np.zeros((len(v0), 0 if held is None else len(held)))
        vm = v0.copy()  # initial guess: the current velocity
        v_scale = float(np.max(np.abs(v0), initial=0.0))
        for _ in range(self.max_iter):
            xm = x0 + half * vm
            self.system.accelerate(xm, vm, self.acc)
            self.stats["newton_iterations"] += 1
            residual = self.m * (vm - v0) - half * (self.m * self.acc)  # G(v_m)
            if self.iteration == "newton":
                step = self.solve(xm, vm, half, -residual, held, vm)
                if held is not None and len(held):
                    impulse = self.impulses(xm, vm, half, step, -residual, held)
            else:
                step = v0 + half * self.acc - vm
                if held is not None and len(held):  # friction, then the held directions
                    step[:, held.idx] += 0.5 * held.push / self.m[:, held.idx]
                    step[:, held.idx] += held.prescribed(vm + step)
                    impulse = 2.0 * residual[:, held.idx] - held.push
            vm += step
            size = float(np.max(np.abs(step), initial=0.0))
            scale = max(float(np.max(np.abs(vm), initial=0.0)), v_scale)
            if not math.isfinite(size):
                break
            if size <= self.tol * scale or size == 0.0:
                return vm, impulse
        raise SolveError(
            f"{self.iteration.replace('_', '-')} iteration of the implicit midpoint rule did not "
            f"converge to tol = {self.tol:g} in {self.max_iter} iterations"
            + (
                " (fixed-point needs h*omega < 2: use iteration: newton)"
                if self.iteration != "newton"
                else ""
            )
        )

    def _dissipated_in_step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> float:
        """-h P_nc at the midpoint state ((x0 + x1)/2, (v0 + v1)/2): the midpoint rule's own
        quadrature (it makes the balance exact for linear forces)."""
        mid = 0.5 * (y + out)
        return -h * self.system.nonconservative_power(*split_rows(mid))


def _factory(cls: type[ImplicitStepper]) -> StepperFactory:
    """``make`` for an implicit stepper class: the validated solver options go to its
    constructor."""

    def make(
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        **options: Any,
    ) -> ImplicitStepper:
        return cls(system, y0, t0, t_end, h, **options)

    return make


def backward_euler_factory() -> StepperFactory:
    return _factory(BackwardEulerStepper)


def implicit_midpoint_factory() -> StepperFactory:
    return _factory(ImplicitMidpointStepper)
