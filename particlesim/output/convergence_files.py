"""convergence.json and convergence.csv: the results a convergence sweep writes (and the only
input of its plots). Each file is written next to its final name and renamed into place, so a
reader never sees half a file."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

CSV_COLUMNS = [
    "solver",
    "options",
    "order",
    "family",
    "h",
    "rtol",
    "steps",
    "force_evaluations",
    "wall_time_s",
    "cpu_time_s",
    "repeats",
    "error",
    "velocity_error",
    "error_per_second",
    "local_error",
    "local_velocity_error",
    "status",
    "engine",
    "threads",
    "role",
    "local_role",
    "observed_order",
    "observed_local_order",
]


def _atomic_write(path: Path, text: str) -> Path:
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def csv_text(data: dict[str, Any]) -> str:
    """One row per solver and step size (a convergence result as a dict); ``solver`` is the
    variant's label (``rk4:compensated=true``), ``options`` its options as JSON (``{}`` for
    none)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for s in data["solvers"]:
        for row in s["rows"]:
            rec = {k: ("" if v is None else v) for k, v in row.items()}
            for key in ("solver", "order", "family", "observed_order", "observed_local_order"):
                rec[key] = "" if s.get(key) is None else s[key]
            rec["options"] = json.dumps(s.get("options") or {}, sort_keys=True)
            w.writerow(rec)
    return buf.getvalue()


def write_results(data: dict[str, Any], out_dir: Path) -> list[Path]:
    """Write ``convergence.json`` and ``convergence.csv`` into ``out_dir`` (created)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        _atomic_write(out_dir / "convergence.json", json.dumps(data, indent=1) + "\n"),
        _atomic_write(out_dir / "convergence.csv", csv_text(data)),
    ]


def read_results(out_dir_or_file: Path) -> dict[str, Any]:
    p = Path(out_dir_or_file)
    if p.is_dir():
        p = p / "convergence.json"
    data: dict[str, Any] = json.loads(p.read_text(encoding="utf-8"))
    return data
