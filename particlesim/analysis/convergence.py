"""Convergence sweeps: error and cost of each solver as the step size halves.

For every solver and step size h_i = h0 / 2^i (i < levels) one run of the whole scene gives the
global error at the end (largest position / velocity error over particles against the
reference), its cost (steps, derivative evaluations, median wall time of the stepping alone) and,
from a single step of h_i from the initial state, the local error. Orders are fitted by
:func:`particlesim.analysis.order.fit_order` on the asymptotic range only.

Adaptive solvers (``SolverInfo.adaptive``) have no step size to halve: they are swept over the
tolerance, rtol_i = 10^-(3 + i) with atol = rtol (down to 1e-13), and their order is fitted against the mean step
size duration / steps. Their orders are reported, not checked (a controller's tolerance
proportionality is not the method's order); they have no local error row.

Each solver is a :class:`~particlesim.analysis.variants.SolverVariant`: a registered solver with
options (``rk4:compensated=true``), so the same solver can be swept twice; its ``label`` names it
in every output. An adaptive variant's ``rtol`` is the loosest tolerance of its sweep and its
``atol``, when given, stays fixed (rtol_i = rtol 10^-i, atol_i = atol).

A solver that refuses the scene (a symplectic one on velocity-dependent forces) is reported as
``refused`` with the reason; it does not stop the others.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from particlesim.analysis.errors import series_error, solution_scale, state_error
from particlesim.analysis.order import OrderFit, fit_order
from particlesim.analysis.timing import median_times
from particlesim.analysis.variants import SolverVariant, as_variant, format_option
from particlesim.build import Setup, apply_overrides, build
from particlesim.config.errors import SceneError
from particlesim.config.load import validate_scene
from particlesim.implementation import Implementation, make_stepper
from particlesim.references import Reference, ReferenceParams, make_reference
from particlesim.references.numerical import NumericalReference
from particlesim.solvers import SolverInfo, Stepper, plan_steps
from particlesim.state import FloatArray

ORDER_TOLERANCE = 0.2  # flag an observed order more than this below the declared one
RTOL0 = 1e-3
RTOL_MIN = 1e-13  # tighter tolerances are below what double precision can control
SAMPLES = 200  # points of the error-over-time series
_ALL = 1 << 62


@dataclass
class Row:
    """One step size (or tolerance) of one solver."""

    h: float  # the step size (s); for adaptive solvers the mean step duration / steps
    steps: int
    force_evaluations: int
    wall_time_s: float  # median over ``repeats`` runs, of the stepping alone
    repeats: int
    error: float | None  # largest position error at the end (m); None: diverged
    velocity_error: float | None  # (m/s)
    error_per_second: float | None  # error / simulated duration (m/s)
    local_error: float | None  # one step of h from the initial state (m)
    local_velocity_error: float | None
    status: str = "completed"  # or "diverged"
    # the implementation that stepped (and was timed on) this row: "compiled" or "numpy", and
    # its thread count; decided by the scene, solver and options only, so a study's rows agree
    engine: str = ""
    threads: int = 1
    cpu_time_s: float | None = None  # median CPU time of this process over the same runs
    role: str = ""  # role in the global-order fit (see analysis.order)
    local_role: str = ""
    rtol: float | None = None  # adaptive solvers only: the swept tolerance (ias15: epsilon)


@dataclass
class SolverResult:
    solver: str  # the variant's label: "rk4", "rk4:compensated=true"
    order: int
    family: str
    kinds: list[str]
    status: str  # "measured", "refused", "failed", "interrupted"
    note: str = ""
    name: str = ""  # the registry name ("rk4")
    options: dict[str, Any] = field(default_factory=dict)  # the variant's options
    observed_order: float | None = None
    observed_local_order: float | None = None
    expected_local_order: int | None = None
    best_h: float | None = None
    best_error: float | None = None
    check: str = "not checked"  # "pass", "fail", "undetermined", "not checked"
    fit_note: str = ""
    local_fit_note: str = ""
    fit_h_range: list[float] | None = None
    rows: list[Row] = field(default_factory=list)
    error_over_time: dict[str, Any] | None = None
    engine: str = ""  # the implementation of every row (see Row.engine)
    threads: int = 1
    engine_note: str | None = None  # why numpy ran when the compiled engine was asked for


@dataclass
class ConvergenceResult:
    scene: str
    scene_file: str
    duration: float
    t0: float
    h0: float
    levels: int
    reference: dict[str, Any]
    solvers: list[SolverResult]
    interrupted: bool = False
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return _clean(asdict(self))

    @property
    def failed_check(self) -> list[SolverResult]:
        return [s for s in self.solvers if s.check in ("fail", "undetermined")]


def _clean(obj: Any) -> Any:
    """JSON-safe: non-finite floats become None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, np.floating):
        return _clean(float(obj))
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def step_times(t0: float, duration: float, h: float, stride: int) -> list[float]:
    """Times after every ``stride``-th step of a fixed-step run (and its end), as the steppers
    compute them (t0 + k h, the end exactly t0 + duration)."""
    n, _ = plan_steps(duration, h)
    ks = list(range(0, n, stride)) + [n]
    t_end = t0 + duration
    return [t_end if k >= n else t0 + k * h for k in ks]


