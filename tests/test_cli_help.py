"""Every command's --help shows its help text as written (no Rich markup eaten: "h [s]" keeps
"[s]"), found by walking the Typer app; fixed choices are enums matching their registries."""

from __future__ import annotations

import re

import pytest
import typer
from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.cli.choices import ExecutorChoice, ReferenceChoice

runner = CliRunner()
ROOT = typer.main.get_command(app)
COMMANDS = sorted(ROOT.commands)  # type: ignore[attr-defined]


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def _help_of(args: list[str]) -> str:
    res = runner.invoke(app, [*args, "--help"], terminal_width=400)
    assert res.exit_code == 0, res.output
    return _flat(res.stdout)


def test_the_walk_finds_every_command():
    assert {
        "run",
        "convergence",
        "sweep",
        "explain",
        "animate",
        "inspect",
        "solvers",
        "scenes",
    } <= set(COMMANDS)


@pytest.mark.parametrize("name", COMMANDS)
def test_help_shows_every_text_as_written(name):
    shown = _help_of([name])
    command = ROOT.commands[name]  # type: ignore[attr-defined]
    first = (command.help or "").strip().split("\n\n")[0]
    assert _flat(first) in shown
    for param in command.params:
        text = getattr(param, "help", None)
        if text:
            assert _flat(text) in shown, f"{name} {param.name}: {text!r} not shown as written"
        for opt in getattr(param, "opts", []):
            if opt.startswith("-"):
                assert opt in shown


def test_help_keeps_square_brackets():
    assert "Override the step size h [s]." in _help_of(["run"])
    assert "[s]" in _help_of(["convergence"])


def test_root_help_lists_commands_and_completion():
    shown = _help_of([])
    for name in COMMANDS:
        assert name in shown
    assert "--install-completion" in shown and "--show-completion" in shown


def test_choice_enums_match_their_registries():
    from particlesim.references import REFERENCES
    from particlesim.sweep.executors import EXECUTORS

    assert [c.value for c in ReferenceChoice] == list(REFERENCES)
    assert [c.value for c in ExecutorChoice] == list(EXECUTORS)


@pytest.mark.parametrize(
    ("args", "choices"),
    [
        (["convergence", "--reference", "bogus"], ReferenceChoice),
        (["sweep", "x.yaml", "--executor", "slurm"], ExecutorChoice),
    ],
)
def test_a_bad_choice_is_a_usage_error_listing_the_choices(args, choices):
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    for c in choices:
        assert c.value in res.output


@pytest.mark.parametrize("name", ["run", "explain", "convergence", "sweep"])
def test_commands_that_read_a_scene_take_set_and_solver_options(name):
    shown = _help_of([name])
    assert "--set KEY=VALUE" in shown and "-O" in shown and "--solver-option" in shown


def test_shell_completion_completes_commands_and_choices():
    import os
    import subprocess
    import sys

    def complete(words: str, cword: int) -> list[str]:
        env = {
            **os.environ,
            "_PARTICLESIM_COMPLETE": "complete_bash",
            "COMP_WORDS": words,
            "COMP_CWORD": str(cword),
        }
        code = (
            "import sys; sys.argv[0] = 'particlesim'; from particlesim.cli.app import main; main()"
        )
        res = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
        )
        assert res.returncode == 0, res.stderr
        return res.stdout.split()

    assert complete("particlesim sc", 1) == ["scenes"]
    assert complete("particlesim convergence --reference ", 3) == [c.value for c in ReferenceChoice]


def test_the_command_line_starts_without_the_heavy_libraries():
    """`particlesim --help` (and every command's start) imports no numpy, pydantic, h5py,
    matplotlib or numba: each command imports what it needs when it runs."""
    import subprocess
    import sys

    code = (
        "import sys, particlesim.cli.app; "
        "print(sorted(m for m in ('numpy', 'pydantic', 'h5py', 'matplotlib', 'numba') "
        "if m in sys.modules))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"
