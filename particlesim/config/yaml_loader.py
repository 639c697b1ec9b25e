"""A hardened YAML loader that remembers where every key and value stands.

* Safe: only plain YAML types; any explicit tag (``!!python/...``, ``!foo``) is an error.
* YAML 1.2 core-schema scalars: ``1e-3`` is a float (PyYAML's YAML 1.1 resolver reads it as a
  string), ``010`` is ten (not octal eight), ``1:30`` is a string (not sexagesimal 90), and only
  ``true``/``false`` are booleans (``yes``, ``no``, ``on``, ``off`` stay strings).
* Duplicate keys in a mapping are errors.
* Every node's position is kept, so a problem can name the file, line and column.
* Bounded: a text of more than :data:`MAX_TEXT_CHARS` characters, a document that expands (YAML
  aliases, ``*name``, repeat whole subtrees: a "billion laughs") to more than
  :data:`MAX_VALUES` values, or nesting deeper than :data:`MAX_DEPTH` levels is one error, found
  before anything is expanded.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from particlesim.config.errors import KeyPath, Problem, SceneError

MAX_TEXT_CHARS = 16 << 20  # 16 Mi characters: a scene of some 10^5 particles written out
MAX_VALUES = 2_000_000  # keys, values and items after alias expansion
MAX_DEPTH = 100  # nesting levels of mappings and lists (a scene needs fewer than 10)

# YAML 1.2 core schema (no "_" digit separators: ``1_0`` is a string); plain integers are ints
_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+\.[0-9]*)(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9]+[eE][-+]?[0-9]+
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


_INT_12 = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_BOOL_12 = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_REPLACED = {"tag:yaml.org,2002:float", "tag:yaml.org,2002:int", "tag:yaml.org,2002:bool"}
# YAML 1.1 only: timestamps (2024-01-15), merge keys (<<) and the value key (=) are plain
# strings in the YAML 1.2 core schema
_DROPPED = {
    "tag:yaml.org,2002:timestamp",
    "tag:yaml.org,2002:merge",
    "tag:yaml.org,2002:value",
    "tag:yaml.org,2002:yaml",
}


class _Loader(yaml.SafeLoader):
    """SafeLoader with the YAML 1.2 core schema's int, float and bool rules."""


def _construct_int(loader: yaml.SafeLoader, node: yaml.Node) -> int:
    text = str(loader.construct_scalar(node))  # type: ignore[arg-type]
    if text.startswith("0o"):
        return int(text[2:], 8)
    if text.startswith("0x"):
        return int(text[2:], 16)
    return int(text, 10)


def _construct_bool(loader: yaml.SafeLoader, node: yaml.Node) -> bool:
    return str(loader.construct_scalar(node)).lower() == "true"  # type: ignore[arg-type]


# Replace the YAML 1.1 resolvers for numbers and booleans with the YAML 1.2 ones.
_Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag not in _REPLACED | _DROPPED]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.copy().items()
}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", _INT_12, list("-+0123456789"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:bool", _BOOL_12, list("tTfF"))
_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_Loader.add_constructor("tag:yaml.org,2002:bool", _construct_bool)

_STANDARD_TAGS = {
    "tag:yaml.org,2002:str",
    "tag:yaml.org,2002:int",
    "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool",
    "tag:yaml.org,2002:null",
    "tag:yaml.org,2002:map",
    "tag:yaml.org,2002:seq",
}


class Positions:
    """Maps key paths to (line, column), 1-based."""

    def __init__(self) -> None:
        self.key: dict[KeyPath, tuple[int, int]] = {}
        self.value: dict[KeyPath, tuple[int, int]] = {}

    def lookup(self, path: KeyPath) -> tuple[int | None, int | None]:
        """Position of the key at ``path``, or of its nearest ancestor present in the file."""
        p = tuple(path)
        while True:
            if p in self.key:
                return self.key[p]
            if p in self.value:
                return self.value[p]
            if not p:
                return (None, None)
            p = p[:-1]


def _mark(node: yaml.Node) -> tuple[int, int]:
    return (node.start_mark.line + 1, node.start_mark.column + 1)


def _syntax_problem(exc: yaml.YAMLError, text: str, filename: str) -> Problem:
    """One located line for a YAML error (PyYAML's own message spans several lines)."""
    if isinstance(exc, yaml.reader.ReaderError):
        before = text[: exc.position]
        at = exc.position - (before.rfind("\n") + 1) + 1
        msg = f"character #x{exc.character:04x} is not allowed in YAML ({exc.reason})"
        return Problem(filename, before.count("\n") + 1, at, (), msg)
    mark = getattr(exc, "problem_mark", None)
    line = mark.line + 1 if mark is not None else None
    col = mark.column + 1 if mark is not None else None
    msg = getattr(exc, "problem", None) or " ".join(str(exc).split())
    return Problem(filename, line, col, (), f"YAML syntax error: {msg}")


def too_big_problem(filename: str, chars: int | None) -> Problem:
    """The file (``chars`` characters; None: read only up to the limit) is too big."""
    has = f" (it has {chars} characters)" if chars is not None else ""
    return Problem(
        filename,
        None,
        None,
        (),
        f"the file is larger than the limit of {MAX_TEXT_CHARS >> 20} Mi characters{has}; "
        "generate large particle sets with a generate: block",
    )


