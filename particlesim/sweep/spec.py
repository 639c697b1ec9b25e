"""Sweep files: a base scene, a grid of dotted-key overrides, fixed overrides and checks.

A sweep file is read with the same hardened YAML loader as scenes, validated by a pydantic
model, and every problem is reported as ``file:line:column: key.path: message``. Members are
the Cartesian product of the grid (in file order, the last key varying fastest), or the union of
the products of a list of grids (so each solver can get its own step sizes); each member's
overrides are applied to the scene's plain data before validation, so a bad grid value is
reported at its place in the sweep file, naming the scene key it would have set.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import Discriminator, Field, Tag, ValidationError

from particlesim.config.errors import KeyPath, Problem, SceneError
from particlesim.config.load import (
    SceneSource,
    _clean_loc,
    describe_error,
    read_scene_file,
    read_text_file,
    validate_scene,
)
from particlesim.config.names import Name, name_problem
from particlesim.config.overrides import Origin, Override, apply, make_override
from particlesim.config.strict import StrictModel
from particlesim.config.yaml_loader import Positions, load_yaml
from particlesim.size_limits import (
    DEFAULT_MAX_STEPS,
    check_member_count,
    check_steps,
    estimate_output_bytes,
    step_count,
)


def _numeric_summary_keys() -> tuple[str, ...]:
    """The numeric keys of ``run --json`` (fields of :class:`~particlesim.runner.RunSummary`)."""
    import dataclasses

    from particlesim.runner import RunSummary

    out = []
    for f in dataclasses.fields(RunSummary):
        kind = str(f.type)
        if ("float" in kind or "int" in kind) and "dict" not in kind and "list" not in kind:
            out.append(f.name)
    return tuple(out)


#: numeric member columns a check may test: the numeric keys of ``run --json`` plus ``error``
#: (the error against the scene's reference, when it has one)
METRICS = ("error", *_numeric_summary_keys())
#: a check over groups of members that differ only in h: the slope of log(of) against log(h)
OBSERVED_ORDER = "observed_order"


class _Strict(StrictModel):
    """Unknown keys, ``.nan``/``.inf`` and ``true``/``false`` for numbers are errors."""


class CheckSpec(_Strict):
    """One gate: ``metric`` of every member matching ``where`` must lie in [min, max].

    ``metric: observed_order`` fits, for each group of matching members that differ only in
    ``h``, the slope of log(``of``) against log(h) and tests that instead.
    """

    metric: str
    min: float | None = None
    max: float | None = None
    where: dict[str, Any] = Field(default_factory=dict)
    of: str | None = None


def _dict_or_list(value: Any) -> str:
    return "list" if isinstance(value, list) else "dict"


class SweepModel(_Strict):
    """A whole sweep file."""

    scene: str
    name: Name | None = None  # a folder name: no path, see config/names.py
    description: str | None = None
    grid: Annotated[
        Annotated[dict[str, list[Any]], Tag("dict")]
        | Annotated[list[dict[str, list[Any]]], Tag("list")],
        Discriminator(_dict_or_list),
    ]
    set: dict[str, Any] = Field(default_factory=dict)
    plots: bool = False
    checks: list[CheckSpec] = Field(default_factory=list)


_KNOWN = {
    "": list(SweepModel.model_fields),
    "checks": list(CheckSpec.model_fields),
}


@dataclass(frozen=True)
class Member:
    """One run of the sweep: its name (short hash of the resolved scene) and its grid values."""

    name: str
    index: int
    values: dict[str, Any]  # grid key -> value
    overrides: tuple[Override, ...]
    scene: dict[str, Any]  # the resolved scene, validated (JSON form)
    steps: float = 0.0  # duration / h
    output_bytes: float = 0.0  # the member folder's estimated size (size_limits)


@dataclass
class Sweep:
    """A validated sweep: the base scene, its members and checks."""

    file: str
    name: str
    model: SweepModel
    scene_source: SceneSource
    members: list[Member]
    positions: Positions
    keys: list[str] = field(default_factory=list)  # grid keys, in file order
    max_steps: float | None = DEFAULT_MAX_STEPS  # each member's step limit (run --max-steps)

    @property
    def checks(self) -> list[CheckSpec]:
        return list(self.model.checks)


def grid_blocks(model: SweepModel) -> list[tuple[KeyPath, dict[str, list[Any]]]]:
    """The grid as (key path in the file, block) pairs: one block, or one per list entry."""
    if isinstance(model.grid, dict):
        return [(("grid",), model.grid)]
    return [(("grid", j), block) for j, block in enumerate(model.grid)]


def grid_values(model: SweepModel) -> dict[str, list[Any]]:
    """Every grid key (in order of first appearance) with the values any block gives it."""
    out: dict[str, list[Any]] = {}
    for _, block in grid_blocks(model):
        for key, values in block.items():
            out.setdefault(key, []).extend(values)
    return out


def scene_hash(resolved: dict[str, Any]) -> str:
    """Short, stable name of a resolved scene: the first 10 hex digits of its SHA-256."""
    blob = json.dumps(resolved, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


class _Locator:
    def __init__(self, file: str, positions: Positions):
        self.file, self.positions = file, positions

    def problem(self, path: KeyPath, message: str) -> Problem:
        line, col = self.positions.lookup(path)
        return Problem(self.file, line, col, tuple(path), message)

    def origin(self, path: KeyPath) -> Origin:
        line, col = self.positions.value.get(path) or self.positions.lookup(path)
        return Origin(self.file, line, col, path)


def _validate_model(data: Any, loc: _Locator) -> SweepModel:
    if not isinstance(data, dict):
        raise SceneError([loc.problem((), "a sweep must be a mapping with keys scene, grid, ...")])
    try:
        return SweepModel.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            path, _ = _clean_loc(
                tuple(err["loc"]), data, final_is_key=err["type"] in ("missing", "extra_forbidden")
            )
            if err["type"] == "extra_forbidden":
                parent = "checks" if "checks" in path[:-1] else ""
                close = difflib.get_close_matches(str(path[-1]), _KNOWN[parent], n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                msg = f"unknown key {path[-1]!r}{hint}"
            elif err["type"] == "missing":
                msg = "required key is missing"
            elif err["type"] == "list_type" and path[:1] == ("grid",) and len(path) in (2, 3):
                msg = (
                    f"a grid key takes a list of values, got {err['input']!r}; "
                    f"write [{err['input']!r}] or put a single value under 'set'"
                )
            else:
                msg = describe_error(dict(err))
            problems.append(loc.problem(path, msg))
        raise SceneError(list(dict.fromkeys(problems))) from None


def _check_checks(model: SweepModel, loc: _Locator) -> list[Problem]:
    problems: list[Problem] = []
    grid = grid_values(model)
    for i, chk in enumerate(model.checks):
        base = ("checks", i)
        known = (*METRICS, OBSERVED_ORDER)
        if chk.metric not in known:
            close = difflib.get_close_matches(chk.metric, known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            problems.append(
                loc.problem(
                    base + ("metric",),
                    f"unknown metric {chk.metric!r} (known: {', '.join(known)}){hint}",
                )
            )
        if chk.min is None and chk.max is None:
            problems.append(loc.problem(base, "a check needs min, max or both"))
        elif chk.min is not None and chk.max is not None and chk.min > chk.max:
            problems.append(loc.problem(base + ("max",), f"max {chk.max:g} is below min"))
        if chk.metric == OBSERVED_ORDER:
            of = chk.of or "error"
            if of not in METRICS:
                problems.append(loc.problem(base + ("of",), f"unknown metric {of!r}"))
            if not any(len(b.get("h", [])) >= 2 for _, b in grid_blocks(model)):
                problems.append(
                    loc.problem(
                        base + ("metric",),
                        "observed_order needs at least two step sizes in the grid (grid.h)",
                    )
                )
            if "h" in chk.where:
                problems.append(
                    loc.problem(base + ("where", "h"), "observed_order fits over h; drop h here")
                )
        elif chk.of is not None:
            problems.append(loc.problem(base + ("of",), "'of' is only for observed_order"))
        for key, value in chk.where.items():
            if key not in grid:
                close = difflib.get_close_matches(key, list(grid), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                problems.append(
                    loc.problem(base + ("where", key), f"{key!r} is not a grid key{hint}")
                )
            elif not any(_same(value, v) for v in grid[key]):
                problems.append(
                    loc.problem(
                        base + ("where", key),
                        f"{value!r} is not among the grid's values of {key} "
                        f"({', '.join(map(repr, grid[key]))}): the check would match nothing",
                    )
                )
    return problems


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a * b))
    return bool(a == b)


def matches(values: dict[str, Any], where: dict[str, Any]) -> bool:
    """True when a member's grid values agree with every ``where`` entry."""
    return all(k in values and _same(values[k], v) for k, v in where.items())


