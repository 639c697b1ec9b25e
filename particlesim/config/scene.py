"""The scene model: what a scene file may say, validated (strings become objects here)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    PositiveFloat,
    PositiveInt,
    Tag,
)

from particlesim.colliders import COLLIDER_PARAMS
from particlesim.config.names import Name
from particlesim.config.strict import StrictModel
from particlesim.forces import FORCE_PARAMS
from particlesim.plugin import freeze
from particlesim.references import REFERENCE_PARAMS

Vector = list[float]


class _Strict(StrictModel):
    """Unknown keys, ``.nan``/``.inf`` and ``true``/``false`` for numbers are errors."""


GroupNames = str | list[str] | None  # the groups (under ``groups:``) a particle entry joins


class ParticleSpec(_Strict):
    """One particle: ``{position: [x, y], velocity: [vx, vy], mass: 1, charge: 0, group: g}``."""

    position: Vector = Field(min_length=1, max_length=3)
    velocity: Vector | None = None
    mass: PositiveFloat = 1.0
    charge: float = 0.0
    group: GroupNames = None
    # pinned: the particle never moves (inverse mass 0, velocity 0); its mass still attracts
    fixed: bool = False


class Uniform(_Strict):
    """Uniform in the box [low, high] per coordinate."""

    distribution: Literal["uniform"]
    low: Vector
    high: Vector


class Normal(_Strict):
    """Normal with per-coordinate mean and standard deviation (a number or a vector)."""

    distribution: Literal["normal"]
    mean: Vector
    std: float | Vector


class Ball(_Strict):
    """Uniform inside a ball (disc in 2-D, segment in 1-D) of ``radius`` about ``center``."""

    distribution: Literal["ball"]
    center: Vector
    radius: PositiveFloat


Distribution = Annotated[Uniform | Normal | Ball, Field(discriminator="distribution")]


def _list_or_dict(value: Any) -> str:
    # Called on raw input when validating and on model instances when serializing.
    return "dict" if isinstance(value, (dict, BaseModel)) else "list"


# A fixed vector, or a distribution mapping; the callable discriminator keeps errors specific.
VectorOrDistribution = Annotated[
    Annotated[Vector, Tag("list")] | Annotated[Distribution, Tag("dict")],
    Discriminator(_list_or_dict),
]


class UniformScalar(_Strict):
    distribution: Literal["uniform"]
    low: PositiveFloat
    high: PositiveFloat


class GenerateSpec(_Strict):
    """Particles drawn from a seeded random generator (numpy's PCG64)."""

    count: PositiveInt
    seed: int = Field(0, ge=0)
    position: VectorOrDistribution
    velocity: VectorOrDistribution | None = None
    mass: Annotated[
        Annotated[PositiveFloat, Tag("list")] | Annotated[UniformScalar, Tag("dict")],
        Discriminator(_list_or_dict),
    ] = 1.0
    charge: float = 0.0
    group: GroupNames = None
    fixed: bool = False  # every particle of the block pinned


class GenerateBlock(_Strict):
    generate: GenerateSpec


class LatticeSpec(_Strict):
    """Particles on a regular grid (a chain or a cloth); see :mod:`particlesim.lattice`.

    ``shape``: particles along each lattice axis ([n0] or [n0, n1]); ``origin``: the position of
    lattice index [0, 0]; ``span``: one vector per axis, from the first to the last particle
    along it. Lattice index [a, b] is particle ``first + a * n1 + b``. The lattice's particles
    form a group named ``name``, which spring ``topology:`` refers to. ``mass`` is per particle,
    ``total_mass`` the whole lattice's (split evenly); give at most one. ``fixed``: lattice indices
    of pinned particles (negative ones count from the end: [0, -1] is the last of row 0).
    """

    name: str = Field(min_length=1)
    shape: list[PositiveInt] = Field(min_length=1, max_length=2)
    origin: Vector = Field(min_length=1, max_length=3)
    span: list[Vector] = Field(min_length=1, max_length=2)
    velocity: Vector | None = None
    mass: PositiveFloat | None = None
    total_mass: PositiveFloat | None = None
    charge: float = 0.0
    group: GroupNames = None
    fixed: list[list[int]] = Field(default_factory=list)

    @property
    def count(self) -> int:
        n = 1
        for s in self.shape:
            n *= s
        return n


class LatticeBlock(_Strict):
    lattice: LatticeSpec


def entry_count(entry: Any) -> int:
    """Number of particles a ``particles:`` entry stands for."""
    if isinstance(entry, GenerateBlock):
        return int(entry.generate.count)
    if isinstance(entry, LatticeBlock):
        return entry.lattice.count
    return 1


class OutputSpec(_Strict):
    """``every``: record every N-th step (the first and final states are always recorded).

    ``flush_frames`` / ``flush_seconds``: write buffered frames to disk after that many frames
    (default: as many as fit in 32 MB, at most 1024) or that many seconds, whichever comes
    first; a killed run loses at most what was not flushed.
    """

    every: PositiveInt = 1
    flush_frames: PositiveInt | None = None
    flush_seconds: PositiveFloat = 10.0


class SolverSpec(BaseModel):
    """``solver: {name: rk45, rtol: 1.0e-9, atol: 1.0e-12}``: a solver with its options.

    The options are checked against the named solver's own option model when the scene is
    built (unknown or invalid options are located scene errors).
    """

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)

    name: str

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


