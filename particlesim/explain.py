"""What a run of a scene will simulate and cost, without running it (``particlesim explain``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from particlesim.build import Setup
from particlesim.forces.base import Force
from particlesim.selection import Selection
from particlesim.solvers import plan_steps


def _who(setup: Setup) -> Callable[[Selection], str]:
    """How ``explain`` names a ``particles:`` selection: all, a group, or listed indices."""
    n = setup.state.n

    def who(sel: Selection) -> str:
        if sel is None:
            return f"all {n}"
        if isinstance(sel, str):
            return f"group {sel!r} ({len(setup.groups.get(sel, ()))})"
        shown = ", ".join(str(i) for i in sel[:6]) + (", ..." if len(sel) > 6 else "")
        return f"[{shown}] ({len(sel)})"

    return who


def _nature(force: Force) -> str:
    if not force.dissipative:
        return "conservative"
    if force.has_potential:
        return "conservative + damping"
    return "non-conservative"


def _effects(setup: Setup) -> list[dict[str, Any]]:
    """One row per force and collider, each describing itself (``acts_on``, ``cost_class``,
    ``nature``: declared in its own file, see :class:`~particlesim.forces.base.ForceParams`)."""
    n = setup.state.n
    ctx = setup.context
    who = _who(setup)
    out = []
    for i, (spec, force) in enumerate(zip(setup.scene.forces, setup.system.forces, strict=True)):
        out.append(
            {
                "name": f"forces[{i}]",
                "type": spec.type,
                "acts_on": spec.acts_on(who, ctx),
                "cost": force.cost_class(n),
                "velocity_dependent": bool(force.velocity_dependent),
                "nature": _nature(force),
            }
        )
    for i, (cspec, col) in enumerate(
        zip(setup.scene.colliders, setup.system.post_step, strict=True)
    ):
        out.append(
            {
                "name": f"colliders[{i}]",
                "type": cspec.type,
                "acts_on": cspec.acts_on(who, ctx),
                "cost": col.cost_class(n),
                "velocity_dependent": False,
                "nature": cspec.nature(),
            }
        )
    return out


def _contacts(setup: Setup) -> str | None:
    """How the colliders act with this solver (None without colliders): corrections after
    each step, or contacts held in the implicit solve (:mod:`particlesim.solvers.contacts`)."""
    if not setup.scene.colliders:
        return None
    if setup.solver.family != "implicit":
        return "each collider corrects the particles after every step"
    from particlesim.solvers.contacts import PASSES

    text = (
        "resting particles are held in the implicit solve, with Coulomb friction "
        "(Baraff-Witkin); the collider corrects the others after every step"
    )
    if setup.solver.name == "backward_euler":
        text += (
            f"; arrivals on a surface of restitution 0 are held too, solving a step again "
            f"(up to {PASSES} solves, so up to {PASSES} evaluations a step)"
        )
    return text


def output_estimate(setup: Setup, steps: int) -> dict[str, Any]:
    """Frames and bytes of ``trajectory.h5`` for a run of ``steps`` steps
    (:meth:`particlesim.output.sizes.TrajectoryLayout.estimate`)."""
    return setup.trajectory_layout.estimate(steps, setup.every)


def stability(setup: Setup) -> dict[str, Any]:
    """The pre-run stability verdict (:func:`particlesim.stability.diagnose`, as ``run`` uses).

    ``verdict``: "stable", "unstable" or "no-limit" (no force oscillates or damps); ``text``
    the report's message; ``suggested_h`` a stable step for this solver when h is not.
    """
    from particlesim.stability import diagnose

    report = diagnose(setup.system, setup.solver, setup.h)
    if report.omega == 0 and report.gamma == 0:
        verdict = "no-limit"
    else:
        verdict = "stable" if report.ok else "unstable"
    return {
        "omega_max": report.omega,
        "gamma": report.gamma,
        "h_omega": report.h_omega,
        "limit": report.limit,
        "verdict": verdict,
        "text": report.message,
        "suggested_h": report.suggested_h,
    }


def explain(setup: Setup) -> dict[str, Any]:
    """Everything ``particlesim explain`` prints, as plain data."""
    steps, _ = plan_steps(setup.duration, setup.h)
    s = setup.solver
    return {
        "name": setup.name,
        "file": setup.source.file,
        "particles": setup.state.n,
        "dimensions": setup.state.d,
        "groups": {name: len(idx) for name, idx in setup.groups.items()},
        "solver": {
            "name": s.name,
            "order": s.order,
            "evaluations_per_step": s.evals_per_step,
            "family": s.family,
        },
        "h": setup.h,
        "duration": setup.duration,
        "steps": steps,
        "evaluations": steps * s.evals_per_step,
        "effects": _effects(setup),
        "contacts": _contacts(setup),
        "output": output_estimate(setup, steps),
        "stability": stability(setup),
    }


def format_explain(info: dict[str, Any]) -> str:
    """Plain-text rendering of :func:`explain`."""
    s = info["solver"]
    groups = ", ".join(f"{k} ({v})" for k, v in info["groups"].items()) or "none"
    lines = [
        f"scene {info['name']} ({info['file']}): {info['particles']} particles in "
        f"{info['dimensions']}-D; groups: {groups}",
        f"solver {s['name']} ({s['family']}, order {s['order']}, {s['evaluations_per_step']} "
        f"evaluations per step); h = {info['h']:g} s, {info['steps']} steps to "
        f"t = {info['duration']:g} s ({info['evaluations']} evaluations)",
        "effects (nothing else is built or evaluated):",
    ]
    rows = [("effect", "type", "acts on", "cost", "kind")]
    for e in info["effects"]:
        kind = e["nature"] + (", velocity-dependent" if e["velocity_dependent"] else "")
        rows.append((e["name"], e["type"], e["acts_on"], e["cost"], kind))
    if len(rows) == 1:
        rows.append(("(none)", "", "free motion", "", ""))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    if info["contacts"]:
        lines.append(f"contacts: {info['contacts']}")
    o = info["output"]
    lines.append(
        f"output: {o['frames']} frames (every {o['every']} steps), about "
        f"{o['bytes'] / 1e6:.3g} MB in trajectory.h5"
    )
    st = info["stability"]
    lines.append(f"stability: {st['verdict']} — {st['text']}")
    return "\n".join(lines)
