"""The derivative of the lecture: given s = [x, v], return s_dot = [v, F/m].

A :class:`System` holds only the forces the scene lists. It counts every evaluation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from particlesim.forces.base import Force
from particlesim.state import FloatArray


class PostStep(Protocol):
    """An effect that corrects a finished step (y_old at t -> y_new at t + h), in place."""

    def apply(self, y_old: FloatArray, y_new: FloatArray, t: float, h: float) -> None: ...


class System:
    """Forces acting on n particles of masses ``m`` (n,), in d dimensions."""

    def __init__(
        self,
        forces: Sequence[Force],
        m: FloatArray,
        d: int,
        post_step: Sequence[PostStep] = (),
    ):
        self.forces: tuple[Force, ...] = tuple(forces)
        # Effects applied to a finished step (e.g. colliders); empty unless the scene lists one.
        self.post_step: tuple[PostStep, ...] = tuple(post_step)
        self.m = np.ascontiguousarray(m, dtype=np.float64)
        self.inv_m = 1.0 / self.m
        self.n = len(self.m)
        self.d = d
        self.evaluations = 0
        self.velocity_dependent = any(f.velocity_dependent for f in self.forces)

    # -- evaluation -------------------------------------------------------------------------
    def force(self, x: FloatArray, v: FloatArray, out: FloatArray) -> FloatArray:
        """Total force (d, n) into ``out``."""
        out.fill(0.0)
        for f in self.forces:
            f.accumulate(x, v, out)
        return out

    def accelerate(self, x: FloatArray, v: FloatArray, out: FloatArray) -> FloatArray:
        """Accelerations F/m, shape (d, n), into ``out``; counts one evaluation."""
        self.evaluations += 1
        self.force(x, v, out)
        out *= self.inv_m
        return out

    def derive(self, t: float, y: FloatArray, out: FloatArray) -> FloatArray:
        """s_dot for the packed state ``y`` (2, d, n), written into ``out`` (2, d, n)."""
        out[0] = y[1]
        self.accelerate(y[0], y[1], out[1])
        return out

    def __call__(self, t: float, y: FloatArray) -> FloatArray:
        """Allocating form of :meth:`derive`, for tests and interactive use."""
        return self.derive(t, y, np.empty_like(y))

    # -- energy -----------------------------------------------------------------------------
    def kinetic_energy(self, y: FloatArray) -> float:
        v = y[1]
        return float(0.5 * np.einsum("n,dn,dn->", self.m, v, v))

    def potential_energy(self, y: FloatArray) -> float:
        return float(sum(f.potential(y[0]) for f in self.forces if f.has_potential))

    def max_frequency(self) -> float:
        """Stiffest natural angular frequency of the listed forces (rad/s), 0 if none."""
        return max((f.max_frequency(self.m) for f in self.forces), default=0.0)
