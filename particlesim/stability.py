"""Pre-run stability diagnosis: is the step h stable for the stiffest mode of the scene?

The stiffest mode of the linearized scene is modelled as the damped oscillator

    x'' = -omega^2 x - gamma x',    eigenvalues  lambda = -gamma/2 +- sqrt(gamma^2/4 - omega^2)

with omega^2 bounded by the sum over the forces of their :meth:`Force.max_frequency` squared
(stiffness matrices add; springs: a Gershgorin bound over the pair structure with the masses,
exact sqrt(k/mu) for one pair, mu the reduced mass, and 2 sqrt(k/m) for a uniform chain;
anchors: sqrt(k/m)) and gamma the largest damping rate a force reports
(:meth:`Force.max_damping_rate`). A solver is stable on that mode when its amplification factor
satisfies |R(h lambda)| <= 1:

* explicit Runge–Kutta methods (and the adaptive pairs' propagating solution): R is the stability
  polynomial of the tableau (Hairer & Wanner, *Solving ODEs II*, IV.2). Undamped, that is the
  imaginary-axis limit h omega <= beta (rk4: 2 sqrt 2; Euler: none, it is unstable for every h);
* symplectic splittings (velocity-independent forces only): h omega below the limit of the
  method's transfer matrix (Verlet: 2);
* implicit solvers here are A-stable: no limit.

Adaptive solvers stay stable by themselves (their error control shrinks h), but a stiff scene
makes them crawl at h ~ beta / omega; the report says so without failing.

This is a diagnosis from the initial state and the force constants, not a proof: nonlinear forces
(n-body close encounters) are not covered, and springs at large stretch may be stiffer.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from particlesim.solvers.base import SolverInfo
    from particlesim.system import System

SAFETY = 0.9  # the suggested h is this fraction of the largest stable h
IMPLICIT_ALTERNATIVES = "backward_euler or implicit_midpoint"


@dataclass(frozen=True)
class StabilityReport:
    """The verdict for one scene and solver.

    ``omega`` (rad/s) and ``gamma`` (1/s) describe the stiffest mode; ``h_omega`` = h * omega;
    ``limit`` is the solver's imaginary-axis stability limit (None: unbounded); ``ok`` is False
    when h is unstable on that mode; ``suggested_h`` (s) is a stable step for this solver (None
    when there is none or none is needed); ``suggested_solver`` an alternative when no h helps.
    """

    solver: str
    h: float
    omega: float
    gamma: float
    h_omega: float
    limit: float | None
    ok: bool
    message: str
    suggested_h: float | None = None
    suggested_solver: str | None = None
    amplification: float | None = None  # max |R(h lambda)| over the mode's eigenvalues

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def mode_eigenvalues(omega: float, gamma: float) -> list[complex]:
    """Eigenvalues (1/s) of x'' = -omega^2 x - gamma x'."""
    disc = cmath.sqrt(complex(gamma * gamma / 4 - omega * omega))
    return [-gamma / 2 + disc, -gamma / 2 - disc]


def amplification(info: SolverInfo, z: complex) -> float | None:
    """|R(z)| of the solver for z = h lambda, or None when the solver has no formula here."""
    tab = info.method.get("tableau")
    if tab is None:
        return None
    coeffs = tab.stability_polynomial()
    return float(abs(np.polynomial.polynomial.polyval(z, coeffs)))


def _stable(info: SolverInfo, h: float, lams: list[complex]) -> tuple[bool, float | None]:
    """(stable, max |R|) for step h on eigenvalues ``lams``.

    An undamped mode (lambda = +- i omega) is judged by the exact imaginary-axis limit; a damped
    one by |R(h lambda)| <= 1 where the solver has a stability polynomial.
    """
    if info.implicit:
        return True, None
    amps = [amplification(info, h * lam) for lam in lams]
    worst = max(a for a in amps if a is not None) if all(a is not None for a in amps) else None
    undamped = all(lam.real == 0 for lam in lams)
    limit = info.stability_limit_imag
    if undamped or worst is None:
        if limit is None or math.isinf(limit):
            return True, worst
        return h * max(abs(lam) for lam in lams) <= limit, worst
    return worst <= 1.0 + 1e-14, worst


