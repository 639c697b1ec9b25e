"""Symplectic splitting methods: a list of drift/kick coefficients run by one stepper.

For H = T(v) + U(x) a step is a sequence of

* drift(c): x += c h v
* kick(c):  v += c h a(x)

The acceleration at the current positions is cached, so a kick right after a kick (the last
kick of one velocity-Verlet step and the first of the next) reuses it: velocity Verlet costs one
force evaluation per step after the first. These methods require forces that do not depend on v.
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

import numpy as np

from particlesim.solvers.base import FixedStepper, StepperFactory
from particlesim.state import FloatArray
from particlesim.system import System

Op = tuple[str, Fraction]


class SplittingStepper(FixedStepper):
    def __init__(
        self,
        ops: Sequence[Op],
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
    ):
        super().__init__(system, y0, t0, t_end, h)
        self.ops = [(kind, float(c)) for kind, c in ops]
        self.acc = np.empty_like(self.y[1])
        self.acc_valid = False  # acc holds a(x) for the positions of self.y

    def invalidate(self) -> None:
        self.acc_valid = False  # a post-step effect moved the end positions

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        np.copyto(out, y)
        x, v = out[0], out[1]
        valid = self.acc_valid
        for kind, c in self.ops:
            if kind == "drift":
                x += (c * h) * v
                valid = False
            else:
                if not valid:
                    self.system.accelerate(x, v, self.acc)
                    valid = True
                v += (c * h) * self.acc
        self.acc_valid = valid  # describes ``out``, which becomes self.y on success


SYMPLECTIC_EULER: list[Op] = [("kick", Fraction(1)), ("drift", Fraction(1))]
VELOCITY_VERLET: list[Op] = [
    ("kick", Fraction(1, 2)),
    ("drift", Fraction(1)),
    ("kick", Fraction(1, 2)),
]


def splitting_factory(ops: Sequence[Op]) -> StepperFactory:
    def make(
        system: System, y0: FloatArray, t0: float, t_end: float, h: float, **_: object
    ) -> SplittingStepper:
        return SplittingStepper(ops, system, y0, t0, t_end, h)

    return make
