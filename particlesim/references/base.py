"""The reference contract: the exact (or a much more accurate) state of a scene at given times.

A reference type has a pydantic ``Params`` model (its keys under the scene's ``reference:``,
``type`` the discriminator) and a :class:`Reference` class. A reference takes no Setup, only
what it reads: an :class:`InitialValueProblem` (the scene's validated force entries, the built
System, the initial State, the duration). ``Reference.applicable(problem, params)`` lists why
the scene does not match the closed form (empty when it does); ``make_reference`` turns those
reasons into a :class:`~particlesim.config.errors.SceneError` located in the file.

States are returned in the engine's layout, a series ``(times, 2, d, n)`` of packed states
(positions in m, velocities in m/s; build them with :func:`particlesim.state.pack_rows` and
take them apart with its accessors).
"""

from __future__ import annotations

import builtins
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from particlesim.config.errors import KeyPath
from particlesim.config.strict import StrictModel
from particlesim.state import FloatArray, State

if TYPE_CHECKING:
    from particlesim.system import System

# (key path in the scene, message): why a reference does not fit a scene
Mismatch = tuple[KeyPath, str]


class ReferenceParams(StrictModel):
    """Base of every reference's scene keys (``reference: {type: ..., ...}``; unknown keys,
    ``.nan``/``.inf`` and ``true``/``false`` for numbers are errors)."""

    type: str


@dataclass(frozen=True)
class InitialValueProblem:
    """What a reference reads of a scene: its validated ``forces:`` entries (parameter models,
    for the applicability checks and their key paths), the built ``system`` (the forces with
    selections resolved), the initial ``state`` and the ``duration`` (s)."""

    forces: Sequence[Any]
    system: System
    state: State
    duration: float

    @classmethod
    def of(cls, setup: Any) -> InitialValueProblem:
        """The problem of a built scene (anything with ``scene.forces``, ``system``, ``state``
        and ``duration``, such as :class:`particlesim.build.Setup`)."""
        return cls(list(setup.scene.forces), setup.system, setup.state, float(setup.duration))


class Reference(ABC):
    """The state of one scene at any requested time."""

    type: ClassVar[str]
    analytic: ClassVar[bool] = True
    params_model: ClassVar[builtins.type[ReferenceParams]]

    def __init__(self, problem: InitialValueProblem, params: ReferenceParams):
        self.problem = problem
        self.params = params
        self.t0 = float(problem.state.t)

    @classmethod
    def applicable(cls, problem: InitialValueProblem, params: ReferenceParams) -> list[Mismatch]:
        """Reasons this reference (with ``params``) cannot describe ``problem`` (empty: it
        can)."""
        problems: list[Mismatch] = []
        if problem.system.post_step:
            problems.append(
                (
                    ("reference", "type"),
                    f"the {cls.type} reference has no post-step effects (colliders), "
                    "but the scene has some",
                )
            )
        return problems

    @abstractmethod
    def states(self, times: FloatArray) -> FloatArray:
        """States at ``times`` (k,) in s: shape (k, 2, d, n)."""

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary for reports."""
        return {"type": self.type, "analytic": self.analytic, "description": self.description()}

    def description(self) -> str:
        return self.type


def as_times(times: FloatArray | float) -> FloatArray:
    return np.atleast_1d(np.asarray(times, dtype=np.float64))