def largest_stable_h(info: SolverInfo, lams: list[complex]) -> float | None:
    """The largest h with |R(h lambda)| <= 1 on the mode, by bracketing and bisection.

    Stability regions of the methods here contain [0, h*] on each ray h lambda (they may have
    islands further out, which this ignores). None when no h > 0 is stable (Euler undamped);
    inf when every h is.
    """
    scale = max(abs(lam) for lam in lams)
    if scale == 0:
        return math.inf
    hi = 1.0 / scale
    if _stable(info, hi, lams)[0]:
        lo = hi
        while _stable(info, 2 * lo, lams)[0]:
            lo *= 2
            if lo > 1e6 / scale:
                return math.inf
        hi = 2 * lo
    else:
        lo = hi
        for _ in range(80):
            lo /= 2
            if _stable(info, lo, lams)[0]:
                break
        else:
            return None
        hi = 2 * lo
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _stable(info, mid, lams)[0]:
            lo = mid
        else:
            hi = mid
    return lo


def verdict(info: SolverInfo, h: float, omega: float, gamma: float = 0.0) -> StabilityReport:
    """The stability verdict for ``info`` at step ``h`` on the mode (omega, gamma)."""
    limit = info.stability_limit_imag
    if limit is not None and math.isinf(limit):
        limit = None
    h_omega = h * omega
    base: dict[str, Any] = dict(
        solver=info.name, h=h, omega=omega, gamma=gamma, h_omega=h_omega, limit=limit
    )
    if omega == 0 and gamma == 0:
        return StabilityReport(
            **base, ok=True, message="no spring or damping stiffness in the scene"
        )
    lams = mode_eigenvalues(omega, gamma)
    stable, amp = _stable(info, h, lams)
    mode = f"omega = {omega:.4g} rad/s" + (f", gamma = {gamma:.4g} 1/s" if gamma else "")
    lim = f"{limit:.4g}" if limit is not None else "none (A-stable)"
    if info.implicit:
        return StabilityReport(
            **base,
            ok=True,
            amplification=amp,
            message=f"h*omega = {h_omega:.3g} ({mode}); {info.name} is A-stable, any h is stable",
        )
    if info.adaptive:
        h_star = largest_stable_h(info, lams)
        note = (
            f"; error control will hold steps near {h_star:.3g} s or below (stiff: consider "
            f"{IMPLICIT_ALTERNATIVES})"
            if h_star is not None and math.isfinite(h_star) and h_star < h
            else ""
        )
        return StabilityReport(
            **base,
            ok=True,
            amplification=amp,
            suggested_h=h_star if h_star is not None and math.isfinite(h_star) else None,
            message=f"h*omega = {h_omega:.3g} ({mode}); {info.name} adapts its step{note}",
        )
    if stable:
        where = (
            f"within {info.name}'s stability limit {lim}"
            if gamma == 0
            else f"stable for {info.name} on this damped mode (|R(h lambda)| = {amp:.3g})"
        )
        return StabilityReport(
            **base,
            ok=True,
            amplification=amp,
            message=f"h*omega = {h_omega:.3g} ({mode}) is {where}",
        )
    h_star = largest_stable_h(info, lams)
    if h_star is None:
        return StabilityReport(
            **base,
            ok=False,
            amplification=amp,
            suggested_solver=_alternative(info),
            message=(
                f"{info.name} is unstable for every h on this scene's stiffest mode ({mode}; "
                f"imaginary-axis limit {lim}); use {_alternative(info)}"
            ),
        )
    suggested = SAFETY * h_star
    return StabilityReport(
        **base,
        ok=False,
        amplification=amp,
        suggested_h=suggested,
        suggested_solver=_alternative(info),
        message=(
            f"h = {h:g} s is unstable for {info.name}: h*omega = {h_omega:.3g} ({mode}) exceeds "
            f"its stability limit {lim} on the imaginary axis"
            + (f" (|R(h lambda)| = {amp:.3g} > 1)" if amp is not None else "")
            + f"; use h <= {suggested:.3g} s or {_alternative(info)}"
        ),
    )


def _alternative(info: SolverInfo) -> str:
    return IMPLICIT_ALTERNATIVES if not info.implicit else "a smaller h"


def diagnose(system: System, solver: SolverInfo, h: float) -> StabilityReport:
    """The stability verdict of ``solver`` at step ``h`` (s) on ``system`` (its forces and
    masses)."""
    # stiffness matrices add, so lambda_max(sum K_f) <= sum lambda_max(K_f) (Weyl): an upper bound
    # on omega^2 over all forces together (an anchor and springs on the same bead stiffen it)
    omega = math.sqrt(sum(f.max_frequency(system.m) ** 2 for f in system.forces))
    gamma = max((f.max_damping_rate(system.m) for f in system.forces), default=0.0)
    return verdict(solver, h, omega, gamma)


__all__ = ["StabilityReport", "diagnose", "largest_stable_h", "mode_eigenvalues", "verdict"]
