"""References against which runs are judged: closed forms and a numerical fallback.

:data:`REFERENCE_PARAMS` maps a scene's ``reference: {type: ...}`` to its keys
(:mod:`particlesim.references.params`, all that validating a scene loads); :data:`REFERENCES` to
its class, imported from ``particlesim/references/<type>.py`` on first use. Each class checks
that it fits the scene (:meth:`Reference.applicable`) before it is used.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING

from particlesim.plugin import model_in
from particlesim.references.base import (
    InitialValueProblem,
    Mismatch,
    Reference,
    ReferenceParams,
)
from particlesim.references.params import REFERENCE_PARAMS, NumericalParams

if TYPE_CHECKING:
    from particlesim.build import Setup


class _Implementations(Mapping[str, type[Reference]]):
    """Scene ``type`` -> its :class:`Reference` class, the one defined in
    ``particlesim/references/<type>.py``, imported on first use (validating a scene needs only
    :data:`REFERENCE_PARAMS`)."""

    def __getitem__(self, name: str) -> type[Reference]:
        if name not in REFERENCE_PARAMS:
            raise KeyError(name)
        cls = model_in(f"{__name__}.{name}", Reference)  # type: ignore[type-abstract]
        if cls.params_model is not REFERENCE_PARAMS[name]:
            raise TypeError(f"{cls.__qualname__}.params_model is not {name}'s scene keys")
        return cls

    def __iter__(self) -> Iterator[str]:
        return iter(REFERENCE_PARAMS)

    def __len__(self) -> int:
        return len(REFERENCE_PARAMS)


REFERENCES: Mapping[str, type[Reference]] = _Implementations()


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
    if isinstance(chosen, NumericalParams):
        from particlesim.references.numerical import NumericalReference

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
