"""``particlesim convergence [SCENE]``: how accurate each solver is, and what that costs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from particlesim.cli.choices import ReferenceChoice
from particlesim.cli.common import (
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_INVALID,
    EXIT_ORDER_CHECK,
    EXIT_USAGE,
    EngineOption,
    SetAssignments,
    ThreadsOption,
    fail,
    implementation_choice,
    is_terminal,
    notify_stderr,
    parse_solver_options,
    scene_errors,
    scene_overrides,
)
from particlesim.size_limits import DEFAULT_MAX_STEPS

if TYPE_CHECKING:
    from particlesim.analysis.convergence import ConvergenceResult

DEFAULT_SCENE = "kepler_orbit.yaml"


def bundled_scene(name: str = DEFAULT_SCENE) -> Path:
    """The bundled scene ``name`` (package data, see :mod:`particlesim.bundled`)."""
    from particlesim import bundled

    path = bundled.find(name)
    if path is None:
        raise fail(
            f"error: the bundled scene {name} is missing from {bundled.configs_dir()} "
            "(a broken installation); pass a SCENE file",
            EXIT_USAGE,
        )
    return path


def _tolerance_name(name: str) -> str:
    from particlesim.analysis.convergence import tolerance_keys
    from particlesim.solvers import SOLVERS

    return tolerance_keys(SOLVERS[name])[0] if name in SOLVERS else "rtol"


def _fmt(x: float | None, spec: str = ".3e") -> str:
    return "—" if x is None else format(x, spec)


def print_tables(result: ConvergenceResult) -> None:
    """The rich tables: one per solver, then the summary."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console(highlight=False, width=None if is_terminal() else 140)
    console.print(
        f"[bold]{escape(result.scene)}[/bold] ({escape(result.scene_file)}), "
        f"t = {result.duration:g} s"
    )
    console.print(
        escape(f"reference: {result.reference.get('description', result.reference['type'])}")
    )
    for note in result.notes:
        console.print(escape(f"note: {note}"))
    for s in result.solvers:
        if not s.rows:
            continue
        adaptive = any(r.rtol is not None for r in s.rows)
        engine = s.engine if s.engine != "compiled" else f"compiled, {s.threads} threads"
        t = Table(
            title=f"{s.solver} (declared order {s.order}, {', '.join(s.kinds)}; {engine})"
            + (f"\nnumpy engine: {s.engine_note}" if s.engine_note else "")
        )
        if adaptive:  # the swept option's own name (rtol; epsilon for ias15)
            t.add_column(_tolerance_name(s.name), justify="right")
        t.add_column(escape("mean h [s]" if adaptive else "h [s]"), justify="right")
        for col in ("steps", "evals", "wall [s]", "cpu [s]", "error [m]", "error/s [m/s]"):
            t.add_column(escape(col), justify="right")
        if not adaptive:
            t.add_column(escape("local error [m]"), justify="right")
        t.add_column("fit", justify="left")
        for r in s.rows:
            cells = [f"{r.rtol:.0e}"] if adaptive else []
            cells += [
                f"{r.h:.4g}",
                str(r.steps),
                str(r.force_evaluations),
                f"{r.wall_time_s:.3g}",
                _fmt(r.cpu_time_s, ".3g"),
                _fmt(r.error),
                _fmt(r.error_per_second),
            ]
            if not adaptive:
                cells.append(_fmt(r.local_error))
            cells.append(r.role if r.status == "completed" else r.status)
            t.add_row(*cells)
        console.print(t)
    summary = Table(title="observed orders (fitted on the asymptotic range)")
    for col in (
        "solver",
        "declared",
        "observed",
        "local (expected)",
        "best h [s]",
        "best error [m]",
    ):
        summary.add_column(escape(col), justify="right" if col != "solver" else "left")
    summary.add_column("check")
    summary.add_column("notes", overflow="fold")
    for s in result.solvers:
        local = (
            f"{_fmt(s.observed_local_order, '.2f')} ({s.expected_local_order})"
            if s.expected_local_order is not None
            else "—"
        )
        check = {"fail": "[red]FAIL[/red]", "undetermined": "[yellow]?[/yellow]"}.get(
            s.check, s.check
        )
        notes = escape("; ".join(x for x in (s.note, s.fit_note) if x))
        summary.add_row(
            s.solver,
            str(s.order),
            _fmt(s.observed_order, ".2f"),
            local,
            _fmt(s.best_h, ".4g"),
            _fmt(s.best_error),
            check if s.status == "measured" else s.status,
            notes,
        )
    console.print(summary)


