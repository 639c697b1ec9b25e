"""The README's tables of forces, colliders and solvers, generated from the registries.

Each table sits between two markers in README.md::

    <!-- registry table: forces (generated from the registry; python -m particlesim.readme_tables) -->
    | `type` | keys | ... |
    <!-- end of registry table: forces -->

and every row comes from what the registered entry declares about itself: a force's or
collider's ``readme`` cells (in its own file), a solver's :class:`~particlesim.solvers.base.
SolverInfo` (order, evaluations per step, kind, ``notes``). ``python -m particlesim.readme_tables
README.md`` rewrites the tables in place; ``--check`` exits 1 when the file differs from the
registries (the test suite runs that check), so a table cannot drift from the code.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from pathlib import Path

from particlesim.registry import COLLIDER_PARAMS, FORCE_PARAMS, SOLVERS
from particlesim.solvers.base import SolverInfo

# header cells; after the first (the name), the keys each entry's ``readme`` must declare
COLUMNS: dict[str, list[str]] = {
    "forces": ["type", "keys", "law", "potential", "velocity_dependent"],
    "colliders": ["type", "keys", "surface"],
    "solvers": ["name", "order", "evaluations", "kind", "notes"],
}
_HEADERS = {
    "forces": ["`type`", "keys", "law", "potential", "velocity-dependent"],
    "colliders": ["`type`", "keys", "surface"],
    "solvers": ["name", "order", "evaluations / step", "kind", "notes"],
}


def _table(section: str, rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(_HEADERS[section]) + " |", "|" + "---|" * len(_HEADERS[section])]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _effect_rows(section: str, registry: dict[str, type]) -> list[list[str]]:
    rows = []
    for name, model in registry.items():
        cells: dict[str, str] = getattr(model, "readme", {})
        missing = [key for key in COLUMNS[section][1:] if not cells.get(key)]
        if missing:
            raise ValueError(
                f"{section} type {name!r} ({model.__module__}) declares no README "
                f"{', '.join(missing)} (its ``readme`` class attribute)"
            )
        rows.append([f"`{name}`"] + [cells[key] for key in COLUMNS[section][1:]])
    return rows


def solver_row(info: SolverInfo) -> list[str]:
    """A solver's README cells: order (with its embedded orders), evaluations per step (plus
    the linear solves of an implicit one), kind, and its ``notes``."""
    if not info.notes:
        raise ValueError(f"solver {info.name!r} has no README notes (SolverInfo.notes)")
    pair = info.method.get("pair")
    order = str(info.order)
    if pair is not None:
        inner = [pair.error_order] + ([pair.low_order] if pair.b_low else [])
        order += "(" + ",".join(str(q) for q in inner) + ")"
    evals = info.evals_label or str(info.evals_per_step)
    kind = {"explicit": "explicit RK"}.get(info.family, info.family)
    if info.implicit and info.symplectic:
        kind = "implicit, symplectic"
    return [f"`{info.name}`", order, evals, kind, info.notes]


TABLES: dict[str, Callable[[], str]] = {
    "forces": lambda: _table("forces", _effect_rows("forces", FORCE_PARAMS)),
    "colliders": lambda: _table("colliders", _effect_rows("colliders", COLLIDER_PARAMS)),
    "solvers": lambda: _table("solvers", [solver_row(i) for i in SOLVERS.values()]),
}


def _markers(section: str) -> tuple[str, str]:
    return (
        f"<!-- registry table: {section} (generated from the registry; "
        "python -m particlesim.readme_tables README.md) -->",
        f"<!-- end of registry table: {section} -->",
    )


def render(text: str) -> str:
    """``text`` (the README) with every marked table replaced by the registries' version."""
    for section, make in TABLES.items():
        begin, end = _markers(section)
        pattern = re.compile(re.escape(begin) + r"\n.*?" + re.escape(end), re.S)
        if not pattern.search(text):
            raise ValueError(f"README has no {section} table between {begin!r} and {end!r}")
        text = pattern.sub(lambda _m: f"{begin}\n{make()}\n{end}", text)  # noqa: B023
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m particlesim.readme_tables", description=__doc__.splitlines()[0]
    )
    parser.add_argument("readme", type=Path, help="the README.md to update")
    parser.add_argument("--check", action="store_true", help="only say whether it is current")
    args = parser.parse_args(argv)
    old = args.readme.read_text(encoding="utf-8")
    new = render(old)
    if args.check:
        if new != old:
            print(f"{args.readme}: the registry tables are out of date; run {parser.prog}")
            return 1
        return 0
    if new != old:
        args.readme.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
