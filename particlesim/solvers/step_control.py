"""The step-size controller of the embedded pairs, written once for both engines.

Plain scalar functions: :class:`particlesim.solvers.adaptive.AdaptiveRKStepper` calls them as
they are, and every generated kernel module of the compiled engine binds their numba-compiled
twins (:func:`particlesim.fast.twins.compiled_law`) for its ``adaptive_steps`` loop, so the
two engines take the same decisions by the same formulae. Editing this file invalidates the
compiled kernels (their cache key hashes it).

After an accepted step with scaled error norm ``norm`` (at most 1), Gustafsson's PI controller
(ACM TOMS 17 (1991) 533; Hairer & Wanner, *Solving ODEs II*, IV.2, eq. (2.43c)):

    h_new = h * clamp(safety * norm^(-alpha) * err_old^(beta), fac_min, fac_max)

not above 1 right after a rejection; ``err_old`` is the norm of the last accepted step (at
least 1e-4). After a rejection h shrinks by ``safety * norm^(-1/k)`` (at least ``fac_min``;
exactly ``fac_min`` for a non-finite trial step).
"""

from __future__ import annotations

import math

EPS = 2.220446049250313e-16  # float64 unit round-off (numpy.finfo(float).eps)


def accepted_factor(
    norm: float,
    err_old: float,
    rejected_last: bool,
    safety: float,
    fac_min: float,
    fac_max: float,
    alpha: float,
    beta: float,
) -> float:
    """The factor of the next step after an accepted one."""
    fac = safety * max(norm, 1e-10) ** (-alpha) * err_old**beta
    fac = min(fac_max, max(fac_min, fac))
    if rejected_last:
        fac = min(fac, 1.0)
    return fac


def remembered_error(norm: float) -> float:
    """The ``err_old`` the next accepted step's controller uses."""
    return max(norm, 1e-4)


def rejected_factor(norm: float, safety: float, fac_min: float, k_exp: float) -> float:
    """The factor of the retried step after a rejected one (``norm`` inf: non-finite)."""
    if math.isinf(norm):
        return fac_min
    return max(fac_min, safety * norm ** (-k_exp))


def step_floor(min_step: float, t: float, t_end: float) -> float:
    """The smallest step allowed at time t: ``min_step``, and never below the round-off of t."""
    return max(min_step, 4 * EPS * max(abs(t), abs(t_end)))


def lands_on_end(h: float, remaining: float, max_step: float) -> bool:
    """Whether this step is stretched (by up to 1 %, as DOPRI5) to land on t_end exactly
    rather than leave a sliver before it."""
    return 1.01 * h >= remaining and remaining <= max_step
