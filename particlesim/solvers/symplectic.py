"""Symplectic splitting methods: a list of drift/kick coefficients run by one stepper.

For H = T(v) + U(x) a step is a sequence of

* drift(c): x += c h v
* kick(c):  v += c h a(x)

The acceleration at the current positions is cached, so a kick right after a kick (the last
kick of one velocity-Verlet step and the first of the next) reuses it: velocity Verlet costs one
force evaluation per step after the first. These methods require forces that do not depend on v.

``yoshida4`` is Yoshida's fourth-order symmetric composition of three Verlet steps of lengths
w1 h, w0 h, w1 h with w1 = 1/(2 - 2^(1/3)), w0 = -2^(1/3)/(2 - 2^(1/3)) (H. Yoshida,
"Construction of higher order symplectic integrators", Phys. Lett. A 150 (1990) 262, eq. (4.4)
and (4.5) with k = 1; also Forest & Ruth 1990). Adjacent half kicks merge, so a step is four
kicks and three drifts: three force evaluations per step after the first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np

from particlesim.solvers.base import FixedStepper, SolverInfo
from particlesim.state import FloatArray, split_rows, velocity_rows
from particlesim.system import System

Op = tuple[str, Fraction | float]


class SplittingStepper(FixedStepper):
    def __init__(
        self,
        ops: Sequence[Op],
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool = False,
    ):
        super().__init__(system, y0, t0, t_end, h, compensated)
        self.ops = [(kind, float(c)) for kind, c in ops]
        self.acc = np.empty_like(velocity_rows(self.y))
        self.incr = np.empty_like(velocity_rows(self.y))
        self.acc_valid = False  # acc holds a(x) for the positions of self.y

    def invalidate(self) -> None:
        self.acc_valid = False  # a post-step effect moved the end positions

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        np.copyto(out, y)
        x, v = split_rows(out)
        valid = self.acc_valid
        for kind, c in self.ops:
            if kind == "drift":
                np.multiply(v, c * h, out=self.incr)
                self._add("x", x, self.incr)
                valid = False
            else:
                if not valid:
                    self.system.accelerate(x, v, self.acc)
                    valid = True
                np.multiply(self.acc, c * h, out=self.incr)
                self._add("v", v, self.incr)
        self.acc_valid = valid  # describes ``out``, which becomes self.y on success


SYMPLECTIC_EULER: list[Op] = [("kick", Fraction(1)), ("drift", Fraction(1))]
VELOCITY_VERLET: list[Op] = [
    ("kick", Fraction(1, 2)),
    ("drift", Fraction(1)),
    ("kick", Fraction(1, 2)),
]


def _yoshida_weights() -> tuple[float, float]:
    """w1 = 1/(2 - 2^(1/3)), w0 = -2^(1/3)/(2 - 2^(1/3)), correctly rounded to double."""
    with localcontext() as ctx:
        ctx.prec = 50
        cbrt2 = Decimal(2) ** (Decimal(1) / Decimal(3))
        w1 = Decimal(1) / (2 - cbrt2)
        w0 = -cbrt2 / (2 - cbrt2)
    return float(w1), float(w0)


YOSHIDA_W1, YOSHIDA_W0 = _yoshida_weights()
YOSHIDA4: list[Op] = [
    ("kick", YOSHIDA_W1 / 2),
    ("drift", YOSHIDA_W1),
    ("kick", (YOSHIDA_W1 + YOSHIDA_W0) / 2),
    ("drift", YOSHIDA_W0),
    ("kick", (YOSHIDA_W0 + YOSHIDA_W1) / 2),
    ("drift", YOSHIDA_W1),
    ("kick", YOSHIDA_W1 / 2),
]


def force_evaluations_per_step(ops: Sequence[Op]) -> int:
    """Kicks that follow a drift (a kick after a kick reuses the cached acceleration)."""
    count = 0
    valid = ops[-1][0] == "kick"  # a leading kick reuses the previous step's last kick
    for kind, _ in ops:
        if kind == "drift":
            valid = False
        elif not valid:
            count, valid = count + 1, True
    return count


def transfer_trace(ops: Sequence[Op], z: float | np.ndarray) -> float | np.ndarray:
    """Trace of one step's linear map on the oscillator x'' = -omega^2 x, for z = h omega.

    In the variables (x, v/omega) a drift(c) is [[1, c z], [0, 1]] and a kick(c)
    [[1, 0], [-c z, 1]]; the map has determinant 1 and is stable iff |trace| <= 2.
    ``z`` may be an array (the matrix entries are carried elementwise).
    """
    zz = np.asarray(z, dtype=float)
    m11, m12 = np.ones_like(zz), np.zeros_like(zz)
    m21, m22 = np.zeros_like(zz), np.ones_like(zz)
    for kind, c in ops:
        cz = float(c) * zz
        if kind == "drift":  # first row += cz * second row
            m11, m12 = m11 + cz * m21, m12 + cz * m22
        else:  # second row -= cz * first row
            m21, m22 = m21 - cz * m11, m22 - cz * m12
    trace = m11 + m22
    return float(trace) if trace.ndim == 0 else trace


def splitting_stability_limit(ops: Sequence[Op], z_max: float = 10.0) -> float:
    """Largest z = h omega with |trace| <= 2 on all of [0, z] (Verlet: 2), by scan and bisection."""
    grid = np.linspace(0.0, z_max, 20001)[1:]
    bad = grid[np.abs(transfer_trace(ops, grid)) > 2.0 + 1e-12]
    if not len(bad):
        return math.inf
    hi = float(bad[0])
    lo = hi - (grid[1] - grid[0])
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if abs(float(transfer_trace(ops, mid))) > 2.0 + 1e-12:
            hi = mid
        else:
            lo = mid
    return round(lo, 10)


@dataclass(frozen=True, eq=False)
class SplittingFactory:
    """The registry's ``make`` for the splitting ``ops``: a :class:`SplittingStepper` (the numpy
    stepper). It carries its ops, so that the compiled engine (chosen in
    :mod:`particlesim.implementation`) runs exactly the method this factory makes."""

    ops: Sequence[Op]

    def __call__(
        self,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool = False,
        **_: object,
    ) -> FixedStepper:
        return SplittingStepper(self.ops, system, y0, t0, t_end, h, compensated)


def splitting_factory(ops: Sequence[Op]) -> SplittingFactory:
    """The registry's ``make`` for ``ops`` (see :class:`SplittingFactory`)."""
    return SplittingFactory(ops)


def splitting_solver(
    name: str, order: int, ops: Sequence[Op], description: str, notes: str
) -> SolverInfo:
    """The registry entry of a splitting method: force evaluations and the stability limit
    come from its ops. It needs velocity-independent forces (a kick uses a(x) only)."""
    return SolverInfo(
        name=name,
        order=order,
        evals_per_step=force_evaluations_per_step(ops),
        family="symplectic",
        description=description,
        make=splitting_factory(ops),
        symplectic=True,
        requires_velocity_independent=True,
        stability_limit_imag=splitting_stability_limit(ops),
        method={"ops": ops},
        notes=notes,
    )
