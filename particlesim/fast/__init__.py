"""The compiled engine: numba kernels and the steppers that run them.

The one entry point is :func:`compiled_stepper`, called by the implementation chooser
(:mod:`particlesim.implementation`); it raises :class:`Unsupported` with a reason for a scene,
solver or option the compiled engine cannot run, and the chooser then runs the numpy stepper.
The decision depends on the scene, the solver and its options only, never on the run's length.

* :mod:`particlesim.fast.program`: which systems the kernels support, as flat arrays (no numba);
* :mod:`particlesim.fast.kernels`: the force kernels (gravity, drag, spring, anchor, nbody) on
  the coordinate-major (d, n) layout, and the fused fixed-step loops (any explicit RK tableau;
  splitting), all in one file so that numba's on-disk cache never mixes old and new code;
* :mod:`particlesim.fast.fieldgen`: the register-fused field-force kernel, generated per tableau;
* :mod:`particlesim.fast.steppers`: steppers with the numpy steppers' contract.

Importing this package does not import numba: that happens when a compiled stepper is made.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from particlesim.fast.program import (
    ForceProgram,
    Unsupported,
    force_program,
    program_for,
    supported,
)
from particlesim.solvers.base import SolverInfo, Stepper
from particlesim.state import FloatArray
from particlesim.system import System

__all__ = [
    "COMPILING_MESSAGE",
    "ForceProgram",
    "Unsupported",
    "compiled_stepper",
    "force_program",
    "program_for",
    "supported",
]

COMPILING_MESSAGE = "compiling kernels for this scene, once"


def _check_options(solver: SolverInfo, options: Mapping[str, Any]) -> None:
    """Refuse options the compiled loops do not implement (compensated summation)."""
    if options.get("compensated"):
        raise Unsupported("compensated summation has no compiled path yet")
    if solver.family in ("explicit", "symplectic"):
        extra = sorted(k for k in options if k != "compensated")
        if extra:
            raise Unsupported(f"solver options {', '.join(extra)} have no compiled path")


def _set_threads(threads: int) -> int:
    """Let numba's parallel kernels use ``threads`` threads (at most what numba has): the
    number set."""
    import numba

    count = max(1, min(int(threads), int(numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    numba.set_num_threads(count)
    return count


@contextmanager
def _announce_compiles(notify: Callable[[str], None] | None) -> Iterator[None]:
    """Call ``notify(COMPILING_MESSAGE)`` once, right before numba compiles anything (a kernel
    loaded from numba's on-disk cache triggers no compile event and says nothing)."""
    if notify is None:
        yield
        return
    from numba.core import event

    told = [False]
    say = notify

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            if not told[0]:
                told[0] = True
                say(COMPILING_MESSAGE)

        def on_end(self, ev: Any) -> None:
            pass

    with event.install_listener("numba:compile", _Listener()):
        yield


def _require_numba() -> None:
    """Unsupported("numba is not installed") when numba cannot be imported, so that the chooser
    runs the numpy engine with that note instead of failing."""
    try:
        import numba  # noqa: F401
    except ImportError as exc:
        missing = isinstance(exc, ModuleNotFoundError) and exc.name == "numba"
        raise Unsupported(
            "numba is not installed" if missing else f"numba cannot be imported ({exc})"
        ) from None


def compiled_stepper(
    solver: SolverInfo,
    system: System,
    y0: FloatArray,
    t0: float,
    t_end: float,
    h: float,
    options: Mapping[str, Any],
    *,
    threads: int,
    notify: Callable[[str], None] | None = None,
) -> Stepper:
    """A compiled stepper for ``solver`` on ``system`` (same contract as ``solver.make``), or
    :class:`Unsupported` with the reason the compiled engine cannot run it.

    Making it compiles (first time for this combination: ``notify`` is told first) or loads the
    cached kernels. ``threads``: numba's thread count for the parallel kernels (the stepper's
    ``threads`` attribute says how many it uses).
    """
    _require_numba()
    opts = dict(options)
    _check_options(solver, opts)
    if solver.family == "implicit":  # their own steppers (colliders applied after each step)
        from particlesim.fast.implicit import implicit_stepper

        with _announce_compiles(notify):
            return implicit_stepper(solver.name, system, y0, t0, t_end, h, opts)
    if system.post_step:
        raise Unsupported("colliders have no compiled kernels yet")
    if solver.family == "symplectic" and system.nonconservative:
        raise Unsupported("the compiled splitting loop does not track dissipated energy yet")
    program = program_for(system)
    used = _set_threads(threads)
    with _announce_compiles(notify):
        stepper = _make(solver, system, program, y0, t0, t_end, h, opts)
    stepper.threads = used if getattr(stepper, "parallel", False) else 1
    return stepper


def _make(
    solver: SolverInfo,
    system: System,
    program: ForceProgram,
    y0: FloatArray,
    t0: float,
    t_end: float,
    h: float,
    options: dict[str, Any],
) -> Stepper:
    from particlesim.fast import steppers
    from particlesim.solvers.adaptive import AdaptiveFactory
    from particlesim.solvers.explicit_rk import RKFactory
    from particlesim.solvers.symplectic import SplittingFactory

    if "gauss_radau" in solver.method:  # ias15: its own whole-loop kernel (fast/gauss_radau.py)
        from particlesim.fast.gauss_radau import compiled_gauss_radau

        return compiled_gauss_radau(system, y0, t0, t_end, h, options)
    # the method is read from the factory itself, so the compiled stepper runs exactly what
    # the numpy one would (a registry entry whose ``make`` is replaced changes both)
    make = solver.make
    if isinstance(make, RKFactory):
        return steppers.CompiledRKStepper(make.tableau, system, program, y0, t0, t_end, h)
    if isinstance(make, SplittingFactory):
        return steppers.CompiledSplittingStepper(make.ops, system, program, y0, t0, t_end, h)
    if isinstance(make, AdaptiveFactory):
        if not make.default_stepper:  # another error norm: no compiled twin
            raise Unsupported(
                f"{solver.name}: its stepper {make.stepper.__name__} has no compiled twin"
            )
        return steppers.CompiledAdaptiveStepper(
            make.pair,
            system,
            program,
            y0,
            t0,
            t_end,
            h,
            options.get("rtol", 1e-6),
            options.get("atol", 1e-9),
            options.get("min_step"),
            options.get("max_step"),
        )
    raise Unsupported(f"{solver.name}: its factory has no compiled twin")
