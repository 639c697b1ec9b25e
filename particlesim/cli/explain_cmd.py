"""``particlesim explain SCENE``: what a run would simulate and cost, without running it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from particlesim.cli.common import (
    DurationOverride,
    SetAssignments,
    SolverOptionAssignments,
    SolverOverride,
    StepOverride,
    scene_errors,
    scene_overrides,
)


def explain_command(
    scene: Annotated[Path, typer.Argument(help="Scene file (YAML) or a bundled scene's name.")],
    solver: SolverOverride = None,
    h: StepOverride = None,
    duration: DurationOverride = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    set_: SetAssignments = None,
    solver_option: SolverOptionAssignments = None,
) -> None:
    """Show what a scene would simulate and cost, without running it.

    Lists the effects, the particles each acts on and its cost class, the solver's evaluations
    per step, the estimated size of trajectory.h5 and the stability verdict for h.
    """
    from particlesim.build import load
    from particlesim.explain import explain, format_explain

    with scene_errors():
        overrides = scene_overrides(
            solver=solver,
            h=h,
            duration=duration,
            solver_options=solver_option,
            assignments=set_,
        )
        setup = load(str(scene), overrides=overrides)
    info = explain(setup)
    typer.echo(json.dumps(info) if json_out else format_explain(info))
