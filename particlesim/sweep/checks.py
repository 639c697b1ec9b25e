"""Sweep gates: each check selects members by grid values and tests one metric against bounds.

``metric: observed_order`` groups the selected members by every grid key except ``h`` and
fits, per group, the least-squares slope p of log(of) = p log(h) + c over the group's step
sizes: the observed order of convergence of the error ``of`` (default ``error``, the error
against the reference; ``max_relative_energy_error`` works for any conservative scene).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from particlesim.sweep.spec import OBSERVED_ORDER, CheckSpec, matches


@dataclass
class CheckResult:
    """How one check went: the values it tested and the ones that violated it."""

    index: int
    description: str
    passed: bool
    tested: list[dict[str, Any]] = field(default_factory=list)
    violations: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "check": self.index,
            "description": self.description,
            "passed": self.passed,
            "tested": self.tested,
            "violations": self.violations,
        }


def describe(chk: CheckSpec) -> str:
    """``max_relative_energy_error <= 1e-06 where solver=rk4, h=0.0025``."""
    metric = (
        f"{OBSERVED_ORDER}({chk.of or 'error'})" if chk.metric == OBSERVED_ORDER else chk.metric
    )
    bounds = []
    if chk.min is not None:
        bounds.append(f">= {chk.min:g}")
    if chk.max is not None:
        bounds.append(f"<= {chk.max:g}")
    where = ", ".join(f"{k}={v}" for k, v in chk.where.items())
    return f"{metric} {' and '.join(bounds)}" + (f" where {where}" if where else "")


def _out_of_bounds(chk: CheckSpec, value: float) -> str:
    if not math.isfinite(value):
        return f"{value} is not finite"
    if chk.min is not None and value < chk.min:
        return f"{value:.6g} < {chk.min:g}"
    if chk.max is not None and value > chk.max:
        return f"{value:.6g} > {chk.max:g}"
    return ""


def observed_order(h: list[float], err: list[float]) -> float:
    """Least-squares slope of log(err) against log(h) (needs two distinct h, err > 0)."""
    lh, le = np.log(np.asarray(h, float)), np.log(np.asarray(err, float))
    slope = np.polyfit(lh, le, 1)[0]
    return float(slope)


def _number(row: dict[str, Any], metric: str) -> float | None:
    value = row.get(metric)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def evaluate(
    checks: list[CheckSpec], rows: list[dict[str, Any]], keys: list[str]
) -> list[CheckResult]:
    """Evaluate every check on the member rows (``keys``: the grid keys, in order)."""
    results = []
    for i, chk in enumerate(checks):
        selected = [r for r in rows if matches({k: r.get(k) for k in keys}, chk.where)]
        res = CheckResult(i, describe(chk), True)
        if chk.metric == OBSERVED_ORDER:
            _order_check(chk, selected, keys, res)
        else:
            for r in selected:
                ident = {"member": r["member"], **{k: r.get(k) for k in keys}}
                value = _number(r, chk.metric)
                if r.get("status") != "completed" or value is None:
                    why = f"member {r.get('status')}" + (
                        "" if value is not None else f", no {chk.metric}"
                    )
                    res.violations.append({**ident, "value": value, "reason": why})
                    continue
                res.tested.append({**ident, "value": value})
                if why := _out_of_bounds(chk, value):
                    res.violations.append({**ident, "value": value, "reason": why})
        if not res.tested and not res.violations:
            res.violations.append({"reason": "no member matched"})
        res.passed = not res.violations
        results.append(res)
    return results


def _order_check(
    chk: CheckSpec, selected: list[dict[str, Any]], keys: list[str], res: CheckResult
) -> None:
    of = chk.of or "error"
    others = [k for k in keys if k != "h"]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in selected:
        groups.setdefault(repr([r.get(k) for k in others]), []).append(r)
    for members in groups.values():
        ident = {k: members[0].get(k) for k in others}
        bad = [r for r in members if r.get("status") != "completed"]
        pts = [(r["h"], _number(r, of)) for r in members if r.get("status") == "completed"]
        pts_ok = [(h, e) for h, e in pts if e is not None and e > 0 and math.isfinite(e)]
        if bad or len({h for h, _ in pts_ok}) < 2 or len(pts_ok) < len(members):
            reason = (
                f"members {', '.join(r['member'] for r in bad)} did not complete"
                if bad
                else f"needs positive {of} at two or more step sizes"
            )
            res.violations.append({**ident, "value": None, "reason": reason})
            continue
        hs, es = zip(*sorted(pts_ok), strict=True)
        p = observed_order(list(hs), list(es))
        entry = {**ident, "value": p, "h": list(hs), of: list(es)}
        res.tested.append(entry)
        if why := _out_of_bounds(chk, p):
            res.violations.append({**entry, "reason": why})
