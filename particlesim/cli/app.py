"""The ``particlesim`` command: registers each command module (imports stay lazy and light)."""

from __future__ import annotations

import typer

from particlesim import __version__
from particlesim.cli.animate_cmd import animate_command
from particlesim.cli.convergence_cmd import convergence_command
from particlesim.cli.explain_cmd import explain_command
from particlesim.cli.inspect_cmd import inspect_command
from particlesim.cli.run_cmd import run_command
from particlesim.cli.scenes_cmd import scenes_command
from particlesim.cli.solvers_cmd import solvers_command
from particlesim.cli.sweep_cmd import sweep_command

app = typer.Typer(
    name="particlesim",
    help="Run, check and compare particle-system simulations.",
    no_args_is_help=True,
    # help text is shown as written, never read as Rich markup ("h [s]" keeps its "[s]"), the
    # same under every supported Typer (whose default mode changed between versions)
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
)

app.command("run")(run_command)
app.command("inspect")(inspect_command)
app.command("solvers")(solvers_command)
app.command("convergence")(convergence_command)
app.command("sweep")(sweep_command)
app.command("explain")(explain_command)
app.command("animate")(animate_command)
app.command("scenes")(scenes_command)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"particlesim {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Show the version."
    ),
) -> None:
    """Run, check and compare particle-system simulations."""


def main() -> None:
    """Entry point: run the app under the top-level error handler (no tracebacks; see run_reporting_errors)."""
    import sys

    from particlesim.cli.common import run_reporting_errors

    code = run_reporting_errors(app)
    h5md = sys.modules.get("particlesim.output.h5md")
    if h5md is not None and h5md.unclosed_files():
        # HDF5 could not close a file (the disk is full): its own clean-up at exit would crash
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
