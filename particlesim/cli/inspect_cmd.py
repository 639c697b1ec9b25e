"""``particlesim inspect FILE``: what a trajectory file holds, also a killed run's ``.partial``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from particlesim.cli.common import JsonInsteadOfText, scene_errors


def inspect_command(
    file: Annotated[Path, typer.Argument(help="A trajectory.h5 (or trajectory.h5.partial).")],
    json_out: JsonInsteadOfText = False,
) -> None:
    """Say what a trajectory file holds: scene, solver, frames, status, last time, energy error."""
    from particlesim.output.inspect import inspect_file

    with scene_errors():
        report = inspect_file(file)
    if json_out:
        typer.echo(report.to_json())
    else:
        typer.echo("\n".join(report.lines()))
