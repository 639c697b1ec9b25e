"""Compiled steppers: the numpy steppers' contract, with ``advance`` running compiled loops.

They are made by :func:`particlesim.fast.compiled_stepper` (chosen by
:mod:`particlesim.implementation`); creating one compiles or loads the cached kernels, so that cost lands in the
run's set-up time, not in its integration time.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from particlesim.fast.kernels import (
    adaptive_steps,
    rk_field_steps,
    rk_steps,
    rk_steps_direct,
    split_steps,
)
from particlesim.fast.program import ForceProgram
from particlesim.solvers.adaptive import AdaptiveRKStepper
from particlesim.solvers.base import Failure, FixedStepper, first_bad_particles
from particlesim.solvers.tableau import ButcherTableau, EmbeddedPair
from particlesim.state import FloatArray
from particlesim.system import System

BLOCK = 256  # particles per cache block for the blocked RK loop
FIELD_BLOCK = 1024  # particles per block (one coordinate row) of the fused field-force kernel
FIELD_MIN = 256  # fewest particles for which the fused field-force kernel is used


def _stage_tables(
    a_terms: Sequence[Sequence[tuple[int, float]]], s: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row i's nonzero terms [(j, a_ij)] as the kernels read them: (a_idx, a_cf), shape
    (s, max(s, 1)), the first a_cnt[i] entries of row i used, and a_cnt, shape (s,)."""
    a_idx = np.zeros((s, max(s, 1)), dtype=np.int64)
    a_cf = np.zeros((s, max(s, 1)))
    a_cnt = np.zeros(s, dtype=np.int64)
    for i, terms in enumerate(a_terms):
        a_cnt[i] = len(terms)
        for t, (j, coef) in enumerate(terms):
            a_idx[i, t], a_cf[i, t] = j, coef
    return a_idx, a_cf, a_cnt


def _padded_terms(terms: Sequence[tuple[int, float]]) -> tuple[np.ndarray, np.ndarray]:
    """A weight row's nonzero terms [(j, w_j)] as (indices, coefficients), padded by one
    entry (so that an empty row is still an array)."""
    return (
        np.array([j for j, _ in terms] + [0], dtype=np.int64),
        np.array([cf for _, cf in terms] + [0.0]),
    )


class _CompiledFixed(FixedStepper):
    """Shared bookkeeping: take the compiled loop's result back into the stepper's state."""

    compiled = True
    tracks_every_step = False  # energy statistics over the recorded frames only (I2: to do)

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
        self,
        y: FloatArray,
        out: FloatArray,
        h: float,
        h_last: float,
        k0: int,
        k1: int,
        n_steps: int,
    ) -> tuple[int, bool, int, float]:
        """Run the compiled loop for steps k0 .. k1-1: (steps taken, failed, evaluations,
        energy dissipated by non-conservative forces in the taken steps)."""
        raise NotImplementedError

    def advance(self, n: int) -> None:
        if self.failure is not None:
            return
        stop = min(self.n_steps, self.steps + max(n, 0))
        done, failed, evals, work = self._run(
            self.y, self.out, self.h, self.h_last, self.steps, stop, self.n_steps
        )
        self.dissipated += work
        if done % 2:  # the loop swaps its two buffers after every good step
            self.y, self.out = self.out, self.y
        self.system.evaluations += evals
        self.steps += done
        self.t = self.time_at(self.steps)
        if failed:
            self.failure = Failure(self.steps + 1, self.t, first_bad_particles(self.out))

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        """One step of length h from ``y`` into ``out`` (the FixedStepper API; y is not changed)."""
        _, _, evals, _ = self._run(np.ascontiguousarray(y), out, h, h, 0, 1, 1)
        self.system.evaluations += evals


