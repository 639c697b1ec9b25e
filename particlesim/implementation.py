"""The one place that chooses how a run is stepped: the compiled engine or the numpy one.

A top layer above :mod:`particlesim.solvers` and :mod:`particlesim.fast`: the solver factories
make numpy steppers only, :func:`particlesim.fast.compiled_stepper` makes compiled ones, and
:func:`make_stepper` picks between them. The choice depends on the scene, the solver and its
options only, never on the run's length, so every row of a convergence study or a sweep is
stepped (and timed) by the same implementation.

* ``engine``: ``compiled`` (the default) runs the compiled engine wherever it supports the
  scene and otherwise numpy, saying why in :attr:`Implementation.note`; ``numpy`` runs the
  numpy reference steppers. Set by ``--engine`` or the environment variable
  ``PARTICLESIM_ENGINE``.
* ``threads``: how many threads the compiled kernels may use (default: every core this process
  may run on); ``--threads`` or ``PARTICLESIM_THREADS``. Results do not depend on it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from particlesim.solvers.base import SolverInfo, Stepper
    from particlesim.state import FloatArray
    from particlesim.system import System


class Engine(str, Enum):
    """Which implementation steps a run."""

    COMPILED = "compiled"
    NUMPY = "numpy"


ENGINE_ENV = "PARTICLESIM_ENGINE"  # compiled | numpy ; default compiled
THREADS_ENV = "PARTICLESIM_THREADS"  # positive int ; default all cores
DEFAULT_ENGINE = Engine.COMPILED


def resolve_engine(value: str | Engine | None = None) -> Engine:
    """``value`` if given, else ``PARTICLESIM_ENGINE``, else compiled; a bad value raises
    ValueError naming where it came from and the accepted values."""
    if isinstance(value, Engine):
        return value
    where = "--engine"
    if value is None:
        value = os.environ.get(ENGINE_ENV)
        where = ENGINE_ENV
        if value is None or not value.strip():
            return DEFAULT_ENGINE
    text = str(value).strip().lower()
    try:
        return Engine(text)
    except ValueError:
        known = ", ".join(e.value for e in Engine)
        raise ValueError(f"{where}: unknown engine {value!r} (expected one of {known})") from None


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def resolve_threads(value: int | str | None = None) -> int:
    """``value`` if given, else ``PARTICLESIM_THREADS``, else every available core; it must be
    a positive whole number (ValueError otherwise, naming where it came from)."""
    where = "--threads"
    if value is None:
        env = os.environ.get(THREADS_ENV)
        if env is None or not env.strip():
            return available_cores()
        value, where = env, THREADS_ENV
    try:
        if isinstance(value, bool):
            raise ValueError
        number = int(str(value).strip()) if not isinstance(value, int) else value
    except ValueError:
        raise ValueError(f"{where}: expected a positive whole number, got {value!r}") from None
    if number < 1:
        raise ValueError(f"{where}: expected a positive whole number, got {value!r}")
    return number


@dataclass(frozen=True)
class Implementation:
    """What actually stepped a run: the engine, its thread count, and (when the compiled
    engine was asked for but numpy ran) why."""

    engine: Engine
    threads: int
    note: str | None = None

    @property
    def label(self) -> str:
        """``compiled, 2 threads`` / ``numpy``: for tables and plot legends."""
        if self.engine is Engine.NUMPY:
            return "numpy"
        return f"compiled, {self.threads} thread{'s' if self.threads != 1 else ''}"

    def to_dict(self) -> dict[str, Any]:
        return {"engine": self.engine.value, "threads": self.threads, "note": self.note}


Notify = Callable[[str], None]


def make_stepper(
    solver: SolverInfo,
    system: System,
    y0: FloatArray,
    t0: float,
    t_end: float,
    h: float,
    options: Mapping[str, Any] | None = None,
    *,
    engine: Engine | str | None = None,
    threads: int | None = None,
    notify: Notify | None = None,
) -> tuple[Stepper, Implementation]:
    """A stepper for one run of ``solver`` on ``system`` from ``y0`` (2, d, n) at ``t0`` to
    ``t_end`` with step (or first trial step) ``h``, and the implementation that will step it.

    ``engine`` and ``threads`` as in :func:`resolve_engine` / :func:`resolve_threads` (None:
    the environment, then the defaults). With the compiled engine, a scene the compiled code
    cannot run (:class:`particlesim.fast.Unsupported`) runs on numpy and the returned
    :class:`Implementation` says why. ``notify(message)`` is called before kernels are compiled
    for a combination that is not cached yet (the CLI prints it on stderr).

    Creating a compiled stepper compiles or loads its kernels, so that cost belongs to the
    caller's set-up time, not to the integration.
    """
    chosen = resolve_engine(engine)
    count = resolve_threads(threads)
    opts = dict(options or {})
    note: str | None = None
    if chosen is Engine.COMPILED:
        from particlesim.fast import Unsupported, compiled_stepper

        try:
            stepper = compiled_stepper(
                solver, system, y0, t0, t_end, h, opts, threads=count, notify=notify
            )
        except Unsupported as exc:
            note = str(exc) or "not supported by the compiled engine"
        else:
            used = int(getattr(stepper, "threads", count))
            return stepper, Implementation(Engine.COMPILED, used, None)
    stepper = solver.make(system, y0, t0, t_end, h, **opts)
    return stepper, Implementation(Engine.NUMPY, 1, note)
