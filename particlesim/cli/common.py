"""Exit codes, error reporting and option declarations shared by the commands."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Annotated, Any

import typer

from particlesim.implementation import Engine

EXIT_OK = 0
EXIT_ERROR = 1  # an I/O error outside the scene (disk full, permission denied) or a bug
EXIT_USAGE = 2
EXIT_INVALID = 3
EXIT_DIVERGED = 4
EXIT_SWEEP_FAILED = 5
EXIT_ORDER_CHECK = 6
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


# options that mean the same in several commands, declared once (same flag, type and help)
SolverOverride = Annotated[
    str | None, typer.Option("--solver", help="Override the scene's solver.")
]
StepOverride = Annotated[float | None, typer.Option("--h", help="Override the step size h [s].")]
DurationOverride = Annotated[
    float | None, typer.Option("--duration", help="Override the duration [s].")
]
EngineOption = Annotated[
    Engine | None,
    typer.Option(
        "--engine",
        case_sensitive=False,
        help="compiled (default: numba kernels; numpy where a scene has none) or numpy "
        "(the reference steppers); also PARTICLESIM_ENGINE.",
    ),
]
ThreadsOption = Annotated[
    int | None,
    typer.Option(
        "--threads",
        min=1,
        help="Threads for the compiled kernels (default: all cores; also PARTICLESIM_THREADS); "
        "results do not depend on it.",
    ),
]
JsonInsteadOfText = Annotated[
    bool, typer.Option("--json", help="Print one JSON object instead of text.")
]
SetAssignments = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override any scene key by dotted path, e.g. --set forces.0.G=2 "
        "(value read as YAML; repeatable).",
    ),
]
SolverOptionAssignments = Annotated[
    list[str] | None,
    typer.Option(
        "--solver-option",
        "-O",
        metavar="KEY=VALUE",
        help="Set a solver option, KEY=VALUE (repeatable), e.g. -O rtol=1e-10 -O atol=1e-13.",
    ),
]


def parse_solver_options(items: Sequence[str]) -> dict[str, Any]:
    """``["rtol=1e-10", "compensated=true"]`` -> {"rtol": 1e-10, "compensated": True}; the values
    are read as YAML 1.2 like ``--set`` values (:func:`config.overrides.parse_value`: a value
    that cannot be read is a located SceneError)."""
    from particlesim.config.overrides import Origin, parse_value

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise fail(f"error: --solver-option expects KEY=VALUE, got {item!r}", EXIT_USAGE)
        key = key.strip()
        out[key] = parse_value(value, Origin(f"--solver-option {item}"), ("solver", key))
    return out


def scene_overrides(
    *,
    solver: str | None = None,
    h: float | None = None,
    duration: float | None = None,
    solver_options: Sequence[str] | None = None,
    assignments: Sequence[str] | None = None,
) -> list[Any]:
    """The scene overrides of the shared options, in the order they apply: ``--solver``,
    ``--h``, ``--duration``, then ``-O`` (solver options), then ``--set`` (any key)."""
    from particlesim.config.overrides import Origin, make_override, parse_assignment

    overrides = [
        make_override(key, value, Origin(f"--{key} {value}"))
        for key, value in (("solver", solver), ("h", h), ("duration", duration))
        if value is not None
    ]
    options = parse_solver_options(solver_options) if solver_options else {}
    overrides += [
        make_override(f"solver.{key}", value, Origin(f"--solver-option {key}={value}"))
        for key, value in options.items()
    ]
    overrides += [parse_assignment(text) for text in assignments or []]
    return overrides


def fail(message: str, code: int) -> typer.Exit:
    """Print ``message`` to stderr and return the Exit to raise."""
    typer.echo(message, err=True)
    return typer.Exit(code)


DEBUG_ENV = "PARTICLESIM_DEBUG"


@contextmanager
def scene_errors() -> Iterator[None]:
    """Turn scene problems into one line each on stderr and exit code 3 (no traceback).

    Also a trajectory file that cannot be read (given to ``inspect`` or ``run --from``).
    """
    from particlesim.config.errors import SceneError
    from particlesim.output.h5md import TrajectoryFileError

    try:
        yield
    except SceneError as exc:
        for problem in exc.problems:
            typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(EXIT_INVALID) from None
    except TrajectoryFileError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_INVALID) from None


def run_reporting_errors(app: Any, args: Sequence[str] | None = None) -> int:
    """Run the Typer ``app`` and return its exit code; never lets a traceback through.

    Usage errors print Click's message (exit 2); Ctrl-C outside a run prints one line (130);
    an OSError (disk full, permission denied) prints its message (1); any other exception is a
    bug: one line naming it and how to see the traceback (set ``PARTICLESIM_DEBUG=1``), exit 1.
    """
    try:
        rv = app(args=list(args) if args is not None else None, standalone_mode=False)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        return EXIT_INTERRUPTED
    except OSError as exc:
        if os.environ.get(DEBUG_ENV):
            raise
        typer.echo(f"error: {exc}", err=True)
        return EXIT_ERROR
    except Exception as exc:
        # Click's exceptions (Typer may vendor Click, so they are recognised by class name)
        names = {cls.__name__ for cls in type(exc).__mro__}
        if "ClickException" in names:
            exc.show()  # type: ignore[attr-defined]
            return int(exc.exit_code)  # type: ignore[attr-defined]
        if "Abort" in names:  # Click's form of KeyboardInterrupt
            typer.echo("interrupted", err=True)
            return EXIT_INTERRUPTED
        if os.environ.get(DEBUG_ENV):
            raise
        typer.echo(
            f"error: internal error ({type(exc).__name__}: {exc}); this is a bug in particlesim, "
            f"please report it with the command and scene file (set {DEBUG_ENV}=1 to see the "
            "traceback)",
            err=True,
        )
        return EXIT_ERROR
    return rv if isinstance(rv, int) else EXIT_OK


def implementation_choice(engine: Engine | None, threads: int | None) -> tuple[Engine, int]:
    """``--engine`` / ``--threads`` resolved (the environment variables when not given); a bad
    environment value is a usage error (exit 2)."""
    from particlesim.implementation import resolve_engine, resolve_threads

    try:
        return resolve_engine(engine), resolve_threads(threads)
    except ValueError as exc:
        raise fail(f"error: {exc}", EXIT_USAGE) from None


def notify_stderr(message: str) -> None:
    """Tell the user something on stderr (the compiled engine's "compiling kernels ..." line)."""
    typer.echo(message, err=True)


def is_terminal() -> bool:
    return sys.stderr.isatty()
