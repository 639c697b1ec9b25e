"""Registration by module: a force or collider is registered by naming the file that states it.

``particlesim.forces.register("particlesim.forces.drag")`` imports that module, finds the one
parameter model it defines (the :class:`~particlesim.forces.ForceParams` subclass whose
``__module__`` is that module) and enters it under its scene ``type`` (the model's
``type: Literal["NAME"]`` field). So a new effect needs its file and that one line, and the
registry cannot disagree with the file about the effect's name.
"""

from __future__ import annotations

import importlib
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def scene_type(model: type[Any]) -> str:
    """The ``type`` a parameter model is listed under in a scene: its ``Literal`` value."""
    field = getattr(model, "model_fields", {}).get("type")
    args = typing.get_args(field.annotation) if field is not None else ()
    if len(args) != 1 or not isinstance(args[0], str):
        raise TypeError(f'{model.__qualname__} must declare `type: Literal["NAME"]`')
    return args[0]


def model_in(module: str, base: type[T]) -> type[T]:
    """The one subclass of ``base`` that the module ``module`` (a dotted name) defines."""
    mod = importlib.import_module(module)
    found = [
        obj
        for obj in vars(mod).values()
        if isinstance(obj, type)
        and issubclass(obj, base)
        and obj is not base
        and obj.__module__ == mod.__name__
    ]
    if len(found) != 1:
        names = ", ".join(sorted(c.__qualname__ for c in found)) or "none"
        raise TypeError(
            f"{module} must define exactly one {base.__qualname__} subclass (found {names})"
        )
    return found[0]


# Registries that a model has been built from (config/scene.py builds the scene's ``forces:`` /
# ``colliders:`` entry types once, when it is imported), by id, with who read them: an effect
# registered after that would be silently unknown to scene files, so it is refused.
_FROZEN: dict[int, str] = {}


def freeze(registry: dict[str, Any], reader: str) -> None:
    """Mark ``registry`` as read by ``reader`` (a module name): later registrations fail."""
    _FROZEN[id(registry)] = reader


def register_model(registry: dict[str, type[T]], base: type[T], module: str) -> type[T]:
    """Enter the parameter model that ``module`` states into ``registry`` under its scene
    type; a type registered twice is an error, and so is a new one after the registry was
    read (:func:`freeze`)."""
    model = model_in(module, base)
    name = scene_type(model)
    if registry.get(name) is model:
        return model
    if name in registry:
        raise ValueError(f"{base.__qualname__} type {name!r} registered twice")
    if id(registry) in _FROZEN:
        raise RuntimeError(
            f"{module}: register {base.__qualname__} types before {_FROZEN[id(registry)]} is "
            "imported (it builds the scene's entry types from the registry once)"
        )
    registry[name] = model
    return model
