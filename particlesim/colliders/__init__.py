"""Colliders: surfaces particles may not cross, applied after each step (post-step effects).

:data:`COLLIDER_PARAMS` maps a scene ``type`` under ``colliders:`` to its parameter model. Each
collider is registered by one line below, naming its module (:mod:`particlesim.plugin`).
"""

from __future__ import annotations

from particlesim.colliders.base import Collider, ColliderParams
from particlesim.plugin import register_model

COLLIDER_PARAMS: dict[str, type[ColliderParams]] = {}


def register(module: str) -> type[ColliderParams]:
    """Register the collider that ``module`` (a dotted module name) states; returns its model."""
    return register_model(COLLIDER_PARAMS, ColliderParams, module)


register("particlesim.colliders.plane")
register("particlesim.colliders.sphere")

__all__ = ["COLLIDER_PARAMS", "Collider", "ColliderParams", "register"]
