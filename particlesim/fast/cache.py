"""A cache folder that works: for generated kernels, and for numba's own on-disk cache.

:func:`cache_dir` gives a folder that exists and can be written: ``$PARTICLESIM_CACHE_DIR``,
else ``~/.cache/particlesim``, else a temporary folder for this process (removed at exit), the
first of them that is usable. :func:`prepare_numba_cache` runs before numba is imported (from
``particlesim/fast/__init__.py``): numba's ``cache=True`` writes next to the source, in
``particlesim/fast/__pycache__``; where that cannot be written (a read-only site-packages) and
``NUMBA_CACHE_DIR`` is unset or unusable, it points ``NUMBA_CACHE_DIR`` at
``cache_dir()/numba``, so the compiled engine runs instead of failing. A cache only saves
compile time: results are bit-identical with or without one (tests/test_cache.py).

Importing this module does not import numba.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

CACHE_ENV = "PARTICLESIM_CACHE_DIR"
NUMBA_ENV = "NUMBA_CACHE_DIR"

_chosen: Path | None = None


def usable(folder: Path) -> bool:
    """True when ``folder`` exists (or can be made) and a file can be created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except (OSError, ValueError):
        return False
    return True


def _home_cache() -> Path | None:
    home = os.environ.get("HOME")
    if not home:
        try:
            return Path.home() / ".cache" / "particlesim"
        except (RuntimeError, KeyError):  # no home folder known at all
            return None
    return Path(home) / ".cache" / "particlesim"


def cache_dir() -> Path:
    """particlesim's cache folder (see the module docstring); the same folder for the whole
    process once chosen, unless ``$PARTICLESIM_CACHE_DIR`` changes."""
    global _chosen
    env = os.environ.get(CACHE_ENV)
    for candidate in (Path(env) if env else None, _home_cache()):
        if candidate is not None and usable(candidate):
            return candidate
    if _chosen is None or not usable(_chosen):
        _chosen = Path(tempfile.mkdtemp(prefix="particlesim-cache-"))
        atexit.register(shutil.rmtree, _chosen, True)
    return _chosen


def prepare_numba_cache() -> None:
    """Make numba's ``cache=True`` work here (call before numba is imported)."""
    given = os.environ.get(NUMBA_ENV)
    if given and usable(Path(given)):
        return
    in_tree = Path(__file__).resolve().parent / "__pycache__"
    if not given and usable(in_tree):
        return
    os.environ[NUMBA_ENV] = str(cache_dir() / "numba")
    try:  # numba already imported (by someone else): tell its config too
        import sys

        config = sys.modules.get("numba.core.config")
        if config is not None:
            config.CACHE_DIR = os.environ[NUMBA_ENV]  # type: ignore[attr-defined]
    except Exception:  # pragma: no cover - best effort
        pass


# particlesim/fast/__init__.py imports this module first, so numba's cache folder is settled
# before any module of fast/ imports numba
prepare_numba_cache()