def convergence_command(
    scene: Annotated[
        Path | None,
        typer.Argument(
            help=f"Scene file (YAML) or bundled scene name; default the bundled {DEFAULT_SCENE}."
        ),
    ] = None,
    solver: Annotated[
        list[str] | None,
        typer.Option(
            "--solver",
            help="Solver to measure (repeatable); 'all' for the whole registry; with options "
            "NAME:KEY=VALUE[,KEY=VALUE...], e.g. 'rk4:compensated=true'.",
        ),
    ] = None,
    levels: Annotated[
        int, typer.Option("--levels", help="Number of step sizes (h halves each time).")
    ] = 8,
    h0: Annotated[
        float | None, typer.Option("--h0", help="Largest step size [s] (default: the scene's h).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default results/<name>/convergence/)."),
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print one JSON object instead of the tables.")
    ] = False,
    check: Annotated[
        bool,
        typer.Option(
            "--check", help="Exit 6 when an observed order is more than 0.2 below the declared one."
        ),
    ] = False,
    repeats: Annotated[
        int | None,
        typer.Option(
            "--repeats", help="Timed runs per step size (default: repeat short runs up to 0.5 s)."
        ),
    ] = None,
    reference: Annotated[
        ReferenceChoice | None,
        typer.Option("--reference", help="Override the scene's reference."),
    ] = None,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="Skip the PNG plots.")] = False,
    engine: EngineOption = None,
    threads: ThreadsOption = None,
    set_: SetAssignments = None,
    solver_option: Annotated[
        list[str] | None,
        typer.Option(
            "--solver-option",
            "-O",
            metavar="KEY=VALUE",
            help="Set a solver option on every measured solver (repeatable), e.g. "
            "-O compensated=true.",
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Replace an earlier study's files in the output folder (nothing else is removed).",
        ),
    ] = False,
    max_steps: Annotated[
        int,
        typer.Option(
            "--max-steps", min=1, help="Refuse studies whose finest run takes more steps (exit 3)."
        ),
    ] = DEFAULT_MAX_STEPS,
) -> None:
    """Measure observed orders, errors and cost of solvers as h halves; write tables and plots."""
    from particlesim.analysis.variants import SolverVariant, parse_variant, validated
    from particlesim.build import load
    from particlesim.config.overrides import Origin
    from particlesim.references import REFERENCE_PARAMS
    from particlesim.solvers import SOLVERS

    if levels < 2:
        raise fail("error: --levels must be at least 2", EXIT_USAGE)
    if h0 is not None and not h0 > 0:
        raise fail("error: --h0 must be positive", EXIT_USAGE)
    if repeats is not None and repeats < 1:
        raise fail("error: --repeats must be at least 1", EXIT_USAGE)
    ref_params = None
    if reference is not None:
        ref_params = REFERENCE_PARAMS[reference.value](type=reference.value)
    chosen_engine, chosen_threads = implementation_choice(engine, threads)
    scene_path = scene if scene is not None else bundled_scene()
    with scene_errors():
        setup = load(str(scene_path), overrides=scene_overrides(assignments=set_))
        options = parse_solver_options(solver_option) if solver_option else {}
    setup.engine, setup.threads = chosen_engine, chosen_threads
    variants = []
    for spec in solver or [setup.solver.name]:
        try:
            with scene_errors():
                variants += (
                    [SolverVariant(n) for n in SOLVERS]
                    if spec.strip() == "all"
                    else [parse_variant(spec, "--solver")]
                )
        except ValueError as exc:
            raise fail(f"error: {exc}", EXIT_USAGE) from None
    if options:  # -O: the same options on every measured solver (a variant's own win)
        where = Origin("--solver-option " + " ".join(solver_option or []))
        try:
            with scene_errors():
                variants = [validated(v.name, {**options, **v.options}, where) for v in variants]
        except ValueError as exc:
            raise fail(f"error: {exc}", EXIT_USAGE) from None

    from particlesim.outdir import CONVERGENCE_FILES, OutputFolder, OutputFolderError
    from particlesim.size_limits import check_convergence_steps

    if any(not SOLVERS[v.name].adaptive for v in variants):  # adaptive ones sweep tolerances
        ref = ref_params if ref_params is not None else setup.scene.reference
        refine = getattr(ref, "refine", 4) if ref is None or ref.type == "numerical" else 1
        with scene_errors():  # the size guard, as for run: refused before anything runs
            check_convergence_steps(
                setup.duration, h0 or setup.h, levels, setup.source, max_steps, refine
            )

    out_dir = out if out is not None else Path("results") / setup.name / "convergence"
    try:  # checked, marked and locked before anything is measured (particlesim.outdir)
        folder = OutputFolder.claim(out_dir, "convergence", force=force, own=CONVERGENCE_FILES)
    except OutputFolderError as exc:
        raise fail(f"error: {exc}", EXIT_USAGE) from None
    with folder:
        _measure_and_write(
            setup, variants, levels, h0, ref_params, repeats, out_dir, json_out, no_plots, check
        )