class _Ref:
    """The reference with every state that will be asked for computed in one pass."""

    def __init__(self, reference: Reference):
        self.reference = reference
        self.cache: dict[float, tuple[FloatArray, float]] = {}

    def prefetch(self, times: Sequence[float]) -> None:
        ts = np.array(sorted(set(float(t) for t in times)))
        if isinstance(self.reference, NumericalReference):
            states, est, _ = self.reference.evaluate(ts)
        else:
            states, est = self.reference.states(ts), np.zeros(len(ts))
        for t, y, e in zip(ts, states, est, strict=True):
            self.cache[float(t)] = (y, float(e))

    def get(self, times: Sequence[float]) -> tuple[FloatArray, FloatArray]:
        missing = [t for t in times if float(t) not in self.cache]
        if missing:
            self.prefetch(missing)
        rows = [self.cache[float(t)] for t in times]
        return np.stack([r[0] for r in rows]), np.array([r[1] for r in rows])


def _setup_for(setup: Setup, variant: SolverVariant) -> Setup:
    """The scene built for ``variant`` (raises SceneError when the solver refuses it); the
    variant's options go on top of the scene's own options for that solver. The engine and
    threads asked for carry over."""
    src = apply_overrides(setup.source, variant.overrides())
    built = build(validate_scene(src), src)
    built.engine, built.threads = setup.engine, setup.threads
    return built


def _scene_options(setup: Setup, variant: SolverVariant) -> str:
    """The non-default options ``setup`` has beyond the variant's own (a scene with
    ``solver: {name: rk4, compensated: true}`` keeps them for its own solver), as ``k=v, ...``."""
    defaults = variant.info.params().model_dump()
    extra = {
        k: v
        for k, v in setup.solver_options.items()
        if k not in variant.options and v != defaults.get(k)
    }
    return ", ".join(f"{k}={format_option(v)}" for k, v in extra.items())


def _choose(
    setup: Setup, info: SolverInfo, t_end: float, h: float, **options: Any
) -> tuple[Stepper, Implementation]:
    """A stepper from the implementation chooser, and which implementation it is."""
    return make_stepper(
        info,
        setup.system,
        setup.state.y,
        setup.state.t,
        t_end,
        h,
        {**setup.solver_options, **options},
        engine=setup.engine,
        threads=setup.threads,
    )


def _make(setup: Setup, info: SolverInfo, t_end: float, h: float, **options: Any) -> Stepper:
    return _choose(setup, info, t_end, h, **options)[0]


def _measure(
    setup: Setup,
    info: SolverInfo,
    h: float,
    options: dict[str, Any],
    y_exact: FloatArray,
    repeats: int | None,
) -> Row:
    """One row: run to the end (median wall time over repeats) and the final-state error.

    The local (one-step) errors are left None for the caller to fill in.
    """
    st, wall, cpu, evals, impl = _run_to_end(setup, info, h, options)
    diverged = st.failure is not None
    err, verr = (None, None) if diverged else state_error(st.y, y_exact)

    def again() -> tuple[float, float]:
        _, w, c, _, again_impl = _run_to_end(setup, info, h, options)
        assert again_impl == impl  # one implementation for every run of a row
        return w, c

    wall_med, cpu_med, count = median_times(again, first=(wall, cpu), repeats=repeats)
    return Row(
        h=h,
        steps=st.steps,
        force_evaluations=evals,
        wall_time_s=wall_med,
        repeats=count,
        error=err,
        velocity_error=verr,
        error_per_second=None if err is None else err / float(setup.duration),
        local_error=None,
        local_velocity_error=None,
        status="diverged" if diverged else "completed",
        engine=impl.engine.value,
        threads=impl.threads,
        cpu_time_s=cpu_med,
    )


