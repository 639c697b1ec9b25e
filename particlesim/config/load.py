"""Scene file -> validated :class:`Scene`, with every problem located in the file."""

from __future__ import annotations

import difflib
import math
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from particlesim.config.errors import KeyPath, Problem, SceneError
from particlesim.config.scene import Scene
from particlesim.config.yaml_loader import MAX_TEXT_CHARS, Positions, load_yaml, too_big_problem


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


def read_text_file(path: str | Path) -> str:
    """The text of a scene or sweep file (UTF-8), read at most up to the size limit
    (:data:`~particlesim.config.yaml_loader.MAX_TEXT_CHARS`, in bytes here), so that
    ``/dev/zero`` or a huge file is refused at once; a SceneError for a file that is missing,
    unreadable or too big."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            raw = fh.read(MAX_TEXT_CHARS + 1)
        if len(raw) > MAX_TEXT_CHARS:
            raise SceneError([too_big_problem(str(p), None)])
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise SceneError([Problem(str(p), None, None, (), "file not found")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError([Problem(str(p), None, None, (), f"cannot read: {exc}")]) from None
    return text


def read_scene_file(path: str | Path) -> SceneSource:
    p = Path(path)
    return read_scene_text(read_text_file(p), str(p))


Branch = tuple[KeyPath, str]  # where a union stands, and which of its members an error is from


def _clean_loc(
    loc: tuple[Any, ...], data: Any, final_is_key: bool
) -> tuple[KeyPath, Branch | None]:
    """Drop pydantic's union-member names from an error location, keeping real keys.

    Returns the path and, if a union member's name was dropped, the path of that union's value
    and the member's name (errors from the members of one union are merged by
    :func:`_merge_branches`).
    """
    out: list[str | int] = []
    union_at: Branch | None = None
    node = data
    for i, part in enumerate(loc):
        if isinstance(node, dict) and part in node:
            out.append(part)
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            out.append(part)
            node = node[part]
        elif final_is_key and i == len(loc) - 1 and isinstance(part, str):
            out.append(part)  # a missing or extra key
            node = None
        else:  # a union member such as 'gravity' or 'list[float]': the innermost one counts
            union_at = (tuple(out), str(part))

    return tuple(out), union_at


def _show(value: Any) -> str:
    """A value as the scene file would spell it (``.nan``, ``.inf``), shortened."""
    if isinstance(value, float) and not math.isfinite(value):
        shown = ".nan" if math.isnan(value) else ("-.inf" if value < 0 else ".inf")
    elif value is None:
        shown = "null"
    elif isinstance(value, bool):
        shown = "true" if value else "false"
    else:
        shown = repr(value)
    return shown if len(shown) <= 40 else shown[:37] + "..."


# What a type error expected, in words.
_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "a whole number",
    "int_parsing": "a whole number",
    "int_from_float": "a whole number",
    "list_type": "a list",
    "tuple_type": "a list",
    "dict_type": "a mapping of keys",
    "model_type": "a mapping of keys",
    "model_attributes_type": "a mapping of keys",
    "string_type": "a text string",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "none_required": "nothing (null)",
}


def _is_type_error(kind: str) -> bool:
    return kind in _EXPECTED


def _message(err: dict[str, Any], path: KeyPath, data: Any) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    got = f" (got {_show(err['input'])})" if "input" in err else ""
    if kind == "extra_forbidden":
        return _unknown_key(path, data)
    if kind == "missing":
        return "required key is missing"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        disc = str(ctx.get("discriminator", "type")).strip("'")
        names = _tags_at(path[:-1], disc)
        if kind == "union_tag_not_found":
            listed = f" (one of {', '.join(names)})" if names else ""
            return f"required key is missing{listed}"
        tag = ctx.get("tag")
        if not names:
            names = [t.strip().strip("'") for t in str(ctx.get("expected_tags", "")).split(",")]
        close = difflib.get_close_matches(str(tag), names, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"unknown {disc} {tag!r} (expected one of {', '.join(names)}){hint}"
    if kind in _EXPECTED:
        return f"expected {_EXPECTED[kind]}{got}"
    if kind == "finite_number":
        return f"expected a finite number{got}"
    bounds = {
        "greater_than": ">",
        "greater_than_equal": ">=",
        "less_than": "<",
        "less_than_equal": "<=",
    }
    if kind in bounds:
        limit = next(iter(ctx.values()), "?")
        if isinstance(limit, (int, float)) and not isinstance(limit, bool):
            limit = f"{limit:g}"
        return f"expected a number {bounds[kind]} {limit}{got}"
    if kind == "too_short":
        return f"expected at least {ctx.get('min_length')} item(s), got {ctx.get('actual_length')}"
    if kind == "too_long":
        return f"expected at most {ctx.get('max_length')} item(s), got {ctx.get('actual_length')}"
    if kind == "literal_error":
        return f"expected {ctx.get('expected', 'another value')}{got}"
    msg = str(err["msg"])
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    return msg + got


def describe_error(err: dict[str, Any]) -> str:
    """One pydantic error as this module words it: what was expected and what was given."""
    return _message(err, tuple(err.get("loc", ())), None)


def _merge_branches(
    found: list[tuple[KeyPath, Branch | None, dict[str, Any]]], data: Any
) -> list[tuple[KeyPath, str]]:
    """One message per key: a union's members each report the same mistake differently.

    Where errors come from several members of one union (``k: float | list[float]`` given a
    word), only the member reaching deepest into the value is kept (the one whose shape
    matched); several errors left at one key become one: a constraint error (the value had the
    right type) wins, else the expected types are joined with "or". A tagged union (forces by
    ``type``) has one member per value: its errors are all kept.
    """
    depth: dict[KeyPath, dict[str, int]] = {}
    for path, branch, _ in found:
        if branch is not None:
            members = depth.setdefault(branch[0], {})
            members[branch[1]] = max(members.get(branch[1], 0), len(path))
    keep: dict[KeyPath, set[str]] = {}
    for at, members in depth.items():
        deepest = max(members.values())
        keep[at] = {m for m, d in members.items() if d == deepest}
    by_path: dict[KeyPath, list[dict[str, Any]]] = {}
    for path, branch, err in found:
        if branch is not None and branch[1] not in keep[branch[0]]:
            continue
        by_path.setdefault(path, []).append(err)
    out: list[tuple[KeyPath, str]] = []
    for path, errs in by_path.items():
        constraint = [e for e in errs if not _is_type_error(e["type"])]
        if constraint:
            msgs = list(dict.fromkeys(_message(e, path, data) for e in constraint))
            out.extend((path, m) for m in msgs)
            continue
        expected = list(dict.fromkeys(_EXPECTED[e["type"]] for e in errs))
        got = f" (got {_show(errs[0]['input'])})" if "input" in errs[0] else ""
        out.append((path, f"expected {' or '.join(expected)}{got}"))
    return out


def _node(data: Any, path: KeyPath) -> Any:
    for part in path:
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, list) and isinstance(part, int) and 0 <= part < len(data):
            data = data[part]
        else:
            return None
    return data


def _model_keys(parent: KeyPath, data: Any) -> list[str] | None:
    """The keys the model at ``parent`` accepts, found by walking the Scene model's fields."""
    model = _model_at(Scene, parent, _node(data, ()))
    return list(model.model_fields) if model is not None else None


