"""``particlesim run SCENE``: integrate a scene, write trajectory.h5 and plots."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from particlesim.cli.common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_INVALID,
    EXIT_TERMINATED,
    EXIT_USAGE,
    DurationOverride,
    EngineOption,
    SetAssignments,
    SolverOptionAssignments,
    SolverOverride,
    StepOverride,
    ThreadsOption,
    fail,
    implementation_choice,
    is_terminal,
    notify_stderr,
    scene_errors,
    scene_overrides,
)
from particlesim.size_limits import DEFAULT_MAX_STEPS


def _engine_label(engine: str, threads: int) -> str:
    """``compiled, 2 threads`` or ``numpy``."""
    from particlesim.implementation import Engine, Implementation

    return Implementation(Engine(engine), threads).label


def format_profile(profile: dict[str, Any]) -> str:
    """The ``--profile`` table as plain text."""
    rows = [("effect", "kind", "calls", "time [s]", "share", "µs/call")]
    for e in profile["effects"]:
        rows.append(
            (
                e["name"],
                e["kind"],
                str(e["calls"]),
                f"{e['time_s']:.4f}",
                f"{100 * e['share']:.1f}%",
                f"{e['us_per_call']:.2f}",
            )
        )
    rows.append(
        (
            "other",
            "solver, checks, output",
            "",
            f"{profile['other_time_s']:.4f}",
            f"{100 * profile['other_share']:.1f}%",
            "",
        )
    )
    lines = ["  profile:", *_table(rows)]
    lines.append(
        f"    {profile['evaluations_per_step']:.3g} derivative evaluations per step, "
        f"{profile['us_per_step']:.2f} µs per step"
    )
    if profile.get("note"):
        lines.append(f"    note: {profile['note']}")
    if profile.get("phases"):
        table = [("kernel phase", "time [s]", "share", "covers")]
        for ph in profile["phases"]:
            table.append(
                (ph["name"], f"{ph['time_s']:.4f}", f"{100 * ph['share']:.1f}%", ph["covers"])
            )
        lines += _table(table)
    return "\n".join(lines)


def _table(rows: Sequence[tuple[str, ...]]) -> list[str]:
    """Rows of cells as indented lines, each column as wide as its widest cell."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    cells = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return ["    " + line.rstrip() for line in cells]


