"""Compiled steppers on the generated kernels, with the numpy steppers' contract.

:func:`compiled_stepper` makes one for a registered solver: explicit tableaux
(:class:`CompiledRK`), splitting methods (:class:`CompiledSplitting`) and embedded pairs
(:class:`CompiledAdaptive`), on the kernel module that :mod:`particlesim.fast.generate` writes
for the scene's effects. Creating a stepper loads (or, the first time, compiles) its kernels,
so that cost lands in the run's set-up time. Same failure contract as the numpy steppers (the
finite check after every step, the failing step, time and particles, the last finite state
kept), same evaluation counts, and the same post-step contract (system.PostStep): the
colliders' tallies are added to each collider's ``collisions`` and ``dissipated``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

import particlesim.fast.generate as gen
from particlesim.fast.plan import BLOCK, Plan, Unsupported
from particlesim.fast.threads import use_threads
from particlesim.solvers.adaptive import AdaptiveRKStepper
from particlesim.solvers.base import Failure, FixedStepper, Stepper, first_bad_particles
from particlesim.solvers.tableau import ButcherTableau, EmbeddedPair
from particlesim.state import FloatArray, velocity_rows
from particlesim.system import System

COMPILING = "compiling kernels for this scene, once"
PARALLEL_POINTS = 8 * BLOCK  # particles from which point-law passes run over threads
PARALLEL_PAIRS = 1 << 15  # receiver-source pairs from which pair passes run over threads

Notify = Callable[[str], None]


def _parallel(plan: Plan) -> bool:
    """Whether the scene is big enough for the threaded variant (decided by the scene only,
    so that the same compiled code runs whatever the thread count)."""
    pairs = sum(
        (plan.n if p.receivers is None else len(p.receivers))
        * (plan.n if p.sources is None else len(p.sources))
        for p in plan.pair
    )
    return plan.n >= PARALLEL_POINTS or pairs >= PARALLEL_PAIRS


class Kernels:
    """The loaded kernel module of one scene, its parameter tuple and the thread count."""

    def __init__(
        self,
        system: System,
        threads: int,
        notify: Notify | None,
        tableau: ButcherTableau | None = None,
        compensated: bool = False,
    ):
        self.plan = gen.make_plan(system, compensated)
        self.parallel = parallel = _parallel(self.plan)
        text = gen.module_source(self.plan, parallel, compensated, tableau)
        self.key = gen.source_key(text, self.plan.functions)
        self.module = gen.load(text, self.key)
        self.prm = self.plan.args()
        self.threads = max(1, int(threads))
        self.notify = notify
        self.notified = False
        self.system = system
        lines = self.plan.lines
        index = {name: int(slot[1:]) for name, slot in lines.items()}
        self.hits: np.ndarray = self.prm[index["hits"]]
        self.diss: np.ndarray = self.prm[index["diss"]]

    def set_threads(self) -> None:
        use_threads(self.threads)

    def call(self, name: str, *args: Any) -> Any:
        """Call kernel ``name``; the first call in a process loads it from numba's cache or
        compiles it, and a compile is announced (once per scene) through ``notify``."""
        fn = getattr(self.module, name)
        self.set_threads()
        if fn.signatures or self.notify is None or self.notified:
            return fn(*args)
        with _announce(self):
            return fn(*args)

    def collect(self) -> None:
        """Add the post-step tallies of the last call to the colliders; reset them."""
        if not self.plan.post:
            return
        for e, hits, diss in zip(self.system.post_step, self.hits, self.diss, strict=False):
            e.collisions += int(hits)
            e.dissipated += float(diss)
        self.hits[:] = 0
        self.diss[:] = 0.0

    def warm(self, y: FloatArray) -> None:
        """Compile or load the energy kernel now (set-up time, not the run's)."""
        self.energies(y, fresh=True)

    def energies(self, y: FloatArray, fresh: bool = True) -> tuple[float, float]:
        kin, pot = self.call("energies", y, self.system.m, self.prm, fresh)
        return float(kin), float(pot)


@contextmanager
def _announce(kernels: Kernels) -> Iterator[None]:
    """Tell ``kernels.notify`` (once) right before numba compiles anything; a kernel loaded
    from numba's on-disk cache compiles nothing and says nothing."""
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            if not kernels.notified and kernels.notify is not None:
                kernels.notified = True
                kernels.notify(COMPILING)

        def on_end(self, ev: Any) -> None:
            pass

    with event.install_listener("numba:compile", _Listener()):
        yield


def _stage_tables(
    a_terms: Sequence[Sequence[tuple[int, float]]], s: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row i's nonzero terms [(j, a_ij)] as (a_idx, a_cf) of shape (s, max(s, 1)) and a_cnt."""
    a_idx = np.zeros((s, max(s, 1)), dtype=np.int64)
    a_cf = np.zeros((s, max(s, 1)))
    a_cnt = np.zeros(s, dtype=np.int64)
    for i, terms in enumerate(a_terms):
        a_cnt[i] = len(terms)
        for t, (j, coef) in enumerate(terms):
            a_idx[i, t], a_cf[i, t] = j, coef
    return a_idx, a_cf, a_cnt


def _padded_terms(terms: Sequence[tuple[int, float]]) -> tuple[np.ndarray, np.ndarray]:
    """A weight row's nonzero terms as (indices, coefficients), padded by one entry."""
    return (
        np.array([j for j, _ in terms] + [0], dtype=np.int64),
        np.array([cf for _, cf in terms] + [0.0]),
    )


class _KernelStepper:
    """What every stepper on a generated kernel module (``self.kernels``) shares: it is
    compiled, threaded when its kernels are, and hands the loops its per-step energy statistics
    (PLAN.md I2) packed as et (8,) = [track, E0, max |E - E0|, max |E + D - E0|,
    max |K| + |U|, K, U, D at the call's start]."""

    compiled = True
    tracks_every_step = True
    kernels: Kernels

    @property
    def parallel(self) -> bool:
        """Whether the kernels run over threads (the scene is big enough)."""
        return self.kernels.parallel


class _CompiledFixed(_KernelStepper, FixedStepper):
    """Shared bookkeeping of the fixed-step compiled steppers."""

    def __init__(
        self,
        kernels: Kernels,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool,
    ):
        super().__init__(system, y0, t0, t_end, h, compensated)
        self.kernels = kernels
        self.m = system.m
        self.inv_m = np.ascontiguousarray(system.inv_m)
        # the Kahan carry, or a (2, d, 1) dummy the kernels recognise by its shape
        if not compensated:
            self.comp = np.zeros((2, system.d, 1))
        self.acc_valid = False

    def _run(
        self, y: FloatArray, out: FloatArray, h: float, h_last: float, k0: int, k1: int, n: int
    ) -> tuple[int, bool, int, float, bool]:
        """Steps k0 .. k1-1: (taken, failed, evaluations, dissipated work, state changed)."""
        raise NotImplementedError

    def advance(self, n: int) -> None:
        if self.failure is not None:
            return
        stop = min(self.n_steps, self.steps + max(n, 0))
        self.et = self._energy_in()
        done, failed, evals, work, _ = self._run(
            self.y, self.out, self.h, self.h_last, self.steps, stop, self.n_steps
        )
        self._energy_out(self.et)
        self.kernels.collect()
        self.dissipated += work
        if done % 2:  # the loop swaps its two buffers after every good step
            self.y, self.out = self.out, self.y
        self.system.evaluations += evals
        self.steps += done
        self.t = self.time_at(self.steps)
        if failed:
            self.failure = Failure(self.steps + 1, self.t, first_bad_particles(self.out))

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        """One step of length h from ``y`` into ``out`` (the FixedStepper API)."""
        self.et = np.zeros(8)
        _, _, evals, _, _ = self._run(np.ascontiguousarray(y), out, h, h, 0, 1, 1)
        self.system.evaluations += evals

    def energies(self) -> tuple[float, float]:
        """Kinetic and potential energy (J) at ``self.y``, compiled (pair potentials from the
        last force pass when it was at these positions)."""
        return self.kernels.energies(self.y, fresh=not self.acc_valid)


class CompiledRK(_CompiledFixed):
    """Any explicit Butcher tableau: the fused per-particle pass for point-law scenes, the
    stage-array loop (:func:`particlesim.fast.loops.rk_steps`) otherwise."""

    def __init__(
        self,
        tableau: ButcherTableau,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        threads: int,
        notify: Notify | None,
        compensated: bool = False,
    ):
        kernels = Kernels(system, threads, notify, tableau, compensated)
        super().__init__(kernels, system, y0, t0, t_end, h, compensated)
        self.tableau = tableau
        s = tableau.stages
        self.fused = kernels.plan.local
        _, a_terms, b_terms = tableau.float_terms
        self.a_idx, self.a_cf, self.a_cnt = _stage_tables(a_terms, s)
        self.b_cnt = len(b_terms)
        self.b_idx, self.b_cf = _padded_terms(b_terms)
        if not self.fused:
            self.K = np.zeros((s, 2, system.d, system.n))
            self.xs = np.empty((system.d, system.n))
        self.advance(0)  # compile or load the loop now (set-up time)
        kernels.warm(self.y)

    def _run(
        self, y: FloatArray, out: FloatArray, h: float, h_last: float, k0: int, k1: int, n: int
    ) -> tuple[int, bool, int, float, bool]:
        kern = self.kernels
        if self.fused:
            done, failed, work, changed = kern.call(
                "rk_fused",
                y,
                out,
                h,
                h_last,
                k0,
                k1,
                n,
                self.m,
                self.inv_m,
                kern.prm,
                self.comp,
                self.et,
            )
        else:
            done, failed, work, changed = kern.call(
                "rk_steps", y, out, self.K, self.xs, self.a_idx, self.a_cf, self.a_cnt,
                self.b_idx, self.b_cf, self.b_cnt, h, h_last, k0, k1, n, self.m, self.inv_m,
                kern.prm, self.comp, self.et,
            )  # fmt: skip
        return done, bool(failed), self.tableau.stages * (done + int(failed)), work, changed


class CompiledSplitting(_CompiledFixed):
    """Drift/kick splitting methods (:func:`particlesim.fast.loops.split_steps`)."""

    def __init__(
        self,
        ops: Sequence[tuple[str, object]],
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        threads: int,
        notify: Notify | None,
        compensated: bool = False,
    ):
        kernels = Kernels(system, threads, notify, None, compensated)
        super().__init__(kernels, system, y0, t0, t_end, h, compensated)
        for kind, _ in ops:
            if kind not in ("drift", "kick"):
                raise Unsupported(f"unknown splitting operation {kind!r}")
        self.ops = [(kind, float(c)) for kind, c in ops]  # type: ignore[arg-type]
        self.kinds = np.array([0 if k == "drift" else 1 for k, _ in self.ops], dtype=np.int64)
        self.coefs = np.array([c for _, c in self.ops], dtype=np.float64)
        self.acc = np.empty_like(velocity_rows(self.y))
        self.track = bool(system.nonconservative)
        self.advance(0)
        kernels.warm(self.y)

    def invalidate(self) -> None:
        self.acc_valid = False

    def _run(
        self, y: FloatArray, out: FloatArray, h: float, h_last: float, k0: int, k1: int, n: int
    ) -> tuple[int, bool, int, float, bool]:
        kern = self.kernels
        valid_in = self.acc_valid and y is self.y  # the cache describes self.y only
        done, failed, evals, valid, work, changed = kern.call(
            "split_steps", y, out, self.acc, valid_in, self.kinds, self.coefs, h, h_last, k0,
            k1, n, self.m, self.inv_m, kern.prm, self.comp, self.track, self.et,
        )  # fmt: skip
        self.acc_valid = bool(valid) if y is self.y else False
        return done, bool(failed), evals, work, changed


class CompiledAdaptive(_KernelStepper, AdaptiveRKStepper):
    """An embedded pair with the step controller compiled
    (:func:`particlesim.fast.loops.adaptive_steps`); state, stats and failure messages are the
    numpy stepper's. A pair with ``b_low`` (DOP853) runs the combined estimator."""

    def __init__(
        self,
        pair: EmbeddedPair,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        threads: int,
        notify: Notify | None,
        **options: Any,
    ):
        super().__init__(pair, system, y0, t0, t_end, h, **options)
        self.kernels = Kernels(system, threads, notify)
        self.inv_m = np.ascontiguousarray(system.inv_m)
        c, a, b, e, e_low = pair.float_terms
        self.a_idx, self.a_cf, self.a_cnt = _stage_tables(a, pair.stages)
        self.c_arr = np.array(c)
        self.b_idx, self.b_cf = _padded_terms(b)
        self.e_idx, self.e_cf = _padded_terms(e)
        self.e3_idx, self.e3_cf = _padded_terms(e_low)
        self.K = np.zeros((pair.stages, 2, system.d, system.n))
        self.xs = np.empty((system.d, system.n))
        self.P = np.zeros(pair.stages)
        self.comp = np.zeros((2, system.d, 1))
        self.advance(0)
        self.kernels.warm(self.y)

    def advance(self, n: int) -> None:
        if self.done:
            return
        kern = self.kernels
        et = self._energy_in()
        out = kern.call(
            "adaptive_steps", self.y, self.y_new, self.K, self.xs, self.err, self.a_idx,
            self.a_cf, self.a_cnt, self.c_arr, self.b_idx, self.b_cf, len(self.b), self.e_idx,
            self.e_cf, len(self.e), self.e3_idx, self.e3_cf, len(self.e_low), self.fsal,
            self.t, self.t_end, self.h, self.max_step, self.min_step, self.rtol, self.atol,
            self.err_old, self.rejected_last, self.k1_valid, self.P, max(n, 0), self.safety,
            self.fac_min, self.fac_max, self.alpha, self.beta, self.k_exp, self.system.m,
            self.inv_m, kern.prm, self.comp, et,
        )  # fmt: skip
        self._energy_out(et)
        (taken, t, h, err_old, rejected_last, k1_valid, last_h, rejected, evals, work, swaps,
         status, h_fail, nonfinite, _changed) = out  # fmt: skip
        kern.collect()
        if swaps % 2:
            self.y, self.y_new = self.y_new, self.y
        self.t = float(t)
        self.h = float(h)
        self.err_old = float(err_old)
        self.rejected_last = bool(rejected_last)
        self.k1_valid = bool(k1_valid)
        if taken:
            self.last_h = float(last_h)
        self.steps += taken
        self.stats["accepted"] += taken
        self.stats["rejected"] += rejected
        self.system.evaluations += evals
        self.dissipated += work
        if status == 1:
            self._fail(float(h_fail), bool(nonfinite))

    def energies(self) -> tuple[float, float]:
        return self.kernels.energies(self.y, fresh=True)


def compiled_stepper(
    solver: Any,
    system: System,
    y0: FloatArray,
    t0: float,
    t_end: float,
    h: float,
    options: Mapping[str, Any] | None = None,
    *,
    threads: int = 1,
    notify: Notify | None = None,
) -> Stepper:
    """The compiled stepper of registered ``solver`` (a SolverInfo) for this run, or
    :class:`Unsupported` with the reason when the compiled engine cannot run it."""
    opts = dict(options or {})
    # the method as data: the factory's own (what the numpy stepper would run), else the entry's
    make = getattr(solver, "make", None)
    data = dict(getattr(solver, "method", None) or {})
    for key in ("tableau", "ops", "pair"):
        if getattr(make, key, None) is not None:
            data[key] = getattr(make, key)
    family = getattr(solver, "family", "")
    if family == "explicit" and "tableau" in data:
        compensated = bool(opts.pop("compensated", False))
        _no_more(solver, opts)
        return CompiledRK(data["tableau"], system, y0, t0, t_end, h, threads, notify, compensated)
    if family == "symplectic" and "ops" in data:
        compensated = bool(opts.pop("compensated", False))
        _no_more(solver, opts)
        return CompiledSplitting(
            data["ops"], system, y0, t0, t_end, h, threads, notify, compensated
        )
    if family == "adaptive" and "pair" in data:
        pair: EmbeddedPair = data["pair"]
        keys = {"rtol", "atol", "min_step", "max_step"}
        adaptive = {k: opts.pop(k) for k in list(opts) if k in keys}
        _no_more(solver, opts)
        return CompiledAdaptive(pair, system, y0, t0, t_end, h, threads, notify, **adaptive)
    raise Unsupported(f"solver {getattr(solver, 'name', solver)!r} has no compiled stepper")


def _no_more(solver: Any, opts: Mapping[str, Any]) -> None:
    if opts:
        keys = ", ".join(sorted(opts))
        raise Unsupported(f"{getattr(solver, 'name', solver)}: options {keys} run on numpy")


def post_apply(
    law: Any, m: FloatArray, d: int
) -> Callable[[FloatArray, FloatArray, float], tuple[int, float, bool]]:
    """One post-step law alone, compiled: ``apply(y_old, y_new, h) -> (hits, dissipated,
    changed)`` corrects y_new (2, d, n) in place, as the generated loops do after a step (for
    the colliders' compiled-vs-reference tests)."""

    class _Effect:
        kind = "post"
        collisions = 0
        dissipated = 0.0

        def law(self) -> Any:
            return law

        def apply(self, *args: Any) -> bool:  # pragma: no cover - the numpy path is not used
            raise NotImplementedError

        def cost_class(self, n: int) -> str:  # pragma: no cover
            return "O(n)"

    system = System([], np.ascontiguousarray(m, np.float64), d, post_step=[_Effect()])
    kernels = Kernels(system, 1, None)
    comp = np.zeros((2, d, 1))

    def apply(y_old: FloatArray, y_new: FloatArray, h: float) -> tuple[int, float, bool]:
        changed = kernels.call("post_pass", y_old, y_new, h, system.m, kernels.prm, comp)
        hits, diss = int(kernels.hits[0]), float(kernels.diss[0])
        kernels.hits[:] = 0
        kernels.diss[:] = 0.0
        return hits, diss, bool(changed)

    return apply
