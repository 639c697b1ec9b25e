"""Compiled twins of the plain law functions, as the generated kernel modules bind them.

:func:`compiled_law` is ``numba.njit`` of the very function in an effect's file (``Force.law()``,
``Collider.law()``, see :mod:`particlesim.laws`), its helpers compiled the same way;
:func:`law_sources` names the files those functions come from (the kernel cache hashes them).
The step-size controller of the adaptive loop (:data:`CONTROL`) is bound the same way in every
generated module.

Nothing in this file imports numba at import time; :func:`compiled_law` does.
"""

from __future__ import annotations

import importlib
import inspect
import types
from collections.abc import Callable
from typing import Any

# the adaptive loop's step-size controller (solvers/step_control.py), bound compiled in every module
CONTROL = "particlesim.solvers.step_control"
CONTROL_FUNCTIONS = (
    "accepted_factor",
    "lands_on_end",
    "rejected_factor",
    "remembered_error",
    "step_floor",
)


# -- compiling a law and its helpers ---------------------------------------------------------
_COMPILED: dict[tuple[str, str, bool], Any] = {}


def compiled_law(module: str, name: str, inline: bool = False) -> Any:
    """``numba.njit`` of the plain function ``module.name``, whose globals are rebound so that
    every plain Python function it calls is compiled the same way. ``inline``: numba's
    IR-level ``inline="always"``, for the pair laws' rows: LLVM does not inline a law across
    numba's module boundary, and a call per receiver row doubles the cost of a small n-body
    scene (3 bodies, rk4: 1.11 against 0.60 us a step); the other laws are called once per
    particle and stage, where a call costs nothing measurable, and inlining them (the
    colliders' responses at every site) multiplied a scene's first compile by up to 6."""
    key = (module, name, inline)
    if key in _COMPILED:
        return _COMPILED[key]
    fn = getattr(importlib.import_module(module), name)
    out = _jit(fn, {}, inline)
    _COMPILED[key] = out
    return out


def _jit(fn: types.FunctionType, seen: dict[int, Any], inline: bool) -> Any:
    from numba import njit

    if id(fn) in seen:
        return seen[id(fn)]
    glb = dict(fn.__globals__)
    for name in _referenced(fn):
        obj = glb.get(name)
        if isinstance(obj, types.FunctionType):
            glb[name] = _jit(obj, seen, inline)
    clone = types.FunctionType(fn.__code__, glb, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__qualname__ = fn.__qualname__
    clone.__module__ = fn.__module__
    options: dict[str, Any] = {"inline": "always"} if inline else {}
    out = njit(error_model="numpy", **options)(clone)
    seen[id(fn)] = out
    return out


def _referenced(fn: types.FunctionType) -> set[str]:
    names: set[str] = set()
    stack = [fn.__code__]
    while stack:
        code = stack.pop()
        names.update(code.co_names)
        stack.extend(c for c in code.co_consts if isinstance(c, types.CodeType))
    return names


def law_sources(functions: list[Callable[..., Any]]) -> list[str]:
    """The source files of the given law functions and of every plain function they reach."""
    files: set[str] = set()
    seen: set[int] = set()
    stack = list(functions)
    while stack:
        fn = stack.pop()
        if id(fn) in seen or not isinstance(fn, types.FunctionType):
            continue
        seen.add(id(fn))
        src = inspect.getsourcefile(fn)
        if src:
            files.add(src)
        for name in _referenced(fn):
            obj = fn.__globals__.get(name)
            if isinstance(obj, types.FunctionType):
                stack.append(obj)
    return sorted(files)
