"""Colliders: surfaces particles may not cross, applied after each step (post-step effects).

:data:`COLLIDER_PARAMS` maps a scene ``type`` under ``colliders:`` to its parameter model.
"""

from __future__ import annotations

from particlesim.colliders.base import Collider, ColliderParams
from particlesim.colliders.plane import PlaneParams
from particlesim.colliders.sphere import SphereParams

COLLIDER_PARAMS: dict[str, type[ColliderParams]] = {
    "plane": PlaneParams,
    "sphere": SphereParams,
}

__all__ = ["COLLIDER_PARAMS", "Collider", "ColliderParams"]
