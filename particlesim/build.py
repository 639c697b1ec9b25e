"""Validated scene -> the objects of a run: State, System (listed forces only), solver, plan."""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from particlesim.config.errors import KeyPath, ParamError, Problem, SceneError
from particlesim.config.load import (
    SceneSource,
    describe_error,
    read_scene_file,
    read_scene_text,
    validate_scene,
)
from particlesim.config.overrides import Override
from particlesim.config.overrides import apply as _apply_overrides
from particlesim.config.scene import (
    GenerateBlock,
    GenerateSpec,
    LatticeBlock,
    LatticeSpec,
    ParticleSpec,
    Scene,
    entry_count,
)
from particlesim.drawing import Drawable
from particlesim.forces import BuildContext
from particlesim.implementation import Engine, Implementation, Notify
from particlesim.lattice import Lattice, flat_index
from particlesim.lattice import positions as lattice_positions
from particlesim.output.sizes import TrajectoryLayout, recorded_observables
from particlesim.profile import Profiler
from particlesim.size_limits import check_memory
from particlesim.solvers import SOLVERS, SolverInfo, Stepper
from particlesim.state import FloatArray, State, position_rows, velocity_rows
from particlesim.system import System


@dataclass
class Setup:
    """Everything a run needs, built from a scene and nothing else."""

    name: str
    scene: Scene
    source: SceneSource
    state: State
    system: System
    solver: SolverInfo
    h: float
    duration: float
    every: int
    solver_options: dict[str, Any] = field(default_factory=dict)
    profiler: Profiler | None = None  # set when built with profile=True
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # name -> particle indices
    # what the effects were built from (sizes, masses, initial state, charges, groups)
    context: BuildContext | None = None
    # the implementation asked for (None: PARTICLESIM_ENGINE / PARTICLESIM_THREADS, then the
    # defaults: compiled, every core); see particlesim.implementation
    engine: Engine | None = None
    threads: int | None = None

    @property
    def trajectory_layout(self) -> TrajectoryLayout:
        """What ``trajectory.h5`` holds per frame for this run (:mod:`particlesim.output.sizes`)."""
        return TrajectoryLayout(
            self.state.n,
            self.state.d,
            recorded_observables(
                dissipative=bool(self.system.nonconservative),
                collides=bool(self.system.post_step),
                numerical=self.solver.damps_numerically,
            ),
        )

    def drawables(self) -> list[Drawable]:
        """What ``particlesim animate`` draws besides the particles: each force's and
        collider's own :meth:`drawing` (declared in its file), in scene order."""
        ctx = self.context
        if ctx is None:
            return []
        return [
            d for spec in (*self.scene.forces, *self.scene.colliders) for d in spec.drawing(ctx)
        ]

    def make_stepper(self, notify: Notify | None = None) -> Stepper:
        """A stepper for the whole run, chosen by :func:`particlesim.implementation.make_stepper`
        (see :meth:`choose_stepper` for which implementation it is)."""
        return self.choose_stepper(notify)[0]

    def choose_stepper(self, notify: Notify | None = None) -> tuple[Stepper, Implementation]:
        """A stepper for the whole run and the implementation that steps it."""
        from particlesim.implementation import make_stepper

        return make_stepper(
            self.solver,
            self.system,
            self.state.y,
            self.state.t,
            self.state.t + self.duration,
            self.h,
            self.solver_options,
            engine=self.engine,
            threads=self.threads,
            notify=notify,
        )


