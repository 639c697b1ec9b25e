"""Force terms: one physical law per module, collected in :data:`FORCE_PARAMS`.

Each force is registered by one line below, naming its module; the module's one
:class:`ForceParams` subclass is entered under its scene ``type`` (:mod:`particlesim.plugin`).
"""

from __future__ import annotations

from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.plugin import register_model

# Registry: scene ``type`` -> its parameter model (whose ``build`` makes the force).
FORCE_PARAMS: dict[str, type[ForceParams]] = {}


def register(module: str) -> type[ForceParams]:
    """Register the force that ``module`` (a dotted module name) states; returns its model."""
    return register_model(FORCE_PARAMS, ForceParams, module)


register("particlesim.forces.gravity")
register("particlesim.forces.drag")
register("particlesim.forces.spring")
register("particlesim.forces.anchor")
register("particlesim.forces.nbody")
register("particlesim.forces.quadratic_drag")
register("particlesim.forces.wind")
register("particlesim.forces.vortex")
register("particlesim.forces.coulomb")

__all__ = ["FORCE_PARAMS", "BuildContext", "Force", "ForceParams", "register"]
