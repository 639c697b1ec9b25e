"""particlesim's environment variables: one registry, checked before any command runs.

Each variable is registered once, here, with what it takes and a check that raises
ValueError (its message names the variable) for a value it does not take; the check imports
its owner lazily, so checking costs nothing for a variable that is not set. A variable named
``PARTICLESIM_...`` that is not registered (a typo, or one that was removed) is an error too.
The CLI checks them all before any command (:func:`problems`; one line each, exit 2); the
library's own readers (``resolve_engine`` and the like) raise the same errors.

A new variable is one :func:`register` call below.
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass

PREFIX = "PARTICLESIM_"


@dataclass(frozen=True)
class EnvVar:
    """A variable: its name, what it takes (for messages and the README) and its check."""

    name: str
    takes: str
    check: Callable[[str], None]


VARIABLES: dict[str, EnvVar] = {}
# variables of earlier versions: what replaced them
RETIRED = {"PARTICLESIM_FAST": "PARTICLESIM_ENGINE=compiled or PARTICLESIM_ENGINE=numpy"}


def register(name: str, takes: str, check: Callable[[str], None]) -> None:
    if not name.startswith(PREFIX):
        raise ValueError(f"{name}: particlesim's variables start with {PREFIX}")
    VARIABLES[name] = EnvVar(name, takes, check)


def _engine(value: str) -> None:
    from particlesim.implementation import resolve_engine

    try:
        resolve_engine(value)
    except ValueError as exc:
        raise ValueError(str(exc).replace("--engine", "PARTICLESIM_ENGINE", 1)) from None


def _threads(value: str) -> None:
    from particlesim.implementation import resolve_threads

    try:
        resolve_threads(value)
    except ValueError as exc:
        raise ValueError(str(exc).replace("--threads", "PARTICLESIM_THREADS", 1)) from None


_FLAGS = {"", "0", "1", "true", "false", "yes", "no", "on", "off"}


def _flag(name: str) -> Callable[[str], None]:
    def check(value: str) -> None:
        if value.strip().lower() not in _FLAGS:
            raise ValueError(f"{name}: expected 1 or 0 (or true/false), got {value!r}")

    return check


def _text(name: str) -> Callable[[str], None]:
    def check(value: str) -> None:
        if not value.isprintable():
            raise ValueError(f"{name}: holds a control or unprintable character")

    return check


def _folder(name: str) -> Callable[[str], None]:
    def check(value: str) -> None:
        if not value.strip():
            raise ValueError(f"{name}: expected a folder, got an empty value")
        if "\x00" in value:
            raise ValueError(f"{name}: holds a NUL character")

    return check


register("PARTICLESIM_ENGINE", "compiled | numpy", _engine)
register("PARTICLESIM_THREADS", "a positive whole number", _threads)
register("PARTICLESIM_DEBUG", "1 or 0", _flag("PARTICLESIM_DEBUG"))
register("PARTICLESIM_AUTHOR", "a name (text)", _text("PARTICLESIM_AUTHOR"))
register("PARTICLESIM_CACHE_DIR", "a folder", _folder("PARTICLESIM_CACHE_DIR"))


def problems(environ: Mapping[str, str] | None = None) -> list[str]:
    """One message per particlesim variable whose value (or name) is not accepted."""
    from particlesim.config.names import escape

    env = os.environ if environ is None else environ
    found: list[str] = []
    for name in sorted(k for k in env if k.startswith(PREFIX)):
        var = VARIABLES.get(name)
        if var is None and name in RETIRED:
            found.append(f"{name} is no longer read; use {RETIRED[name]} (and unset {name})")
            continue
        if var is None:
            close = difflib.get_close_matches(name, list(VARIABLES), n=1, cutoff=0.85)
            hint = f"; did you mean {close[0]}?" if close else ""
            found.append(
                f"{escape(name)} is not a particlesim setting (known: {', '.join(VARIABLES)})"
                f"{hint}; unset it"
            )
            continue
        try:
            var.check(env[name])
        except ValueError as exc:
            found.append(escape(str(exc)))
    return found
