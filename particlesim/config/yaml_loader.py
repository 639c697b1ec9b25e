"""A hardened YAML loader that remembers where every key and value stands.

* Safe: only plain YAML types; any explicit tag (``!!python/...``, ``!foo``) is an error.
* YAML 1.2 numbers: ``1e-3`` is a float (PyYAML's YAML 1.1 resolver reads it as a string).
* Duplicate keys in a mapping are errors.
* Every node's position is kept, so a problem can name the file, line and column.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from particlesim.config.errors import KeyPath, Problem, SceneError

_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Loader(yaml.SafeLoader):
    """SafeLoader with the YAML 1.2 float rule."""


# Replace the float resolver with one that also accepts exponents without a dot.
_Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.copy().items()
}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))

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


def load_yaml(text: str, filename: str) -> tuple[Any, Positions]:
    """Parse ``text``; returns the plain data and the positions of its keys and values.

    Raises :class:`SceneError` for syntax errors, tags and duplicate keys (all found at once).
    """
    pos = Positions()
    problems: list[Problem] = []
    try:
        loader = _Loader(text)
    except yaml.reader.ReaderError as exc:  # a control character: the reader refuses the text
        at = int(exc.position)
        row, column = text.count("\n", 0, at) + 1, at - text.rfind("\n", 0, at)
        msg = f"YAML syntax error: character #x{exc.character:04x} is not allowed ({exc.reason})"
        raise SceneError([Problem(filename, row, column, (), msg)]) from None
    try:
        root = loader.get_single_node()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        col = mark.column + 1 if mark is not None else None
        msg = getattr(exc, "problem", None) or str(exc)
        raise SceneError([Problem(filename, line, col, (), f"YAML syntax error: {msg}")]) from None
    finally:
        loader.dispose()
    if root is None:
        return None, pos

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
                    else (loader.construct_object(knode))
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
        return loader.construct_object(node)

    data = build(root, ())
    if problems:
        raise SceneError(problems)
    return data, pos