def _too_deep(filename: str, node: yaml.Node | None) -> Problem:
    line, col = _mark(node) if node is not None else (None, None)
    return Problem(filename, line, col, (), f"nesting deeper than {MAX_DEPTH} levels")


def _check_bounds(root: yaml.Node, filename: str) -> None:
    """Refuse a document nested deeper than MAX_DEPTH or expanding to more than MAX_VALUES
    values; the graph of nodes (aliases share nodes) is walked once, without expanding it."""
    size: dict[int, int] = {}  # id(node) -> values in its expansion (itself included)
    stack: list[tuple[yaml.Node, int, bool]] = [(root, 0, False)]
    on_path: set[int] = set()
    while stack:
        node, depth, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in _children(node))
            if size[key] > MAX_VALUES:
                line, col = _mark(node)
                raise SceneError(
                    [
                        Problem(
                            filename,
                            line,
                            col,
                            (),
                            f"the document expands to more than {MAX_VALUES} values (YAML "
                            "aliases repeat what they name; refusing to expand it)",
                        )
                    ]
                )
            continue
        if key in size:
            continue
        if depth > MAX_DEPTH:
            raise SceneError([_too_deep(filename, node)])
        if key in on_path:  # a recursive alias (PyYAML refuses these; be safe anyway)
            raise SceneError([_too_deep(filename, node)])
        on_path.add(key)
        stack.append((node, depth, True))
        for child in _children(node):
            if id(child) not in size:
                stack.append((child, depth + 1, False))


def check_plain_bounds(data: Any, filename: str) -> None:
    """The same bounds for plain data read otherwise (the JSON scene stored in a trajectory)."""
    count = 0
    stack: list[tuple[Any, int]] = [(data, 0)]
    while stack:
        value, depth = stack.pop()
        count += 1
        if depth > MAX_DEPTH:
            raise SceneError([_too_deep(filename, None)])
        if count > MAX_VALUES:
            raise SceneError([Problem(filename, None, None, (), f"more than {MAX_VALUES} values")])
        if isinstance(value, dict):
            stack.extend((v, depth + 1) for v in value.values())
        elif isinstance(value, list):
            stack.extend((v, depth + 1) for v in value)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def load_yaml(text: str, filename: str) -> tuple[Any, Positions]:
    """Parse ``text``; returns the plain data and the positions of its keys and values.

    Raises :class:`SceneError` for syntax errors, tags and duplicate keys (all found at once).
    """
    pos = Positions()
    problems: list[Problem] = []
    if len(text) > MAX_TEXT_CHARS:
        raise SceneError([too_big_problem(filename, len(text))])
    try:
        loader = _Loader(text)
    except yaml.YAMLError as exc:  # an unreadable character (ReaderError)
        raise SceneError([_syntax_problem(exc, text, filename)]) from None
    try:
        root = loader.get_single_node()
    except yaml.YAMLError as exc:
        raise SceneError([_syntax_problem(exc, text, filename)]) from None
    except RecursionError:  # PyYAML composes nested nodes recursively
        raise SceneError([_too_deep(filename, None)]) from None
    finally:
        loader.dispose()
    if root is None:
        return None, pos
    _check_bounds(root, filename)

    def build(node: yaml.Node, path: KeyPath) -> Any:
        pos.value[path] = _mark(node)
        if node.tag not in _STANDARD_TAGS:
            line, col = _mark(node)
            problems.append(
                Problem(filename, line, col, path, f"YAML tag {node.tag!r} is not allowed")
            )
            return None
        if isinstance(node, yaml.MappingNode):
            out: dict[Any, Any] = {}
            for knode, vnode in node.value:
                key = (
                    build(knode, path + ("<key>",))
                    if not isinstance(knode, yaml.ScalarNode)
                    else scalar(knode, path + ("<key>",))
                )
                if not isinstance(key, str):
                    line, col = _mark(knode)
                    problems.append(
                        Problem(filename, line, col, path, f"key {key!r} must be a string")
                    )
                    continue
                kpath = path + (key,)
                if key in out:
                    line, col = _mark(knode)
                    first = pos.key[kpath][0]
                    problems.append(
                        Problem(
                            filename,
                            line,
                            col,
                            kpath,
                            f"duplicate key (first given on line {first})",
                        )
                    )
                    continue
                pos.key[kpath] = _mark(knode)
                out[key] = build(vnode, kpath)
            return out
        if isinstance(node, yaml.SequenceNode):
            return [build(item, path + (i,)) for i, item in enumerate(node.value)]
        return scalar(node, path)

    def scalar(node: yaml.Node, path: KeyPath) -> Any:
        try:
            return loader.construct_object(node)
        except (ValueError, TypeError, yaml.YAMLError):  # e.g. ``!!int abc``
            line, col = _mark(node)
            kind = node.tag.rsplit(":", 1)[-1]
            problems.append(
                Problem(filename, line, col, path, f"{node.value!r} is not a valid {kind}")
            )
            return None

    data = build(root, ())
    if problems:
        raise SceneError(problems)
    return data, pos
