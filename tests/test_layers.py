"""Dependencies run one way (read from the source: every import counts, also one inside a
function; only ``if TYPE_CHECKING:`` blocks are exempt, as in /work/shared/tools/import_cycles.py).

    config -> build -> {size_limits, explain, stability, references} -> runner -> cli

The physics (forces, colliders, system, engine, state, selection, drawing) imports none of the
compiled engine, the output, the CLI, the sweeps or the layers above it; config imports only the
registries it validates against; the output reads files and never imports the engine or the
build.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import particlesim

ROOT = Path(particlesim.__file__).parent


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    found: set[str] = set()
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]

    class Visit(ast.NodeVisitor):
        def visit_If(self, node: ast.If) -> None:
            test = node.test
            if getattr(test, "id", None) == "TYPE_CHECKING" or getattr(test, "attr", None) == (
                "TYPE_CHECKING"
            ):
                for n in node.orelse:
                    self.visit(n)
                return
            self.generic_visit(node)

        def visit_Import(self, node: ast.Import) -> None:
            found.update(a.name for a in node.names)

        def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)

    Visit().visit(ast.parse(path.read_text(encoding="utf-8")))
    return {m for m in found if m.startswith("particlesim")}


GRAPH = {_module(p): _imports(p) for p in ROOT.rglob("*.py")}


def _within(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


P = "particlesim."
PHYSICS = tuple(
    P + m for m in ("forces", "colliders", "system", "engine", "state", "selection", "drawing")
)
ABOVE_PHYSICS = tuple(
    P + m
    for m in (
        "fast", "output", "cli", "sweep", "runner", "build", "explain", "stability",
        "size_limits", "references", "analysis", "implementation", "replay", "profile",
    )
)  # fmt: skip
RULES = [
    (PHYSICS, ABOVE_PHYSICS),
    # config validates against the registries (forces, colliders, solvers, references: their
    # parameter models) and nothing above them
    ((P + "config",), tuple(m for m in ABOVE_PHYSICS if m != P + "references")),
    # solvers step a System; the compiled engine is chosen above them (implementation.py)
    ((P + "solvers",), ABOVE_PHYSICS),
    ((P + "output",), (P + "build", P + "runner", P + "engine", P + "cli", P + "sweep")),
    (
        (P + "build",),
        (P + "runner", P + "cli", P + "explain", P + "stability", P + "references", P + "sweep"),
    ),
    (
        (P + "size_limits", P + "explain", P + "stability", P + "references"),
        (P + "runner", P + "cli", P + "sweep"),
    ),
    ((P + "runner",), (P + "cli",)),
]


@pytest.mark.parametrize("lower, upper", RULES, ids=lambda v: ",".join(v).replace(P, ""))
def test_no_import_points_up(lower, upper):
    wrong = [
        f"{mod} imports {dep}"
        for mod, deps in sorted(GRAPH.items())
        if _within(mod, lower)
        for dep in sorted(deps)
        if _within(dep, upper)
    ]
    assert not wrong, "\n".join(wrong)


def test_importing_the_scene_model_loads_no_heavy_dependency():
    """Validating a scene needs pydantic and numpy; no compiled engine, HDF5, plotting, scipy,
    solver or writer is imported for it."""
    code = (
        "import sys, particlesim.config.scene, particlesim.config.load\n"
        "heavy = ('numba', 'h5py', 'matplotlib', 'scipy', 'particlesim.fast', "
        "'particlesim.output', 'particlesim.solvers', 'particlesim.build')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy or "
        "any(m == h or m.startswith(h + '.') for h in heavy)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_validating_a_scene_loads_no_reference_implementation():
    """The scene model needs the references' keys (references/params.py), not their closed
    forms or the numerical run: those load when a reference is made."""
    code = (
        "import sys, particlesim.config.scene\n"
        "from particlesim.references import REFERENCES\n"
        "before = sorted(m for m in sys.modules if m.startswith('particlesim.references.'))\n"
        "REFERENCES['kepler']\n"
        "print(before, 'particlesim.references.kepler' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    expected = "['particlesim.references.base', 'particlesim.references.params'] True"
    assert out.stdout.strip() == expected, out.stdout
