"""Names are names: a scene's or sweep's ``name`` becomes a folder name, never a path.

A name is refused when it is empty, ``.`` or ``..``, holds a path separator (``/`` or ``\\``),
a control character (C0, DEL or C1, NUL included) or a character that is not printable text,
or is longer than :data:`MAX_NAME_LENGTH` characters. An absolute path is refused by the
separator rule. The check is one function, :func:`name_problem`, used by the scene model, the
sweep model, the name taken from a file's stem, and the name stored in a trajectory file for
``run --from``.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator

MAX_NAME_LENGTH = 100


def escape(text: str) -> str:
    """``text`` with control and other unprintable characters escaped (``\\x1b``, ``\\u202e``),
    so that printing it cannot move the cursor, recolour the terminal or hide text."""
    out = []
    for ch in text:
        if ch.isprintable():
            out.append(ch)
        else:
            code = ord(ch)
            out.append(
                f"\\x{code:02x}"
                if code < 0x100
                else f"\\u{code:04x}"
                if code < 0x10000
                else f"\\U{code:08x}"
            )
    return "".join(out)


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name an output folder, or None when it can."""
    shown = repr(escape(name)) if len(name) <= 40 else repr(escape(name[:37]) + "...")
    if not name.strip():
        return "a name must not be empty"
    if name in (".", ".."):
        return f"{shown} is not a name (it is a folder of the path)"
    if "/" in name or "\\" in name:
        return f"{shown} holds a path separator; a name is a folder name, not a path"
    bad = [ch for ch in name if not ch.isprintable()]  # control, format, odd spaces, ...
    if bad:
        return f"{shown} holds a control or unprintable character ({escape(bad[0])})"
    if name != name.strip():
        return f"{shown} starts or ends with white space"
    if len(name) > MAX_NAME_LENGTH:
        return f"a name may have at most {MAX_NAME_LENGTH} characters (this one has {len(name)})"
    return None


def _check(name: str) -> str:
    problem = name_problem(name)
    if problem is not None:
        raise ValueError(problem)
    return name


# The ``name`` field of a scene or sweep file: a pydantic error at its key when it is no name.
Name = Annotated[str, AfterValidator(_check)]
