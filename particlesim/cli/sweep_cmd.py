"""``particlesim sweep SWEEP.yaml``: run a grid of scene variants in parallel, check, report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from particlesim.cli.choices import ExecutorChoice
from particlesim.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_SWEEP_FAILED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    EngineOption,
    SetAssignments,
    ThreadsOption,
    fail,
    implementation_choice,
    is_terminal,
    scene_errors,
    scene_overrides,
)
from particlesim.implementation import Engine
from particlesim.size_limits import DEFAULT_MAX_STEPS


def _label(values: dict[str, Any]) -> str:
    return " ".join(f"{k}={v}" for k, v in values.items())


def member_implementation(
    engine: Engine | None, threads: int | None, jobs: int | None
) -> tuple[str, int]:
    """The engine and threads every member asks for: ``--engine`` / ``--threads`` (else the
    environment variables); without either, the cores shared out among the parallel workers
    (``--jobs``, default one per core), so that members do not compete for them."""
    import os

    from particlesim.implementation import THREADS_ENV, available_cores

    chosen, count = implementation_choice(engine, threads)
    if threads is None and not os.environ.get(THREADS_ENV, "").strip():
        workers = jobs or available_cores()
        count = max(1, available_cores() // workers)
    return chosen.value, count


def sweep_command(
    sweep_file: Annotated[
        Path,
        typer.Argument(
            metavar="SWEEP", help="Sweep file (YAML) or a bundled sweep's name (sweeps/...)."
        ),
    ],
    jobs: Annotated[
        int | None,
        typer.Option("--jobs", "-j", min=1, help="Parallel workers (default: number of cores)."),
    ] = None,
    executor: Annotated[
        ExecutorChoice, typer.Option("--executor", help="local (process pool) or dask.")
    ] = ExecutorChoice.local,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            metavar="ADDRESS",
            help="Dask scheduler, e.g. tcp://host:8786 (default: a local cluster).",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default results/sweeps/<name>/)."),
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the summary as one JSON object.")
    ] = False,
    max_steps: Annotated[
        int,
        typer.Option("--max-steps", min=1, help="Refuse members of more steps than this (exit 3)."),
    ] = DEFAULT_MAX_STEPS,
    resume: Annotated[
        bool, typer.Option("--resume", help="Reuse finished members; run only the others.")
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Remove an earlier sweep in the output folder.")
    ] = False,
    set_: SetAssignments = None,
    solver_option: Annotated[
        list[str] | None,
        typer.Option(
            "--solver-option",
            "-O",
            metavar="KEY=VALUE",
            help="Set a solver option on every member's solver (repeatable), e.g. -O rtol=1e-9.",
        ),
    ] = None,
    engine: EngineOption = None,
    threads: ThreadsOption = None,
) -> None:
    """Run every member of a sweep, write summary.csv/json/md and sweep.png, apply the checks."""
    import json
    import signal

    from particlesim import bundled
    from particlesim.outdir import OutputFolderError
    from particlesim.sweep import (
        ExecutorUnavailable,
        default_out_dir,
        load_sweep,
        open_executor,
        run_sweep,
    )
    from particlesim.sweep.driver import SweepStop

    if scheduler and executor is not ExecutorChoice.dask:
        raise fail("error: --scheduler needs --executor dask", EXIT_USAGE)
    if resume and force:
        raise fail("error: --resume and --force exclude each other", EXIT_USAGE)
    try:
        with scene_errors():
            sweep = load_sweep(
                bundled.resolve(sweep_file),
                scene_overrides(assignments=set_),
                scene_overrides(solver_options=solver_option),
                max_steps=max_steps,
            )
    except KeyboardInterrupt:
        raise typer.Exit(EXIT_INTERRUPTED) from None
    out_dir = out if out is not None else default_out_dir(sweep)
    from particlesim.sweep.driver import check_output_size

    with scene_errors():  # the size guard, before any worker starts
        check_output_size(sweep, out_dir, force=force)
    total = len(sweep.members)
    chosen_engine, chosen_threads = member_implementation(engine, threads, jobs)

    bar = task = None
    if is_terminal() and not json_out:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[last]}"),
            transient=True,
        )
        task = bar.add_task(sweep.name, total=total, last="")
    done = 0

    def on_member(member: Any, row: dict[str, Any], reused: bool) -> None:
        nonlocal done
        done += 1
        note = f"{_label(member.values)}: {row.get('status')}" + (" (reused)" if reused else "")
        if bar is not None and task is not None:
            bar.update(task, advance=1, last=note)
        elif not json_out:
            typer.echo(f"[{done}/{total}] {member.name} {note}", err=True)

    stop = SweepStop()
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in handlers:
        signal.signal(sig, lambda signum, frame: stop.request(signum))
    try:
        with open_executor(executor.value, jobs, scheduler) as pool:
            if bar is not None:
                bar.start()
            try:
                result = run_sweep(
                    sweep,
                    pool,
                    out_dir,
                    resume=resume,
                    force=force,
                    on_member=on_member,
                    stop=stop,
                    engine=chosen_engine,
                    threads=chosen_threads,
                )
            finally:
                if bar is not None:
                    bar.stop()
    except OutputFolderError as exc:  # exists (no --resume/--force), locked, not particlesim's
        raise fail(f"error: {exc}", EXIT_USAGE) from None
    except ExecutorUnavailable as exc:
        raise fail(f"error: {exc}", EXIT_USAGE) from None
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)

    if json_out:
        typer.echo(json.dumps(result.to_dict(), default=str))
    else:
        _print_human(result)
    if result.interrupted:
        typer.echo(
            f"interrupted; finished members are kept in {result.out} (continue with --resume)",
            err=True,
        )
        raise typer.Exit(EXIT_TERMINATED if stop.signum == signal.SIGTERM else EXIT_INTERRUPTED)
    if not result.passed:
        for r in result.failed_members:
            values = _label({k: r.get(k) for k in sweep.keys})
            typer.echo(
                f"error: member {r['member']} ({values}) {r.get('status')}: {r.get('message', '')}",
                err=True,
            )
        for c in result.checks:
            for v in c.violations:
                typer.echo(f"error: check failed: {c.description}: {_violation(v)}", err=True)
        raise typer.Exit(EXIT_SWEEP_FAILED)


def _violation(v: dict[str, Any]) -> str:
    ident = {
        k: val
        for k, val in v.items()
        if k not in ("value", "reason") and not isinstance(val, list) and val is not None
    }
    return f"{_label(ident)}: {v.get('reason')}" if ident else str(v.get("reason"))


def _print_human(result: Any) -> None:
    from particlesim.sweep.report import markdown

    rows = result.rows
    completed = sum(r.get("status") == "completed" for r in rows)
    typer.echo(markdown(rows, result.sweep.keys, result.checks), nl=False)
    typer.echo(
        f"\n{result.sweep.name}: {completed}/{len(rows)} members completed"
        + (f" ({len(result.reused)} reused)" if result.reused else "")
        + f", {sum(c.passed for c in result.checks)}/{len(result.checks)} checks passed"
    )
    for path in result.files:
        typer.echo(f"  wrote {path}")
