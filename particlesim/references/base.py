"""The reference contract: the exact (or a much more accurate) state of a scene at given times.

A reference type has a pydantic ``Params`` model (its keys under the scene's ``reference:``,
``type`` the discriminator) and a :class:`Reference` class. ``Reference.applicable(setup)``
lists why the scene does not match the closed form (empty when it does); ``make_reference``
turns those reasons into a :class:`~particlesim.config.errors.SceneError` located in the file.

States are returned in the engine's layout, a series ``(times, 2, d, n)`` of packed states
(positions in m, velocities in m/s; build them with :func:`particlesim.state.pack_rows` and
take them apart with its accessors).
"""

from __future__ import annotations

import builtins
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from particlesim.config.errors import KeyPath
from particlesim.config.strict import StrictModel
from particlesim.state import FloatArray

if TYPE_CHECKING:
    from particlesim.build import Setup

# (key path in the scene, message): why a reference does not fit a scene
Mismatch = tuple[KeyPath, str]


class ReferenceParams(StrictModel):
    """Base of every reference's scene keys (``reference: {type: ..., ...}``; unknown keys,
    ``.nan``/``.inf`` and ``true``/``false`` for numbers are errors)."""

    type: str


class Reference(ABC):
    """The state of one scene at any requested time."""

    type: ClassVar[str]
    analytic: ClassVar[bool] = True
    params_model: ClassVar[builtins.type[ReferenceParams]]

    def __init__(self, setup: Setup, params: ReferenceParams):
        self.setup = setup
        self.params = params
        self.t0 = float(setup.state.t)

    @classmethod
    def applicable(cls, setup: Setup) -> list[Mismatch]:
        """Reasons this reference cannot describe ``setup`` (empty: it can)."""
        problems: list[Mismatch] = []
        if setup.system.post_step:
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


def forces_of(setup: Setup) -> list[tuple[int, Any]]:
    """(index, params) of the scene's forces."""
    return list(enumerate(setup.scene.forces))


def as_times(times: FloatArray | float) -> FloatArray:
    return np.atleast_1d(np.asarray(times, dtype=np.float64))
