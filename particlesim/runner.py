"""One run, end to end: integrate a built scene, write its HDF5 file and plots, summarize."""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from particlesim import drawing, jsonutil
from particlesim.build import Setup
from particlesim.config.errors import SceneError
from particlesim.energy import EnergyObserver
from particlesim.engine import Outcome, integrate
from particlesim.interrupt import StopRequest, stop_requests
from particlesim.outdir import OutputExistsError, OutputFolder
from particlesim.output.h5md import OutputWriteError, TrajectoryWriter
from particlesim.output.plot_worker import PlotWorker
from particlesim.size_limits import DEFAULT_MAX_STEPS, check_size
from particlesim.solvers.base import Failure, Stepper
from particlesim.stability import StabilityReport, diagnose
from particlesim.state import FloatArray, velocity_rows

__all__ = ["OutputExistsError", "RunSummary", "default_out_dir", "run"]


@dataclass
class RunSummary:
    """What ``particlesim run --json`` prints."""

    name: str
    status: str
    solver: str
    h: float
    duration: float
    steps: int
    force_evaluations: int
    wall_time_s: float
    setup_time_s: float
    t_final: float
    energy_initial: float
    energy_final: float
    max_relative_energy_error: float
    frames: int
    output: str
    plots: list[str] = field(default_factory=list)
    failure: dict[str, Any] | None = None
    message: str = ""
    stats: dict[str, int] = field(default_factory=dict)  # rk45: accepted / rejected steps
    solver_options: dict[str, Any] = field(default_factory=dict)
    stability: dict[str, Any] | None = None  # the pre-run StabilityReport
    warnings: list[str] = field(default_factory=list)
    # kinetic + potential + dissipated bookkeeping (scenes with non-conservative effects)
    energy_dissipated: float = 0.0
    max_relative_energy_balance_error: float | None = None
    # J removed by the method itself (backward Euler's numerical damping); None for the others
    numerical_dissipation: float | None = None
    collisions: int | None = None  # impacts on colliders over the run (scenes with colliders)
    profile: dict[str, Any] | None = None  # per-effect cost (run --profile)
    signal: str | None = None  # "SIGINT" or "SIGTERM" when a signal stopped the run
    engine: str = "numpy"  # the implementation that stepped the run: "compiled" or "numpy"
    threads: int = 1  # threads its kernels used
    engine_note: str | None = None  # why numpy ran when the compiled engine was asked for
    # what max_relative_energy_error covers: "every step", or "recorded frames" for a stepper
    # that cannot track every step
    energy_statistics: str = "every step"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        """Strict JSON: non-finite numbers (a diverged run's energy) become null."""
        return jsonutil.dumps(self.to_dict())


def default_out_dir(setup: Setup) -> Path:
    """``results/<name>``; a name that is no folder name (set by hand) is a ValueError."""
    from particlesim.config.names import name_problem

    problem = name_problem(setup.name)
    if problem is not None:
        raise ValueError(f"scene name: {problem}")
    return Path("results") / setup.name


def _diagnosis(setup: Setup, outcome: Outcome) -> str:
    f = outcome.failure
    if f is None:
        return ""
    who = ", ".join(str(p) for p in f.particles) or "?"
    if f.reason == "non-finite state":
        return (
            f"diverged at step {f.step} (t = {f.t:.6g} s): {f.reason} of particle(s) {who}; "
            f"kept {outcome.steps} good steps. Try a smaller h (now {setup.h:g}) or a more stable "
            f"solver (verlet for conservative scenes, or an implicit one for stiff springs)"
        )
    # solvers and checks with their own diagnosis (step-size underflow, solve failure, energy)
    where = f", particle(s) {who}" if f.particles else ""
    return (
        f"diverged at step {f.step} (t = {f.t:.6g} s){where}: {f.reason}; "
        f"kept {outcome.steps} good steps"
    )


def energy_growth_check(setup: Setup, factor: float) -> Callable[[Stepper], Failure | None]:
    """A check for :func:`integrate`: fail when |K| + |U| exceeds ``factor`` x its initial value.

    The mechanical energy scale |K| + |U| (J) is used rather than K + U, so that scenes with
    E0 = 0 or E0 < 0 (bound orbits) are covered; it is checked at every recorded block of steps.
    """
    system = setup.system

    def scale(y: FloatArray) -> float:
        return abs(system.kinetic_energy(y)) + abs(system.potential_energy(y))

    e0 = scale(setup.state.y)

    def check(stepper: Stepper) -> Failure | None:
        e = scale(stepper.y)
        if e <= factor * e0 or (e0 == 0 and e == 0):
            return None
        v = velocity_rows(stepper.y)
        ke = 0.5 * system.m * np.einsum("dn,dn->n", v, v)
        top = [int(i) for i in np.argsort(-ke)[:3]]
        grown = f"{e / e0:.3g}x" if e0 > 0 else f"from 0 to {e:.3g} J"
        return Failure(
            stepper.steps,
            stepper.t,
            top,
            reason=(
                f"energy scale |K| + |U| grew {grown} (limit {factor:g}x): the integration is "
                f"unstable; try a smaller h (now {setup.h:g}) or a more stable solver"
            ),
        )

    return check


