"""Every registered force, collider and solver, walked from the registries (never listed here).

Each effect declares what the README, ``explain``, ``animate`` and these tests need (its
``readme`` row, an ``example`` entry, its ``acts_on`` and ``drawing``); a new effect is covered by
these tests the moment its registration line exists (tests/test_plugins.py proves it with a
dummy registered from a temporary module). ``--profile`` is transparent: with it or without it,
every attribute of every effect and every decision made from them is the same.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

import particlesim
from particlesim.cli.app import app
from particlesim.drawing import SHAPES, from_json, to_json
from particlesim.explain import explain
from particlesim.readme_tables import COLUMNS, render
from particlesim.registry import FORCE_PARAMS, SOLVERS, effects, example_of, example_scene
from particlesim.stability import diagnose
from particlesim.state import position_rows, velocity_rows
from tests.conftest import ROOT

EFFECTS = [(section, name) for section, name, _ in effects()]
MODELS = {(section, name): model for section, name, model in effects()}
runner = CliRunner()


def _load(scene: dict, profile: bool = False) -> particlesim.Setup:
    return particlesim.load(yaml.safe_dump(scene), text=True, profile=profile)


@pytest.mark.parametrize("section, name", EFFECTS)
def test_each_effect_declares_its_readme_row_and_an_example(section, name):
    model = MODELS[section, name]
    assert list(model.readme) == COLUMNS[section][1:], f"{name}: readme cells"
    assert all(cell.strip() for cell in model.readme.values())
    assert model.example.get("type") == name
    setup = _load(example_of(section, name))  # the example is a valid entry of its scene
    assert len(getattr(setup.scene, section)) == 1


@pytest.mark.parametrize("section, name", EFFECTS)
def test_each_effect_runs_explains_and_draws_itself(section, name, tmp_path):
    setup = _load(example_of(section, name))
    info = explain(setup)
    (row,) = info["effects"]
    assert row["type"] == name and row["acts_on"] and row["cost"].startswith("O(")
    drawn = setup.drawables()
    assert all(item.shape in SHAPES for item in drawn)
    # what the run stores is what animate reads back
    assert from_json(json.loads(json.dumps(to_json(drawn))), 3, 2) == drawn
    summary = particlesim.run(setup, tmp_path / "out", plots=False, handle_signals=False)
    assert summary.status == "completed" and summary.steps == 10
    assert np.isfinite(summary.energy_final)


def _decisions(setup: particlesim.Setup) -> dict:
    """Everything decided from the built effects: their attributes and what they report."""
    system = setup.system
    m = system.m
    x, v = position_rows(setup.state.y), velocity_rows(setup.state.y)
    rng = np.random.default_rng(1)
    dx, dv = rng.normal(size=x.shape), rng.normal(size=v.shape)
    out: dict = {
        "velocity_dependent": system.velocity_dependent,
        "nonconservative": [type(f).__name__ for f in system.nonconservative],
        "stability": diagnose(system, setup.solver, setup.h).to_dict(),
        "explain": explain(setup),
        "drawables": to_json(setup.drawables()),
        "stepper": type(setup.make_stepper()).__name__,
    }
    for i, f in enumerate((*system.forces, *system.post_step)):
        jvp = np.zeros_like(x)
        if hasattr(f, "jvp"):
            f.jvp(x, v, dx, dv, jvp)
        out[f"effect {i}"] = {
            "class": type(f),
            "attributes": sorted(vars(f)),
            "methods": {k: getattr(type(f), k) for k in dir(type(f)) if not k.startswith("__")},
            "max_frequency": f.max_frequency(m) if hasattr(f, "max_frequency") else None,
            "max_damping_rate": f.max_damping_rate(m) if hasattr(f, "max_damping_rate") else None,
            "jvp": jvp.tolist(),
            "cost": f.cost_class(system.n),
        }
    return out


@pytest.mark.parametrize("section, name", [*EFFECTS, ("all", "all")])
def test_profiling_changes_no_attribute_and_no_decision(section, name):
    """The same objects, the same answers: what --profile used to shadow (a drag-only scene's
    damping rate read 0, the analytic Jacobians fell back to finite differences) is compared
    for every registered effect, and for all of them in one scene."""
    if section == "all":
        scene = example_scene(
            forces=[MODELS[k].example for k in EFFECTS if k[0] == "forces"],
            colliders=[MODELS[k].example for k in EFFECTS if k[0] == "colliders"],
        )
    else:
        scene = example_of(section, name)
    for solver in ("rk4", "backward_euler", "rk45"):
        scene["solver"] = solver
        plain, profiled = _load(scene), _load(scene, profile=True)
        assert profiled.system.profiler is not None and plain.system.profiler is None
        assert _decisions(plain) == _decisions(profiled)
        # and the run itself: bit for bit
        a, b = plain.make_stepper(), profiled.make_stepper()
        a.advance(10)
        b.advance(10)
        np.testing.assert_array_equal(a.y, b.y)
        assert a.energy_dissipated == b.energy_dissipated


def test_strict_refuses_the_same_scenes_with_and_without_profile(tmp_path):
    """A drag-only scene whose h is unstable for Euler: --strict refuses it, also with
    --profile (the profiler used to hide the damping rate, so --strict --profile ran it)."""
    scene = example_scene(forces=[{"type": "drag", "k": 50.0}], solver="euler", h=0.1)
    path = tmp_path / "drag.yaml"
    path.write_text(yaml.safe_dump(scene))
    for extra in ([], ["--profile"]):
        res = runner.invoke(
            app,
            ["run", str(path), "--strict", "--no-plots", "--out", str(tmp_path / "o"), *extra],
        )
        assert res.exit_code == 3, (extra, res.output)
        assert "--strict" in res.stderr


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_each_solver_runs_the_example_scene(name):
    info = SOLVERS[name]
    forces = [{"type": "anchor", "point": [0.0, 0.0], "k": 5.0}]
    if not info.requires_velocity_independent:
        forces.append({"type": "drag", "k": 0.1})
    setup = _load(example_scene(forces=forces, solver=name))
    stepper = setup.make_stepper()
    stepper.advance(10**6)
    assert stepper.done and stepper.failure is None
    assert abs(stepper.t - 0.05) < 1e-12 and np.all(np.isfinite(stepper.y))


def test_readme_tables_are_the_registries():
    """The forces, colliders and solvers tables of README.md are exactly what the registries
    generate (``python -m particlesim.readme_tables README.md`` rewrites them)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert render(text) == text, "run: python -m particlesim.readme_tables README.md"
    for _, name in EFFECTS:
        assert f"| `{name}` |" in text
    for name in SOLVERS:
        assert f"| `{name}` |" in text


