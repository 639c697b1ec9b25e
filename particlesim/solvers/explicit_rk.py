"""One generic stepper that runs any explicit Butcher tableau."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from particlesim.solvers.base import FixedStepper, SolverInfo
from particlesim.solvers.tableau import ButcherTableau
from particlesim.state import FloatArray
from particlesim.system import System


class ExplicitRKStepper(FixedStepper):
    """Fixed-step explicit Runge–Kutta driven by a :class:`ButcherTableau`.

    Stage vectors are preallocated; zero coefficients are skipped, so Euler costs one
    derivative evaluation and one axpy per step.
    """

    def __init__(
        self,
        tableau: ButcherTableau,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool = False,
    ):
        super().__init__(system, y0, t0, t_end, h, compensated)
        self.tableau = tableau
        s = tableau.stages
        self.k = [np.empty_like(self.y) for _ in range(s)]
        self.tmp = np.empty_like(self.y)
        self.scratch = np.empty_like(self.y)
        self.c, self.a, self.b = tableau.float_terms
        self.stage_power = [0.0] * s  # non-conservative power at each stage (W)

    def _combine(
        self, base: FloatArray, terms: list[tuple[int, float]], h: float, out: FloatArray
    ) -> None:
        """out = base + h * sum coeff_j k_j."""
        np.copyto(out, base)
        for j, coeff in terms:
            np.multiply(self.k[j], h * coeff, out=self.scratch)
            out += self.scratch

    def _step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> None:
        f = self.system.derive
        system = self.system
        f(t, y, self.k[0])
        power = self.stage_power
        power[0] = system.power
        for i in range(1, len(self.k)):
            self._combine(y, self.a[i], h, self.tmp)
            f(t + self.c[i] * h, self.tmp, self.k[i])
            power[i] = system.power
        # the increment h sum b_j k_j, then one (optionally compensated) update of the state
        delta = self.tmp
        delta.fill(0.0)
        for j, coeff in self.b:
            np.multiply(self.k[j], h * coeff, out=self.scratch)
            delta += self.scratch
        self._update(y, delta, out)

    def _dissipated_in_step(self, y: FloatArray, out: FloatArray, t: float, h: float) -> float:
        """-h sum_i b_i P(stage_i): the method applied to D' = -P, as if D were a state component.

        The stage powers come free with the stage evaluations, and the quadrature has the
        method's order, so kinetic + potential + dissipated is conserved to the method's error.
        """
        return -h * sum(bj * self.stage_power[j] for j, bj in self.b)


@dataclass(frozen=True, eq=False)
class RKFactory:
    """The registry's ``make`` for ``tableau``: an :class:`ExplicitRKStepper` (the numpy
    stepper). It carries its tableau, so that the compiled engine (chosen above the solvers, in
    :mod:`particlesim.implementation`) runs exactly the method this factory makes."""

    tableau: ButcherTableau

    def __call__(
        self,
        system: System,
        y0: FloatArray,
        t0: float,
        t_end: float,
        h: float,
        compensated: bool = False,
        **_: object,
    ) -> FixedStepper:
        return ExplicitRKStepper(self.tableau, system, y0, t0, t_end, h, compensated)


def rk_factory(tableau: ButcherTableau) -> RKFactory:
    """The registry's ``make`` for ``tableau`` (see :class:`RKFactory`)."""
    return RKFactory(tableau)


def tableau_solver(tableau: ButcherTableau, description: str, notes: str) -> SolverInfo:
    """The registry entry of an explicit Runge–Kutta method: everything but the words comes
    from its tableau (name, order, stages, stability limit). ``notes`` is its README row's last
    cell."""
    return SolverInfo(
        name=tableau.name,
        order=tableau.order,
        evals_per_step=tableau.stages,
        family="explicit",
        description=description,
        make=rk_factory(tableau),
        stability_limit_imag=tableau.imaginary_stability_limit(),
        method={"tableau": tableau},
        notes=notes,
    )
