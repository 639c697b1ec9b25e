"""Re-run a stored result: the scene a trajectory file was made from, exactly.

A trajectory keeps, in ``parameters/particlesim``, the scene file verbatim (``scene_text``), its
name (``scene_file``) and the validated scene as it ran (``resolved_scene``: defaults filled in
and command-line overrides such as ``--h`` applied). :func:`load_stored` rebuilds a
:class:`~particlesim.build.Setup` from the resolved scene, so the re-run takes the same steps with
the same solver from the same particles (generated ones are drawn from the stored seed).
Problems are reported against the stored text, named ``<scene_file> (stored in <h5 file>)``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from particlesim.build import Setup, apply_overrides, build
from particlesim.config.errors import Problem, SceneError
from particlesim.config.load import SceneSource, read_scene_text, validate_scene
from particlesim.config.overrides import Override
from particlesim.config.yaml_loader import check_plain_bounds


def stored_scene(path: str | Path) -> dict[str, Any]:
    """The scene attributes of a trajectory file (also a ``.partial`` one)."""
    from particlesim.output.h5md import TrajectoryFileError, open_h5, read_parameters

    try:
        with open_h5(path) as f:
            params = read_parameters(f)
    except TrajectoryFileError as exc:
        raise SceneError(
            [Problem(str(path), None, None, (), str(exc).split(": ", 1)[-1])]
        ) from None
    missing = [k for k in ("scene_text", "resolved_scene") if k not in params]
    if missing:
        raise SceneError(
            [Problem(str(path), None, None, (), f"holds no stored scene (no {', '.join(missing)})")]
        )
    return params


def load_stored(
    path: str | Path,
    overrides: Mapping[str, Any] | Iterable[Override] | None = None,
    *,
    profile: bool = False,
) -> Setup:
    """The Setup of the run stored in ``path``; ``overrides`` apply on top (like ``--h``)."""
    params = stored_scene(path)
    label = f"{params.get('scene_file', '<scene>')} (stored in {path})"
    text = str(params["scene_text"])
    try:
        resolved = json.loads(params["resolved_scene"])
    except (TypeError, ValueError, RecursionError):  # RecursionError: nested too deep
        raise SceneError(
            [Problem(str(path), None, None, (), "its stored scene is not valid JSON")]
        ) from None
    check_plain_bounds(resolved, label)
    src = read_scene_text(text, label)
    src = SceneSource(src.file, src.text, resolved, src.positions)
    src = apply_overrides(src, overrides or {})
    setup = build(validate_scene(src), src, profile=profile)
    stored = params.get("name")
    if isinstance(stored, str) and stored:
        from particlesim.config.names import name_problem

        why = name_problem(stored)
        if why is not None:  # a crafted file: its name must not become a path either
            raise SceneError([Problem(str(path), None, None, ("name",), f"stored name: {why}")])
        setup.name = stored
    return setup
