"""Where the generated kernel modules are stored, under which key, and how they are loaded.

A module is written to the cache folder under the SHA-256 (:func:`source_key`) of its own text
plus the full text of every source file it is built from: each law's module, the generator's
own files (:data:`GENERATOR_FILES`, the loop templates among them) and the step-size
controller; then imported (:func:`load`). Its functions are compiled with ``cache=True``, so a
later run loads them. Editing any of those files changes the key: a stale kernel is never
loaded.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
import tempfile
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

from particlesim.fast.plan import Unsupported
from particlesim.fast.twins import CONTROL, law_sources

VERSION = "1"
# the files of fast/ that the generated text is written from (their edits change every key)
GENERATOR_FILES = (
    "generate.py",
    "plan.py",
    "twins.py",
    "lines.py",
    "writer.py",
    "kernel_cache.py",
    "loops.py",
)

_FILES: dict[str, tuple[tuple[int, int], bytes]] = {}


def file_bytes(path: str) -> bytes:
    """The bytes of a source file, read again only when its size or mtime changed (creating a
    stepper hashes every source its kernels are built from)."""
    st = os.stat(path)
    stamp = (st.st_mtime_ns, st.st_size)
    hit = _FILES.get(path)
    if hit is None or hit[0] != stamp:
        hit = (stamp, Path(path).read_bytes())
        _FILES[path] = hit
    return hit[1]


# -- cache and loading ------------------------------------------------------------------------
_LOADED: dict[str, types.ModuleType] = {}
_TEMP: list[Path] = []


def cache_dir() -> Path:
    """The folder for generated kernels: fast/cache.py's when present, else
    ``$PARTICLESIM_CACHE_DIR`` or ``~/.cache/particlesim``; a temporary folder for this process
    when that cannot be written."""
    try:
        from particlesim.fast.cache import cache_dir as shared_dir

        folder = Path(shared_dir())
    except (ImportError, AttributeError):
        env = os.environ.get("PARTICLESIM_CACHE_DIR")
        folder = Path(env) if env else Path.home() / ".cache" / "particlesim"
    folder = folder / "kernels"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return folder
    except OSError:
        if not _TEMP:
            _TEMP.append(Path(tempfile.mkdtemp(prefix="particlesim-kernels-")))
        return _TEMP[0]


def source_key(text: str, functions: list[Callable[..., Any]]) -> str:
    """SHA-256 of the module text, the generator's files (the loop templates among them), the
    step-size controller and every law source."""
    h = hashlib.sha256()
    h.update(VERSION.encode())
    h.update(text.encode())
    here = Path(__file__)
    generator = [str(here.with_name(name)) for name in GENERATOR_FILES]
    control = str(Path(importlib.import_module(CONTROL).__file__ or ""))
    for path in [*generator, control, *law_sources(functions)]:
        h.update(path.encode())
        h.update(file_bytes(path))
    return h.hexdigest()[:20]


def load(text: str, key: str) -> types.ModuleType:
    """Import the generated module ``text`` stored under ``key`` (writing it if needed)."""
    if key in _LOADED:
        return _LOADED[key]
    folder = cache_dir()
    path = folder / f"k_{key}.py"
    if not path.exists() or path.read_text() != text:
        with tempfile.NamedTemporaryFile("w", dir=folder, suffix=".tmp", delete=False) as f:
            f.write(text)
        os.replace(f.name, path)  # atomic: a concurrent run never reads half a file
    name = f"particlesim_kernels_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:  # pragma: no cover
        raise Unsupported(f"cannot load the generated kernels from {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache finds the module by name when it reloads
    spec.loader.exec_module(module)
    _LOADED[key] = module
    return module
