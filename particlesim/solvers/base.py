"""The solver contract.

A *solver* is a registry entry (:class:`SolverInfo`): its name, order, evaluations per step and
family, and a factory that makes a :class:`Stepper` for one run. A stepper owns the run's state
buffer and advances it; the engine only asks it to take up to N steps.

Fixed-step solvers implement :meth:`FixedStepper._step` (the maths, from ``y`` into ``out``);
:meth:`Stepper.advance` does the bookkeeping: step count, time, the finite-state check after every
step, and keeping the last finite state when a step fails. A compiled stepper may override
``advance`` as a whole, as long as it keeps that contract.

Energies (the contract every stepper keeps, numpy and compiled):

* :meth:`Stepper.energies` -> (kinetic, potential) in J at ``self.y``; the default asks the
  System, a compiled stepper overrides it with its kernels.
* per-step tracking, switched on by :meth:`Stepper.start_energy_tracking` (the energy observer
  does this before the first step): after *every* accepted step the stepper updates

  - ``energy_now``: (K, U) at ``self.y``,
  - ``energy_max_deviation``: max |K + U - E0| over every step so far (J),
  - ``energy_max_balance_deviation``: max |K + U + D - E0| with D = ``energy_dissipated`` (J),
  - ``energy_max_scale``: max |K| + |U| over every step so far (J, the scale when E0 = 0),

  with ``energy_e0`` = K + U at the start. The numpy steppers call :meth:`_track_energy` after
  each step; a compiled loop computes the same quantities in the loop and stores them back.
  A stepper that cannot track every step sets ``tracks_every_step = False``; its statistics
  then cover the recorded frames only (the observer feeds them in with :meth:`note_energy`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from particlesim.config.strict import StrictModel
from particlesim.state import (
    FloatArray,
    finite_particles,
    position_rows,
    split_rows,
    velocity_rows,
)
from particlesim.system import System

WHOLE_STEP_TOLERANCE = 1e-9


def plan_steps(duration: float, h: float) -> tuple[int, float]:
    """Number of steps and the length of the last one, so the run ends exactly at ``duration``.

    A ratio duration/h within 1e-9 (relative) of a whole number counts as whole:
    3.0 / 1e-4 is 30000 steps, not 29999 plus a sliver.
    """
    if not (duration > 0 and h > 0):
        raise ValueError("duration and h must be positive")
    ratio = duration / h
    nearest = round(ratio)
    if nearest >= 1 and abs(ratio - nearest) <= WHOLE_STEP_TOLERANCE * max(1.0, ratio):
        return int(nearest), h
    n = math.ceil(ratio)
    return n, duration - (n - 1) * h


@dataclass
class Failure:
    """Why a run stopped early: the step that produced a non-finite state."""

    step: int  # the step (1-based) that failed; the last good state is after step - 1
    t: float  # time of the last good state
    particles: list[int]  # particles whose state went non-finite
    reason: str = "non-finite state"


def first_bad_particles(y: FloatArray, limit: int = 10) -> list[int]:
    """Indices of particles with any non-finite component in a (2, d, n) buffer."""
    bad = ~finite_particles(y)
    return [int(i) for i in np.flatnonzero(bad)[:limit]]


def is_finite(y: FloatArray) -> bool:
    """True when every entry is finite: one pass and no temporary array when the sum of the
    entries is finite; when it is not, an exact check (huge finite entries can overflow the
    sum: 1e308 + 1e308 is inf, and the state would be called non-finite a step early with no
    particle to name)."""
    if math.isfinite(float(np.add.reduce(y, axis=None))):
        return True
    return bool(np.isfinite(y).all())


class Stepper(ABC):
    """Advances one run. ``y`` (2, d, n) is always the latest finite state, at time ``t``."""

    damps_numerically: bool = False  # True: ``numerical_dissipation`` is tracked (J)

    def __init__(self, system: System, y0: FloatArray, t0: float, t_end: float):
        self.system = system
        self.y = np.array(y0, dtype=np.float64, order="C")
        self.t = float(t0)
        self.t0 = float(t0)
        self.t_end = float(t_end)
        self.steps = 0
        self.failure: Failure | None = None
        self.stats: dict[str, int] = {}
        self.dissipated = 0.0  # J: work the non-conservative forces took out, integrated per step
        # J: energy the method itself removed (backward Euler's numerical damping), never counted
        # as physical dissipation; only steppers with ``damps_numerically`` report it
        self.numerical_dissipation = 0.0
        # energy tracking (see the module docstring); off until start_energy_tracking()
        self.track_energy = False
        self.energy_e0 = 0.0
        self.energy_now: tuple[float, float] | None = None
        self.energy_max_deviation = 0.0
        self.energy_max_balance_deviation = 0.0
        self.energy_max_scale = 0.0

    threads: int = 1  # threads its kernels use (set by the compiled engine)
    tracks_every_step: bool = True  # whether the energy statistics cover every step

    # -- energies (I2) ----------------------------------------------------------------------
    def energies(self) -> tuple[float, float]:
        """(kinetic, potential) energy in J at ``self.y``."""
        y = self.y
        return float(self.system.kinetic_energy(y)), float(self.system.potential_energy(y))

    def start_energy_tracking(self) -> tuple[float, float]:
        """Track K + U after every step from now on (E0 = the current K + U); (K, U) now."""
        ke, pe = self.energies()
        self.track_energy = True
        self.energy_e0 = ke + pe
        self.energy_now = (ke, pe)
        self.energy_max_deviation = 0.0
        self.energy_max_balance_deviation = abs(self.energy_dissipated)
        self.energy_max_scale = abs(ke) + abs(pe)
        return ke, pe

    def note_energy(self, ke: float, pe: float) -> None:
        """Fold (K, U) at ``self.y`` into the running statistics."""
        e = ke + pe
        self.energy_now = (ke, pe)
        dev = abs(e - self.energy_e0)
        if dev > self.energy_max_deviation:
            self.energy_max_deviation = dev
        bal = abs(e + self.energy_dissipated - self.energy_e0)
        if bal > self.energy_max_balance_deviation:
            self.energy_max_balance_deviation = bal
        scale = abs(ke) + abs(pe)
        if scale > self.energy_max_scale:
            self.energy_max_scale = scale

    def _track_energy(self) -> None:
        """After an accepted step (numpy steppers): update the statistics if tracking."""
        if self.track_energy:
            self.note_energy(*self.energies())

    def _energy_in(self) -> np.ndarray:
        """The energy statistics for a compiled loop that folds in each step itself, packed
        as et (8,) = [track, E0, max |E - E0|, max |E + D - E0|, max |K| + |U|, K, U, D at
        the call's start] (all 0 when not tracking)."""
        et = np.zeros(8)
        if self.track_energy:
            assert self.energy_now is not None
            et[:] = (
                1.0,
                self.energy_e0,
                self.energy_max_deviation,
                self.energy_max_balance_deviation,
                self.energy_max_scale,
                *self.energy_now,
                self.energy_dissipated,
            )
        return et

    def _energy_out(self, et: np.ndarray) -> None:
        """Take back the statistics a compiled loop updated in ``et`` (see :meth:`_energy_in`)."""
        if et[0] != 0.0:
            self.energy_max_deviation = float(et[2])
            self.energy_max_balance_deviation = float(et[3])
            self.energy_max_scale = float(et[4])
            self.energy_now = (float(et[5]), float(et[6]))

    @property
    def energy_dissipated(self) -> float:
        """Mechanical energy removed so far (J): by forces, plus by post-step effects."""
        return self.dissipated + sum(e.dissipated for e in self.system.post_step)

    def invalidate(self) -> None:  # noqa: B027 - a hook: most steppers cache nothing
        """A post-step effect changed the state: forget anything cached about it."""

    @property
    def done(self) -> bool:
        return self.failure is not None or self.t >= self.t_end

    def phases(self) -> list[tuple[str, str, float]] | None:
        """With ``--profile``, where a compiled kernel's time went, (phase, what it covers,
        seconds), for steppers that time their own phases (the compiled implicit ones);
        None for the rest, whose effects the System times (see :mod:`particlesim.profile`)."""
        return None

    @abstractmethod
    def advance(self, n: int) -> None:
        """Take up to ``n`` steps; stop early at ``t_end`` or at a non-finite state."""


def kahan_add(s: FloatArray, incr: FloatArray, comp: FloatArray, tmp: FloatArray) -> None:
    """s += incr with compensated (Kahan) summation, in place.

    ``comp`` carries the low-order part lost by earlier additions (start with zeros) and is
    updated; ``incr`` is overwritten; ``tmp`` is scratch; all have the same shape. The running
    sum's round-off then stays O(eps) instead of growing with the number of additions
    (Kahan, CACM 8 (1965) 40; Higham, *Accuracy and Stability of Numerical Algorithms*, 4.3).
    """
    np.add(incr, comp, out=incr)  # y_k = increment + carried low part
    np.add(s, incr, out=tmp)  # t = s + y_k (rounded)
    np.subtract(s, tmp, out=comp)  # (s - t) + y_k: what the rounding lost
    comp += incr
    np.copyto(s, tmp)


class FixedStepper(Stepper):
    """Bookkeeping for fixed-step methods: h constant, the last step shortened to end on t_end.

    With ``compensated=True`` the state updates that :meth:`_update` and :meth:`_add` perform
    use Kahan summation: the running state keeps its low-order bits in ``self.comp`` (2, d, n),
    which lowers the round-off floor at tiny h at the price of a few extra array operations.
    """

    def __init__(
        self,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool = False,
    ):
        super().__init__(system, y0, t0, t_end)
        self.h = float(h)
        self.n_steps, self.h_last = plan_steps(self.t_end - self.t0, self.h)
        self.out = np.empty_like(self.y)
        self.compensated = bool(compensated)
        # Kahan buffers only when asked for: two state-sized arrays (96 MB at 10^6 particles in 3-D)
        shape = self.y.shape if self.compensated else (2, 0, 0)
        self.comp = np.zeros(shape)
        self._kahan_tmp = np.empty(shape)

    def _update(self, y: FloatArray, delta: FloatArray, out: FloatArray) -> None:
        """out = y + delta (all (2, d, n)); ``delta`` may be overwritten. Compensated if asked."""
        if self.compensated:
            np.copyto(out, y)
            kahan_add(out, delta, self.comp, self._kahan_tmp)
        else:
            np.add(y, delta, out=out)

    def _add(self, part: Literal["x", "v"], target: FloatArray, incr: FloatArray) -> None:
        """target += incr for ``target`` = the position (part "x") or velocity (part "v") rows
        (d, n) of the state."""
        if self.compensated:
            rows = position_rows if part == "x" else velocity_rows
            kahan_add(target, incr, rows(self.comp), rows(self._kahan_tmp))
        else:
            target += incr

    @property
    def done(self) -> bool:
        return self.failure is not None or self.steps >= self.n_steps

    def step_size(self, k: int) -> float:
        """Length of step k (0-based)."""
        return self.h_last if k == self.n_steps - 1 else self.h

    def time_at(self, k: int) -> float:
        """Time after k steps, computed from k (no accumulated round-off)."""
        return self.t_end if k >= self.n_steps else self.t0 + k * self.h

    def advance(self, n: int) -> None:
        stop = min(self.n_steps, self.steps + n)
        tracks = bool(self.system.nonconservative)
        while self.steps < stop and self.failure is None:
            k = self.steps
            h = self.step_size(k)
            self._step(self.y, self.out, self.t, h)
            work = self._dissipated_in_step(self.y, self.out, self.t, h) if tracks else 0.0
            if self.system.post_step and self.system.after_step(self.y, self.out, self.t, h):
                self.invalidate()
                if self.compensated:  # an effect moved the state: carried bits are stale
                    self.comp.fill(0.0)
            if not is_finite(self.out):
                self.failure = Failure(k + 1, self.t, first_bad_particles(self.out))
                return
            self.dissipated += work
            self.y, self.out = self.out, self.y
            self.steps = k + 1
            self.t = self.time_at(k + 1)
            if self.track_energy:
                self._track_energy()

    @abstractmethod
    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        """One step of length h from ``y`` at time t, into ``out`` (both (2, d, n))."""

    def _dissipated_in_step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> float:
        """Energy (J) the non-conservative forces removed during the step just taken.

        The default is the trapezoidal rule on the step's ends (order 2, two evaluations of the
        non-conservative forces only). A stepper that sees its stages overrides this with its own
        quadrature of the same order as the method (see ExplicitRKStepper).
        """
        p0 = self.system.nonconservative_power(*split_rows(y))
        p1 = self.system.nonconservative_power(*split_rows(out))
        return -0.5 * h * (p0 + p1)


StepperFactory = Callable[..., Stepper]


class SolverOptions(StrictModel):
    """Options a solver takes from the scene's ``solver:`` mapping (unknown keys are errors;
    so are ``.nan``/``.inf`` and ``true``/``false`` given for numbers)."""


class FixedStepOptions(SolverOptions):
    """Options of every fixed-step solver."""

    compensated: bool = False  # Kahan-compensated state update (lower round-off floor)


@dataclass(frozen=True)
class SolverInfo:
    """A registry entry: what a solver is and how to make one for a run."""

    name: str
    order: int
    evals_per_step: int
    family: str  # "explicit", "symplectic", "adaptive", "implicit"
    description: str
    make: StepperFactory = field(repr=False)
    symplectic: bool = False
    adaptive: bool = False
    implicit: bool = False
    requires_velocity_independent: bool = False
    damps_numerically: bool = False  # its steppers report numerical_dissipation (per frame too)
    stability_limit_imag: float | None = None  # largest h*omega on the imaginary axis, if bounded
    # the method as data (tableau, splitting ops, embedded pair), for stability analysis and
    # compiled steppers; not the user's options (those are ``params``, given as ``solver_options``)
    method: dict[str, Any] = field(default_factory=dict)
    params: type[SolverOptions] = FixedStepOptions  # the scene options, passed to ``make``
    # the README's solvers table (particlesim.readme_tables): its "notes" cell, and the
    # "evaluations / step" cell when it is more than ``evals_per_step`` (linear solves, ...)
    notes: str = ""
    evals_label: str | None = None

    def kinds(self) -> list[str]:
        out = ["implicit" if self.implicit else "explicit"]
        if self.symplectic:
            out.append("symplectic")
        if self.adaptive:
            out.append("adaptive")
        return out