def _measure_and_write(
    setup: Any,
    variants: list[Any],
    levels: int,
    h0: float | None,
    ref_params: Any,
    repeats: int | None,
    out_dir: Path,
    json_out: bool,
    no_plots: bool,
    check: bool,
) -> None:
    from particlesim.analysis.convergence import measure

    status = None
    progress = None
    if is_terminal() and not json_out:
        from rich.console import Console

        status = Console(stderr=True).status("measuring ...")
        status.start()

        def progress(msg: str) -> None:
            assert status is not None
            status.update(f"measuring: {msg}")

    try:
        with scene_errors():
            result = measure(
                setup,
                variants,
                levels=levels,
                h0=h0,
                reference=ref_params,
                repeats=repeats,
                progress=progress,
                notify=notify_stderr,
            )
    except ValueError as exc:
        raise fail(f"error: {exc}", EXIT_USAGE) from None
    except FloatingPointError as exc:  # the numerical reference diverged
        raise fail(f"error: {exc}; use a smaller --h0", EXIT_DIVERGED) from None
    finally:
        if status is not None:
            status.stop()

    data = result.to_dict()
    files: list[Any] = []
    from particlesim.output.convergence_files import write_results

    try:
        files += write_results(data, out_dir)
        if not no_plots and any(s["rows"] for s in data["solvers"]):
            from particlesim.output.convergence_plots import plot_convergence

            files += list(plot_convergence(data, out_dir))
    except OSError as exc:
        raise fail(f"error: cannot write to {out_dir}: {exc}", EXIT_USAGE) from None
    if json_out:
        typer.echo(json.dumps(data))
    else:
        print_tables(result)
        for f in files:
            typer.echo(f"wrote {f}")
    if result.interrupted:
        typer.echo("interrupted: kept the solvers measured so far", err=True)
        raise typer.Exit(EXIT_INTERRUPTED)
    if not any(s.rows for s in result.solvers):
        reasons = "; ".join(f"{s.solver}: {s.note}" for s in result.solvers)
        raise fail(f"error: no solver could be measured on this scene ({reasons})", EXIT_INVALID)
    if check and result.failed_check:
        bad = ", ".join(
            f"{s.solver} (declared {s.order}, observed {_fmt(s.observed_order, '.2f')})"
            for s in result.failed_check
        )
        raise fail(f"order check failed: {bad}", EXIT_ORDER_CHECK)
