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


# Between two checks of ``should_stop`` the engine advances at most this many seconds of work:
# the chunk of steps grows or shrinks so that a stop request is honoured within ~0.1 s.
STOP_CHECK_SECONDS = 0.05


def integrate(
    stepper: Stepper,
    every: int,
    observers: Sequence[Observer] = (),
    progress: Callable[[int, float], None] | None = None,
    check: Callable[[Stepper], Failure | None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> Outcome:
    """Run ``stepper`` to its end time, recording every ``every``-th step.

    On a non-finite state the run stops at once; the last finite state is recorded as the final
    frame. On KeyboardInterrupt the current (always consistent) state is recorded and the
    outcome says "interrupted"; so it is when ``should_stop()`` turns true (checked between
    chunks of steps, never inside a step, about every :data:`STOP_CHECK_SECONDS` of work
    whatever ``every`` is). ``check`` (optional) is asked after each block of steps (every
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
    chunk = 1
    try:
        while not stepper.done:
            if should_stop is not None and should_stop():
                status = "interrupted"
                break
            n = every - stepper.steps % every
            if should_stop is not None and n > chunk:
                n = chunk
            t_chunk = time.perf_counter()
            stepper.advance(n)
            if should_stop is not None:
                spent = time.perf_counter() - t_chunk
                if spent < STOP_CHECK_SECONDS / 4:
                    chunk *= 2
                elif spent > STOP_CHECK_SECONDS and chunk > 1:
                    chunk //= 2
            at_block_end = stepper.steps % every == 0 or stepper.done
            if stepper.failure is None and check is not None and at_block_end:
                stepper.failure = check(stepper)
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
