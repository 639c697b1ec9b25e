"""Exit codes and error reporting shared by the commands."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

import typer

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_INVALID = 3
EXIT_DIVERGED = 4
EXIT_SWEEP_FAILED = 5
EXIT_ORDER_CHECK = 6
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


def fail(message: str, code: int) -> typer.Exit:
    """Print ``message`` to stderr and return the Exit to raise."""
    typer.echo(message, err=True)
    return typer.Exit(code)


@contextmanager
def scene_errors() -> Iterator[None]:
    """Turn scene problems into one line each on stderr and exit code 3 (no traceback)."""
    from particlesim.config.errors import SceneError

    try:
        yield
    except SceneError as exc:
        for problem in exc.problems:
            typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(EXIT_INVALID) from None


def is_terminal() -> bool:
    return sys.stderr.isatty()
