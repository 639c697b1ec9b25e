"""A numerical reference: the scene integrated by the tool itself at a much smaller step.

For scenes without a closed form. The reference solver is the highest-order registered
fixed-step solver that accepts the scene (explicit before implicit, then fewest evaluations per
step), unless the scene names one; its step is h_ref = (finest judged h) / ``refine`` with
``refine`` a power of two, so every time a judged run visits (t0 + k h) is also a reference
step time, bit for bit. How far the reference itself is converged is estimated by Richardson's
formula from a second run at 2 h_ref: err(h_ref) ~ |y(h_ref) - y(2 h_ref)| / (2^p - 1) for a
method of order p (Richardson 1911; Hairer, Norsett & Wanner, *Solving ODEs I*, II.4).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from particlesim.references.base import (
    InitialValueProblem,
    Mismatch,
    Reference,
    ReferenceParams,
    as_times,
)
from particlesim.references.params import NumericalParams
from particlesim.state import FloatArray, position_rows, velocity_rows

if TYPE_CHECKING:
    from particlesim.solvers import SolverInfo

_ON_GRID = 1e-9  # relative tolerance for "this time is a reference step time"


def reference_solver(problem: InitialValueProblem, name: str | None = None) -> SolverInfo | str:
    """The reference solver for ``problem`` (``name``, else the best fit), or why there is none
    (a message)."""
    from particlesim.solvers import SOLVERS

    def fits(info: SolverInfo) -> bool:
        return not info.adaptive and not (
            info.requires_velocity_independent and problem.system.velocity_dependent
        )

    if name is not None:
        if name not in SOLVERS:
            return f"unknown solver {name!r} (known: {', '.join(SOLVERS)})"
        info = SOLVERS[name]
        if info.adaptive:
            return f"{name} is adaptive; the numerical reference needs a fixed-step solver"
        if not fits(info):
            return f"{name} needs forces that do not depend on velocity"
        return info
    candidates = [info for info in SOLVERS.values() if fits(info)]
    if not candidates:
        return "no registered fixed-step solver accepts this scene"
    return min(candidates, key=lambda i: (-i.order, i.implicit, i.evals_per_step, i.name))


class NumericalReference(Reference):
    """The scene itself at step h_ref = finest_h / refine, with a Richardson error estimate."""

    type = "numerical"
    analytic = False
    params_model = NumericalParams

    @classmethod
    def applicable(cls, problem: InitialValueProblem, params: ReferenceParams) -> list[Mismatch]:
        name = params.solver if isinstance(params, NumericalParams) else None
        found = reference_solver(problem, name)
        if isinstance(found, str):
            key = ("reference", "solver") if name is not None else ("reference",)
            return [(key, f"no numerical reference: {found}")]
        return []

    def __init__(self, problem: InitialValueProblem, params: ReferenceParams, finest_h: float):
        super().__init__(problem, params)
        assert isinstance(params, NumericalParams)
        found = reference_solver(problem, params.solver)
        assert not isinstance(found, str), found
        self.solver = found
        self.refine = params.refine
        self.h_ref = float(finest_h) / self.refine
        self.t_end = self.t0 + problem.duration
        self.steps_taken = 0
        self.estimate_pos: float | None = None  # largest Richardson estimate seen (m)
        self.estimate_vel: float | None = None
        self._cache: dict[float, tuple[FloatArray, float, float]] = {}

    def _run(self, h: float, times: FloatArray) -> FloatArray:
        st = self.solver.make(self.problem.system, self.problem.state.y, self.t0, self.t_end, h)
        n_steps = int(getattr(st, "n_steps"))  # noqa: B009 - fixed-step steppers have it
        out = np.empty((len(times),) + st.y.shape)
        for i, t in enumerate(times):
            if abs(t - self.t_end) <= _ON_GRID * max(abs(self.t_end), h):
                k = n_steps
            else:
                k = round((t - self.t0) / h)
                if abs(self.t0 + k * h - t) > _ON_GRID * max(abs(t), h) or not 0 <= k <= n_steps:
                    raise ValueError(f"time {t!r} is not a step time of the reference (h = {h!r})")
            if k < st.steps:
                raise ValueError("reference times must be increasing")
            with np.errstate(over="ignore", invalid="ignore"):
                st.advance(k - st.steps)
            if st.failure is not None:
                raise FloatingPointError(
                    f"the numerical reference ({self.solver.name}, h = {h:g} s) diverged at "
                    f"t = {st.failure.t:.6g} s"
                )
            out[i] = st.y
        self.steps_taken += st.steps
        return out

    def evaluate(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """States (k, 2, d, n) and Richardson estimates of their position / velocity errors (k,)."""
        ts = as_times(times)
        todo = np.unique(ts[[float(t) not in self._cache for t in ts]])
        if len(todo):
            fine = self._run(self.h_ref, todo)
            coarse = self._run(2 * self.h_ref, todo)
            factor = 2.0**self.solver.order - 1
            for t, yf, yc in zip(todo, fine, coarse, strict=True):
                dy = yf - yc
                dpos = float(np.max(np.linalg.norm(position_rows(dy), axis=0))) / factor
                dvel = float(np.max(np.linalg.norm(velocity_rows(dy), axis=0))) / factor
                self._cache[float(t)] = (yf, dpos, dvel)
        rows = [self._cache[float(t)] for t in ts]
        est_p = np.array([r[1] for r in rows])
        est_v = np.array([r[2] for r in rows])
        self.estimate_pos = max(self.estimate_pos or 0.0, float(est_p.max(initial=0.0)))
        self.estimate_vel = max(self.estimate_vel or 0.0, float(est_v.max(initial=0.0)))
        return np.stack([r[0] for r in rows]), est_p, est_v

    def states(self, times: FloatArray) -> FloatArray:
        return self.evaluate(times)[0]

    def description(self) -> str:
        est = (
            f"; Richardson estimate of its own error {self.estimate_pos:.2e} m"
            if self.estimate_pos is not None
            else ""
        )
        return (
            f"numerical reference: {self.solver.name} (order {self.solver.order}) at "
            f"h_ref = {self.h_ref:.6g} s = finest h / {self.refine}{est}"
        )

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        out.update(
            solver=self.solver.name,
            solver_order=self.solver.order,
            h=self.h_ref,
            refine=self.refine,
            steps=self.steps_taken,
            estimated_error=self.estimate_pos,
            estimated_velocity_error=self.estimate_vel,
            estimate_method="Richardson: |y(h_ref) - y(2 h_ref)| / (2^p - 1)",
        )
        return out
