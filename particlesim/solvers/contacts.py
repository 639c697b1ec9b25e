"""Contacts held inside the implicit solvers' linear solves, with Coulomb friction (Baraff &
Witkin, "Large steps in cloth simulation", SIGGRAPH 1998, sec. 5.3).

Against stiff springs a collider's correction after the step (a particle put back on the
surface, its velocity changed) stretches the particle's springs, and the implicit step damps
what that puts in, every step the contact lasts: a cloth resting on a sphere took 35 W from the
correction and gave it to backward Euler's numerical damping. So a collider that can hold
contacts (:class:`Holder`, the colliders of :mod:`particlesim.colliders`) lists the particles
resting on its surface, and the implicit stepper makes them constraints of its solve: at the
start of each step it gathers them (:meth:`Contacts.gather`) and

* prescribes each one's normal velocity, -s0 / h (s0 its distance at the step's start, so it
  ends on the surface), and filters the normal direction out of conjugate gradients, like the
  pinned particles' three (the per-particle filter S = I - n n^T); a *sticking* contact has its
  whole velocity prescribed (tangential 0) and S = 0;
* a *sliding* contact gets its friction impulse mu lambda_n as a known force in the right-hand
  side, along its sliding direction;
* after the solve, each contact's impulse lambda (N s) is the unfiltered residual A dv - b
  there.

Which particles are held: those the collider lists (its response left them resting on the
surface, or the last step held them and they pressed, lambda_n > 0); with ``predict`` (backward
Euler) also *arrivals*, the particles a step would carry behind a surface of restitution 0:
first those x0 + h v0 puts there, then, after each solve, those its x1 puts there, and the step
is solved again (:meth:`Contacts.revise`, at most :data:`PASSES` solves; a resting scene needs
one). An arrival that pulls is dropped within the step; each particle joins and leaves at most
once a step, so the passes end. A listed contact that pulls is let go in the next step.

Friction modes change between steps (:meth:`Contacts.settle`): a sticking contact whose
tangential impulse leaves the friction cone (|lambda_t| > mu lambda_n) slides, along that
impulse; a sliding one sticks when its friction pushed it forward or would stop it within the
step; a new contact sticks.

The springs of the whole cloth answer the contact inside the step. :meth:`Contacts.settle`
hands the normal impulses back to the colliders (a contact that pressed stays held) with the
energy the contacts removed: the work -(lambda + f) . v of the constraint and friction impulses
with the velocity the method's quadrature uses (backward Euler: v1; implicit midpoint: v_m),
plus, for backward Euler, the inelastic loss 1/2 m |P dv|^2 of the velocity change the contact
prescribed (P its constrained directions), a part of backward Euler's 1/2 dv^T M dv that the
contact decided, not the method. With those books K + U + dissipated + numerical_dissipation
closes as it does without contacts.

A particle two colliders hold is held by the first one only (one normal per particle).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Protocol, runtime_checkable

import numpy as np

from particlesim.state import FloatArray, rowdot, split_rows
from particlesim.system import System

PASSES = 4  # solves per step at most (contacts released, or arrivals held)


@runtime_checkable
class Holder(Protocol):
    """A post-step effect whose contacts an implicit solver can hold (see
    :class:`particlesim.colliders.base.Collider`)."""

    mu: float

    def start_holding(self) -> None: ...

    def contacts(self, y: FloatArray, h: float) -> tuple[np.ndarray, FloatArray, FloatArray]: ...

    def arrivals(
        self, y: FloatArray, h: float, x1: FloatArray
    ) -> tuple[np.ndarray, FloatArray, FloatArray]: ...

    def take_impulses(self, g: np.ndarray, impulse: FloatArray, removed: float) -> None: ...


def _tangential(normal: FloatArray, vec: FloatArray) -> FloatArray:
    """vec (d, K) less its components along the unit normals (d, K)."""
    return np.asarray(vec - normal * rowdot(normal, vec))


def _unit(vec: FloatArray, size: FloatArray) -> FloatArray:
    """vec (d, K) over its lengths ``size`` (K,), 0 where the length is 0."""
    return np.asarray(np.where(size > 0, vec / np.where(size > 0, size, 1.0), 0.0))


@dataclass(frozen=True)
class Held:
    """The contacts held in one step: particles ``idx`` (K,), unit normals ``normal`` (d, K),
    the normal velocities ``target`` (K,) the step ends with, ``stick`` (K,) whether the whole
    velocity is held, ``push`` (d, K) the friction impulse (N s) of a sliding one, its
    coefficient ``mu`` (K,), and ``owner`` (K,) which holder each came from."""

    idx: np.ndarray
    normal: FloatArray
    target: FloatArray
    stick: np.ndarray
    push: FloatArray
    mu: FloatArray
    owner: np.ndarray

    def __len__(self) -> int:
        return len(self.idx)

    def normal_part(self, vec: FloatArray) -> FloatArray:
        """n . vec at each contact, (K,), for vec (d, n)."""
        return rowdot(self.normal, vec[:, self.idx])

    def prescribed(self, v: FloatArray) -> FloatArray:
        """The velocity changes (d, K) the contacts prescribe from velocity v (d, n): to the
        target along n (sliding), to target n (sticking)."""
        vk = v[:, self.idx]
        out = self.normal * (self.target - rowdot(self.normal, vk))
        if self.stick.any():
            out[:, self.stick] = (self.normal * self.target - vk)[:, self.stick]
        return np.asarray(out)

    def filter(self, vec: FloatArray) -> None:
        """Remove the held directions from vec (d, n) in place: the normal component at a
        sliding contact, everything at a sticking one."""
        if len(self.idx):
            sub = vec[:, self.idx]
            sub -= self.normal * rowdot(self.normal, sub)
            sub[:, self.stick] = 0.0
            vec[:, self.idx] = sub

    def constrained(self, dv: FloatArray) -> FloatArray:
        """The part (d, K) of dv (d, n) along the held directions."""
        sub = dv[:, self.idx]
        out = self.normal * rowdot(self.normal, sub)
        out[:, self.stick] = sub[:, self.stick]
        return np.asarray(out)

    def kept(self, keep: np.ndarray) -> Held:
        """These contacts where ``keep`` (K,) is True (every field has the contacts last)."""
        return Held(*(getattr(self, f.name)[..., keep] for f in fields(self)))

    def joined(self, other: Held) -> Held:
        """These contacts and ``other``'s."""
        pairs = ((getattr(self, f.name), getattr(other, f.name)) for f in fields(self))
        return Held(*(np.concatenate(pair, axis=-1) for pair in pairs))


