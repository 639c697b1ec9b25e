"""Compiled steppers: the numpy steppers' contract, with ``advance`` running compiled loops.

They are chosen by the solver factories at build time (see :func:`particlesim.fast.program.
force_program`); creating one compiles or loads the cached kernels, so that cost lands in the
run's set-up time, not in its integration time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from particlesim.fast.loops import rk_steps, split_steps
from particlesim.fast.program import ForceProgram
from particlesim.solvers.base import Failure, FixedStepper, first_bad_particles
from particlesim.solvers.tableau import ButcherTableau
from particlesim.state import FloatArray
from particlesim.system import System

BLOCK = 256  # particles per cache block of the fused field-force kernel


class _CompiledFixed(FixedStepper):
    """Shared bookkeeping: take the compiled loop's result back into the stepper's state."""

    compiled = True

    def __init__(
        self,
        system: System,
        program: ForceProgram,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
    ):
        super().__init__(system, y0, t0, t_end, h)
        self.program = program
        self.prog = program.args()
        self.m = system.m
        self.inv_m = np.ascontiguousarray(system.inv_m)

    def _run(
        self, y: FloatArray, out: FloatArray, h: float, h_last: float, k0: int, k1: int, n_steps: int
    ) -> tuple[int, bool, int]:
        """Run the compiled loop for steps k0 .. k1-1: (steps taken, failed, evaluations)."""
        raise NotImplementedError

    def advance(self, n: int) -> None:
        if self.failure is not None:
            return
        stop = min(self.n_steps, self.steps + max(n, 0))
        done, failed, evals = self._run(
            self.y, self.out, self.h, self.h_last, self.steps, stop, self.n_steps
        )
        if done % 2:  # the loop swaps its two buffers after every good step
            self.y, self.out = self.out, self.y
        self.system.evaluations += evals
        self.steps += done
        self.t = self.time_at(self.steps)
        if failed:
            self.failure = Failure(self.steps + 1, self.t, first_bad_particles(self.out))

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        """One step of length h from ``y`` into ``out`` (the FixedStepper API; y is not changed)."""
        _, _, evals = self._run(np.ascontiguousarray(y), out, h, h, 0, 1, 1)
        self.system.evaluations += evals


class CompiledRKStepper(_CompiledFixed):
    """Any explicit Butcher tableau, run by :func:`particlesim.fast.loops.rk_steps`."""

    def __init__(
        self,
        tableau: ButcherTableau,
        system: System,
        program: ForceProgram,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
    ):
        super().__init__(system, program, y0, t0, t_end, h)
        self.tableau = tableau
        s = tableau.stages
        self.A = np.array([[float(a) for a in row] for row in tableau.a], dtype=np.float64)
        self.b = np.array([float(x) for x in tableau.b], dtype=np.float64)
        self.c = np.array([float(x) for x in tableau.c], dtype=np.float64)
        n = system.n
        self.block = min(BLOCK, n) if program.local else n
        self.K = np.empty((s, 2, system.d, self.block))
        self.tmp = np.empty((2, system.d, self.block))
        self.advance(0)  # compile or load the cached loop now (set-up time)

    def _run(
        self, y: FloatArray, out: FloatArray, h: float, h_last: float, k0: int, k1: int, n_steps: int
    ) -> tuple[int, bool, int]:
        done, failed = rk_steps(
            y, out, self.K, self.tmp, self.A, self.b, self.c, h, h_last, k0, k1, n_steps,
            self.m, self.inv_m, self.prog, self.block,
        )
        return done, failed, self.tableau.stages * (done + int(failed))


class CompiledSplittingStepper(_CompiledFixed):
    """Drift/kick splitting methods, run by :func:`particlesim.fast.loops.split_steps`."""

    def __init__(
        self,
        ops: Sequence[tuple[str, object]],
        system: System,
        program: ForceProgram,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
    ):
        super().__init__(system, program, y0, t0, t_end, h)
        for kind, _ in ops:
            if kind not in ("drift", "kick"):
                raise ValueError(f"unknown splitting operation {kind!r}")
        self.ops = [(kind, float(c)) for kind, c in ops]  # type: ignore[arg-type]
        self.kinds = np.array([0 if k == "drift" else 1 for k, _ in self.ops], dtype=np.int64)
        self.coefs = np.array([c for _, c in self.ops], dtype=np.float64)
        self.acc = np.empty_like(self.y[1])
        self.acc_valid = False
        self.advance(0)  # compile or load the cached loop now (set-up time)

    def _run(
        self, y: FloatArray, out: FloatArray, h: float, h_last: float, k0: int, k1: int, n_steps: int
    ) -> tuple[int, bool, int]:
        # the acceleration cache describes self.y only
        valid_in = self.acc_valid and y is self.y
        done, failed, evals, valid = split_steps(
            y, out, self.acc, valid_in, self.kinds, self.coefs, h, h_last, k0, k1, n_steps,
            self.m, self.inv_m, self.prog,
        )
        self.acc_valid = bool(valid) if y is self.y else False
        return done, failed, evals
