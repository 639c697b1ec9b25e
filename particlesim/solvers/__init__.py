"""Solver registry: one name -> :class:`SolverInfo`. The CLI, docs and tests walk it."""

from __future__ import annotations

from particlesim.solvers.base import FixedStepper, SolverInfo, Stepper, plan_steps
from particlesim.solvers.explicit_rk import rk_factory
from particlesim.solvers.symplectic import SYMPLECTIC_EULER, VELOCITY_VERLET, splitting_factory
from particlesim.solvers.tableau import EULER, MIDPOINT, RK3, RK4, ButcherTableau

SOLVERS: dict[str, SolverInfo] = {}


def register(info: SolverInfo) -> SolverInfo:
    if info.name in SOLVERS:
        raise ValueError(f"solver {info.name!r} registered twice")
    SOLVERS[info.name] = info
    return info


def _register_tableau(tab: ButcherTableau, description: str) -> None:
    register(
        SolverInfo(
            name=tab.name,
            order=tab.order,
            evals_per_step=tab.stages,
            family="explicit",
            description=description,
            make=rk_factory(tab),
            stability_limit_imag=tab.imaginary_stability_limit(),
            options={"tableau": tab},
        )
    )


_register_tableau(EULER, "explicit Euler")
_register_tableau(MIDPOINT, "explicit midpoint (RK2)")
_register_tableau(RK3, "Kutta's third-order Runge-Kutta")
_register_tableau(RK4, "classic fourth-order Runge-Kutta")
register(
    SolverInfo(
        name="symplectic_euler",
        order=1,
        evals_per_step=1,
        family="symplectic",
        description="symplectic Euler (kick, then drift)",
        make=splitting_factory(SYMPLECTIC_EULER),
        symplectic=True,
        requires_velocity_independent=True,
        stability_limit_imag=2.0,
    )
)
register(
    SolverInfo(
        name="verlet",
        order=2,
        evals_per_step=1,
        family="symplectic",
        description="velocity Verlet (half kick, drift, half kick; one force evaluation per step)",
        make=splitting_factory(VELOCITY_VERLET),
        symplectic=True,
        requires_velocity_independent=True,
        stability_limit_imag=2.0,
    )
)


def get_solver(name: str) -> SolverInfo:
    try:
        return SOLVERS[name]
    except KeyError:
        raise KeyError(f"unknown solver {name!r}; known: {', '.join(SOLVERS)}") from None


__all__ = [
    "SOLVERS",
    "FixedStepper",
    "SolverInfo",
    "Stepper",
    "get_solver",
    "plan_steps",
    "register",
]
