"""Sweep reports: summary.csv, summary.json, summary.md and sweep.png (read rows, never run)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from particlesim.sweep.checks import CheckResult

#: the columns of ``summary.md`` after the grid keys (all columns are in the CSV and JSON)
MD_COLUMNS = (
    "status",
    "steps",
    "force_evaluations",
    "wall_time_s",
    "engine",
    "threads",
    "max_relative_energy_error",
    "error",
)


def columns(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> list[str]:
    """``member``, the grid keys, then every other key in the order the rows first give them."""
    cols = ["member", *keys]
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    return cols


def _cell(value: Any) -> Any:
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, default=str)
    return "" if value is None else value


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) and abs(value) >= 1e-3 else f"{value:.3e}"
    if value is None:
        return ""
    if isinstance(value, (dict, list)):
        return json.dumps(value)
    return str(value)


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _series(row: dict[str, Any]) -> str:
    """One line of sweep.png per solver and implementation: ``rk4 (compiled, 1 thread)``."""
    engine = row.get("engine")
    if engine == "compiled":
        threads = int(row.get("threads") or 1)
        engine = f"compiled, {threads} thread{'s' if threads != 1 else ''}"
    return f"{row.get('solver')} ({engine})" if engine else str(row.get("solver"))


def markdown(
    rows: Sequence[dict[str, Any]], keys: Sequence[str], checks: Sequence[CheckResult]
) -> str:
    cols = ["member", *keys, *(c for c in MD_COLUMNS if any(c in r for r in rows))]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c)).replace("|", "\\|") for c in cols) + " |")
    if checks:
        lines += ["", "| check | result |", "|---|---|"]
        for c in checks:
            lines.append(f"| {c.description} | {'pass' if c.passed else 'FAIL'} |")
    return "\n".join(lines) + "\n"


def write_summaries(
    out: Path,
    document: dict[str, Any],
    rows: Sequence[dict[str, Any]],
    keys: Sequence[str],
    checks: Sequence[CheckResult],
) -> list[Path]:
    """Write the three summaries atomically; returns their paths."""
    cols = columns(rows, keys)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({c: _cell(r.get(c)) for c in cols})
    paths = [out / "summary.csv", out / "summary.json", out / "summary.md"]
    _atomic(paths[0], buf.getvalue())
    _atomic(paths[1], json.dumps(document, indent=1, default=str) + "\n")
    _atomic(paths[2], f"# {document['name']}\n\n" + markdown(rows, keys, checks))
    return paths


def plot_sweep(out: Path, rows: Sequence[dict[str, Any]], title: str) -> Path | None:
    """``sweep.png``: error against cost, one line per solver.

    Left: max relative energy error against force evaluations. Right: the error against the
    reference against force evaluations when the members have one, else the energy error
    against wall time. Members that did not complete or have no positive error are left out.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    has_error = any(isinstance(r.get("error"), (int, float)) for r in rows)
    panels = [
        ("force_evaluations", "max_relative_energy_error", "force evaluations", "max |ΔE/E0|"),
        (
            (
                "force_evaluations",
                "error",
                "force evaluations",
                "position error against reference [m]",
            )
            if has_error
            else ("wall_time_s", "max_relative_energy_error", "wall time [s]", "max |ΔE/E0|")
        ),
    ]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if r.get("status") == "completed":
            groups.setdefault(_series(r), []).append(r)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    drawn = 0
    for ax, (xk, yk, xl, yl) in zip(axes, panels, strict=True):
        for solver, members in groups.items():
            pts = sorted(
                (float(r[xk]), float(r[yk]))
                for r in members
                if isinstance(r.get(xk), (int, float))
                and isinstance(r.get(yk), (int, float))
                and r[xk] > 0
                and r[yk] > 0
            )
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.loglog(xs, ys, "o-", label=solver)
                drawn += 1
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
    fig.suptitle(f"{title}: error against cost (down and left is better)")
    fig.tight_layout()
    path = out / "sweep.png"
    if drawn:
        fig.savefig(path, dpi=110)
    plt.close(fig)
    return path if drawn else None