def _solver_kind(value: Any) -> str:
    return "spec" if isinstance(value, (dict, SolverSpec)) else "name"


SolverEntry = Annotated[
    Annotated[str, Tag("name")] | Annotated[SolverSpec, Tag("spec")],
    Discriminator(_solver_kind),
]


def _tagged_union(registry: dict[str, Any]) -> Any:
    """One scene entry of a registry (forces, colliders, references): the union of its
    parameter models, told apart by their ``type`` key."""
    models = tuple(registry.values())
    union: Any = models[0]
    for m in models[1:]:
        union = union | m
    return Annotated[union, Field(discriminator="type")]


def _particle_kind(value: Any) -> str:
    if isinstance(value, GenerateBlock) or (isinstance(value, dict) and "generate" in value):
        return "generate"
    if isinstance(value, LatticeBlock) or (isinstance(value, dict) and "lattice" in value):
        return "lattice"
    return "particle"


ParticleEntry = Annotated[
    Annotated[ParticleSpec, Tag("particle")]
    | Annotated[GenerateBlock, Tag("generate")]
    | Annotated[LatticeBlock, Tag("lattice")],
    Discriminator(_particle_kind),
]


class Scene(_Strict):
    """A whole scene file."""

    name: Name | None = None  # a folder name: no path, see config/names.py
    description: str | None = None
    duration: PositiveFloat
    h: PositiveFloat
    solver: SolverEntry = "rk4"
    particles: list[ParticleEntry] = Field(min_length=1)
    forces: list[_tagged_union(FORCE_PARAMS)] = Field(default_factory=list)  # type: ignore[valid-type]
    colliders: list[_tagged_union(COLLIDER_PARAMS)] = Field(default_factory=list)  # type: ignore[valid-type]
    # name -> particle indices; particle entries may also join groups with ``group:``
    groups: dict[str, list[int]] = Field(default_factory=dict)
    output: OutputSpec = OutputSpec()
    # what `particlesim convergence` judges runs against (kepler, projectile, harmonic, numerical)
    reference: _tagged_union(REFERENCE_PARAMS) | None = None  # type: ignore[valid-type]

    @property
    def dimension(self) -> int:
        """Coordinates per position (1, 2 or 3 once built), read from the first particle entry
        (a fixed position, or a distribution's low / mean / center); the build checks that
        every entry agrees."""
        entry = self.particles[0]
        if isinstance(entry, ParticleSpec):
            return len(entry.position)
        if isinstance(entry, LatticeBlock):
            return len(entry.lattice.origin)
        pos = entry.generate.position
        if isinstance(pos, list):
            return len(pos)
        if isinstance(pos, Uniform):
            return len(pos.low)
        if isinstance(pos, Normal):
            return len(pos.mean)
        return len(pos.center)

    @property
    def particle_count(self) -> int:
        """Particles the scene describes: single entries and generated blocks, before any is
        drawn."""
        return sum(entry_count(e) for e in self.particles)

    @property
    def solver_name(self) -> str:
        return self.solver if isinstance(self.solver, str) else self.solver.name

    @property
    def solver_options(self) -> dict[str, Any]:
        """The options given in a ``solver:`` mapping (empty for a plain name)."""
        return {} if isinstance(self.solver, str) else self.solver.options


# the entry types above are built: a force or collider registered from now on would be unknown
# to scene files, so the registries refuse it (particlesim.plugin)
freeze(FORCE_PARAMS, __name__)
freeze(COLLIDER_PARAMS, __name__)

__all__ = [
    "GenerateBlock",
    "GenerateSpec",
    "LatticeBlock",
    "LatticeSpec",
    "OutputSpec",
    "ParticleSpec",
    "Scene",
    "SolverSpec",
    "entry_count",
]