def _built(name: str):
    setup = _load(example_of("forces", name))
    (force,) = setup.system.forces
    return force, position_rows(setup.state.y).copy(), velocity_rows(setup.state.y).copy()


WITH_POTENTIAL = [n for n in FORCE_PARAMS if _built(n)[0].has_potential]


@pytest.mark.parametrize("name", WITH_POTENTIAL)
def test_each_conservative_force_is_minus_the_gradient_of_its_potential(name):
    """At rest (v = 0, so a damping part vanishes), F = -grad U, by central differences."""
    force, x, _ = _built(name)
    F = force.force(x, np.zeros_like(x))
    grad = np.zeros_like(x)
    eps = 1e-6
    for idx in np.ndindex(*x.shape):
        xp, xm = x.copy(), x.copy()
        xp[idx] += eps
        xm[idx] -= eps
        grad[idx] = (force.potential(xp) - force.potential(xm)) / (2 * eps)
    # central differences: error O(eps^2 U''') ; round-off ~ |U| eps_mach / eps
    np.testing.assert_allclose(F, -grad, rtol=1e-5, atol=1e-6 * (1 + np.abs(F).max()))


@pytest.mark.parametrize("name", sorted(FORCE_PARAMS))
def test_each_force_jacobian_product_matches_its_force(name):
    """(dF/dx) dx + (dF/dv) dv, as the implicit solvers use it, against central differences of
    the force itself (an analytic jvp with a wrong sign or factor fails this)."""
    force, x, v = _built(name)
    rng = np.random.default_rng(3)
    dx, dv = rng.normal(size=x.shape), rng.normal(size=v.shape)
    got = np.zeros_like(x)
    force.jvp(x, v, dx, dv, got)
    eps = 1e-6
    fd = (force.force(x + eps * dx, v + eps * dv) - force.force(x - eps * dx, v - eps * dv)) / (
        2 * eps
    )
    np.testing.assert_allclose(got, fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(fd).max()))


@pytest.mark.parametrize(
    "selection",
    [{"sources": [0, 1]}, {"particles": [1, 2]}, {"particles": [0, 2], "sources": [1, 2]},
     {"particles": "pair", "sources": [2]}],
    ids=["sources", "particles", "both", "group-one-source"],
)  # fmt: skip
def test_nbody_jacobian_product_honours_particles_and_sources(selection):
    """The implicit solvers' (dF/dx) dx of ``nbody`` sums the pairs the force sums: receivers
    ``particles`` and attractors ``sources`` (it summed every pair before), against central
    differences of the force."""
    scene = example_scene(forces=[{"type": "nbody", "G": 1.0, "softening": 0.01, **selection}])
    setup = _load(scene)
    (force,) = setup.system.forces
    x, v = position_rows(setup.state.y).copy(), velocity_rows(setup.state.y).copy()
    rng = np.random.default_rng(3)
    dx = rng.normal(size=x.shape)
    got = np.zeros_like(x)
    force.jvp(x, v, dx, np.zeros_like(v), got)
    eps = 1e-6
    fd = (force.force(x + eps * dx, v) - force.force(x - eps * dx, v)) / (2 * eps)
    assert np.abs(fd).max() > 0.1  # the selection leaves something to compare
    np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-7 * (1 + np.abs(fd).max()))