def _draw(spec: Any, count: int, d: int, rng: np.random.Generator, path: tuple) -> FloatArray:
    """Values (count, d) from a fixed vector or a distribution."""
    if isinstance(spec, list):
        arr = np.asarray(spec, dtype=np.float64)
        if arr.shape != (d,):
            raise ParamError(path, f"expected {d} numbers, got {len(spec)}")
        return np.tile(arr, (count, 1))
    kind = spec.distribution
    if kind == "uniform":
        lo, hi = np.asarray(spec.low, float), np.asarray(spec.high, float)
        for key, arr in (("low", lo), ("high", hi)):
            if arr.shape != (d,):
                raise ParamError(path + (key,), f"expected {d} numbers, got {len(arr)}")
        if np.any(hi < lo):
            raise ParamError(path + ("high",), "high must not be below low")
        with np.errstate(over="ignore"):
            if not np.all(np.isfinite(hi - lo)):
                raise ParamError(path + ("high",), "the range high - low overflows a float")
        return rng.uniform(lo, hi, size=(count, d))
    if kind == "normal":
        mean = np.asarray(spec.mean, float)
        std = (
            np.broadcast_to(np.asarray(spec.std, float), (d,))
            if np.ndim(spec.std) == 0
            else np.asarray(spec.std, float)
        )
        if mean.shape != (d,):
            raise ParamError(path + ("mean",), f"expected {d} numbers, got {len(mean)}")
        if std.shape != (d,) or np.any(std < 0):
            raise ParamError(path + ("std",), f"expected a non-negative number or {d} of them")
        return rng.normal(mean, std, size=(count, d))
    # ball: direction uniform on the sphere, radius ~ R u^(1/d)
    center = np.asarray(spec.center, float)
    if center.shape != (d,):
        raise ParamError(path + ("center",), f"expected {d} numbers, got {len(center)}")
    direction = rng.normal(size=(count, d))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    r = spec.radius * rng.uniform(size=(count, 1)) ** (1.0 / d)
    return center + r * direction


def build_particles(scene: Scene) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions (n, d), velocities (n, d) and masses (n,) of the scene, in file order."""
    d = scene.dimension
    if not 1 <= d <= 3:
        raise ParamError(
            ("particles", 0, "position"), f"positions must have 1, 2 or 3 coordinates, got {d}"
        )
    xs, vs, ms = [], [], []
    for i, entry in enumerate(scene.particles):
        if isinstance(entry, ParticleSpec):
            if len(entry.position) != d:
                raise ParamError(
                    ("particles", i, "position"),
                    f"expected {d} coordinates like particle 0, got {len(entry.position)}",
                )
            vel = entry.velocity if entry.velocity is not None else [0.0] * d
            if len(vel) != d:
                raise ParamError(
                    ("particles", i, "velocity"), f"expected {d} components, got {len(vel)}"
                )
            if entry.fixed and any(c != 0 for c in vel):
                raise ParamError(
                    ("particles", i, "velocity"),
                    "a fixed particle never moves: its velocity must be zero (or left out)",
                )
            xs.append(np.asarray([entry.position], float))
            vs.append(np.asarray([vel], float))
            ms.append(np.asarray([entry.mass], float))
        elif isinstance(entry, LatticeBlock):
            x, v, m = _lattice_particles(entry.lattice, d, ("particles", i, "lattice"))
            xs.append(x)
            vs.append(v)
            ms.append(m)
        else:
            assert isinstance(entry, GenerateBlock)
            g: GenerateSpec = entry.generate
            rng = np.random.default_rng(g.seed)
            base = ("particles", i, "generate")
            xs.append(_draw(g.position, g.count, d, rng, base + ("position",)))
            if g.velocity is None:
                vs.append(np.zeros((g.count, d)))
            elif g.fixed:
                raise ParamError(
                    base + ("velocity",),
                    "a fixed block never moves: its velocity must be left out",
                )
            else:
                vs.append(_draw(g.velocity, g.count, d, rng, base + ("velocity",)))
            if isinstance(g.mass, float):
                ms.append(np.full(g.count, g.mass))
            else:
                if g.mass.high < g.mass.low:
                    raise ParamError(base + ("mass", "high"), "high must not be below low")
                ms.append(rng.uniform(g.mass.low, g.mass.high, size=g.count))
    return np.concatenate(xs), np.concatenate(vs), np.concatenate(ms)


def _lattice_particles(
    spec: LatticeSpec, d: int, path: tuple
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions (count, d), velocities (count, d) and masses (count,) of a lattice entry;
    its pinned sites start at rest."""
    shape = tuple(spec.shape)
    if len(spec.origin) != d:
        raise ParamError(path + ("origin",), f"expected {d} coordinates, got {len(spec.origin)}")
    if len(spec.span) != len(shape):
        raise ParamError(
            path + ("span",),
            f"expected one vector per lattice axis ({len(shape)}), got {len(spec.span)}",
        )
    for k, vec in enumerate(spec.span):
        if len(vec) != d:
            raise ParamError(path + ("span", k), f"expected {d} components, got {len(vec)}")
    if spec.mass is not None and spec.total_mass is not None:
        raise ParamError(path + ("total_mass",), "give mass (per particle) or total_mass, not both")
    count = spec.count
    x = lattice_positions(shape, np.asarray(spec.origin, float), np.asarray(spec.span, float))
    vel = spec.velocity if spec.velocity is not None else [0.0] * d
    if len(vel) != d:
        raise ParamError(path + ("velocity",), f"expected {d} components, got {len(vel)}")
    v = np.tile(np.asarray(vel, float), (count, 1))
    v[_lattice_fixed(spec, path)] = 0.0
    mass = spec.total_mass / count if spec.total_mass is not None else (spec.mass or 1.0)
    return x, v, np.full(count, float(mass))


