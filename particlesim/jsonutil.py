"""Strict JSON for summaries: non-finite floats (a diverged run's energy) become null."""

from __future__ import annotations

import json
import math
from typing import Any


def finite_or_none(value: Any) -> Any:
    """A copy of a JSON-like value with inf/nan floats replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    return value


def dumps(value: Any) -> str:
    """``json.dumps`` that never writes ``Infinity``/``NaN`` (invalid in strict JSON)."""
    return json.dumps(finite_or_none(value), allow_nan=False)
