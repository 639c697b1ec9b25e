"""References against which runs are judged: closed forms and a numerical fallback.

:data:`REFERENCES` maps a scene's ``reference: {type: ...}`` to its class; each class checks
that it fits the scene (:meth:`Reference.applicable`) before it is used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from particlesim.references.base import (
    InitialValueProblem,
    Mismatch,
    Reference,
    ReferenceParams,
)
from particlesim.references.harmonic import HarmonicReference
from particlesim.references.kepler import KeplerReference
from particlesim.references.numerical import NumericalParams, NumericalReference
from particlesim.references.projectile import ProjectileReference

if TYPE_CHECKING:
    from particlesim.build import Setup

REFERENCES: dict[str, type[Reference]] = {
    "kepler": KeplerReference,
    "projectile": ProjectileReference,
    "harmonic": HarmonicReference,
    "numerical": NumericalReference,
}

# Scene keys of each reference type (the scene model's discriminated union).
REFERENCE_PARAMS: dict[str, type[ReferenceParams]] = {
    name: cls.params_model for name, cls in REFERENCES.items()
}


def make_reference(
    setup: Setup, params: ReferenceParams | None = None, *, finest_h: float
) -> Reference:
    """The reference for ``setup``: ``params``, else the scene's ``reference:``, else numerical.

    Raises :class:`~particlesim.config.errors.SceneError`, located in the scene file, when the
    reference does not fit the scene. ``finest_h`` is the smallest step that will be judged.
    The reference itself gets only the scene's :class:`InitialValueProblem`.
    """
    from particlesim.config.errors import SceneError

    chosen: ReferenceParams = (
        params if params is not None else setup.scene.reference or NumericalParams(type="numerical")
    )
    problem = InitialValueProblem.of(setup)
    cls = REFERENCES[chosen.type]
    if isinstance(chosen, NumericalParams) and setup.scene.reference is not chosen:
        # an override: check the solver it names, not the scene's
        from particlesim.references.numerical import reference_solver

        found = reference_solver(problem, chosen.solver)
        mismatches: list[Mismatch] = [] if not isinstance(found, str) else [(("reference",), found)]
    else:
        mismatches = cls.applicable(problem, chosen)
    if mismatches:
        raise SceneError([setup.source.problem(path, msg) for path, msg in mismatches])
    if cls is NumericalReference:
        return NumericalReference(problem, chosen, finest_h)
    return cls(problem, chosen)


__all__ = [
    "REFERENCES",
    "REFERENCE_PARAMS",
    "InitialValueProblem",
    "Reference",
    "ReferenceParams",
    "make_reference",
]
