"""Per-effect cost of a run (``particlesim run --profile``), at no cost when not asked for.

When profiling is on, the build wraps each listed force and post-step effect in a timing proxy
(:class:`TimedForce`, :class:`TimedEffect`) before the System sees it; when it is off nothing is
wrapped, so the step runs exactly the unprofiled code. A proxy counts calls and the wall time
spent inside them (``time.perf_counter``; its own overhead, two clock reads per call, is part of
the figure).
"""

from __future__ import annotations

import time
from typing import Any

from particlesim.forces.base import Force
from particlesim.state import FloatArray


class Timer:
    """Calls and seconds of one effect."""

    def __init__(self, name: str, kind: str):
        self.name = name
        self.kind = kind
        self.calls = 0
        self.seconds = 0.0


class TimedForce(Force):
    """A force that times its evaluations; everything else is the wrapped force's."""

    def __init__(self, inner: Force, timer: Timer):
        self.inner = inner
        self.timer = timer
        self.kind = inner.kind  # type: ignore[misc]
        self.velocity_dependent = inner.velocity_dependent  # type: ignore[misc]
        self.has_potential = inner.has_potential  # type: ignore[misc]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    def accumulate(self, x: FloatArray, v: FloatArray, F: FloatArray) -> None:
        t0 = time.perf_counter()
        self.inner.accumulate(x, v, F)
        self.timer.seconds += time.perf_counter() - t0
        self.timer.calls += 1

    def accumulate_power(self, x: FloatArray, v: FloatArray, F: FloatArray) -> float:
        t0 = time.perf_counter()
        p = self.inner.accumulate_power(x, v, F)
        self.timer.seconds += time.perf_counter() - t0
        self.timer.calls += 1
        return p

    def potential(self, x: FloatArray) -> float:
        return self.inner.potential(x)

    def max_frequency(self, m: FloatArray) -> float:
        return self.inner.max_frequency(m)

    def cost_class(self, n: int) -> str:
        return self.inner.cost_class(n)


class TimedEffect:
    """A post-step effect (collider) that times its calls."""

    def __init__(self, inner: Any, timer: Timer):
        self.inner = inner
        self.timer = timer

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["inner"], name)

    def apply(self, y_old: FloatArray, y_new: FloatArray, t: float, h: float) -> bool:
        t0 = time.perf_counter()
        changed = bool(self.inner.apply(y_old, y_new, t, h))
        self.timer.seconds += time.perf_counter() - t0
        self.timer.calls += 1
        return changed


class Profiler:
    """The timers of one run, and the report built from them."""

    def __init__(self) -> None:
        self.timers: list[Timer] = []

    def force(self, name: str, f: Force) -> Force:
        timer = Timer(name, f.kind)
        self.timers.append(timer)
        return TimedForce(f, timer)

    def effect(self, name: str, e: Any) -> Any:
        timer = Timer(name, getattr(e, "kind", type(e).__name__))
        self.timers.append(timer)
        return TimedEffect(e, timer)

    def report(self, wall_time_s: float, steps: int, evaluations: int) -> dict[str, Any]:
        """Per effect: calls, seconds, share of the integration time; and per-step figures.

        ``other`` is the rest of the integration time: the solver's own vector arithmetic,
        the finite-state checks and recording the frames.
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
        return {
            "effects": effects,
            "other_time_s": max(0.0, wall_time_s - spent),
            "other_share": max(0.0, wall_time_s - spent) / wall,
            "wall_time_s": wall_time_s,
            "steps": steps,
            "evaluations_per_step": evaluations / steps if steps else 0.0,
            "us_per_step": 1e6 * wall_time_s / steps if steps else 0.0,
        }
