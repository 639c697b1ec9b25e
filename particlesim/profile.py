"""Per-effect cost of a run (``particlesim run --profile``), without changing the run.

Profiling never wraps or replaces a force or collider: the :class:`~particlesim.system.System`
is built from exactly the objects an unprofiled run uses, and every decision made from them
(the stability verdict, ``--strict``, which engine and stepper run, analytic Jacobians, the
dissipated-energy bookkeeping) is the same with and without ``--profile``. Instead the System
is handed a :class:`Profiler` (:meth:`System.profile`), and its own evaluation loop
(:meth:`System.force`) and post-step loop (:meth:`System.after_step`) time each effect:
calls and wall time (``time.perf_counter``; its own overhead, two clock reads per call, is
part of the figure).

A compiled stepper evaluates the scene's effects fused in one kernel and does not go through
those loops: its effects then show no calls, and the report says that the breakdown needs
``--engine numpy`` (the whole integration time is still reported).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from particlesim.state import FloatArray

if TYPE_CHECKING:
    from particlesim.forces.base import Force
    from particlesim.system import PostStep

NOT_BROKEN_DOWN = (
    "the compiled engine evaluates the effects fused in one kernel; run with --engine numpy "
    "for a per-effect breakdown"
)


class Timer:
    """Calls and seconds of one effect."""

    def __init__(self, name: str, kind: str):
        self.name = name
        self.kind = kind
        self.calls = 0
        self.seconds = 0.0


class Profiler:
    """The timers of one run (one per force, then one per post-step effect, in scene order),
    the timed loops the System runs while profiling, and the report built from them."""

    def __init__(self, forces: Sequence[Force] = (), effects: Sequence[PostStep] = ()):
        self.force_timers = [Timer(f"forces[{i}]", f.kind) for i, f in enumerate(forces)]
        self.effect_timers = [
            Timer(f"colliders[{i}]", str(getattr(e, "kind", type(e).__name__)))
            for i, e in enumerate(effects)
        ]

    @property
    def timers(self) -> list[Timer]:
        return self.force_timers + self.effect_timers

    # -- the timed loops (System.force / System.after_step call these while profiling) -------
    def accumulate(
        self,
        terms: Sequence[tuple[Force, bool]],
        x: FloatArray,
        v: FloatArray,
        out: FloatArray,
    ) -> float:
        """Each force into ``out`` (d, n), timed; returns the non-conservative power (W) of the
        ``(force, non-conservative)`` terms, exactly as the untimed loop does."""
        clock = time.perf_counter
        p = 0.0
        for (f, nc), timer in zip(terms, self.force_timers, strict=True):
            t0 = clock()
            if nc:
                p += f.accumulate_power(x, v, out)
            else:
                f.accumulate(x, v, out)
            timer.seconds += clock() - t0
            timer.calls += 1
        return p

    def apply(
        self,
        effects: Sequence[PostStep],
        y_old: FloatArray,
        y_new: FloatArray,
        t: float,
        h: float,
        one: Callable[[PostStep, FloatArray, FloatArray, float, float], bool],
    ) -> bool:
        """Each post-step effect on the finished step, in order, applied by ``one`` (the
        System's, with its energy books), timed; True if one moved it."""
        clock = time.perf_counter
        moved = False
        for e, timer in zip(effects, self.effect_timers, strict=True):
            t0 = clock()
            moved = one(e, y_old, y_new, t, h) or moved
            timer.seconds += clock() - t0
            timer.calls += 1
        return moved

    # -- the report ---------------------------------------------------------------------------
    def report(
        self,
        wall_time_s: float,
        steps: int,
        evaluations: int,
        phases: Sequence[tuple[str, str, float]] | None = None,
    ) -> dict[str, Any]:
        """Per effect: calls, seconds, share of the integration time; and per-step figures.

        ``other`` is the rest of the integration time: the solver's own vector arithmetic,
        the finite-state checks and recording the frames. ``note`` (None when the breakdown
        is complete) says why the effects show no calls: a compiled stepper ran them fused.
        ``phases`` (a compiled implicit stepper's, see :meth:`Stepper.phases`): where its
        kernels' time went, (name, what it covers, seconds), reported as ``phases`` with
        their shares of the integration time (None: no such breakdown).
        """
        wall = max(wall_time_s, 1e-300)
        effects = [
            {
                "name": t.name,
                "kind": t.kind,
                "calls": t.calls,
                "time_s": t.seconds,
                "share": t.seconds / wall,
                "us_per_call": 1e6 * t.seconds / t.calls if t.calls else 0.0,
            }
            for t in self.timers
        ]
        spent = sum(t.seconds for t in self.timers)
        fused = steps > 0 and bool(self.timers) and all(t.calls == 0 for t in self.timers)
        return {
            "effects": effects,
            "other_time_s": max(0.0, wall_time_s - spent),
            "other_share": max(0.0, wall_time_s - spent) / wall,
            "wall_time_s": wall_time_s,
            "steps": steps,
            "evaluations_per_step": evaluations / steps if steps else 0.0,
            "us_per_step": 1e6 * wall_time_s / steps if steps else 0.0,
            "note": (NOT_BROKEN_DOWN + ("; the kernels' phases: below" if phases else ""))
            if fused
            else None,
            "phases": None if phases is None else _phases(phases, wall_time_s),
        }


OUTSIDE = "the Python between kernel calls: per-step energy statistics, frames, contacts"


def _phases(phases: Sequence[tuple[str, str, float]], wall_time_s: float) -> list[dict[str, Any]]:
    """The kernel phases as report rows, then the rest of the integration time, outside the
    kernels."""
    wall = max(wall_time_s, 1e-300)
    rest = max(0.0, wall_time_s - sum(sec for _, _, sec in phases))
    rows = [*phases, ("outside the kernels", OUTSIDE, rest)]
    return [
        {"name": name, "covers": covers, "time_s": sec, "share": sec / wall}
        for name, covers, sec in rows
    ]
