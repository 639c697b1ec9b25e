"""Validation rules shared by every scene model (the scene's and each force's parameters)."""

from __future__ import annotations

from typing import Any, get_args

from pydantic import BaseModel, ConfigDict, model_validator

# extra keys are errors; .nan / .inf are refused wherever a float is expected
STRICT_CONFIG = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _allows_bool(tp: Any) -> bool:
    return tp is bool or any(_allows_bool(a) for a in get_args(tp))


class StrictModel(BaseModel):
    """Unknown keys, non-finite numbers and ``true``/``false`` given for numbers are errors.

    (pydantic alone would read ``true`` as 1.0 wherever a float is expected.)
    """

    model_config = STRICT_CONFIG

    @model_validator(mode="before")
    @classmethod
    def _no_bool_for_numbers(cls, data: Any) -> Any:
        # A boolean where the field takes none is handed on as its text, so that the field's
        # own validation reports it at its key: "expected a number (got 'true')".
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for key, value in data.items():
            field = cls.model_fields.get(key) if isinstance(key, str) else None
            if field is None or _allows_bool(field.annotation):
                continue
            out[key] = _bools_as_text(value)
        return out


def _bools_as_text(value: Any) -> Any:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return [_bools_as_text(v) for v in value]
    return value
