"""Enums of the commands' fixed choices (shown in --help, checked by Click, completed).

The names mirror registries whose modules are too heavy to import for every ``--help``
(``particlesim.references`` loads pydantic and numpy, ``particlesim.sweep`` the executors);
tests/test_cli_help.py checks that each enum lists exactly its registry's names.
"""

from __future__ import annotations

from enum import Enum


class ReferenceChoice(str, Enum):
    """``convergence --reference``: :data:`particlesim.references.REFERENCES`."""

    kepler = "kepler"
    projectile = "projectile"
    harmonic = "harmonic"
    numerical = "numerical"


class ExecutorChoice(str, Enum):
    """``sweep --executor``: :data:`particlesim.sweep.executors.EXECUTORS`."""

    local = "local"
    dask = "dask"