class CompiledRKStepper(_CompiledFixed):
    """Any explicit Butcher tableau, run by :func:`particlesim.fast.kernels.rk_steps`."""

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
        # the nonzero coefficients, in the order the numpy stepper adds them
        a_terms = [
            [(j, float(a)) for j, a in enumerate(row[:i]) if a != 0]
            for i, row in enumerate(tableau.a)
        ]
        self.a_idx, self.a_cf, self.a_cnt = _stage_tables(a_terms, s)
        b_terms = [(j, float(bj)) for j, bj in enumerate(tableau.b) if bj != 0]
        self.b_cnt = len(b_terms)
        self.b_idx, self.b_cf = _padded_terms(b_terms)
        n = system.n
        # the fused field kernel pays off from a few hundred particles; below, the direct loop
        self.field = program.linear_field and n >= FIELD_MIN
        self.generated = None
        if self.field:
            # padded to sweeps of four terms on the zero row s (see kernels.rk_field_steps)
            self.block = min(FIELD_BLOCK, n)
            width = 4 * max(1, -(-max(int(self.a_cnt.max()), self.b_cnt) // 4))
            self.pa_idx = np.full((s, width), s, dtype=np.int64)
            self.pa_cf = np.zeros((s, width))
            self.pa_idx[:, : self.a_idx.shape[1]] = np.where(
                np.arange(self.a_idx.shape[1])[None, :] < self.a_cnt[:, None], self.a_idx, s
            )
            self.pa_cf[:, : self.a_cf.shape[1]] = self.a_cf
            self.pb_idx = np.full(width, s, dtype=np.int64)
            self.pb_cf = np.zeros(width)
            self.pb_idx[: self.b_cnt] = self.b_idx[: self.b_cnt]
            self.pb_cf[: self.b_cnt] = self.b_cf[: self.b_cnt]
            self.K = np.zeros((s + 1, 2 * self.block))
            self.xs = np.empty(2 * self.block)
            self.coefficients = program.field_coefficients()
            from particlesim.fast.fieldgen import field_kernel

            # the register-fused kernel generated from this tableau (None: the generic one)
            self.generated = field_kernel(
                [[float(x) for x in row] for row in tableau.a], [float(x) for x in tableau.b]
            )
            self.bw = np.array([float(x) for x in tableau.b])
        else:
            self.block = min(BLOCK, n) if program.local else n
            if self.block == n:  # one block: the view-free loop (small systems, coupled forces)
                self.K = np.zeros((s, 2, system.d, n))
                self.xs = np.empty((system.d, n))
            else:
                self.K = np.empty((s, 2 * system.d * self.block))
                self.xs = np.empty(system.d * self.block)
        self.advance(0)  # compile or load the cached loop now (set-up time)

    def _run(
        self,
        y: FloatArray,
        out: FloatArray,
        h: float,
        h_last: float,
        k0: int,
        k1: int,
        n_steps: int,
    ) -> tuple[int, bool, int, float]:
        # the arguments the three table-driven kernels share: tableau tables, then the steps
        steps = (h, h_last, k0, k1, n_steps, self.m, self.inv_m)
        if self.field and self.generated is not None:
            g, kp, damp, stiff = self.coefficients
            done, failed, work = self.generated(
                y, out, h, h_last, k0, k1, n_steps, self.inv_m, g, kp, damp, stiff, self.bw
            )
        elif self.field:
            g, kp, damp, stiff = self.coefficients
            done, failed, work = rk_field_steps(
                y,
                out,
                self.K,
                self.xs,
                self.pa_idx,
                self.pa_cf,
                self.a_cnt,
                self.pb_idx,
                self.pb_cf,
                self.b_cnt,
                *steps,
                g,
                kp,
                damp,
                stiff,
                self.block,
            )
        else:
            tables = (self.a_idx, self.a_cf, self.a_cnt, self.b_idx, self.b_cf, self.b_cnt)
            if self.block == self.system.n:
                done, failed, work = rk_steps_direct(
                    y, out, self.K, self.xs, *tables, *steps, self.prog
                )
            else:
                done, failed, work = rk_steps(
                    y, out, self.K, self.xs, *tables, *steps, self.prog, self.block
                )
        return done, failed, self.tableau.stages * (done + int(failed)), work


class CompiledSplittingStepper(_CompiledFixed):
    """Drift/kick splitting methods, run by :func:`particlesim.fast.kernels.split_steps`."""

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
        self,
        y: FloatArray,
        out: FloatArray,
        h: float,
        h_last: float,
        k0: int,
        k1: int,
        n_steps: int,
    ) -> tuple[int, bool, int, float]:
        # the acceleration cache describes self.y only (and the factory gives only conservative
        # systems to this stepper: nothing is dissipated)
        valid_in = self.acc_valid and y is self.y
        done, failed, evals, valid = split_steps(
            y,
            out,
            self.acc,
            valid_in,
            self.kinds,
            self.coefs,
            h,
            h_last,
            k0,
            k1,
            n_steps,
            self.m,
            self.inv_m,
            self.prog,
        )
        self.acc_valid = bool(valid) if y is self.y else False
        return done, failed, evals, 0.0


_PAIR_ARRAYS: dict[int, tuple[EmbeddedPair, tuple[np.ndarray, ...]]] = {}


def _pair_arrays(pair: EmbeddedPair) -> tuple[np.ndarray, ...]:
    """The pair's nonzero coefficients as the arrays adaptive_steps reads (a_idx, a_cf, a_cnt,
    c, b_idx, b_cf, e_idx, e_cf, e3_idx, e3_cf; index/coefficient lists padded by one entry),
    built once per pair."""
    hit = _PAIR_ARRAYS.get(id(pair))
    if hit is not None and hit[0] is pair:
        return hit[1]
    c, a, b, e, e_low = pair.float_terms
    a_tables = _stage_tables(a, pair.stages)
    weights = (*_padded_terms(b), *_padded_terms(e), *_padded_terms(e_low))
    arrays = (*a_tables, np.array(c), *weights)
    _PAIR_ARRAYS[id(pair)] = (pair, arrays)
    return arrays


class CompiledAdaptiveStepper(AdaptiveRKStepper):
    """An embedded pair with the step controller compiled
    (:func:`particlesim.fast.kernels.adaptive_steps`); everything else is the numpy stepper's
    (its state, stats, failure messages). A pair with ``b_low`` (DOP853) runs the combined
    estimator of :class:`~particlesim.solvers.adaptive.CombinedEstimateStepper`."""

    compiled = True
    tracks_every_step = False  # energy statistics over the recorded frames only (I2: to do)

    def __init__(
        self, pair: EmbeddedPair, system: System, program: ForceProgram, *args: Any, **kw: Any
    ):
        super().__init__(pair, system, *args, **kw)
        self.program = program
        self.prog = program.args()
        self.inv_m = np.ascontiguousarray(system.inv_m)
        s = pair.stages
        (self.a_idx, self.a_cf, self.a_cnt, self.c_arr, self.b_idx, self.b_cf, self.e_idx,
         self.e_cf, self.e3_idx, self.e3_cf) = _pair_arrays(pair)  # fmt: skip
        self.K = np.zeros((s, 2, system.d, system.n))
        self.xs = np.empty((system.d, system.n))
        self.P = np.zeros(s)
        self.advance(0)  # compile or load the cached loop now (set-up time)

    def advance(self, n: int) -> None:
        if self.done:
            return
        out = adaptive_steps(
            self.y, self.y_new, self.K, self.xs, self.err, self.a_idx, self.a_cf, self.a_cnt,
            self.c_arr, self.b_idx, self.b_cf, len(self.b), self.e_idx, self.e_cf,
            len(self.e), self.e3_idx, self.e3_cf, len(self.e_low), self.fsal, self.t, self.t_end, self.h, self.max_step, self.min_step,
            self.rtol, self.atol, self.err_old, self.rejected_last, self.k1_valid, self.P,
            max(n, 0), self.safety, self.fac_min, self.fac_max, self.alpha, self.beta,
            self.k_exp, self.system.m, self.inv_m, self.prog,
        )  # fmt: skip
        (taken, t, h, err_old, rejected_last, k1_valid, last_h, rejected, evals, work, swaps,
         status, h_fail, nonfinite) = out  # fmt: skip
        if swaps % 2:
            self.y, self.y_new = self.y_new, self.y
        self.t = float(t)
        self.h = float(h)
        self.err_old = float(err_old)
        self.rejected_last = bool(rejected_last)
        self.k1_valid = bool(k1_valid)
        if taken:
            self.last_h = float(last_h)
        self.steps += taken
        self.stats["accepted"] += taken
        self.stats["rejected"] += rejected
        self.system.evaluations += evals
        self.dissipated += work
        if status == 1:
            self._fail(float(h_fail), bool(nonfinite))
