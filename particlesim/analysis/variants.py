"""Solver variants: a registered solver with options, ``NAME[:KEY=VALUE[,KEY=VALUE...]]``.

``rk4:compensated=true`` or ``rk45:rtol=1e-8,atol=1e-10`` names the solver and the options a
scene's ``solver: {name: rk4, compensated: true}`` mapping would give it, so one convergence
sweep can measure the same solver twice. Values are read by the overrides' YAML 1.2 reader
(:func:`particlesim.config.overrides.parse_value`) and the options are validated by the solver's
own option model exactly as the scene's mapping is (:func:`particlesim.build.check_solver_options`).

Errors: a malformed spec or an unknown solver raises ValueError (a usage error); an option the
solver does not take, or a bad value, raises :class:`SceneError` located at the spec (the file of
its one problem is ``--solver SPEC``, its key path ``solver.KEY``).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from particlesim.config.overrides import Origin, Override, make_override, parse_value
from particlesim.solvers import SOLVERS, SolverInfo


def format_option(value: Any) -> str:
    """An option value as YAML 1.2 would write it (``true``, ``1e-08``, ``null``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float):
        short = f"{value:g}"
        return short if math.isfinite(value) and float(short) == value else repr(value)
    return str(value)


@dataclass(frozen=True)
class SolverVariant:
    """A solver of the registry with explicit options (validated, given values only)."""

    name: str
    options: dict[str, Any] = field(default_factory=dict, hash=False)
    origin: Origin = field(default=Origin("solver"), compare=False, hash=False)

    @property
    def info(self) -> SolverInfo:
        return SOLVERS[self.name]

    @property
    def label(self) -> str:
        """``rk4`` or ``rk4:compensated=true``: distinct for distinct option sets."""
        if not self.options:
            return self.name
        return (
            self.name + ":" + ",".join(f"{k}={format_option(v)}" for k, v in self.options.items())
        )

    def overrides(self) -> list[Override]:
        """Scene overrides selecting this variant (the solver, then one per option), located at
        the spec so that problems found when the scene is built name it."""
        return [make_override("solver", self.name, self.origin)] + [
            make_override(f"solver.{k}", v, self.origin) for k, v in self.options.items()
        ]


def _known(name: str) -> SolverInfo:
    if name in SOLVERS:
        return SOLVERS[name]
    close = difflib.get_close_matches(name, list(SOLVERS), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"unknown solver {name!r} (known: {', '.join(SOLVERS)}){hint}")


def _split_top(text: str) -> list[str]:
    """Split at commas outside brackets and quotes (a value may be a flow list)."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def validated(name: str, options: Mapping[str, Any], origin: Origin) -> SolverVariant:
    """The variant with ``options`` checked by the solver's option model (values normalised by
    it, e.g. ``1`` -> ``1.0`` for a float option); see the module docstring for the errors."""
    from particlesim.build import check_solver_options

    info = _known(name)
    if "name" in options:
        raise ValueError(
            f"{origin.file}: the solver is named before the colon, not by a 'name' option"
        )
    full = check_solver_options(info, options, origin.problem)
    return SolverVariant(name, {k: full[k] for k in options}, origin)


def parse_variant(spec: str, where: str = "--solver") -> SolverVariant:
    """``"rk45:rtol=1e-8,atol=1e-10"`` -> SolverVariant; ``where`` names the option the spec was
    given with (it locates the errors: ``--solver rk45:rtol=x: solver.rtol: ...``)."""
    origin = Origin(f"{where} {spec}")
    name, sep, rest = spec.strip().partition(":")
    name = name.strip()
    if not name:
        raise ValueError(f"{origin.file}: expected NAME or NAME:KEY=VALUE[,KEY=VALUE...]")
    options: dict[str, Any] = {}
    if sep:
        if not rest.strip():
            raise ValueError(
                f"{origin.file}: no options after {name + ':'!r}; expected "
                f"{name}:KEY=VALUE[,KEY=VALUE...]"
            )
        for item in _split_top(rest):
            key, eq, raw = item.partition("=")
            key = key.strip()
            if not eq or not key:
                raise ValueError(
                    f"{origin.file}: expected KEY=VALUE, got {item.strip()!r} "
                    f"(for example {name}:compensated=true)"
                )
            if key in options:
                raise ValueError(f"{origin.file}: option {key!r} is given twice")
            options[key] = parse_value(raw, origin, ("solver", key))
    return validated(name, options, origin)


def as_variant(item: str | SolverVariant | Mapping[str, Any]) -> SolverVariant:
    """What :func:`particlesim.analysis.convergence.measure` accepts as a solver: a spec string
    (``"rk4"``, ``"rk4:compensated=true"``), a SolverVariant, or a mapping like the scene's
    ``solver:`` one (``{"name": "rk4", "compensated": True}``)."""
    if isinstance(item, SolverVariant):
        return validated(item.name, item.options, item.origin)
    if isinstance(item, Mapping):
        opts = dict(item)
        name = opts.pop("name", None)
        if not isinstance(name, str):
            raise ValueError(f"a solver mapping needs a 'name' (a solver name), got {item!r}")
        variant = SolverVariant(name, opts)
        return validated(name, opts, Origin(f"solver {variant.label}"))
    if isinstance(item, str):
        return parse_variant(item, where="solver")
    raise ValueError(f"expected a solver name, spec or mapping, got {item!r}")


__all__ = ["SolverVariant", "as_variant", "format_option", "parse_variant", "validated"]
