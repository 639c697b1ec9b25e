"""Dotted-key overrides of a scene's plain data, applied before validation.

``forces.0.G`` (or ``forces[0].G``) names the key ``G`` of the first entry of ``forces``. An
override replaces the value at that key path in the scene's parsed data, so the result is
validated exactly like a scene written by hand. Each override remembers where it came from (a
``--set`` option, a key of a sweep file) and any problem found under its key path is reported
there instead of in the scene file.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from particlesim.config.errors import KeyPath, Problem, SceneError, format_path
from particlesim.config.load import SceneSource
from particlesim.config.yaml_loader import Positions, load_yaml

_SEGMENT = re.compile(r"^([^.\[\]]+)((?:\[\d+\])*)$")


@dataclass(frozen=True)
class Origin:
    """Where an override was given: ``file`` (or an option such as ``--set k=v``), line,
    column, and optionally a key path inside that file (then the scene path goes into the
    message)."""

    file: str
    line: int | None = None
    column: int | None = None
    path: KeyPath | None = None

    def problem(self, scene_path: KeyPath, message: str) -> Problem:
        if self.path is None:
            return Problem(self.file, self.line, self.column, tuple(scene_path), message)
        where = format_path(scene_path)
        return Problem(self.file, self.line, self.column, self.path, f"{where}: {message}")


@dataclass(frozen=True)
class Override:
    """Set ``path`` (a key path into the scene data) to ``value``."""

    key: str
    path: KeyPath
    value: Any
    origin: Origin


def parse_key(key: str) -> KeyPath:
    """``"forces.0.G"`` or ``"forces[0].G"`` -> ``("forces", 0, "G")``; ValueError if malformed."""
    if not key or key.strip() != key:
        raise ValueError(f"bad key {key!r}: expected dotted names such as forces.0.G")
    out: list[str | int] = []
    for seg in key.split("."):
        m = _SEGMENT.match(seg)
        if m is None:
            raise ValueError(f"bad key {key!r}: expected dotted names such as forces.0.G")
        name, idx = m.groups()
        out.append(int(name) if name.isdigit() else name)
        out.extend(int(i) for i in re.findall(r"\d+", idx))
    return tuple(out)


def make_override(key: str, value: Any, origin: Origin) -> Override:
    """Parse ``key``; a malformed key raises :class:`SceneError` located at ``origin``."""
    try:
        path = parse_key(key)
    except ValueError as exc:
        raise SceneError([origin.problem((key,), str(exc))]) from None
    return Override(key, path, value, origin)


def parse_value(raw: str, origin: Origin, path: KeyPath) -> Any:
    """The value text of an override read as YAML 1.2 with the project's hardened loader
    (scalars and flow collections: ``1e-10``, ``true``, ``[0, -9.81]``, ``{k: 1}``); a value
    that cannot be read raises :class:`SceneError` located at ``origin`` under ``path``."""
    try:
        value, _ = load_yaml(raw, origin.file)
    except SceneError as exc:
        raise SceneError([origin.problem(path, p.message) for p in exc.problems]) from None
    return value


def parse_assignment(text: str) -> Override:
    """``"forces.0.G=2.5"`` (from ``--set``) -> Override; the value is read by
    :func:`parse_value`."""
    origin = Origin(f"--set {text}")
    key, sep, raw = text.partition("=")
    if not sep:
        raise SceneError(
            [origin.problem((text,), "expected KEY=VALUE, for example forces.0.G=2.5")]
        )
    ov = make_override(key.strip(), None, origin)
    return Override(ov.key, ov.path, parse_value(raw, origin, ov.path), origin)


class OverriddenSource(SceneSource):
    """A scene source whose data has overrides applied; problems under an overridden key path
    are located where the override was given."""

    def __init__(
        self,
        file: str,
        text: str,
        data: Any,
        positions: Positions,
        overrides: Iterable[Override] = (),
    ) -> None:
        super().__init__(file, text, data, positions)
        self.overrides = list(overrides)

    def problem(self, path: KeyPath, message: str) -> Problem:
        p = tuple(path)
        best: Override | None = None
        for ov in self.overrides:
            if p[: len(ov.path)] == ov.path and (best is None or len(ov.path) >= len(best.path)):
                best = ov
        if best is None:
            return super().problem(path, message)
        return best.origin.problem(p, message)


def _default_solver() -> Any:
    from particlesim.config.scene import Scene

    return Scene.model_fields["solver"].default


def _set_solver(data: dict[str, Any], ov: Override) -> bool:
    """The ``solver`` rules; True when ``ov`` was handled here.

    A solver given by name (``solver=rk45``) keeps the scene's solver options when the name is
    the scene's own (``solver: {name: rk45, rtol: ..}`` stays) and drops them otherwise (they
    belong to another solver). Setting an option (``solver.rtol=1e-9``) on a solver given by
    name turns it into ``{name: ..., rtol: ...}``.
    """
    current = data.get("solver", _default_solver())
    if ov.path == ("solver",):
        if isinstance(ov.value, str) and isinstance(current, dict):
            if current.get("name") == ov.value:
                return True
        return False
    if len(ov.path) >= 2 and ov.path[0] == "solver" and isinstance(current, str):
        data["solver"] = {"name": current}
    return False


def _set(data: Any, ov: Override) -> Problem | None:
    """Set ``ov.path`` in ``data`` in place (creating missing mappings); a problem if it can't."""
    if isinstance(data, dict) and ov.path[:1] == ("solver",) and _set_solver(data, ov):
        return None
    node = data
    for depth, part in enumerate(ov.path):
        last = depth == len(ov.path) - 1
        here = ov.path[:depth]
        if isinstance(node, dict):
            if not isinstance(part, str):
                return ov.origin.problem(
                    here, f"{part} is an index, but {format_path(here)} is a mapping"
                )
            if last:
                node[part] = ov.value
            else:
                if node.get(part) is None:
                    node[part] = {}
                node = node[part]
        elif isinstance(node, list):
            if not isinstance(part, int):
                return ov.origin.problem(
                    here, f"{format_path(here)} is a list: expected an index, got {part!r}"
                )
            if not 0 <= part < len(node):
                return ov.origin.problem(
                    here + (part,),
                    f"index {part} is out of range ({format_path(here)} has {len(node)} entries)",
                )
            if last:
                node[part] = ov.value
            else:
                node = node[part]
        else:
            return ov.origin.problem(
                here, f"{format_path(here)} is a single value; it has no key {part!r}"
            )
    return None


