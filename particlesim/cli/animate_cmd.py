"""``particlesim animate FILE.h5``: render a recorded run to an animated GIF or an MP4."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from particlesim.cli.common import EXIT_INVALID, EXIT_USAGE, JsonInsteadOfText, fail

EXIT_ENCODER = 1


class View(str, Enum):
    xy = "xy"
    xz = "xz"
    yz = "yz"
    iso = "iso"


def animate_command(
    file: Annotated[
        Path,
        typer.Argument(
            help="Trajectory file (H5MD) written by `particlesim run`; FILE.partial is read "
            "when the run did not finish."
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Output file, .gif or .mp4 (default: animation.gif beside FILE)."
        ),
    ] = None,
    fps: Annotated[
        float, typer.Option("--fps", help="Playback frames per second (GIF: at most 50).")
    ] = 25,
    every: Annotated[
        int | None,
        typer.Option(
            "--every", min=1, help="Draw every K-th recorded frame (default: fit --max-frames)."
        ),
    ] = None,
    max_frames: Annotated[
        int,
        typer.Option(
            "--max-frames", min=2, help="Frame budget when --every is not given (evenly spaced)."
        ),
    ] = 300,
    trail: Annotated[
        int,
        typer.Option("--trail", min=0, help="Fading trail over the last T drawn frames (0: none)."),
    ] = 0,
    size: Annotated[str, typer.Option("--size", help="Image size WxH in pixels.")] = "640x480",
    view: Annotated[
        View | None,
        typer.Option("--view", help="Projection of a 3-D run (default iso); 2-D runs are xy."),
    ] = None,
    json_out: JsonInsteadOfText = False,
) -> None:
    """Render a run's recorded frames to an animated GIF (or MP4 with ffmpeg)."""
    import json

    from particlesim.output.animation import (
        AnimationError,
        AnimationUsageError,
        EncoderError,
        animate,
        describe,
        parse_size,
    )

    target = out if out is not None else _default_out(file)
    try:
        info = animate(
            file,
            target,
            fps=fps,
            every=every,
            max_frames=max_frames,
            trail=trail,
            size=parse_size(size),
            view=view.value if view is not None else None,
        )
    except AnimationUsageError as exc:
        raise fail(f"error: {exc}", EXIT_USAGE) from None
    except AnimationError as exc:
        raise fail(f"error: {exc}", EXIT_INVALID) from None
    except EncoderError as exc:
        raise fail(f"error: {exc}", EXIT_ENCODER) from None
    if info.source != file:
        typer.echo(f"note: {file} does not exist; read {info.source}", err=True)
    typer.echo(json.dumps(info.to_dict()) if json_out else describe(info))


def _default_out(file: Path) -> Path:
    return file.parent / "animation.gif"
