"""The scene keys of every reference type (``reference: {type: ..., ...}``), apart from the
implementations: validating a scene loads this module, and a reference's module (the closed
form, the numerical run) is imported only when a reference is made
(:data:`particlesim.references.REFERENCES` imports ``particlesim.references.<type>`` on first use).
"""

from __future__ import annotations

from typing import Literal

from pydantic import PositiveInt, field_validator

from particlesim.references.base import ReferenceParams


class KeplerParams(ReferenceParams):
    """``reference: {type: kepler}``: two bodies under their mutual, unsoftened gravity only."""

    type: Literal["kepler"]


class ProjectileParams(ReferenceParams):
    """``reference: {type: projectile}``: uniform gravity and (optionally) linear drag only."""

    type: Literal["projectile"]


class HarmonicParams(ReferenceParams):
    """``reference: {type: harmonic}``: anchors with rest length 0 (damped or not) only."""

    type: Literal["harmonic"]


class NumericalParams(ReferenceParams):
    """``reference: {type: numerical, solver: rk4, refine: 4}`` (both keys optional)."""

    type: Literal["numerical"]
    solver: str | None = None
    refine: PositiveInt = 4

    @field_validator("refine")
    @classmethod
    def _power_of_two(cls, value: int) -> int:
        if value < 2 or value & (value - 1):
            raise ValueError("refine must be a power of two >= 2 (2, 4, 8, ...)")
        return value


# scene ``type`` -> its keys; the implementation of type NAME is the one Reference subclass of
# particlesim/references/NAME.py
REFERENCE_PARAMS: dict[str, type[ReferenceParams]] = {
    "kepler": KeplerParams,
    "projectile": ProjectileParams,
    "harmonic": HarmonicParams,
    "numerical": NumericalParams,
}
