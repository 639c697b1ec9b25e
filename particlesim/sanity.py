"""Physics sanity of a scene's start, before it runs.

* A non-finite initial position, velocity or mass (a generated block can overflow: a normal
  distribution with std 1e308) is an error: the run could not take one step.
* A particle that starts on the solid side of a collider (inside a solid sphere, behind a
  plane) or outside a container (a sphere with ``inside: true``) would be moved to the surface
  in the first step, its energy jump booked as dissipation: a warning naming the particles and
  the collider (``run --strict`` refuses it).

Only the colliders' public geometry is used: ``distance(x, sel)`` (>= 0 on the allowed side).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from particlesim.config.errors import Problem
from particlesim.state import finite_particles, position_rows

if TYPE_CHECKING:
    from particlesim.build import Setup


def _listed(indices: np.ndarray, limit: int = 8) -> str:
    shown = ", ".join(str(int(i)) for i in indices[:limit])
    more = f" and {len(indices) - limit} more" if len(indices) > limit else ""
    return f"{shown}{more}"


def start_errors(setup: Setup) -> list[Problem]:
    """Problems that make the run impossible (exit 3): a non-finite start."""
    y = setup.state.y  # (2, d, n)
    bad = np.nonzero(~(finite_particles(y) & np.isfinite(setup.state.m)))[0]
    if not len(bad):
        return []
    return [
        setup.source.problem(
            ("particles",),
            f"particle(s) {_listed(bad)} start with a non-finite position, velocity or mass "
            "(a generated distribution overflowed?); the run cannot take a step",
        )
    ]


def _colliders(setup: Setup) -> list[Any]:
    return [e for e in setup.system.post_step if hasattr(e, "distance")]


def start_warnings(setup: Setup) -> list[Problem]:
    """Particles that start where a collider does not allow them, one problem per collider,
    located at ``colliders[i]``."""
    x = position_rows(setup.state.y)  # (d, n)
    scale = max(1.0, float(np.max(np.abs(x))) if x.size else 1.0)
    found = []
    for i, collider in enumerate(_colliders(setup)):
        idx = getattr(collider, "idx", None)
        points = x if idx is None else x[:, idx]
        with np.errstate(all="ignore"):
            dist = np.asarray(collider.distance(points, slice(None)), dtype=float)
        inside = np.nonzero(dist < -1e-12 * scale)[0]
        if not len(inside):
            continue
        who = inside if idx is None else np.asarray(idx)[inside]
        kind = getattr(collider, "kind", "collider")
        container = bool(getattr(collider, "inside", False))
        where = "outside the container" if container else "on the solid side of"
        found.append(
            setup.source.problem(
                ("colliders", i),
                f"particle(s) {_listed(who)} start {where} colliders[{i}] ({kind}); the first "
                "step would move them to its surface (booked as dissipated energy); move them",
            )
        )
    return found
