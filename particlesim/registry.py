"""Every registry in one place, and the example scene their entries are exercised in.

The registries themselves live beside what they register: :data:`FORCE_PARAMS`
(``forces/__init__.py``), :data:`COLLIDER_PARAMS` (``colliders/__init__.py``), :data:`SOLVERS`
(``solvers/__init__.py``) and :data:`REFERENCE_PARAMS` (``references/__init__.py``). Whatever
walks "all forces" or "all solvers" — the README tables (:mod:`particlesim.readme_tables`), the
tests, the fuzzers, ``explain``, ``animate``, the profiler — reads them from there, so an effect
or solver is covered the moment its registration line exists.

Every force and collider declares an ``example`` entry that is valid in
:data:`EXAMPLE_SCENE`: three particles in 2-D at (0, 0), (1, 0), (0, 1), moving, of masses 1, 2,
3 and charges +1, -1, +1, in a group ``pair`` of particles 0 and 1.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Sequence
from typing import Any

from particlesim.colliders import COLLIDER_PARAMS
from particlesim.forces import FORCE_PARAMS
from particlesim.references import REFERENCE_PARAMS
from particlesim.solvers import SOLVERS

EXAMPLE_SCENE: dict[str, Any] = {
    "name": "example",
    "duration": 0.05,
    "h": 0.005,
    "solver": "rk4",
    "particles": [
        {"position": [0.0, 0.0], "velocity": [0.3, 0.1], "mass": 1.0, "charge": 1.0},
        {"position": [1.0, 0.0], "velocity": [0.0, -0.2], "mass": 2.0, "charge": -1.0},
        {"position": [0.0, 1.0], "velocity": [-0.1, 0.0], "mass": 3.0, "charge": 1.0},
    ],
    "groups": {"pair": [0, 1]},
    "forces": [],
    "colliders": [],
}


def effects() -> Iterator[tuple[str, str, Any]]:
    """Every registered effect: ``(section, type, parameter model)``, section ``forces`` or
    ``colliders`` (the scene key it is listed under)."""
    for name, model in FORCE_PARAMS.items():
        yield "forces", name, model
    for name, cmodel in COLLIDER_PARAMS.items():
        yield "colliders", name, cmodel


def example_scene(
    forces: Sequence[dict[str, Any]] = (),
    colliders: Sequence[dict[str, Any]] = (),
    **keys: Any,
) -> dict[str, Any]:
    """:data:`EXAMPLE_SCENE` (a fresh copy) listing ``forces`` and ``colliders``, with any
    other top-level ``keys`` (``solver``, ``h``, ...) replaced."""
    scene = copy.deepcopy(EXAMPLE_SCENE)
    scene["forces"] = [dict(f) for f in forces]
    scene["colliders"] = [dict(c) for c in colliders]
    scene.update(copy.deepcopy(keys))
    return scene


def example_of(section: str, name: str) -> dict[str, Any]:
    """The example scene with the one effect ``name`` of ``section`` in it (its ``example``)."""
    registry: dict[str, Any] = FORCE_PARAMS if section == "forces" else COLLIDER_PARAMS
    entry = registry[name].example
    if not entry:
        raise LookupError(f"{section} type {name!r} declares no example entry")
    return example_scene(**{section: [entry]})


__all__ = [
    "COLLIDER_PARAMS",
    "EXAMPLE_SCENE",
    "FORCE_PARAMS",
    "REFERENCE_PARAMS",
    "SOLVERS",
    "effects",
    "example_of",
    "example_scene",
]