def _candidates(annotation: Any) -> list[Any]:
    """The alternatives of a field's type: Annotated, unions and Optional unwrapped."""
    origin = get_origin(annotation)
    if origin is Annotated:
        return _candidates(get_args(annotation)[0])
    if origin in (Union, types.UnionType):
        return [c for a in get_args(annotation) for c in _candidates(a)]
    return [annotation]


def _pick(options: list[Any], node: Any) -> Any:
    """The alternative that ``node`` (the data at this place) is meant to be."""
    if isinstance(node, list):
        lists = [o for o in options if get_origin(o) in (list, tuple)]
        return lists[0] if lists else None
    models = [o for o in options if isinstance(o, type) and issubclass(o, BaseModel)]
    if not isinstance(node, dict) or not models:
        return None
    for m in models:  # a discriminated union: a Literal field matching the data's value
        for name, f in m.model_fields.items():
            if get_origin(f.annotation) is Literal and node.get(name) in get_args(f.annotation):
                return m
    scored = [(len(set(node) & set(m.model_fields)), i, m) for i, m in enumerate(models)]
    best = max(scored)
    return best[2] if best[0] > 0 or len(models) == 1 else None


def _model_at(model: type[BaseModel], path: KeyPath, node: Any) -> type[BaseModel] | None:
    """The model class whose keys the mapping at ``path`` (below ``model``) should have."""
    current: Any = model
    for part in path:
        if isinstance(part, int):
            if get_origin(current) not in (list, tuple):
                return None
            args = get_args(current)
            current = args[0] if args else None
        else:
            if not (isinstance(current, type) and issubclass(current, BaseModel)):
                return None
            f = current.model_fields.get(part)
            if f is None:
                return None
            current = f.annotation
        node = node[part] if _has(node, part) else None
        options = _candidates(current)
        current = options[0] if len(options) == 1 else _pick(options, node)
        if current is None:
            return None
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _has(node: Any, part: str | int) -> bool:
    if isinstance(node, dict):
        return part in node
    return isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node)


