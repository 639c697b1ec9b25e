"""Scene file -> validated :class:`Scene`, with every problem located in the file."""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from particlesim.config.errors import KeyPath, Problem, SceneError
from particlesim.config.scene import Scene
from particlesim.config.yaml_loader import Positions, load_yaml


@dataclass
class SceneSource:
    """A scene as read: its file name, verbatim text, plain data and where each key stands."""

    file: str
    text: str
    data: Any
    positions: Positions

    def problem(self, path: KeyPath, message: str) -> Problem:
        line, col = self.positions.lookup(path)
        return Problem(self.file, line, col, tuple(path), message)


def read_scene_text(text: str, file: str = "<scene>") -> SceneSource:
    data, positions = load_yaml(text, file)
    return SceneSource(file, text, data, positions)


def read_scene_file(path: str | Path) -> SceneSource:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError([Problem(str(p), None, None, (), "file not found")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError([Problem(str(p), None, None, (), f"cannot read: {exc}")]) from None
    return read_scene_text(text, str(p))


def _clean_loc(loc: tuple[Any, ...], data: Any) -> KeyPath:
    """Drop pydantic's union-member names from an error location, keeping real keys."""
    out: list[str | int] = []
    node = data
    for i, part in enumerate(loc):
        if isinstance(node, dict) and part in node:
            out.append(part)
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            out.append(part)
            node = node[part]
        elif i == len(loc) - 1 and isinstance(part, str) and isinstance(node, dict):
            out.append(part)  # a missing or extra key
            node = None
        # else: a union tag such as 'gravity' or 'list' -> skip
    return tuple(out)


def _message(err: dict[str, Any], path: KeyPath, data: Any) -> str:
    kind = err["type"]
    if kind == "extra_forbidden":
        return f"unknown key {path[-1]!r}" + _suggest_key(err, path)
    if kind == "missing":
        return "required key is missing"
    if kind == "union_tag_invalid":
        ctx = err.get("ctx", {})
        tag = ctx.get("tag")
        expected = ctx.get("expected_tags", "")
        names = [t.strip().strip("'") for t in str(expected).split(",")]
        close = difflib.get_close_matches(str(tag), names, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"unknown {ctx.get('discriminator', 'type').strip(chr(39))} {tag!r} (expected one of {expected}){hint}"
    msg = str(err["msg"])
    if "input" in err and kind not in ("missing",):
        shown = repr(err["input"])
        if len(shown) > 40:
            shown = shown[:37] + "..."
        msg += f" (got {shown})"
    return msg


def _suggest_key(err: dict[str, Any], path: KeyPath) -> str:
    # Known keys are not in the error; the caller's model provides them via the hint table.
    parents = [p for p in path[:-1] if isinstance(p, str)]
    known = _KNOWN_KEYS.get(parents[-1] if parents else "", [])
    close = difflib.get_close_matches(str(path[-1]), known, n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


_KNOWN_KEYS: dict[str, list[str]] = {}


def _collect_known_keys() -> None:
    from particlesim.config import scene as sc
    from particlesim.forces import FORCE_PARAMS

    top = list(sc.Scene.model_fields)
    _KNOWN_KEYS[""] = top
    _KNOWN_KEYS["output"] = list(sc.OutputSpec.model_fields)
    _KNOWN_KEYS["generate"] = list(sc.GenerateSpec.model_fields)
    keys: set[str] = set(sc.ParticleSpec.model_fields)
    _KNOWN_KEYS["particles"] = sorted(keys | {"generate"})
    fk: set[str] = set()
    for model in FORCE_PARAMS.values():
        fk |= set(model.model_fields)
    _KNOWN_KEYS["forces"] = sorted(fk)
    from particlesim.colliders import COLLIDER_PARAMS

    ck: set[str] = set()
    for cmodel in COLLIDER_PARAMS.values():
        ck |= set(cmodel.model_fields)
    _KNOWN_KEYS["colliders"] = sorted(ck)


def validate_scene(src: SceneSource) -> Scene:
    """Validate the parsed data against the scene model; all problems at once."""
    if not _KNOWN_KEYS:
        _collect_known_keys()
    if not isinstance(src.data, dict):
        raise SceneError(
            [src.problem((), "a scene must be a mapping of keys (name, duration, h, ...)")]
        )
    try:
        return Scene.model_validate(src.data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            path = _clean_loc(tuple(err["loc"]), src.data)
            if err["type"] == "union_tag_invalid":
                path = path + (str(err.get("ctx", {}).get("discriminator", "type")).strip("'"),)
            problems.append(src.problem(path, _message(dict(err), path, src.data)))
        # pydantic may report one problem through several union branches: keep each once
        unique = list(dict.fromkeys(problems))
        raise SceneError(unique) from None
