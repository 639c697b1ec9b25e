"""Identity decorators so that :mod:`particlesim.fast.loops` (a template) imports for linting.

The generated modules define the real ``kernel`` / ``kernel_fm`` (numba.njit with the module's
flags) before the template text."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def kernel(fn: Callable[..., Any]) -> Callable[..., Any]:
    return fn


def kernel_fm(fn: Callable[..., Any]) -> Callable[..., Any]:
    return fn
