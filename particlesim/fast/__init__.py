"""The compiled engine: kernels generated per combination of effects, and their steppers.

The one entry point is :func:`compiled_stepper`, called by the implementation chooser
(:mod:`particlesim.implementation`); it raises :class:`Unsupported` with a reason for a scene,
solver or option the compiled engine cannot run, and the chooser then runs the numpy stepper.
The decision depends on the scene, the solver and its options only, never on the run's length.

* :mod:`particlesim.fast.generate`: the scene's laws (``Force.law()``, ``Collider.law()``, see
  :mod:`particlesim.laws`) fused into ONE generated module per combination of effects, cached
  under a hash of its text and of every source it is built from;
* :mod:`particlesim.fast.loops`: the templates of the generic step loops (stage arrays,
  splitting, the adaptive controller) that every generated module includes;
* :mod:`particlesim.fast.compiled`: the steppers on those kernels (numpy steppers' contract);
* :mod:`particlesim.fast.gauss_radau` (ias15): a whole-loop kernel of its own;
* :mod:`particlesim.fast.implicit` (backward_euler, implicit_midpoint): assembled spring blocks
  and a preconditioned CG of their own.

Importing this package does not import numba: that happens when a compiled stepper is made.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from particlesim.fast.cache import prepare_numba_cache
from particlesim.fast.plan import Unsupported
from particlesim.fast.threads import use_threads
from particlesim.solvers.base import SolverInfo, Stepper
from particlesim.state import FloatArray
from particlesim.system import System

prepare_numba_cache()  # before numba is imported: a read-only site-packages still caches

__all__ = ["COMPILING_MESSAGE", "Unsupported", "compiled_stepper"]

COMPILING_MESSAGE = "compiling kernels for this scene, once"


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
    ``threads`` attribute says how many it uses; results do not depend on it).
    """
    _require_numba()
    opts = dict(options)
    used = use_threads(threads)
    if solver.family == "implicit":  # their own steppers (colliders applied after each step)
        from particlesim.fast.implicit import implicit_stepper

        with _announce_compiles(notify):
            return implicit_stepper(solver.name, system, y0, t0, t_end, h, opts, threads=used)
    with _announce_compiles(notify):
        if "gauss_radau" in solver.method:  # ias15: its own whole-loop kernel
            from particlesim.fast.gauss_radau import compiled_gauss_radau

            stepper: Stepper = compiled_gauss_radau(system, y0, t0, t_end, h, opts)
        else:
            from particlesim.fast.compiled import compiled_stepper as generated

            stepper = generated(solver, system, y0, t0, t_end, h, opts, threads=used)
    stepper.threads = used if getattr(stepper, "parallel", False) else 1
    return stepper
