"""Force terms: one physical law per module, collected in :data:`FORCE_PARAMS`."""

from __future__ import annotations

from particlesim.forces.anchor import AnchorParams
from particlesim.forces.base import BuildContext, Force, ForceParams
from particlesim.forces.coulomb import CoulombParams
from particlesim.forces.drag import DragParams
from particlesim.forces.gravity import GravityParams
from particlesim.forces.nbody import NBodyParams
from particlesim.forces.quadratic_drag import QuadraticDragParams
from particlesim.forces.spring import SpringParams
from particlesim.forces.vortex import VortexParams
from particlesim.forces.wind import WindParams

# Registry: scene ``type`` -> its parameter model (whose ``build`` makes the force).
FORCE_PARAMS: dict[str, type[ForceParams]] = {
    "gravity": GravityParams,
    "drag": DragParams,
    "spring": SpringParams,
    "anchor": AnchorParams,
    "nbody": NBodyParams,
    "quadratic_drag": QuadraticDragParams,
    "wind": WindParams,
    "vortex": VortexParams,
    "coulomb": CoulombParams,
}

__all__ = ["FORCE_PARAMS", "BuildContext", "Force", "ForceParams"]
