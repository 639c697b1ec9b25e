"""The bundled scenes: the repository's ``configs/``, shipped as package data.

A wheel (or a plain ``pip install .``) holds them as ``particlesim/configs/*.yaml`` (see
setup.py); an editable install or a checkout reads ``configs/`` beside the package. Wherever a
scene path is expected, a bundled name works too (``kepler``, ``kepler.yaml``,
``sweeps/solvers_kepler``): :func:`resolve` turns a name into the bundled file's path, and an
existing path always wins.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path

_SUFFIX = ".yaml"
_WIDTH = 100  # characters of a description in the listing


class BundledSceneError(ValueError):
    """An unknown bundled name, or a copy that would overwrite a file."""


@dataclass(frozen=True)
class BundledScene:
    """One bundled file: its name (``kepler``, ``sweeps/solvers_kepler``), path and summary."""

    name: str
    path: Path
    description: str  # the first sentence of the file's ``description:``, one line


def configs_dir() -> Path:
    """The folder holding the bundled scenes (installed package data, else the checkout's)."""
    package = Path(__file__).resolve().parent
    installed = package / "configs"
    if installed.is_dir():
        return installed
    checkout = package.parent / "configs"
    if checkout.is_dir():
        return checkout
    raise BundledSceneError(
        f"the bundled scenes are missing: neither {installed} nor {checkout} exists "
        "(a broken installation; reinstall particlesim)"
    )


def _summary(path: Path) -> str:
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return ""
    text = " ".join(str(data.get("description", "")).split()) if isinstance(data, dict) else ""
    first = re.split(r"(?<=[.:!?])\s+(?=[A-Z])", text, maxsplit=1)[0]
    if len(first) > _WIDTH:  # one line: cut at a word
        first = first[: first.rfind(" ", 0, _WIDTH - 1)].rstrip(",;:") + " …"
    return first


def list_bundled(*, sweeps: bool = False) -> list[BundledScene]:
    """The bundled scenes (or, with ``sweeps``, the bundled sweep files), sorted by name."""
    root = configs_dir()
    folder = root / "sweeps" if sweeps else root
    return [
        BundledScene(p.relative_to(root).with_suffix("").as_posix(), p, _summary(p))
        for p in sorted(folder.glob("*" + _SUFFIX))
    ]


def find(name: str) -> Path | None:
    """The bundled file called ``name`` (with or without ``.yaml``), or None."""
    stem = name[: -len(_SUFFIX)] if name.endswith(_SUFFIX) else name
    if not stem or stem.startswith(("/", ".")) or "\\" in stem or ".." in stem.split("/"):
        return None
    path = configs_dir() / (stem + _SUFFIX)
    return path if path.is_file() else None


def resolve(scene: str | Path) -> Path:
    """``scene`` as a path: an existing file wins, else a bundled name, else ``scene`` unchanged
    (so that reading it reports the missing file)."""
    path = Path(scene)
    if path.exists():
        return path
    found = find(str(scene))
    return found if found is not None else path


def copy(name: str, folder: str | Path = ".", *, overwrite: bool = False) -> Path:
    """Write the bundled ``name`` into ``folder`` (created if needed) to start from; returns
    the new file. Refuses to overwrite an existing file unless ``overwrite``."""
    source = find(name)
    if source is None:
        known = ", ".join(s.name for s in list_bundled())
        raise BundledSceneError(f"no bundled scene {name!r} (known: {known})")
    target = Path(folder) / source.name
    if target.exists() and not overwrite:
        raise BundledSceneError(f"{target} already exists (remove it or choose another folder)")
    target.parent.mkdir(parents=True, exist_ok=True)
    if source.parent.name == "sweeps":
        # a bundled sweep names its scene relative to configs/ (scene: ../kepler.yaml); the copy
        # names it by its bundled name instead, so that it runs from any folder
        text = source.read_text(encoding="utf-8")
        text = re.sub(r"(?m)^scene:\s*\.\./([\w-]+)\.yaml\s*$", r"scene: \1", text)
        target.write_text(text, encoding="utf-8")
    else:
        shutil.copyfile(source, target)
    return target
