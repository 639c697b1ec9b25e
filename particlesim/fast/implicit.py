"""Compiled backward Euler and implicit midpoint: the numpy steppers' contract, each step one
call into :mod:`particlesim.fast.implicit_steps` (no Python in the step).

The linear algebra was chosen by measurement (``benchmarks/bench_cloth.py``, README): the
operator A = M - tau D - tau^2 K is *assembled* once per linearization into 3x3 blocks (one per
particle, one per spring) and solved by conjugate gradients preconditioned by one V-cycle of
smoothed-aggregation multigrid (:mod:`particlesim.fast.implicit_hierarchy`, its structure
built once per run) from 1024 particles with springs on; below, block Jacobi with a coarse
correction on 48 aggregates (:mod:`particlesim.fast.implicit_twolevel`), and the scene
compiles no multigrid. Against the matrix-free numpy solver (two scatter passes per product
through the forces' jvp) a product costs one pass over the stored blocks; the multigrid cuts the CG iterations of a 64 x 64 cloth
from ~260 (block Jacobi with a 48-aggregate coarse correction) to ~40 per step.

:func:`implicit_program` re-expresses a System as flat arrays by force kind (exact classes only:
a force this module does not know makes the scene :class:`Unsupported`, and the numpy stepper
runs). Nothing here imports numba until a stepper is made.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np

from particlesim.fast.cycles import SLOTS, phase_seconds
from particlesim.fast.implicit_hierarchy import preconditioner_arrays, spring_order
from particlesim.fast.plan import Unsupported  # the chooser then runs the numpy stepper
from particlesim.fast.threads import use_threads
from particlesim.forces.anchor import Anchor
from particlesim.forces.drag import LinearDrag
from particlesim.forces.gravity import UniformGravity
from particlesim.forces.quadratic_drag import QuadraticDrag
from particlesim.forces.spring import DampedSprings
from particlesim.forces.wind import Wind
from particlesim.solvers.base import Failure, first_bad_particles
from particlesim.solvers.contacts import Held
from particlesim.solvers.implicit import BackwardEulerStepper, ImplicitMidpointStepper
from particlesim.state import FloatArray, split_rows
from particlesim.system import System

JACOBIAN_MODES = {"auto": 0, "exact": 1, "definite": 2}
SPRING_FIELDS = ("sp_i", "sp_j", "sp_k", "sp_c", "sp_r")


@dataclass
class ImplicitProgram:
    """A System's forces as the flat arrays the implicit kernels read (d coordinates, n
    particles; E fluid terms, A anchor terms, P springs)."""

    f_const: FloatArray  # (d, n) N: the forces that depend on nothing (gravity)
    fl_on: np.ndarray  # (E, n) bool: who feels fluid term e (drag, quadratic drag, wind)
    fl_k: FloatArray  # (E,) kg/s linear coefficient
    fl_c: FloatArray  # (E,) kg/m quadratic coefficient
    fl_w: FloatArray  # (E, d) m/s the fluid's velocity (0 for drags)
    an_i: np.ndarray  # (A,) particle of each anchor term
    an_p: FloatArray  # (d, A) anchor points
    an_k: FloatArray  # (A,)
    an_c: FloatArray  # (A,)
    an_r: FloatArray  # (A,)
    sp_i: np.ndarray  # (P,)
    sp_j: np.ndarray  # (P,)
    sp_k: FloatArray  # (P,)
    sp_c: FloatArray  # (P,)
    sp_r: FloatArray  # (P,)

    def springs_in(self, order: np.ndarray) -> ImplicitProgram:
        """The same forces with the springs in ``order`` (a permutation)."""
        return replace(
            self,
            **{k: np.ascontiguousarray(getattr(self, k)[order]) for k in SPRING_FIELDS},
        )

    def args(self) -> tuple[Any, ...]:
        return (
            self.f_const,
            self.fl_on,
            self.fl_k,
            self.fl_c,
            self.fl_w,
            self.an_i,
            self.an_p,
            self.an_k,
            self.an_c,
            self.an_r,
            self.sp_i,
            self.sp_j,
            self.sp_k,
            self.sp_c,
            self.sp_r,
        )


def _members(idx: np.ndarray | None, n: int) -> np.ndarray:
    return np.arange(n, dtype=np.int64) if idx is None else np.asarray(idx, dtype=np.int64)


def implicit_program(system: System) -> ImplicitProgram:
    """The flat arrays of ``system``; :class:`Unsupported` for a force without a kernel here."""
    d, n = system.d, system.n
    f_const = np.zeros((d, n))
    fluids: list[tuple[np.ndarray, float, float, FloatArray]] = []
    anchors: list[tuple[np.ndarray, FloatArray, float, float, float]] = []
    springs: list[DampedSprings] = []
    for force in system.forces:
        kind = type(force)
        f: Any = force  # its parameter attributes, by exact class
        if kind is UniformGravity:
            sel = _members(f.idx, n)
            f_const[:, sel] += f.mg
        elif kind is LinearDrag:
            fluids.append((_members(f.idx, n), float(f.k), 0.0, np.zeros(d)))
        elif kind is QuadraticDrag:
            fluids.append((_members(f.idx, n), 0.0, float(f.c), np.zeros(d)))
        elif kind is Wind:
            fluids.append((_members(f.idx, n), float(f.k), float(f.c), f.w[:, 0].copy()))
        elif kind is Anchor:
            anchors.append((_members(f.idx, n), f.point[:, 0], float(f.k), float(f.c), float(f.r)))
        elif kind is DampedSprings:
            springs.append(f)
        else:
            raise Unsupported(f"force {getattr(f, 'kind', kind.__name__)!r} has no implicit kernel")
    fl_on = np.zeros((len(fluids), n), dtype=np.bool_)
    for e, (sel, *_) in enumerate(fluids):
        fl_on[e, sel] = True
    an_i = np.concatenate([a[0] for a in anchors]) if anchors else np.zeros(0, np.int64)
    an_p = (
        np.concatenate([np.repeat(a[1][:, None], len(a[0]), axis=1) for a in anchors], axis=1)
        if anchors
        else np.zeros((d, 0))
    )

    def per_anchor(j: int) -> FloatArray:
        if not anchors:
            return np.zeros(0)
        return np.concatenate([np.full(len(a[0]), a[j]) for a in anchors])

    def per_spring(attr: str, dtype: Any = np.float64) -> np.ndarray:
        if not springs:
            return np.zeros(0, dtype=dtype)
        return np.ascontiguousarray(np.concatenate([getattr(s, attr) for s in springs]), dtype)

    return ImplicitProgram(
        f_const=f_const,
        fl_on=fl_on,
        fl_k=np.array([f[1] for f in fluids], dtype=np.float64),
        fl_c=np.array([f[2] for f in fluids], dtype=np.float64),
        fl_w=np.array([f[3] for f in fluids], dtype=np.float64).reshape(len(fluids), d),
        an_i=an_i.astype(np.int64),
        an_p=np.ascontiguousarray(an_p, dtype=np.float64),
        an_k=per_anchor(2),
        an_c=per_anchor(3),
        an_r=per_anchor(4),
        sp_i=per_spring("i", np.int64),
        sp_j=per_spring("j", np.int64),
        sp_k=per_spring("k"),
        sp_c=per_spring("c"),
        sp_r=per_spring("r"),
    )


_FAILURES = {
    2: "conjugate gradients broke down (p.Ap <= 0): the linearized system is not positive "
    "definite (a strongly compressed spring, or a non-symmetric force Jacobian)",
    3: "conjugate gradients did not reach the relative residual {cg_tol:g} in {cg_max_iter} "
    "iterations",
    4: "newton iteration of the implicit midpoint rule did not converge to tol = {tol:g} in "
    "{max_iter} iterations",
}


class _CompiledImplicit:
    """Mixin: ``advance`` runs the compiled steps; everything else is the numpy stepper's."""

    compiled = True
    system: System
    y: FloatArray
    out: FloatArray

    def _setup_compiled(self, threads: int) -> None:
        self.c_m = np.ascontiguousarray(self.system.m)
        self.c_inv_m = np.ascontiguousarray(self.system.inv_m)
        self.c_free = np.ascontiguousarray((~self.system.fixed).astype(np.float64))
        program = implicit_program(self.system)
        # the springs grouped by chunk of particles: the multigrid's product with A runs
        # each chunk's springs over threads
        n = self.system.n
        self.program = program.springs_in(spring_order(n, program.sp_i, program.sp_j, self.c_free))
        self.prog = self.program.args()
        self.c_stats = np.zeros(4, dtype=np.int64)
        self.c_energy = np.zeros(2)
        # --profile: the kernels' phases in cycles (fast/cycles.py), and the wall time of the
        # kernel calls that counted them; empty (no counter read) otherwise
        profiling = self.system.profiler is not None
        self.c_prof = np.zeros(SLOTS if profiling else 0, dtype=np.int64)
        self.c_prof_wall = 0.0
        # the per-step energy statistics the kernels fold in (when tracking, without post-step
        # effects: see advance)
        self.c_et = np.zeros(8)
        self.c_mode = JACOBIAN_MODES[self.jacobian]  # type: ignore[attr-defined]
        self.hi, self.hb, self.hv, self.lc = preconditioner_arrays(
            self.system.n, self.program.sp_i, self.program.sp_j, self.c_free
        )
        # the multigrid's solve runs over threads (the same results for any count); the
        # small scenes' two-level solve is serial
        self.threads = max(1, int(threads)) if self.hv.ndim == 2 else 1
        # backward Euler's guesses: the last two steps' velocity changes (see
        # implicit_steps.backward_euler_steps), kept once a step is accepted
        self.c_hist = np.zeros((4, self.system.d, n))
        self.c_known = np.zeros(2, dtype=np.int64)
        self._hold(None)
        self._warm_up()

    def _hold(self, held: Held | None) -> None:
        """The held contacts as the kernels read them: particles (K,), normals (K, 3),
        sticking (K,) 1.0 / 0.0, target normal velocities (K,), friction impulses (K, 3), and
        (K, 3) for their constraint impulses."""
        k = 0 if held is None else len(held)
        self.ct_i = np.zeros(k, dtype=np.int64)
        self.ct_n = np.zeros((k, 3))
        self.ct_s = np.zeros(k)
        self.ct_t = np.zeros(k)
        self.ct_f = np.zeros((k, 3))
        self.ct_l = np.zeros((k, 3))
        if held is not None and k:
            d = held.normal.shape[0]
            self.ct_i[:] = held.idx
            self.ct_n[:, :d] = held.normal.T
            self.ct_s[:] = held.stick
            self.ct_t[:] = held.target
            self.ct_f[:, :d] = held.push.T

    def operator_products(
        self, vecs: FloatArray, held: Held | None = None
    ) -> tuple[FloatArray, FloatArray, bool]:
        """The linear system of a step from the current state (tau = h, this stepper's
        Jacobian: definite for ``jacobian: definite``, else exact) applied to ``vecs``
        (k, n, 3), particle-major: (A vecs, B vecs, whether the coarsest level of the
        preconditioner B was factored), B set up for the system filtered at the contacts
        ``held`` as CG sets it up (none by default). For tests and diagnostics; compiles on
        first use."""
        from particlesim.fast.implicit_cg import operator_products as kernel

        operator_products: Any = kernel
        st: Any = self
        vecs = np.ascontiguousarray(vecs, dtype=np.float64)
        out_a, out_b = np.zeros_like(vecs), np.zeros_like(vecs)
        hb, hv, lc = self.hb.copy(), self.hv.copy(), self.lc.copy()
        x, v = (np.ascontiguousarray(rows) for rows in split_rows(self.y))
        self._hold(held)
        direct = operator_products(
            x, v, float(st.h), self.c_mode == 2, self.c_m, self.c_free, *self.prog[1:],
            self.hi, hb, hv, lc, self.ct_i, self.ct_n, self.ct_s, vecs, out_a, out_b,
        )  # fmt: skip
        self._hold(None)
        return out_a, out_b, bool(direct)

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) on a copy, so that cost is set-up time (and
        is not profiled)."""
        use_threads(self.threads)
        y, out = self.y.copy(), self.out.copy()
        stats, energy = self.c_stats.copy(), self.c_energy.copy()
        prof, self.c_prof = self.c_prof, np.zeros(0, dtype=np.int64)
        try:
            self._kernel(y, out, 0, 1, stats, energy)
        finally:
            self.c_prof = prof

    def phases(self) -> list[tuple[str, str, float]] | None:
        """With ``--profile``: where the kernels' time went, (phase, what it covers, seconds)
        (see :func:`particlesim.fast.cycles.phase_seconds`); else None."""
        if self.c_prof.shape[0] == 0:
            return None
        return phase_seconds(self.c_prof, self.c_prof_wall)

    def _kernel(
        self, y: FloatArray, out: FloatArray, k0: int, count: int, stats: Any, energy: Any
    ) -> tuple[int, int]:
        raise NotImplementedError

    def advance(self, n: int) -> None:
        st: Any = self
        use_threads(self.threads)
        stop = min(st.n_steps, st.steps + n)
        while st.steps < stop and st.failure is None:
            k = st.steps
            # one step per call when something must happen between steps (post-step effects,
            # and then the per-step energy statistics, from the numpy energies after them);
            # else the kernel folds each step's energies into the statistics itself
            count = 1 if self.system.post_step else stop - k
            in_kernel = st.track_energy and not self.system.post_step
            self.c_et = st._energy_in() if in_kernel else np.zeros(8)
            stats = np.zeros(4, dtype=np.int64)
            # with colliders (one step per call), the step with its contacts held: the kernel
            # steps a copy of y, so each solve of held_step starts from the same state
            result, held, impulse, vel = st.held_step(
                self.y, st.step_size(k), partial(self._solve, k, count, stats)
            )
            done, status, energy = result
            if status == 0:  # the accepted solve's guesses for the next steps
                self.c_hist[:2] = self.c_hist[2:]
                self.c_known[0] = self.c_known[1]
            if held is not None and status == 0:
                dv = split_rows(self.out)[1] - split_rows(self.y)[1]
                energy[1] -= st.settle(held, impulse, vel, dv)
            if self.system.post_step and status == 0:
                # the kernel left the step in ``out``: effects see (y_old, y_new), then swap
                # (through the System: its energy books, profiling)
                self.system.after_step(self.y, self.out, st.time_at(k), st.step_size(k))
                if not np.isfinite(self.out).all():
                    status = 1
                else:
                    self.y, self.out = self.out, self.y
            self._account(stats, energy)
            if in_kernel:
                st._energy_out(self.c_et)
            st.steps = k + done
            st.t = st.time_at(st.steps)
            if status:
                self._fail(status)
                return
            if st.track_energy and not in_kernel:
                st._track_energy()

    def _solve(
        self, k: int, count: int, stats: Any, held: Held | None
    ) -> tuple[tuple[int, int, FloatArray], FloatArray, FloatArray]:
        """Run the kernel from step k with the contacts ``held``: ((steps done, status, energy
        books), the contacts' constraint impulses (d, K), the velocity of the method's
        quadrature (d, n))."""
        self._hold(held)
        energy = np.zeros(2)
        t0 = time.perf_counter()
        done, status = self._kernel(self.y, self.out, k, count, stats, energy)
        if self.c_prof.shape[0]:
            self.c_prof_wall += time.perf_counter() - t0
        d = self.system.d
        return (done, status, energy), self.ct_l[:, :d].T.copy(), self._velocity()

    def _velocity(self) -> FloatArray:
        raise NotImplementedError

    def _account(self, stats: Any, energy: Any) -> None:
        st: Any = self
        self.system.evaluations += int(stats[3])  # one force evaluation per (Newton) iteration
        st.stats["cg_iterations"] += int(stats[0])
        st.stats["jacobian_products"] += int(stats[1])
        st.stats["newton_iterations"] += int(stats[3])
        if stats[2]:
            st.stats["definite_retries"] = st.stats.get("definite_retries", 0) + int(stats[2])
        st.dissipated += float(energy[0])
        st.numerical_dissipation += float(energy[1])

    def _fail(self, status: int) -> None:
        st: Any = self
        k = st.steps
        if status == 1:
            st.failure = Failure(k + 1, st.t, first_bad_particles(self.out))
            return
        reason = _FAILURES[status].format(
            cg_tol=st.cg_tol,
            cg_max_iter=st.cg_max_iter,
            tol=getattr(st, "tol", 0.0),
            max_iter=getattr(st, "max_iter", 0),
        )
        st.failure = Failure(
            k + 1, st.t, [], reason=f"{reason} at h = {st.step_size(k):g} s; try a smaller h"
        )


class CompiledBackwardEulerStepper(_CompiledImplicit, BackwardEulerStepper):
    """Compiled linearized backward Euler (Baraff & Witkin 1998): one force evaluation, one
    assembly and one multigrid-preconditioned CG solve per step."""

    def __init__(self, *args: Any, threads: int = 1, **kwargs: Any):
        BackwardEulerStepper.__init__(self, *args, **kwargs)
        self._setup_compiled(threads)

    def _kernel(
        self, y: FloatArray, out: FloatArray, k0: int, count: int, stats: Any, energy: Any
    ) -> tuple[int, int]:
        import particlesim.fast.implicit_steps as implicit_steps

        kernel: Any = implicit_steps.backward_euler_steps

        copy_back = not self.system.post_step
        work_y = y if copy_back else y.copy()
        done, status = kernel(
            work_y, out, self.h, self.h_last, k0, self.n_steps, count, self.c_mode,
            self.cg_tol, self.cg_max_iter, bool(self.system.nonconservative), self.c_m,
            self.c_inv_m, self.c_free, *self.prog, self.hi, self.hb, self.hv, self.lc,
            self.ct_i, self.ct_n, self.ct_s, self.ct_t, self.ct_f, self.ct_l, stats, energy,
            self.c_hist, self.c_known, self.c_et, self.c_prof,
        )  # fmt: skip
        return int(done), int(status)

    def _velocity(self) -> FloatArray:
        return split_rows(self.out)[1]  # v1


class CompiledImplicitMidpointStepper(_CompiledImplicit, ImplicitMidpointStepper):
    """Compiled implicit midpoint rule: Newton iterations, each one assembly and one
    multigrid-preconditioned CG solve (or fixed-point iterations)."""

    def __init__(self, *args: Any, threads: int = 1, **kwargs: Any):
        ImplicitMidpointStepper.__init__(self, *args, **kwargs)
        self._setup_compiled(threads)

    def _kernel(
        self, y: FloatArray, out: FloatArray, k0: int, count: int, stats: Any, energy: Any
    ) -> tuple[int, int]:
        import particlesim.fast.implicit_steps as implicit_steps

        kernel: Any = implicit_steps.midpoint_steps

        copy_back = not self.system.post_step
        work_y = y if copy_back else y.copy()
        done, status = kernel(
            work_y, out, self.h, self.h_last, k0, self.n_steps, count, self.c_mode,
            self.cg_tol, self.cg_max_iter, self.iteration == "newton", self.tol,
            self.max_iter, bool(self.system.nonconservative), self.c_m, self.c_inv_m,
            self.c_free, *self.prog, self.hi, self.hb, self.hv, self.lc, self.ct_i, self.ct_n,
            self.ct_s, self.ct_t, self.ct_f, self.ct_l, stats, energy, self.c_et, self.c_prof,
        )  # fmt: skip
        return int(done), int(status)

    def _velocity(self) -> FloatArray:
        return 0.5 * (split_rows(self.out)[1] + split_rows(self.y)[1])  # v_m


STEPPERS = {
    "backward_euler": CompiledBackwardEulerStepper,
    "implicit_midpoint": CompiledImplicitMidpointStepper,
}


def implicit_stepper(
    solver: str,
    system: System,
    y0: FloatArray,
    t0: float,
    t_end: float,
    h: float,
    options: dict[str, Any],
    threads: int = 1,
) -> BackwardEulerStepper | ImplicitMidpointStepper:
    """The compiled stepper of implicit ``solver`` for ``system``; :class:`Unsupported` when
    it cannot run the scene (a force without a kernel, compensated summation). ``threads``:
    how many threads its multigrid solve may use (the results do not depend on it)."""
    cls = STEPPERS.get(solver)
    if cls is None:
        raise Unsupported(f"{solver} is not an implicit solver with a compiled stepper")
    if options.get("compensated"):
        raise Unsupported("compensated summation runs on numpy")
    implicit_program(system)  # refuse early, before numba is imported
    stepper: BackwardEulerStepper | ImplicitMidpointStepper = cls(
        system, y0, t0, t_end, h, threads=threads, **options
    )  # type: ignore[assignment]
    return stepper