def _lattice_fixed(spec: LatticeSpec, path: tuple) -> np.ndarray:
    """Offsets within the lattice of its ``fixed`` sites (int64)."""
    out = []
    for k, site in enumerate(spec.fixed):
        try:
            out.append(flat_index(tuple(spec.shape), tuple(site)))
        except ValueError as exc:
            raise ParamError(path + ("fixed", k), str(exc)) from None
    return np.asarray(out, dtype=np.int64)


def _entry_count(entry: Any) -> int:
    return entry_count(entry)


def build_fixed(scene: Scene) -> np.ndarray:
    """Which particles are pinned, (n,) bool: ``fixed: true`` entries and blocks, and the
    ``fixed:`` sites of lattices."""
    parts = []
    for i, entry in enumerate(scene.particles):
        count = _entry_count(entry)
        if isinstance(entry, LatticeBlock):
            mask = np.zeros(count, dtype=bool)
            mask[_lattice_fixed(entry.lattice, ("particles", i, "lattice"))] = True
            parts.append(mask)
        else:
            pinned = entry.fixed if isinstance(entry, ParticleSpec) else entry.generate.fixed
            parts.append(np.full(count, bool(pinned)))
    return np.concatenate(parts)


def build_lattices(scene: Scene) -> dict[str, Lattice]:
    """The scene's lattices by name, each with the particle index of every site."""
    out: dict[str, Lattice] = {}
    offset = 0
    for i, entry in enumerate(scene.particles):
        count = _entry_count(entry)
        if isinstance(entry, LatticeBlock):
            spec = entry.lattice
            if spec.name in out:
                raise ParamError(
                    ("particles", i, "lattice", "name"),
                    f"a lattice named {spec.name!r} is already defined",
                )
            idx = np.arange(offset, offset + count, dtype=np.int64).reshape(tuple(spec.shape))
            out[spec.name] = Lattice(spec.name, idx)
        offset += count
    return out


def _entry_charge(entry: Any) -> float:
    if isinstance(entry, ParticleSpec):
        return float(entry.charge)
    if isinstance(entry, LatticeBlock):
        return float(entry.lattice.charge)
    return float(entry.generate.charge)


def _entry_groups(entry: Any) -> list[str]:
    """The groups a particle entry joins (a lattice also forms the group of its name)."""
    if isinstance(entry, LatticeBlock):
        names: Any = entry.lattice.group
        own = [entry.lattice.name]
    else:
        names = entry.group if isinstance(entry, ParticleSpec) else entry.generate.group
        own = []
    return own + ([names] if isinstance(names, str) else list(names or []))


def build_charges(scene: Scene) -> FloatArray | None:
    """Charges (n,) in coulombs from the entries' ``charge`` keys; None when all are neutral."""
    parts = []
    for entry in scene.particles:
        parts.append(np.full(_entry_count(entry), _entry_charge(entry)))
    q_all = np.concatenate(parts)
    return q_all if np.any(q_all != 0) else None


