"""The time loop. No YAML, HDF5, Typer or matplotlib here: it asks a stepper for steps and hands
states to observers every N steps (and always the first and the last state)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from particlesim.solvers.base import Failure, Stepper
from particlesim.state import FloatArray


class Observer(Protocol):
    def record(self, step: int, t: float, y: FloatArray) -> None: ...


@dataclass
class Outcome:
    """How an integration ended."""

    status: str  # "completed", "diverged", "interrupted"
    steps: int
    t_final: float
    wall_time_s: float
    failure: Failure | None = None
    frames: int = 0
    stats: dict[str, int] = field(default_factory=dict)


def integrate(
    stepper: Stepper,
    every: int,
    observers: Sequence[Observer] = (),
    progress: Callable[[int, float], None] | None = None,
    guard: Callable[[Stepper], Failure | None] | None = None,
) -> Outcome:
    """Run ``stepper`` to its end time, recording every ``every``-th step.

    On a non-finite state the run stops at once; the last finite state is recorded as the final
    frame. On KeyboardInterrupt the current (always consistent) state is recorded and the
    outcome says "interrupted". ``guard`` (optional) is asked after each block of steps (every
    ``every`` steps) whether the finite state is still acceptable (e.g. an energy-growth check);
    a :class:`Failure` it returns stops the run as "diverged", recording that state.
    """
    frames = 0
    last_recorded = -1

    def record() -> None:
        nonlocal frames, last_recorded
        if stepper.steps == last_recorded:
            return
        for obs in observers:
            obs.record(stepper.steps, stepper.t, stepper.y)
        frames += 1
        last_recorded = stepper.steps

    status = "completed"
    start = time.perf_counter()
    record()
    try:
        while not stepper.done:
            stepper.advance(every - stepper.steps % every)
            if stepper.failure is None and guard is not None:
                stepper.failure = guard(stepper)
            if stepper.failure is not None:
                status = "diverged"
                break
            if stepper.steps % every == 0 or stepper.done:
                record()
            if progress is not None:
                progress(stepper.steps, stepper.t)
    except KeyboardInterrupt:
        status = "interrupted"
    wall = time.perf_counter() - start
    record()  # the last finite state (no-op if already recorded)
    return Outcome(
        status, stepper.steps, stepper.t, wall, stepper.failure, frames, dict(stepper.stats)
    )