def run(
    setup: Setup,
    out_dir: str | Path | None = None,
    *,
    plots: bool = True,
    animate: bool = False,
    force: bool = False,
    progress: Callable[[int, float], None] | None = None,
    setup_time_s: float = 0.0,
    max_steps: float | None = DEFAULT_MAX_STEPS,
    handle_signals: bool = True,
    max_energy_growth: float | None = None,
    stability: StabilityReport | None = None,
    notify: Callable[[str], None] | None = None,
    author: str | None = None,
    plot_worker: PlotWorker | None = None,
) -> RunSummary:
    """Integrate ``setup`` and write ``trajectory.h5`` (and plots) into ``out_dir``.

    Before anything is written the size limits (:mod:`particlesim.size_limits`) refuses runs of more
    than ``max_steps`` steps or whose file would not fit on the disk (SceneError). With
    ``handle_signals`` (and in the main thread), SIGINT and SIGTERM stop the integration between
    steps; the file is then saved with status "interrupted" and ``summary.signal`` names the
    signal.

    ``animate``: also write ``animation.gif`` (``particlesim.output.animation``), from the file.
    ``max_energy_growth``: stop as "diverged" when |K| + |U| exceeds that factor of its initial
    value (see :func:`energy_growth_check`). ``stability``: the pre-run report (computed when None);
    an unstable verdict becomes a warning in the summary (``particlesim run --strict`` refuses
    such a run before calling this). ``notify(message)``: told before kernels are compiled for a
    scene whose combination is not cached yet (see :mod:`particlesim.implementation`).
    ``author``: the file's ``h5md/author@name`` (default
    :func:`particlesim.output.h5md.default_author`). ``plot_worker``: a helper process that
    draws the plots (:mod:`particlesim.output.plot_worker`, started early by the CLI so that
    matplotlib loads while the run runs); the same files either way.
    """
    if stability is None:
        stability = diagnose(setup.system, setup.solver, setup.h)
    warnings = [] if stability.ok else [f"stability: {stability.message}"]
    from particlesim.sanity import start_errors, start_warnings

    if errors := start_errors(setup):  # a non-finite start cannot take a step
        raise SceneError(errors)
    warnings += [f"start: {p.message}" for p in start_warnings(setup)]
    out = Path(out_dir) if out_dir is not None else default_out_dir(setup)
    check_size(
        duration=setup.duration,
        h=setup.h,
        every=setup.every,
        layout=setup.trajectory_layout,
        source=setup.source,
        out_dir=out,
        max_steps=max_steps,
        force=force,
    )
    # the folder is checked, marked and locked for the whole run (particlesim.outdir)
    with (
        OutputFolder.claim(out, "run", force=force),
        stop_requests() if handle_signals else nullcontext(StopRequest()) as stop,
    ):
        return _run(
            setup,
            out,
            plots,
            animate,
            progress,
            setup_time_s,
            stop,
            max_energy_growth,
            stability,
            warnings,
            notify,
            author,
            plot_worker,
        )