def build_groups(scene: Scene, n: int) -> dict[str, np.ndarray]:
    """Named groups: the ``groups:`` index lists, plus the entries that joined with ``group:``.

    Each group is the sorted set of its particle indices.
    """
    members: dict[str, list[np.ndarray]] = {}
    for name, idx in scene.groups.items():
        seen: set[int] = set()
        for i, p in enumerate(idx):
            if not 0 <= p < n:
                raise ParamError(
                    ("groups", name, i),
                    f"particle index {p} out of range (scene has {n} particles)",
                )
            if p in seen:
                raise ParamError(("groups", name, i), f"particle {p} is listed twice")
            seen.add(p)
        members.setdefault(name, []).append(np.asarray(idx, dtype=np.int64))
    offset = 0
    for entry in scene.particles:
        count = _entry_count(entry)
        for name in _entry_groups(entry):
            members.setdefault(name, []).append(np.arange(offset, offset + count))
        offset += count
    return {name: np.unique(np.concatenate(parts)) for name, parts in members.items()}


def _solver(name: str, src: SceneSource) -> SolverInfo:
    if name in SOLVERS:
        return SOLVERS[name]
    close = difflib.get_close_matches(name, list(SOLVERS), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    where: tuple[str, ...] = (
        ("solver", "name")
        if isinstance(src.data, dict) and isinstance(src.data.get("solver"), dict)
        else ("solver",)
    )
    raise SceneError(
        [src.problem(where, f"unknown solver {name!r} (known: {', '.join(SOLVERS)}){hint}")]
    )


def check_solver_options(
    solver: SolverInfo, given: Mapping[str, Any], locate: Callable[[KeyPath, str], Problem]
) -> dict[str, Any]:
    """``given`` options validated by ``solver``'s own option model -> every option, defaults
    filled in. Raises :class:`SceneError` with one problem per bad key, located by
    ``locate(("solver", key, ...), message)`` (the scene's ``solver:`` mapping, an override).
    """
    from pydantic import ValidationError

    try:
        return solver.params.model_validate(dict(given)).model_dump()
    except ValidationError as exc:
        known = ", ".join(solver.params.model_fields) or "none"
        problems = []
        for err in exc.errors():
            loc = tuple(err["loc"])
            key = str(loc[0]) if loc else ""
            if err["type"] == "extra_forbidden":
                close = difflib.get_close_matches(key, list(solver.params.model_fields), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                msg = (
                    f"unknown option {key!r} for solver {solver.name} (its options: {known}){hint}"
                )
            else:
                msg = describe_error(dict(err))
            problems.append(locate(("solver",) + loc, msg))
        raise SceneError(problems) from None


def _solver_options(scene: Scene, solver: SolverInfo, src: SceneSource) -> dict[str, Any]:
    """The solver's options from a ``solver:`` mapping, validated by the solver's own model."""
    return check_solver_options(solver, scene.solver_options, src.problem)


def build(scene: Scene, src: SceneSource, *, profile: bool = False) -> Setup:
    """Build the run objects; problems raise :class:`SceneError` located in the file.

    Only the forces and colliders the scene lists are constructed. With ``profile`` the
    System times each of them (see :mod:`particlesim.profile`); nothing else differs.
    """
    check_memory(scene, src)  # before any particle is drawn
    problems: list[Problem] = []
    solver = None
    options: dict[str, Any] = {}
    try:
        solver = _solver(scene.solver_name, src)
        options = _solver_options(scene, solver, src)
    except SceneError as exc:
        problems += exc.problems
    try:
        x, v, m = build_particles(scene)
    except ParamError as exc:
        raise SceneError(problems + [src.problem(exc.path, exc.message)]) from None
    state = State.from_arrays(x, v, m)
    try:
        groups = build_groups(scene, state.n)
        lattices = build_lattices(scene)
        fixed = build_fixed(scene)
    except ParamError as exc:
        raise SceneError(problems + [src.problem(exc.path, exc.message)]) from None
    ctx = BuildContext(
        n=state.n,
        d=state.d,
        m=state.m,
        x0=position_rows(state.y).copy(),
        v0=velocity_rows(state.y).copy(),
        q=build_charges(scene),
        groups=groups,
        lattices=lattices,
        fixed=fixed,
    )
    forces = []
    for i, spec in enumerate(scene.forces):
        try:
            forces.append(spec.build(ctx))
        except ParamError as exc:
            problems.append(src.problem(("forces", i) + tuple(exc.path), exc.message))
    colliders = []
    for i, cspec in enumerate(scene.colliders):
        try:
            colliders.append(cspec.build(ctx))
        except ParamError as exc:
            problems.append(src.problem(("colliders", i) + tuple(exc.path), exc.message))
    system = System(forces, state.m, state.d, post_step=colliders, fixed=fixed)
    profiler = Profiler(forces, colliders) if profile else None
    system.profile(profiler)  # times the System's own loops; the effects stay as built
    if solver is not None and solver.requires_velocity_independent and system.velocity_dependent:
        culprits = ", ".join(
            f"forces[{i}] ({f.kind})" for i, f in enumerate(forces) if f.velocity_dependent
        )
        problems.append(
            src.problem(
                ("solver",),
                f"{solver.name} is symplectic and needs forces that do not depend on velocity, "
                f"but {culprits} do; use rk4 or another explicit solver",
            )
        )
    name = scene.name or _stem(src.file)
    if scene.name is None:
        from particlesim.config.names import name_problem

        why = name_problem(name)
        if why is not None:  # a file such as '...yaml' (stem '..'): the name must be given
            problems.append(src.problem((), f"scene named after its file: {why}; add a name: key"))
    if problems:
        raise SceneError(problems)
    assert solver is not None
    return Setup(
        name=name,
        scene=scene,
        source=src,
        state=state,
        system=system,
        solver=solver,
        h=scene.h,
        duration=scene.duration,
        every=scene.output.every,
        solver_options=options,
        profiler=profiler,
        groups=groups,
        context=ctx,
    )


def _stem(file: str) -> str:
    from pathlib import Path

    stem = Path(file).stem
    return stem if stem and not stem.startswith("<") else "scene"


def apply_overrides(
    src: SceneSource, overrides: Mapping[str, Any] | Iterable[Override]
) -> SceneSource:
    """Apply dotted-key overrides (``solver``, ``h``, ``forces.0.G``, ...) to the scene's plain
    data before validation, so they are validated like the scene itself; problems under an
    overridden key are reported where the override was given (see :mod:`config.overrides`).

    ``solver`` given as a name keeps the scene's solver options when the name is the scene's
    own (``solver: {name: rk45, rtol: ..}`` stays) and drops them otherwise; ``solver.KEY``
    (or, in a mapping, ``solver_options: {KEY: value}``) sets one solver option.
    """
    return _apply_overrides(src, overrides)


def _read_scene(path: str) -> SceneSource:
    """Read a scene file, or the bundled scene of that name when no such file exists."""
    from particlesim import bundled

    try:
        return read_scene_file(bundled.resolve(path))
    except SceneError as exc:
        if [p.message for p in exc.problems] == ["file not found"]:
            raise SceneError(
                [
                    Problem(
                        str(path),
                        None,
                        None,
                        (),
                        "file not found, and no bundled scene has that name "
                        "(`particlesim scenes` lists them)",
                    )
                ]
            ) from None
        raise


def load(
    path_or_text: str,
    *,
    text: bool = False,
    overrides: Mapping[str, Any] | Iterable[Override] | None = None,
    profile: bool = False,
) -> Setup:
    """Read, validate and build a scene from a file path or a bundled scene's name (``kepler``;
    an existing path wins), or from YAML text with ``text=True``.

    ``profile`` times each effect of the run (``particlesim run --profile``).
    """
    src = read_scene_text(path_or_text) if text else _read_scene(path_or_text)
    src = apply_overrides(src, overrides or ())
    scene = validate_scene(src)
    return build(scene, src, profile=profile)