def _reference_problems(setup: Any) -> list[Problem]:
    """Why the scene's closed-form ``reference:`` does not fit this member (empty: it does)."""
    params = getattr(setup.scene, "reference", None)
    if params is None or params.type == "numerical":
        return []
    from particlesim.references import REFERENCES, InitialValueProblem

    mismatches = REFERENCES[params.type].applicable(InitialValueProblem.of(setup), params)
    return [setup.source.problem(path, msg) for path, msg in mismatches]


def load_sweep(
    path: str | Path,
    overrides: Sequence[Override] = (),
    solver_options: Sequence[Override] = (),
    *,
    max_steps: float | None = DEFAULT_MAX_STEPS,
) -> Sweep:
    """Read and validate a sweep file and every member scene; all problems at once.

    ``overrides`` (``sweep --set``) apply to every member after the file's ``set:`` (a grid
    key cannot be given there too); ``solver_options`` (``solver.KEY`` overrides, ``sweep -O``)
    after the member's grid values, so that they reach whichever solver the member runs.

    The size guard of ``run`` applies up front: more than
    :data:`~particlesim.size_limits.DEFAULT_MAX_MEMBERS` members (counted before any is
    built), or a member of more than ``max_steps`` steps, is a located SceneError."""
    p = Path(path)
    text = read_text_file(p)  # bounded: /dev/zero or a huge file is refused at once
    data, positions = load_yaml(text, str(p))
    loc = _Locator(str(p), positions)
    model = _validate_model(data, loc)
    problems: list[Problem] = []
    blocks = grid_blocks(model)
    if not blocks or any(not b for _, b in blocks):
        problems.append(loc.problem(("grid",), "the grid needs at least one key with values"))
    for where, block in blocks:
        for key, values in block.items():
            if not values:
                problems.append(loc.problem(where + (key,), "a grid key needs at least one value"))
    problems += _check_checks(model, loc)

    fixed: list[Override] = []
    for key in model.set:
        if key in grid_values(model):
            problems.append(
                loc.problem(("set", key), f"{key!r} is also a grid key; give it in one place")
            )
    for ov in overrides:
        if ov.key in grid_values(model):
            problems.append(
                Problem(
                    ov.origin.file,
                    None,
                    None,
                    (),
                    f"{ov.key!r} is a grid key of {p}; it varies there",
                )
            )
    for key, value in model.set.items():
        try:
            fixed.append(make_override(key, value, loc.origin(("set", key))))
        except SceneError as exc:
            problems += exc.problems
    block_overrides: list[list[list[Override]]] = []
    for where, block in blocks:
        per_key = []
        for key, values in block.items():
            try:
                per_key.append(
                    [
                        make_override(key, v, loc.origin(where + (key, i)))
                        for i, v in enumerate(values)
                    ]
                )
            except SceneError as exc:
                problems += exc.problems
        block_overrides.append(per_key)
    if problems:
        raise SceneError(list(dict.fromkeys(problems)))

    scene_path = (
        (p.parent / model.scene) if not Path(model.scene).is_absolute() else Path(model.scene)
    )
    if not scene_path.exists():  # a bundled scene's name works too
        from particlesim import bundled

        scene_path = bundled.find(model.scene) or scene_path
    try:
        base = read_scene_file(scene_path)
    except SceneError as exc:
        if exc.problems and exc.problems[0].message == "file not found":
            raise SceneError(
                [loc.problem(("scene",), f"scene file {scene_path} not found")]
            ) from None
        raise

    from particlesim.build import build

    keys = list(grid_values(model))
    count = sum(math.prod(len(values) for values in per) for per in block_overrides)
    check_member_count(count, loc.problem(("grid",), ""))  # before any member is built
    members: list[Member] = []
    seen: dict[str, int] = {}
    combos = itertools.chain.from_iterable(itertools.product(*per) for per in block_overrides)
    for index, combo in enumerate(combos):
        applied = (*fixed, *overrides, *combo, *solver_options)
        try:
            src = apply(base, applied)
            scene = validate_scene(src)
            setup = build(scene, src)
            problems += _reference_problems(setup)
            steps = step_count(setup.duration, setup.h)
            check_steps(setup.duration, setup.h, src, max_steps)  # as run would, up front
            size = estimate_output_bytes(setup.trajectory_layout, steps, setup.every)
        except SceneError as exc:
            problems += exc.problems
            continue
        resolved = scene.model_dump(mode="json")
        name = scene_hash(resolved)
        chosen = {ov.key: ov.value for ov in combo}
        if name in seen:
            first = members[seen[name]].values
            problems.append(
                Problem(
                    combo[-1].origin.file,
                    combo[-1].origin.line,
                    combo[-1].origin.column,
                    ("grid",),
                    f"members {first} and {chosen} resolve to the same scene; "
                    "remove the duplicate value",
                )
            )
            continue
        seen[name] = len(members)
        members.append(Member(name, index, chosen, applied, resolved, steps, size))
    why = name_problem(p.stem) if model.name is None else None
    if why is not None:
        problems.append(
            Problem(str(p), None, None, (), f"sweep named after its file: {why}; add a name: key")
        )
    if problems:
        raise SceneError(list(dict.fromkeys(problems)))
    return Sweep(
        max_steps=max_steps,
        file=str(p),
        name=model.name or p.stem,
        model=model,
        scene_source=base,
        members=members,
        positions=positions,
        keys=keys,
    )
