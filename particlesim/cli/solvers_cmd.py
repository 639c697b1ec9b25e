"""``particlesim solvers``: list every registered solver (walks the registry)."""

from __future__ import annotations

import json
import math
from typing import Annotated, Any

import typer


def solver_rows() -> list[dict[str, Any]]:
    """One dict per registered solver: name, order, evaluations, kinds, limit, options."""
    from particlesim.solvers import SOLVERS

    rows = []
    for info in SOLVERS.values():
        limit = info.stability_limit_imag
        rows.append(
            {
                "name": info.name,
                "order": info.order,
                "evals_per_step": info.evals_per_step,
                "kind": info.kinds(),
                "stability_limit_imag": None if limit is None or math.isinf(limit) else limit,
                "options": {key: field.default for key, field in info.params.model_fields.items()},
                "description": info.description,
            }
        )
    return rows


def _limit(value: float | None) -> str:
    if value is None:
        return "unbounded"
    return "none" if value == 0 else f"{value:.4g}"


def solvers_command(
    json_out: Annotated[bool, typer.Option("--json", help="Print a JSON list.")] = False,
) -> None:
    """List the solvers: order, evaluations per step, kind, stability limit on the imaginary axis."""
    rows = solver_rows()
    if json_out:
        typer.echo(json.dumps(rows))
        return
    header = ("name", "order", "evals/step", "kind", "h*omega limit", "options")
    table = [
        (
            r["name"],
            str(r["order"]),
            str(r["evals_per_step"]),
            ", ".join(r["kind"]),
            _limit(r["stability_limit_imag"]),
            ", ".join(f"{k}={v}" for k, v in r["options"].items()),
        )
        for r in rows
    ]
    widths = [max(len(h), *(len(row[i]) for row in table)) for i, h in enumerate(header)]
    for row in (header, *table):
        typer.echo("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
    typer.echo(
        "\nevals/step: derivative evaluations per (accepted) step; implicit solvers add "
        "Jacobian-vector products per CG iteration.\nh*omega limit: largest h*omega that is "
        "stable on an undamped oscillator (none: unstable for every h; unbounded: A-stable)."
    )
