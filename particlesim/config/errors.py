"""Scene problems: what was wrong, where (file, line, column) and under which key."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

KeyPath = tuple[str | int, ...]


_PLAIN_KEY = re.compile(r"^[A-Za-z_<][A-Za-z0-9_.>-]*$")


def format_path(path: Sequence[str | int]) -> str:
    """``("particles", 3, "mass")`` -> ``particles[3].mass``; odd keys quoted: ``['a b']``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _PLAIN_KEY.match(str(part)):
            out += ("." if out else "") + str(part)
        else:
            out += f"[{str(part)!r}]"
    return out or "<scene>"


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a scene file."""

    file: str
    line: int | None
    column: int | None
    path: KeyPath
    message: str

    def __str__(self) -> str:
        from particlesim.config.names import escape  # control characters never reach a terminal

        return escape(self._text())

    def _text(self) -> str:
        where = self.file
        if self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        if not self.path:  # about the file as a whole
            return f"{where}: {self.message}"
        return f"{where}: {format_path(self.path)}: {self.message}"


class SceneError(Exception):
    """A scene (or sweep) file that cannot be used; carries every problem found."""

    def __init__(self, problems: Sequence[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


class ParamError(ValueError):
    """Raised by a force/solver builder: ``path`` is relative to the item being built."""

    def __init__(self, path: KeyPath, message: str):
        self.path = path
        self.message = message
        super().__init__(message)