def _run_to_end(
    setup: Setup, info: SolverInfo, h: float, options: dict[str, Any]
) -> tuple[Stepper, float, float, int, Implementation]:
    """One run to the end: the stepper, the wall and CPU time of the stepping alone (making the
    stepper, which may compile or load kernels, is not timed), evaluations used, and the
    implementation that stepped it."""
    st, impl = _choose(setup, info, setup.state.t + setup.duration, h, **options)
    e0 = setup.system.evaluations
    with np.errstate(over="ignore", invalid="ignore"):
        cpu0 = time.process_time()
        start = time.perf_counter()
        while not st.done:
            st.advance(_ALL)
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu0
    return st, wall, cpu, setup.system.evaluations - e0, impl


def _check(info: SolverInfo, fit: OrderFit) -> str:
    if info.adaptive:
        return "not checked"
    if fit.order is None:
        return "pass" if fit.exact else "undetermined"
    return "fail" if fit.order < info.order - ORDER_TOLERANCE else "pass"


def measure(
    setup: Setup,
    solvers: Sequence[str | SolverVariant | Mapping[str, Any]],
    *,
    levels: int = 8,
    h0: float | None = None,
    reference: ReferenceParams | None = None,
    repeats: int | None = None,
    samples: int = SAMPLES,
    progress: Callable[[str], None] | None = None,
    notify: Callable[[str], None] | None = None,
) -> ConvergenceResult:
    """Sweep each solver over ``levels`` step sizes h0 / 2^i on ``setup``.

    A solver is a name (``"rk4"``), a variant spec (``"rk4:compensated=true"``), a
    :class:`SolverVariant` or a mapping like the scene's ``solver:`` one
    (``{"name": "rk4", "compensated": True}``); variants with the same label are measured once.
    Every variant is validated before anything is measured.

    Raises :class:`SceneError` when the reference does not fit the scene or a variant has an
    option its solver does not take (or a bad value), ValueError for bad arguments (an unknown
    solver, a malformed spec). Ctrl-C stops the sweep and returns what was measured (``interrupted``).

    Every row of a variant runs on one implementation (``setup.engine`` / ``setup.threads``, see
    :mod:`particlesim.implementation`), recorded in the rows; ``notify`` is told before kernels
    are compiled. Compile and load time is never inside a row's wall time.
    """
    if levels < 2:
        raise ValueError("levels must be at least 2")
    h0 = float(h0 if h0 is not None else setup.h)
    if not (h0 > 0 and math.isfinite(h0)):
        raise ValueError("h0 must be a positive number")
    if h0 > setup.duration:
        raise ValueError(f"h0 = {h0:g} s is longer than the scene's duration {setup.duration:g} s")
    variants: list[SolverVariant] = []
    for item in solvers:
        v = as_variant(item)
        if v.label not in {u.label for u in variants}:
            variants.append(v)
    for v in variants:
        if v.info.adaptive:
            _tolerances(v, levels)  # raises ValueError when the sweep would be empty
    say = progress or (lambda _msg: None)
    t0, duration = float(setup.state.t), float(setup.duration)
    t_end = t0 + duration
    hs = [h0 / 2**i for i in range(levels)]
    ref = _Ref(make_reference(setup, reference, finest_h=hs[-1]))
    h_plot = hs[levels // 2]
    n_plot, _ = plan_steps(duration, h_plot)
    plot_stride = max(1, n_plot // samples)
    plot_times = step_times(t0, duration, h_plot, plot_stride)
    needs_fixed = any(not v.info.adaptive for v in variants)
    wanted = [t_end] + ([t0 + h for h in hs] + plot_times if needs_fixed else [])
    say(f"reference: {ref.reference.type}")
    ref.prefetch(wanted)
    ys_ref_end, est_end = ref.get([t_end])
    scale = solution_scale(np.stack([setup.state.y, ys_ref_end[0]]))
    result = ConvergenceResult(
        scene=setup.name,
        scene_file=setup.source.file,
        duration=duration,
        t0=t0,
        h0=h0,
        levels=levels,
        reference=ref.reference.describe(),
        solvers=[],
    )
    try:
        for variant in variants:
            info = variant.info
            entry = SolverResult(
                variant.label,
                info.order,
                info.family,
                info.kinds(),
                "measured",
                name=variant.name,
                options=dict(variant.options),
            )
            result.solvers.append(entry)
            try:
                s_setup = _setup_for(setup, variant)
            except SceneError as exc:
                entry.status = "refused"
                entry.check = "not checked"
                entry.note = "; ".join(p.message for p in exc.problems)
                continue
            kept = _scene_options(s_setup, variant)
            if kept:
                entry.note = "with the scene's own options for this solver: " + kept
            try:
                # the implementation is decided once per variant (scene, solver, options; never
                # the run's length), and making this first stepper compiles or loads its kernels
                # before anything is timed
                _, impl = make_stepper(
                    info,
                    s_setup.system,
                    s_setup.state.y,
                    t0,
                    t_end,
                    hs[0] if not info.adaptive else s_setup.h,
                    s_setup.solver_options,
                    engine=s_setup.engine,
                    threads=s_setup.threads,
                    notify=notify,
                )
                entry.engine, entry.threads = impl.engine.value, impl.threads
                entry.engine_note = impl.note
                if info.adaptive:
                    _adaptive(entry, variant, s_setup, ref, levels, repeats, samples, scale, say)
                else:
                    _fixed(
                        entry,
                        info,
                        s_setup,
                        ref,
                        hs,
                        h_plot,
                        plot_stride,
                        plot_times,
                        repeats,
                        scale,
                        say,
                    )
            except (KeyboardInterrupt, SceneError):
                raise
            except Exception as exc:  # a solver that breaks must not hide the others
                entry.status = "failed"
                entry.check = "undetermined"
                entry.note = f"{type(exc).__name__}: {exc}"
    except KeyboardInterrupt:
        result.interrupted = True
        if result.solvers and result.solvers[-1].status == "measured":
            result.solvers[-1].status = "interrupted"
            result.solvers[-1].check = "not checked"
    result.reference = ref.reference.describe()
    if isinstance(ref.reference, NumericalReference):
        result.notes.append(
            "no analytic reference: errors are measured against "
            + ref.reference.description()
            + "; errors within 10x of that estimate are marked reference-limited"
        )
    return result


def _fill_fit(entry: SolverResult, info: SolverInfo, fit: OrderFit, local: OrderFit | None) -> None:
    rows = entry.rows
    for row, role in zip(rows, fit.roles, strict=True):
        row.role = role
    if local is not None:
        for row, role in zip(rows, local.roles, strict=True):
            row.local_role = role
        entry.observed_local_order = local.order
        entry.local_fit_note = local.note
    entry.observed_order = fit.order
    entry.fit_note = fit.note
    if fit.best_index is not None:
        entry.best_h = rows[fit.best_index].h
        entry.best_error = rows[fit.best_index].error
    if fit.fit_range is not None:
        entry.fit_h_range = [rows[fit.fit_range[0]].h, rows[fit.fit_range[1]].h]
    entry.check = _check(info, fit)


def _fixed(
    entry: SolverResult,
    info: SolverInfo,
    setup: Setup,
    ref: _Ref,
    hs: list[float],
    h_plot: float,
    stride: int,
    plot_times: list[float],
    repeats: int | None,
    scale: float,
    say: Callable[[str], None],
) -> None:
    t0, duration = float(setup.state.t), float(setup.duration)
    t_end = t0 + duration
    ys_end, est_end = ref.get([t_end])
    entry.expected_local_order = info.order + 1
    local_est: list[float | None] = []
    for h in hs:
        say(f"{entry.solver}: h = {h:.4g} s")
        row = _measure(setup, info, h, {}, ys_end[0], repeats)
        one = _make(setup, info, t0 + h, h)
        with np.errstate(over="ignore", invalid="ignore"):
            one.advance(1)
        ys_one, est_one = ref.get([t0 + h])
        local_est.append(float(est_one[0]))
        if one.failure is None:
            row.local_error, row.local_velocity_error = state_error(one.y, ys_one[0])
        entry.rows.append(row)
    fit = fit_order(
        hs,
        [r.error for r in entry.rows],
        steps=[r.steps for r in entry.rows],
        scale=scale,
        reference_error=[float(est_end[0])] * len(hs),
    )
    local = fit_order(
        hs,
        [r.local_error for r in entry.rows],
        steps=[1] * len(hs),
        scale=scale,
        reference_error=local_est,
    )
    _fill_fit(entry, info, fit, local)
    # error over time at one common h
    say(f"{entry.solver}: error over time at h = {h_plot:.4g} s")
    st = _make(setup, info, t_end, h_plot)
    ys = [st.y.copy()]
    with np.errstate(over="ignore", invalid="ignore"):
        while not st.done:
            st.advance(stride)
            if st.failure is not None:
                break
            ys.append(st.y.copy())
    times = plot_times[: len(ys)]
    y_ref, _ = ref.get(times)
    pos, vel = series_error(np.stack(ys), y_ref)
    entry.error_over_time = {
        "h": h_plot,
        "t": list(times),
        "error": pos.tolist(),
        "velocity_error": vel.tolist(),
    }


def tolerance_keys(info: SolverInfo) -> tuple[str, str | None]:
    """The option an adaptive solver's sweep varies (``rtol``; ``epsilon`` for ias15) and the
    absolute tolerance it holds (``atol``; None when the solver has none): the options class
    names them (``TOLERANCE``, ``ABSOLUTE_TOLERANCE``)."""
    return (
        getattr(info.params, "TOLERANCE", "rtol"),
        getattr(info.params, "ABSOLUTE_TOLERANCE", "atol"),
    )


def _tolerances(variant: SolverVariant, levels: int) -> list[float]:
    """The sweep of an adaptive variant: rtol0 10^-i (rtol0 = its ``rtol`` (or the option
    :func:`tolerance_keys` names) or RTOL0), one per level, down to RTOL_MIN."""
    key, _ = tolerance_keys(variant.info)
    rtol0 = float(variant.options.get(key, RTOL0))
    rtols = [r for r in (rtol0 * 10.0**-i for i in range(levels)) if r >= RTOL_MIN * (1 - 1e-9)]
    if len(rtols) < 2:
        raise ValueError(
            f"{variant.label}: the tolerance sweep starts at {key} = {rtol0:g} and may not go "
            f"below {RTOL_MIN:g}, which leaves fewer than 2 levels; give a looser {key}"
        )
    return rtols


def _adaptive(
    entry: SolverResult,
    variant: SolverVariant,
    setup: Setup,
    ref: _Ref,
    levels: int,
    repeats: int | None,
    samples: int,
    scale: float,
    say: Callable[[str], None],
) -> None:
    t0, duration = float(setup.state.t), float(setup.duration)
    t_end = t0 + duration
    ys_end, est_end = ref.get([t_end])
    info = variant.info
    rtols = _tolerances(variant, levels)
    key, abs_key = tolerance_keys(info)
    atol = variant.options.get(abs_key) if abs_key else None

    def tolerances(rtol: float) -> dict[str, float]:
        if abs_key is None:
            return {key: rtol}
        return {key: rtol, abs_key: rtol if atol is None else float(atol)}

    for rtol in rtols:
        say(f"{entry.solver}: {key} = {rtol:.0e}")
        opts = tolerances(rtol)
        row = _measure(setup, info, setup.h, opts, ys_end[0], repeats)
        row.h = duration / max(1, row.steps)  # adaptive: the mean step
        row.rtol = rtol
        entry.rows.append(row)
    fit = fit_order(
        [r.h for r in entry.rows],
        [r.error for r in entry.rows],
        steps=[r.steps for r in entry.rows],
        scale=scale,
        reference_error=[float(est_end[0])] * len(rtols),
    )
    _fill_fit(entry, info, fit, None)
    entry.note += "; " if entry.note else ""
    entry.note += (
        f"adaptive: swept over {key}"
        f"{'' if abs_key is None else f' = {abs_key}' if atol is None else f' ({abs_key} = {atol:g})'}; "
        "order fitted against the mean step size, not checked"
    )
    if isinstance(ref.reference, NumericalReference):
        entry.note += "; no error-over-time series (a numerical reference has no dense output)"
        return
    mid = entry.rows[len(rtols) // 2]
    assert mid.rtol is not None
    stride = max(1, mid.steps // samples)
    st = _make(setup, info, t_end, setup.h, **tolerances(mid.rtol))
    ts, ys = [st.t], [st.y.copy()]
    with np.errstate(over="ignore", invalid="ignore"):
        while not st.done:
            st.advance(stride)
            if st.failure is not None:
                break
            ts.append(st.t)
            ys.append(st.y.copy())
    pos, vel = series_error(np.stack(ys), ref.reference.states(np.array(ts)))
    entry.error_over_time = {
        "h": mid.h,
        "rtol": mid.rtol,
        "t": ts,
        "error": pos.tolist(),
        "velocity_error": vel.tolist(),
    }