class Contacts:
    """The holders of a System and their contacts' friction modes, for one implicit stepper;
    ``predict``: a step also holds the particles its solve carried behind a surface of
    restitution 0 (backward Euler), and is solved again."""

    def __init__(self, system: System, predict: bool):
        self.holders: list[Holder] = [e for e in system.post_step if isinstance(e, Holder)]
        for e in self.holders:
            e.start_holding()
        self.predict = predict
        self.movable = ~system.fixed
        self.m = system.m
        self.d = system.d
        # the last step's contacts, per particle: pressed, sticking, normal impulse, and the
        # direction of a sliding one's friction
        self.pressed = np.zeros(system.n, dtype=bool)
        self.stuck = np.zeros(system.n, dtype=bool)
        self.press = np.zeros(system.n)
        self.slide = np.zeros((system.d, system.n))
        self.tried = np.zeros(system.n, dtype=bool)

    def __bool__(self) -> bool:
        return bool(self.holders)

    def _collect(
        self,
        rows: list[tuple[np.ndarray, FloatArray, FloatArray]],
        taken: np.ndarray,
        y: FloatArray,
    ) -> Held:
        """Held contacts from each holder's (particles, normals, targets), skipping the
        particles ``taken`` (and marking the ones kept); friction modes from the last step:
        a new contact sticks (with friction), one that stuck sticks, one that slid slides on,
        its friction mu lambda_n (last step's lambda_n) against its tangential velocity."""
        parts = []
        for o, (g, normal, target) in enumerate(rows):
            keep = np.flatnonzero(~taken[g])
            g = g[keep]
            taken[g] = True
            parts.append((g, normal[:, keep], target[keep], o))
        idx = np.concatenate([q[0] for q in parts]).astype(np.int64)
        normal = np.concatenate([q[1] for q in parts], axis=1).reshape(self.d, len(idx))
        owner = np.concatenate([np.full(len(q[0]), q[3], dtype=np.int64) for q in parts])
        mu = np.array([float(e.mu) for e in self.holders])[owner]
        stick = (mu > 0) & (~self.pressed[idx] | self.stuck[idx])
        # one that just started to slide: along the tangential impulse that no longer held it
        # (its velocity is still 0); else against its tangential velocity
        vt = _tangential(normal, split_rows(y)[1][:, idx])
        speed = np.sqrt(rowdot(vt, vt))
        slide = self.slide[:, idx]
        started = rowdot(slide, slide) > 0
        # a sliding one that its friction would stop within the step sticks
        limit = mu * self.press[idx]
        stick |= (mu > 0) & ~started & (self.m[idx] * speed <= limit)
        direction = np.where(started, slide, -_unit(vt, speed))
        push = direction * (limit * ~stick)
        targets = np.concatenate([q[2] for q in parts])
        return Held(idx, normal, targets, stick, np.asarray(push), mu, owner)

    def gather(self, y: FloatArray, h: float) -> Held:
        """The contacts the holders hold in the step of length h from ``y``; with
        ``predict`` also, as arrivals (see :meth:`revise`), the particles that x0 + h v0 puts
        behind a surface of restitution 0 (on cloth.yaml that saves a sixth of the solves)."""
        self.tried[:] = False  # the arrivals held in this step (see revise)
        taken = ~self.movable  # pinned particles are held already
        held = self._collect([e.contacts(y, h) for e in self.holders], taken, y)
        if self.predict:
            x, v = split_rows(y)
            new = self._collect([e.arrivals(y, h, x + h * v) for e in self.holders], taken, y)
            self.tried[new.idx] = True
            held = held.joined(new)
        return held

    def revise(
        self, held: Held, impulse: FloatArray, y: FloatArray, h: float, x1: FloatArray
    ) -> tuple[Held, bool]:
        """After a solve with ``held`` that gave the contacts' impulses (d, K) and would end
        at positions x1 (d, n): with ``predict``, the contacts for the next solve of the
        step: ``held`` without the arrivals of this step that pull (lambda_n < 0), with the
        particles x1 puts behind a surface of restitution 0 that were not tried yet; and
        whether that differs. (A contact carried over from the last step that pulls is
        released in the next step, not in this one; each particle joins and leaves at most
        once a step, so the passes end.)"""
        if not self.predict:
            return held, False
        fresh = self.tried[held.idx]
        pulling = fresh & (rowdot(held.normal, impulse) < 0)
        revised = held.kept(~pulling) if pulling.any() else held
        taken = ~self.movable | self.tried
        taken[held.idx] = True
        new = self._collect([e.arrivals(y, h, x1) for e in self.holders], taken, y)
        self.tried[new.idx] = True
        if len(new):
            revised = revised.joined(new)
        return revised, bool(pulling.any()) or bool(len(new))

    def settle(self, held: Held, impulse: FloatArray, v: FloatArray, inelastic: FloatArray) -> None:
        """Book the step's contacts: hand each holder its contacts' normal impulses and the
        energy they removed, -(lambda + f) . v + ``inelastic`` (K,) J (v the velocity of the
        method's quadrature); and set the next step's friction modes: a sticking contact
        whose tangential impulse left the cone (|lambda_t| > mu lambda_n) slides, a sliding
        one whose friction pushed it forward sticks."""
        removed = inelastic - rowdot(impulse + held.push, v[:, held.idx])
        ln = rowdot(held.normal, impulse)
        for o, e in enumerate(self.holders):
            mine = held.owner == o
            e.take_impulses(held.idx[mine], ln[mine], float(np.sum(removed[mine])))
        lt = _tangential(held.normal, impulse)
        size = np.sqrt(rowdot(lt, lt))
        vt = _tangential(held.normal, v[:, held.idx])
        slips = held.stick & (size > held.mu * ln)
        sticks = ~held.stick & (held.mu > 0) & (rowdot(held.push, vt) > 0)
        self.pressed[:] = False
        self.stuck[:] = False
        on = ln > 0
        g = held.idx[on]
        self.pressed[g] = True
        self.stuck[g] = ((held.stick & ~slips) | sticks)[on]
        self.press[g] = ln[on]
        self.slide[:] = 0.0
        self.slide[:, g] = np.where(slips, _unit(lt, size), 0.0)[:, on]
