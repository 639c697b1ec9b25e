"""Heun's method (explicit trapezoidal rule), second order, two stages: a test plug-in solver.

A new explicit Runge–Kutta solver is its tableau (checked for its order when it is built), its
``INFO`` (:func:`~particlesim.solvers.explicit_rk.tableau_solver`) and one registration line;
the generic stepper runs it.
"""

from __future__ import annotations

from particlesim.solvers.explicit_rk import tableau_solver
from particlesim.solvers.tableau import ButcherTableau

HEUN = ButcherTableau.from_rows(
    "heun",
    2,
    [[], [1]],
    ["1/2", "1/2"],
    [0, 1],
    source="Heun (1900); Hairer-Norsett-Wanner I, Table II.1.1",
)

INFO = tableau_solver(HEUN, "Heun's method", "explicit trapezoidal rule; two stages")
