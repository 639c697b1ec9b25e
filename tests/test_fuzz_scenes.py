"""Property tests: random and mutated scene files give a valid scene or located problems.

The loader (in-process, many examples) may only return a Setup or raise SceneError whose
problems each name the file; the CLI (through CliRunner, few examples) may only run the scene
(exit 0, or 4 if it diverges) or exit 3 with ``error: file...`` lines; never a traceback.
"""

from __future__ import annotations

import math
from typing import get_args

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.config.errors import SceneError
from particlesim.config.scene import Scene
from particlesim.registry import (
    COLLIDER_PARAMS,
    FORCE_PARAMS,
    REFERENCE_PARAMS,
    SOLVERS,
    effects,
    example_of,
)
from particlesim.size_limits import check_steps
from tests.conftest import CONFIGS

# What the mutations start from: every bundled scene, and every registered effect's example
# scene (so an effect is fuzzed the moment it is registered).
BUNDLED_TEXTS = [p.read_text() for p in sorted(CONFIGS.glob("*.yaml"))] + [
    yaml.safe_dump(example_of(section, name)) for section, name, _ in effects()
]


def _model_keys(model: type[BaseModel], seen: set[type]) -> set[str]:
    """Every key a model (and the models nested in its fields) accepts."""
    if model in seen:
        return set()
    seen.add(model)
    keys = set(model.model_fields)
    for info in model.model_fields.values():
        for arg in _types_in(info.annotation):
            keys |= _model_keys(arg, seen)
    return keys


def _types_in(annotation: object) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in get_args(annotation) for m in _types_in(arg)]


# Keys and names the fuzzer splices in: walked from the scene model and the registries, never
# listed by hand.
KEYS = sorted(
    _model_keys(Scene, set())
    | {k for _, _, model in effects() for k in _model_keys(model, set())}
    | {k for model in REFERENCE_PARAMS.values() for k in _model_keys(model, set())}
    | {k for info in SOLVERS.values() for k in info.params.model_fields}
    | set(FORCE_PARAMS) | set(COLLIDER_PARAMS) | set(REFERENCE_PARAMS) | set(SOLVERS)
    | {"uniform", "normal", "ball"}
)  # fmt: skip


def test_the_fuzzed_keys_cover_every_registered_effect():
    for _, name, model in effects():
        assert name in KEYS and set(model.model_fields) <= set(KEYS)


numbers = st.one_of(
    st.integers(min_value=-3, max_value=60),
    st.sampled_from([0, -1, 10**20, 2**63, 1e-300, 1e300, 0.5, -0.0]),
    st.floats(allow_nan=True, allow_infinity=True),
)
scalars = st.one_of(
    numbers,
    st.booleans(),
    st.none(),
    st.sampled_from(KEYS),
    st.text(max_size=6),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.sampled_from(KEYS), st.text(max_size=4)), inner, max_size=4),
    ),
    max_leaves=12,
)


def _paths(data, prefix=()):
    yield prefix
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from _paths(v, prefix + (i,))


@st.composite
def structured_mutation(draw):
    """A bundled scene with one value replaced, one key deleted or one key added."""
    data = yaml.safe_load(draw(st.sampled_from(BUNDLED_TEXTS)))
    paths = [p for p in _paths(data) if p]
    path = draw(st.sampled_from(paths))
    parent = data
    for part in path[:-1]:
        parent = parent[part]
    action = draw(st.sampled_from(["replace", "delete", "add"]))
    if action == "replace":
        parent[path[-1]] = draw(values)
    elif action == "delete":
        del parent[path[-1]]
    elif isinstance(parent, dict):
        parent[draw(st.sampled_from(KEYS))] = draw(values)
    else:
        parent.append(draw(values))
    # generated blocks stay small enough to build quickly
    entries = data.get("particles") if isinstance(data, dict) else None
    for entry in entries if isinstance(entries, list) else []:
        gen = entry.get("generate") if isinstance(entry, dict) else None
        if isinstance(gen, dict) and isinstance(gen.get("count"), int) and gen["count"] > 200:
            gen["count"] = 200
    return yaml.safe_dump(data, default_flow_style=draw(st.booleans()))


@st.composite
def text_mutation(draw):
    """A bundled scene's text with a few characters deleted, inserted or lines swapped."""
    text = draw(st.sampled_from(BUNDLED_TEXTS))
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["delete", "insert", "swap", "duplicate"]))
        if not text:
            break
        i = draw(st.integers(0, len(text) - 1))
        if kind == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 8)) :]
        elif kind == "insert":
            junk = draw(
                st.sampled_from(
                    [
                        ":",
                        "-",
                        "[",
                        "{",
                        "!",
                        "!!str ",
                        "&a ",
                        "*a",
                        "\t",
                        ".nan",
                        "1e999",
                        "'",
                        "#",
                        "\n  ",
                    ]
                )
            )
            text = text[:i] + junk + text[i:]
        else:
            lines = text.splitlines(keepends=True)
            a = draw(st.integers(0, len(lines) - 1))
            b = draw(st.integers(0, len(lines) - 1))
            if kind == "swap":
                lines[a], lines[b] = lines[b], lines[a]
            else:
                lines.insert(a, lines[b])
            text = "".join(lines)
    return text


random_documents = values.map(lambda v: yaml.safe_dump(v))

scene_texts = st.one_of(
    structured_mutation(), text_mutation(), random_documents, st.text(max_size=80)
)


def _only_valid_or_scene_error(text: str) -> None:
    try:
        setup = load(text, text=True)
    except SceneError as exc:
        assert exc.problems
        for p in exc.problems:
            line = str(p)
            assert line.startswith("<scene>") and "\n" not in line and p.message
        return
    # a valid scene: a finite state and a plan the size limits can judge without crashing
    assert setup.state.y.size and all(math.isfinite(v) for v in setup.state.y.ravel())
    assert setup.h > 0 and setup.duration > 0
    try:
        check_steps(setup.duration, setup.h, setup.source)
    except SceneError as exc:
        assert "--max-steps" in str(exc)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene_texts)
def test_loader_gives_a_scene_or_located_problems(text):
    _only_valid_or_scene_error(text)


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(text=st.one_of(structured_mutation(), text_mutation()))
def test_cli_gives_a_run_or_exit_3(text, tmp_path_factory):
    from particlesim.cli.app import app

    folder = tmp_path_factory.mktemp("fuzz")
    scene = folder / "scene.yaml"
    scene.write_text(text)
    out = folder / "out"
    res = CliRunner().invoke(
        app, ["run", str(scene), "--out", str(out), "--no-plots", "--json", "--max-steps", "300"]
    )
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.output
    assert res.exit_code in (0, 3, 4), res.output
    if res.exit_code == 3:
        lines = res.stderr.strip().splitlines()
        assert lines and all(line.startswith(f"error: {scene}") for line in lines), lines
        assert not out.exists()
    else:
        assert (out / "trajectory.h5").exists()