def apply(src: SceneSource, overrides: Iterable[Override] | Mapping[str, Any]) -> SceneSource:
    """A new source with ``overrides`` applied in order (the original data is not modified).

    A plain mapping ``{"solver": "verlet", "forces.0.G": 2.0}`` is accepted for the Python API;
    its problems name ``override KEY``. Raises :class:`SceneError` for paths that do not exist.
    """
    if isinstance(overrides, Mapping):
        items = []
        # a solver named in the mapping applies before solver_options, whatever the order
        ordered = sorted(overrides.items(), key=lambda kv: kv[0] != "solver")
        for k, v in ordered:
            if k == "solver_options" and isinstance(v, Mapping):  # {rtol: ..} -> solver.rtol
                items += [
                    make_override(f"solver.{o}", ov, Origin(f"override solver_options.{o}"))
                    for o, ov in v.items()
                ]
            else:
                items.append(make_override(k, v, Origin(f"override {k}")))
    else:
        items = list(overrides)
    if not items:
        return src
    if not isinstance(src.data, dict):
        return src  # validate_scene reports the non-mapping scene
    data = copy.deepcopy(src.data)
    problems = [p for ov in items if (p := _set(data, ov)) is not None]
    if problems:
        raise SceneError(problems)
    return OverriddenSource(src.file, src.text, data, src.positions, items)