def _run(
    setup: Setup,
    out: Path,
    plots: bool,
    animate: bool,
    progress: Callable[[int, float], None] | None,
    setup_time_s: float,
    should_stop: StopRequest,
    max_energy_growth: float | None,
    stability: StabilityReport,
    warnings: list[str],
    notify: Callable[[str], None] | None,
    author: str | None = None,
    plot_worker: PlotWorker | None = None,
) -> RunSummary:
    system = setup.system
    spec = setup.scene.output
    # making the stepper may compile or load compiled kernels: that is set-up, not integration
    made = time.perf_counter()
    stepper, implementation = setup.choose_stepper(notify)
    energy = EnergyObserver(stepper)  # tracks K + U after every step from here on
    setup_time_s += time.perf_counter() - made
    observables: dict[str, Callable[[], float]] = {}
    tracks = bool(system.nonconservative) or bool(system.post_step)
    if tracks:
        observables["dissipated_energy"] = lambda: stepper.energy_dissipated
    if stepper.damps_numerically:
        observables["numerical_dissipation"] = lambda: stepper.numerical_dissipation
    if system.post_step:
        counted = [0]

        def collisions_since_last_frame() -> float:
            total = sum(e.collisions for e in system.post_step)
            new, counted[0] = total - counted[0], total
            return new

        observables["collisions"] = collisions_since_last_frame
    writer = TrajectoryWriter(
        out / "trajectory.h5",
        n=setup.state.n,
        d=setup.state.d,
        masses=setup.state.m,
        energy=energy.energies,
        parameters={
            "name": setup.name,
            "scene_file": setup.source.file,
            "scene_text": setup.source.text,
            "resolved_scene": setup.scene.model_dump(mode="json"),
            "solver": setup.solver.name,
            "solver_order": setup.solver.order,
            "h": setup.h,
            "duration": setup.duration,
            "every": setup.every,
            "solver_options": setup.solver_options,
            "stability": stability.to_dict(),
            "drawables": drawing.to_json(setup.drawables()),  # what `animate` draws
            "engine": implementation.engine.value,
            "threads": implementation.threads,
            "engine_note": implementation.note,
        },
        flush_frames=spec.flush_frames,
        flush_seconds=spec.flush_seconds,
        observables=observables,
        charges=_charges(setup),
        author=author,
        connectivity=connectivity(setup),
    )
    evals0 = system.evaluations
    try:
        # a diverging run overflows on its way to inf: the engine detects and reports that
        with np.errstate(over="ignore", invalid="ignore"):
            check = energy_growth_check(setup, max_energy_growth) if max_energy_growth else None
            outcome = integrate(
                stepper, setup.every, [energy, writer], progress, check, should_stop=should_stop
            )
    except BaseException:
        # keep what was computed: close as "error" (renamed); if even that fails (the disk is
        # full, say), leave the .partial, whose committed frames stay readable
        try:
            writer.close("error")
        except OutputWriteError as saved:  # the disk is full: one line saying what was kept
            raise saved from None
        except Exception:
            writer.abort()
        raise
    message = _diagnosis(setup, outcome)
    failure = asdict(outcome.failure) if outcome.failure else None
    stop_signal = None
    if outcome.status == "interrupted":
        stop_signal = should_stop.signal_name or "SIGINT"  # no flag: a KeyboardInterrupt
        message = (
            f"interrupted by {stop_signal} at step {outcome.steps} (t = {outcome.t_final:.6g} s)"
        )
    evaluations = system.evaluations - evals0
    profile = (
        setup.profiler.report(outcome.wall_time_s, outcome.steps, evaluations, stepper.phases())
        if setup.profiler is not None
        else None
    )
    collisions = sum(e.collisions for e in system.post_step) if system.post_step else None
    extra: dict[str, Any] = {
        "steps": outcome.steps,
        "t_final": outcome.t_final,
        "force_evaluations": evaluations,
        "wall_time_s": outcome.wall_time_s,
        "failure": failure,
        "message": message,
        "stop_signal": stop_signal,
        "stats": outcome.stats,
        "warnings": warnings,
        "energy_initial": energy.energy_initial,
        "energy_final": energy.energy_final,
        "max_relative_energy_error": energy.max_relative_energy_error,
        "energy_statistics": "every step" if energy.every_step else "recorded frames",
    }
    if tracks:
        extra["energy_dissipated"] = stepper.energy_dissipated
        extra["max_relative_energy_balance_error"] = energy.max_relative_energy_balance_error
    if stepper.damps_numerically:
        extra["numerical_dissipation"] = stepper.numerical_dissipation
    if collisions is not None:
        extra["collisions"] = collisions
    if profile is not None:
        extra["profile"] = profile
    path = writer.close(outcome.status, extra)
    plot_files: list[str] = []
    if plots and writer.frames > 0:
        from particlesim.output.plots import plot_run

        drawn = (
            plot_worker.draw(path, out, setup.name)
            if plot_worker is not None
            else plot_run(path, out, setup.name)
        )
        plot_files = [str(p) for p in drawn]
    if animate and writer.frames > 0:
        from particlesim.output.animation import animate as animate_file

        plot_files.append(str(animate_file(path, out / "animation.gif").path))
    return RunSummary(
        name=setup.name,
        status=outcome.status,
        solver=setup.solver.name,
        h=setup.h,
        duration=setup.duration,
        steps=outcome.steps,
        force_evaluations=evaluations,
        wall_time_s=outcome.wall_time_s,
        setup_time_s=setup_time_s,
        t_final=outcome.t_final,
        energy_initial=energy.energy_initial,
        energy_final=energy.energy_final,
        max_relative_energy_error=energy.max_relative_energy_error,
        frames=writer.frames,
        output=str(path),
        plots=plot_files,
        failure=failure,
        message=message,
        stats=outcome.stats,
        signal=stop_signal,
        solver_options=setup.solver_options,
        stability=stability.to_dict(),
        warnings=warnings,
        energy_dissipated=stepper.energy_dissipated,
        max_relative_energy_balance_error=(
            energy.max_relative_energy_balance_error if tracks else None
        ),
        numerical_dissipation=stepper.numerical_dissipation if stepper.damps_numerically else None,
        collisions=collisions,
        profile=profile,
        engine=implementation.engine.value,
        threads=implementation.threads,
        engine_note=implementation.note,
        energy_statistics="every step" if energy.every_step else "recorded frames",
    )


def connectivity(setup: Setup) -> dict[str, np.ndarray]:
    """The scene's bonds for ``/connectivity`` of the file: each name an effect declared in its
    drawing (:class:`particlesim.drawing.Links` ``bonds``; springs: ``springs``) -> the particle
    index pairs (P, 2), in scene order (empty dict: none)."""
    bonds: dict[str, list[tuple[int, int]]] = {}
    for item in setup.drawables():
        if isinstance(item, drawing.Links) and item.bonds:
            bonds.setdefault(item.bonds, []).extend(item.pairs)
    return {name: np.asarray(pairs, dtype=np.int64).reshape(-1, 2) for name, pairs in bonds.items()}


def _charges(setup: Setup) -> np.ndarray | None:
    from particlesim.build import build_charges

    return build_charges(setup.scene)