def run_command(
    scene: Annotated[
        Path | None,
        typer.Argument(
            help="Scene file (YAML) or a bundled scene's name (`particlesim scenes`); "
            "or give --from instead."
        ),
    ] = None,
    solver: SolverOverride = None,
    h: StepOverride = None,
    duration: DurationOverride = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Output folder (default results/<name>/).")
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print one JSON summary instead of text.")
    ] = False,
    no_plots: Annotated[
        bool, typer.Option("--no-plots", help="Skip trajectory.png and energy.png.")
    ] = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Overwrite the results particlesim wrote in an existing output folder "
            "(nothing else is removed).",
        ),
    ] = False,
    from_file: Annotated[
        Path | None,
        typer.Option(
            "--from",
            help="Re-run exactly the scene stored in a trajectory.h5 (overrides apply on top).",
        ),
    ] = None,
    max_steps: Annotated[
        int,
        typer.Option("--max-steps", min=1, help="Refuse runs of more steps than this (exit 3)."),
    ] = DEFAULT_MAX_STEPS,
    set_: SetAssignments = None,
    solver_option: SolverOptionAssignments = None,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Refuse (exit 3) a scene whose h is unstable for its solver on the stiffest mode.",
        ),
    ] = False,
    max_energy_growth: Annotated[
        float | None,
        typer.Option(
            "--max-energy-growth",
            min=1.0,
            help="Stop as diverged (exit 4) when |K| + |U| exceeds this factor of its initial value.",
        ),
    ] = None,
    profile: Annotated[
        bool,
        typer.Option(
            "--profile",
            help="Time each effect: calls, total time, share of the step, evaluations per step.",
        ),
    ] = False,
    animate: Annotated[
        bool, typer.Option("--animate", help="Also write animation.gif (see `animate`).")
    ] = False,
    engine: EngineOption = None,
    threads: ThreadsOption = None,
    author: Annotated[
        str | None,
        typer.Option(
            "--author",
            metavar="NAME",
            help="The file's h5md author (default $PARTICLESIM_AUTHOR, else git's user.name, "
            "else $USER).",
        ),
    ] = None,
) -> None:
    """Run a scene and store its trajectory (H5MD), energies and plots."""
    from particlesim.build import load
    from particlesim.outdir import OutputFolderError
    from particlesim.runner import default_out_dir, run
    from particlesim.stability import diagnose

    if (scene is None) == (from_file is None):
        raise fail(
            "error: give either a SCENE file or --from results/X/trajectory.h5 (exactly one)",
            EXIT_USAGE,
        )

    t0 = time.perf_counter()
    chosen_engine, chosen_threads = implementation_choice(engine, threads)
    with scene_errors():
        overrides = scene_overrides(
            solver=solver,
            h=h,
            duration=duration,
            solver_options=solver_option,
            assignments=set_,
        )
        if from_file is not None:
            from particlesim.replay import load_stored

            setup = load_stored(from_file, overrides, profile=profile)
        else:
            setup = load(str(scene), overrides=overrides, profile=profile)
    setup.engine, setup.threads = chosen_engine, chosen_threads
    stability = diagnose(setup.system, setup.solver, setup.h)
    if not stability.ok:
        where = setup.source.problem(("solver",), "")
        loc = str(where).rsplit(": ", 1)[0]
        if strict:
            raise fail(f"error: {loc}: {stability.message} (--strict)", EXIT_INVALID)
        typer.echo(f"warning: {loc}: {stability.message}", err=True)
    from particlesim.config.errors import SceneError
    from particlesim.sanity import start_errors, start_warnings

    with scene_errors():  # a non-finite start (exit 3)
        if errors := start_errors(setup):
            raise SceneError(errors)
    for problem in start_warnings(setup):  # inside a collider, outside a container
        if strict:
            raise fail(f"error: {problem} (--strict)", EXIT_INVALID)
        typer.echo(f"warning: {problem}", err=True)
    out_dir = out if out is not None else default_out_dir(setup)
    setup_time = time.perf_counter() - t0

    # the plots' matplotlib import, in a helper process while the kernels load and the run runs
    # (started before the progress bar's thread: a process with other threads is not forked)
    from particlesim.output import plot_worker

    worker = plot_worker.start() if not no_plots else None
    progress_cb = None
    bar = None
    if is_terminal() and not json_out:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("t = {task.fields[t]:.4g} s"),
            TimeRemainingColumn(),
            transient=True,
        )
        task = bar.add_task(setup.name, total=setup.duration, t=0.0)
        bar.start()

        def progress_cb(steps: int, t: float) -> None:
            bar.update(task, completed=t - setup.state.t, t=t)

    try:
        with scene_errors():
            summary = run(
                setup,
                out_dir,
                plots=not no_plots,
                animate=animate,
                force=force,
                progress=progress_cb,
                setup_time_s=setup_time,
                max_steps=max_steps,
                max_energy_growth=max_energy_growth,
                stability=stability,
                notify=notify_stderr,
                plot_worker=worker,
                author=author,
            )
    except OutputFolderError as exc:  # exists (no --force), locked, or not particlesim's
        raise fail(f"error: {exc}", EXIT_USAGE) from None
    finally:
        if bar is not None:
            bar.stop()
        if worker is not None:
            worker.close()  # (a no-op once it has drawn)

    if json_out:
        typer.echo(summary.to_json())
    else:
        typer.echo(
            f"{summary.name}: {summary.status} — {summary.steps} steps of {summary.solver} (h = {summary.h:g} s) "
            f"to t = {summary.t_final:.6g} s, {summary.force_evaluations} force evaluations, "
            f"{summary.wall_time_s:.3f} s ({_engine_label(summary.engine, summary.threads)})"
            + (
                f" ({summary.stats['accepted']} accepted, {summary.stats['rejected']} rejected steps)"
                if "accepted" in summary.stats
                else ""
            )
            + "\n"
            f"  energy {summary.energy_initial:.9g} -> {summary.energy_final:.9g} J, "
            f"max relative error {summary.max_relative_energy_error:.3e}\n"
            f"  wrote {summary.output}" + "".join(f"\n  wrote {p}" for p in summary.plots)
        )
        if summary.max_relative_energy_balance_error is not None:
            typer.echo(
                f"  dissipated {summary.energy_dissipated:.9g} J; kinetic + potential + dissipated "
                f"max relative error {summary.max_relative_energy_balance_error:.3e}"
            )
        if summary.collisions is not None:
            typer.echo(f"  {summary.collisions} collisions")
        if summary.engine_note:
            typer.echo(f"  numpy engine: {summary.engine_note}")
        if summary.profile is not None:
            typer.echo(format_profile(summary.profile))
    if summary.status == "diverged":
        typer.echo(f"error: {summary.message}", err=True)
        raise typer.Exit(EXIT_DIVERGED)
    if summary.status == "interrupted":
        typer.echo(f"{summary.message}; kept {summary.frames} frames in {summary.output}", err=True)
        raise typer.Exit(EXIT_TERMINATED if summary.signal == "SIGTERM" else EXIT_INTERRUPTED)
