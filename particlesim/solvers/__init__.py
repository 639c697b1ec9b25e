"""Solver registry: one name -> :class:`SolverInfo`. The CLI, docs and tests walk it."""

from __future__ import annotations

import importlib

from particlesim.solvers.adaptive import AdaptiveOptions, adaptive_factory
from particlesim.solvers.base import FixedStepper, SolverInfo, SolverOptions, Stepper, plan_steps
from particlesim.solvers.coefficients import DOP853, DORMAND_PRINCE_54, EULER, MIDPOINT, RK3, RK4
from particlesim.solvers.explicit_rk import tableau_solver
from particlesim.solvers.implicit import (
    ImplicitOptions,
    MidpointOptions,
    backward_euler_factory,
    implicit_midpoint_factory,
)
from particlesim.solvers.symplectic import (
    SYMPLECTIC_EULER,
    VELOCITY_VERLET,
    YOSHIDA4,
    splitting_solver,
)

SOLVERS: dict[str, SolverInfo] = {}


def register(entry: SolverInfo | str) -> SolverInfo:
    """Enter a solver: its :class:`SolverInfo`, or a dotted module name whose ``INFO`` it is
    (``register("particlesim.solvers.gauss_radau")``: the one line a solver in its own file
    needs)."""
    info = entry if isinstance(entry, SolverInfo) else importlib.import_module(entry).INFO
    if not isinstance(info, SolverInfo):
        raise TypeError(f"{entry}.INFO must be a SolverInfo, not {type(info).__name__}")
    if info.name in SOLVERS:
        raise ValueError(f"solver {info.name!r} registered twice")
    SOLVERS[info.name] = info
    return info


register(tableau_solver(EULER, "explicit Euler", "unstable on any undamped oscillator"))
register(
    tableau_solver(
        MIDPOINT,
        "explicit midpoint (RK2)",
        "two Euler calls: half step, then a full step with the midpoint slope",
    )
)
register(
    tableau_solver(
        RK3,
        "Kutta's third-order Runge-Kutta",
        "Kutta's: k3 = f(s − h k1 + 2h k2); stable for h·ω ≤ √3 on the imaginary axis",
    )
)
register(tableau_solver(RK4, "classic fourth-order Runge-Kutta", "classic; stable for h·ω ≤ 2√2"))
register(
    splitting_solver(
        "symplectic_euler",
        1,
        SYMPLECTIC_EULER,
        "symplectic Euler (kick, then drift)",
        "kick then drift; needs velocity-independent forces",
    )
)
register(
    splitting_solver(
        "verlet",
        2,
        VELOCITY_VERLET,
        "velocity Verlet (half kick, drift, half kick; one force evaluation per step)",
        "velocity Verlet; one force evaluation per step after the first; needs velocity-independent forces",
    )
)
register(
    splitting_solver(
        "yoshida4",
        4,
        YOSHIDA4,
        "Yoshida's 4th-order symplectic composition of three Verlet steps (w1, w0, w1)",
        "Yoshida (1990) composition of three Verlet steps w1 h, w0 h, w1 h, w1 = 1/(2 − 2^{1/3}), w0 = −2^{1/3}/(2 − 2^{1/3}); stable for h·ω ≤ 1.573; needs velocity-independent forces",
    )
)
register(
    SolverInfo(
        name="rk45",
        order=DORMAND_PRINCE_54.order,
        evals_per_step=DORMAND_PRINCE_54.evals_per_step,
        family="adaptive",
        description="Dormand-Prince 5(4), error control (rtol, atol), PI step controller, FSAL",
        make=adaptive_factory(DORMAND_PRINCE_54),
        adaptive=True,
        stability_limit_imag=DORMAND_PRINCE_54.tableau.imaginary_stability_limit(),
        method={"tableau": DORMAND_PRINCE_54.tableau, "pair": DORMAND_PRINCE_54},
        params=AdaptiveOptions,
        notes="Dormand–Prince 5(4) with error control (`rtol`, `atol`), Gustafsson PI controller, FSAL (7 stages, 6 new evaluations per accepted step), `min_step` limit, `max_step`; propagates the 5th-order solution",
    )
)
register(
    SolverInfo(
        name="dop853",
        order=DOP853.order,
        evals_per_step=DOP853.evals_per_step,
        family="adaptive",
        description=(
            "Dormand-Prince 8(5,3) (Hairer's DOP853), combined 5th/3rd-order error estimate, "
            "PI step controller, FSAL"
        ),
        make=adaptive_factory(DOP853),
        adaptive=True,
        stability_limit_imag=DOP853.tableau.imaginary_stability_limit(),
        method={"tableau": DOP853.tableau, "pair": DOP853},
        params=AdaptiveOptions,
        notes="Dormand–Prince 8(5,3) (Hairer's DOP853): the same options and controller as `rk45`, Hairer's combined 5th/3rd-order error estimate, FSAL (12 stages + the next step's first, 12 new evaluations per accepted step); the most accurate per unit of time at tight tolerances (Kepler e = 0.5, 10 orbits, to 1e-9: 0.65× REBOUND IAS15's time, 0.015× scipy DOP853's; benchmarks/README.md)",
    )
)
register(
    SolverInfo(
        name="backward_euler",
        order=1,
        evals_per_step=1,
        family="implicit",
        description="linearized implicit Euler (Baraff-Witkin), matrix-free CG; damps numerically",
        make=backward_euler_factory(),
        implicit=True,
        damps_numerically=True,
        stability_limit_imag=None,
        params=ImplicitOptions,
        notes="Baraff–Witkin linearized implicit Euler, matrix-free conjugate gradients on M − hD − h²K; A- and L-stable; damps numerically (see Stability)",
        evals_label="1 (+ CG)",
    )
)
register(
    SolverInfo(
        name="implicit_midpoint",
        order=2,
        evals_per_step=3,
        family="implicit",
        description="implicit midpoint rule (symplectic, A-stable), Newton + CG to tol 1e-12",
        make=implicit_midpoint_factory(),
        implicit=True,
        symplectic=True,
        stability_limit_imag=None,
        params=MidpointOptions,
        notes="implicit midpoint rule, Newton iteration (Jacobian by CG) to `tol` = 1e-12; A-stable, symmetric, no numerical damping; handles velocity-dependent forces",
        evals_label="~3 (+ CG)",
    )
)
register("particlesim.solvers.gauss_radau")


def get_solver(name: str) -> SolverInfo:
    try:
        return SOLVERS[name]
    except KeyError:
        raise KeyError(f"unknown solver {name!r}; known: {', '.join(SOLVERS)}") from None


__all__ = [
    "SOLVERS",
    "FixedStepper",
    "SolverInfo",
    "SolverOptions",
    "Stepper",
    "get_solver",
    "plan_steps",
    "register",
]
