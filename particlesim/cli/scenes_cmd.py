"""``particlesim scenes``: list the bundled scenes, or copy one out to start from."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from particlesim.cli.common import EXIT_USAGE, JsonInsteadOfText, fail


def scenes_command(
    folder: Annotated[
        Path | None,
        typer.Argument(
            metavar="[DIR]", help="With --copy: the folder to write into (default: here)."
        ),
    ] = None,
    copy: Annotated[
        str | None,
        typer.Option(
            "--copy", metavar="NAME", help="Write the bundled scene NAME into DIR to start from."
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="With --copy: overwrite an existing file.")
    ] = False,
    json_out: JsonInsteadOfText = False,
) -> None:
    """List the bundled scenes (a name works wherever a scene file is expected).

    `particlesim run kepler` runs the bundled kepler.yaml (an existing file of that name wins);
    `particlesim scenes --copy kepler my_scenes/` writes it out to edit.
    """
    import json

    from particlesim import bundled

    if copy is None:
        if folder is not None or force:
            raise fail("error: DIR and --force go with --copy NAME", EXIT_USAGE)
        scenes = bundled.list_bundled()
        sweeps = bundled.list_bundled(sweeps=True)
        if json_out:
            typer.echo(
                json.dumps(
                    {
                        "scenes": [{"name": s.name, "description": s.description} for s in scenes],
                        "sweeps": [{"name": s.name, "description": s.description} for s in sweeps],
                        "folder": str(bundled.configs_dir()),
                    }
                )
            )
            return
        width = max(len(s.name) for s in [*scenes, *sweeps])
        for s in scenes:
            typer.echo(f"{s.name.ljust(width)}  {s.description}")
        if sweeps:
            typer.echo("\nsweeps (particlesim sweep NAME):")
            for s in sweeps:
                typer.echo(f"{s.name.ljust(width)}  {s.description}")
        return
    try:
        target = bundled.copy(copy, folder if folder is not None else Path("."), overwrite=force)
    except bundled.BundledSceneError as exc:
        raise fail(f"error: {exc}", EXIT_USAGE) from None
    if json_out:
        typer.echo(json.dumps({"copied": copy, "path": str(target)}))
    else:
        typer.echo(f"wrote {target}")
