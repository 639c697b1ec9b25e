"""Registration is one line naming the file: ``register("package.module")`` enters the module's
one parameter model under its ``type`` literal, and refuses what is ambiguous."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap

import pytest

from particlesim import colliders, forces, solvers
from particlesim.forces import FORCE_PARAMS, ForceParams
from particlesim.plugin import register_model, scene_type
from tests.conftest import ROOT

HEADER = """
from typing import Literal
from particlesim.forces import ForceParams
from particlesim.forces.drag import DragParams  # imported, not defined here: not counted
"""


def _module(tmp_path, monkeypatch, name: str, body: str) -> str:
    (tmp_path / f"{name}.py").write_text(HEADER + textwrap.dedent(body))
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def test_the_builtin_registries_are_keyed_by_each_models_type():
    for registry in (FORCE_PARAMS, colliders.COLLIDER_PARAMS):
        for name, model in registry.items():
            assert scene_type(model) == name
            assert model.__module__.rpartition(".")[2] == name  # one file per effect


def test_one_line_registers_the_model_a_module_defines(tmp_path, monkeypatch):
    name = _module(
        tmp_path, monkeypatch, "plugin_ok", 'class P(ForceParams):\n    type: Literal["ok"]\n'
    )
    registry: dict[str, type[ForceParams]] = {}
    model = register_model(registry, ForceParams, name)
    assert registry == {"ok": model} and model.__name__ == "P"
    assert register_model(registry, ForceParams, name) is model  # the same file again: no-op


@pytest.mark.parametrize(
    "body, message",
    [
        ("X = 1\n", "exactly one ForceParams subclass (found none)"),
        (
            'class A(ForceParams):\n    type: Literal["a"]\n'
            'class B(ForceParams):\n    type: Literal["b"]\n',
            "exactly one ForceParams subclass (found A, B)",
        ),
        ("class A(ForceParams):\n    type: str\n", 'must declare `type: Literal["NAME"]`'),
    ],
)
def test_an_ambiguous_module_is_refused(tmp_path, monkeypatch, body, message):
    name = _module(tmp_path, monkeypatch, f"plugin_bad{len(body)}", body)
    with pytest.raises(TypeError, match=re.escape(message)):
        register_model({}, ForceParams, name)


def test_a_type_registered_twice_is_refused(tmp_path, monkeypatch):
    name = _module(
        tmp_path, monkeypatch, "plugin_dup", 'class G(ForceParams):\n    type: Literal["gravity"]\n'
    )
    with pytest.raises(ValueError, match="'gravity' registered twice"):
        register_model(dict(FORCE_PARAMS), ForceParams, name)
    with pytest.raises(ValueError, match="'rk4' registered twice"):
        solvers.register(solvers.SOLVERS["rk4"])
    assert forces.register("particlesim.forces.drag") is FORCE_PARAMS["drag"]


def test_a_solver_module_is_registered_by_its_info(tmp_path, monkeypatch):
    (tmp_path / "solver_noinfo.py").write_text("INFO = 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(TypeError, match="INFO must be a SolverInfo"):
        solvers.register("solver_noinfo")


def test_every_effect_and_solver_file_in_the_package_is_registered():
    """A file that states a force, collider or solver but was never registered is caught (its
    registration line is the only other edit it needs)."""
    import importlib
    import pkgutil

    from particlesim.colliders import COLLIDER_PARAMS, ColliderParams

    registered = {m.__module__ for m in [*FORCE_PARAMS.values(), *COLLIDER_PARAMS.values()]}
    missing = []
    for package, base in ((forces, ForceParams), (colliders, ColliderParams)):
        for info in pkgutil.iter_modules(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            defines = [
                c
                for c in vars(module).values()
                if isinstance(c, type) and issubclass(c, base) and c is not base
                and c.__module__ == info.name
            ]  # fmt: skip
            if defines and info.name not in registered:
                missing.append(info.name)
    for info in pkgutil.iter_modules(solvers.__path__, solvers.__name__ + "."):
        module = importlib.import_module(info.name)
        entry = getattr(module, "INFO", None)
        if entry is not None and solvers.SOLVERS.get(entry.name) is not entry:
            missing.append(info.name)
    assert not missing, f"not registered: {missing}"


def test_registering_after_the_scene_model_is_built_is_an_error_not_a_silent_no_op():
    """The scene model reads the registries once, when config.scene is imported: a force
    registered later would validate nowhere, so register says so."""
    code = (
        "import particlesim.config.scene\n"
        "from particlesim import forces\n"
        "try:\n"
        "    forces.register('tests.plugins.push')\n"
        "except RuntimeError as exc:\n"
        "    print('refused:', exc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.startswith("refused: tests.plugins.push: register ForceParams types before")
