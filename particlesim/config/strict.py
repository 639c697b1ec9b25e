"""Validation rules shared by every scene model (the scene's and each force's parameters)."""

from __future__ import annotations

import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, model_validator

# extra keys are errors; .nan / .inf are refused wherever a float is expected
STRICT_CONFIG = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Given:
    """A value of the wrong kind, handed on so that the field's own validation refuses it at
    its key (pydantic has no validator that accepts it): ``expected a number (got '0.01')``.
    Its repr is the value as the scene file spells it."""

    __slots__ = ("value",)

    def __init__(self, value: Any):
        self.value = value

    def __repr__(self) -> str:
        if isinstance(self.value, bool):
            return "'true'" if self.value else "'false'"  # as earlier releases worded it
        return repr(self.value)


def _leaves(tp: Any) -> set[Any]:
    """The plain types a field's annotation accepts, containers looked through (list[float]
    -> {float}); a pydantic model stands for itself."""
    origin = get_origin(tp)
    if origin is Annotated:
        return _leaves(get_args(tp)[0])
    if origin is Literal:
        return {type(a) for a in get_args(tp)}
    if origin in (Union, types.UnionType, list, tuple, set, frozenset):
        return {leaf for a in get_args(tp) if a is not Ellipsis for leaf in _leaves(a)}
    if origin is dict:
        args = get_args(tp)
        return _leaves(args[1]) if len(args) == 2 else {Any}
    if tp is None or tp is type(None):
        return {type(None)}
    return {tp}


def _wrong_kinds(tp: Any) -> tuple[bool, bool] | None:
    """(strings are wrong, booleans are wrong) for a field of type ``tp``; None when the field
    takes a model or anything (left to the model's own validation)."""
    leaves = _leaves(tp)
    if (
        Any in leaves
        or object in leaves
        or any(isinstance(t, type) and issubclass(t, BaseModel) for t in leaves)
    ):
        return None
    return (str not in leaves, bool not in leaves)


def _mark(value: Any, strings: bool, booleans: bool) -> Any:
    if isinstance(value, bool):
        return Given(value) if booleans else value
    if isinstance(value, str):
        return Given(value) if strings else value
    if isinstance(value, list):
        return [_mark(v, strings, booleans) for v in value]
    if isinstance(value, dict):
        return {k: _mark(v, strings, booleans) for k, v in value.items()}
    return value


class StrictModel(BaseModel):
    """Unknown keys, non-finite numbers, and a value of the wrong kind are errors: text where
    a number or boolean is needed (``h: '0.01'``, ``two_sided: 'yes'``; YAML 1.2 reads
    ``1_0`` and ``yes`` as text) and ``true``/``false`` where a number is needed.

    (pydantic alone would read ``'0.01'`` as 0.01, ``'yes'`` as true and ``true`` as 1.0.)
    """

    model_config = STRICT_CONFIG

    @model_validator(mode="before")
    @classmethod
    def _strict_kinds(cls, data: Any) -> Any:
        # A value of the wrong kind is handed on wrapped (Given), so that the field's own
        # validation reports it at its key: "expected a number (got '0.01')".
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for key, value in data.items():
            field = cls.model_fields.get(key) if isinstance(key, str) else None
            wrong = _wrong_kinds(field.annotation) if field is not None else None
            if wrong is not None and any(wrong):
                out[key] = _mark(value, *wrong)
        return out