def _tags_at(parent: KeyPath, discriminator: str) -> list[str]:
    from particlesim.forces import FORCE_PARAMS

    if discriminator == "type" and parent[:1] == ("forces",):
        return list(FORCE_PARAMS)
    return []


def _unknown_key(path: KeyPath, data: Any) -> str:
    key = str(path[-1])
    known = _model_keys(path[:-1], data)
    if known is None:  # fall back to every key used under that name
        parents = [p for p in path[:-1] if isinstance(p, str)]
        known = _KNOWN_KEYS.get(parents[-1] if parents else "", [])
        listed = ""
    else:
        listed = f" (expected one of {', '.join(known)})"
    hint = suggest(key, known)
    return f"unknown key {key!r}{listed}{hint}"


def suggest(word: str, known: list[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``known`` (also for an abbreviation), or ""."""
    close = [k for k in difflib.get_close_matches(word, known, n=1) if k != word]
    if not close and len(word) >= 2:
        close = [k for k in known if k != word and k.startswith(word)][:1]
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
        scene = Scene.model_validate(src.data)
    except ValidationError as exc:
        found = []
        for err in exc.errors():
            kind = err["type"]
            path, union_at = _clean_loc(
                tuple(err["loc"]), src.data, final_is_key=kind in ("missing", "extra_forbidden")
            )
            if kind in ("union_tag_invalid", "union_tag_not_found"):
                path = path + (str((err.get("ctx") or {}).get("discriminator", "type")).strip("'"),)
                union_at = None
            found.append((path, union_at, dict(err)))
        problems = [src.problem(path, msg) for path, msg in _merge_branches(found, src.data)]
        solver = src.data.get("solver")
        if isinstance(solver, str) and not any(p.path[:1] == ("solver",) for p in problems):
            problems += _solver_problems(src, solver)  # all problems at once: also this one
        problems = sorted(dict.fromkeys(problems), key=lambda p: (p.line or 0, p.column or 0))
        raise SceneError(problems) from None
    if isinstance(src.data.get("solver"), str):
        unknown = _solver_problems(src, src.data["solver"])
        if unknown:
            raise SceneError(unknown)
    return scene


def _solver_problems(src: SceneSource, name: str) -> list[Problem]:
    from particlesim.solvers import SOLVERS

    if name in SOLVERS:
        return []
    known = list(SOLVERS)
    return [
        src.problem(
            ("solver",),
            f"unknown solver {name!r} (known: {', '.join(known)}){suggest(name, known)}",
        )
    ]
