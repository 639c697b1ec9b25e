"""A cache folder that works: for generated kernels, and for numba's own on-disk cache.

:func:`cache_dir` gives a folder that exists and can be written: ``$PARTICLESIM_CACHE_DIR``,
else ``~/.cache/particlesim``, else a temporary folder for this process (removed at exit), the
first of them that is usable. :func:`prepare_numba_cache` runs before numba is imported (from
``particlesim/fast/__init__.py``): numba's ``cache=True`` writes next to the source, in
``particlesim/fast/__pycache__``; where that cannot be written (a read-only site-packages) and
``NUMBA_CACHE_DIR`` is unset or unusable, it points ``NUMBA_CACHE_DIR`` at
``cache_dir()/numba``, so the compiled engine runs instead of failing. A cache only saves
compile time: results are bit-identical with or without one (tests/test_cache.py). Numba's
cache does not notice when a compiled function's callees in other files change; a stamp of
fast/'s sources beside its machine code drops that code when any of them changed.

Importing this module does not import numba.
"""

from __future__ import annotations

import atexit
import hashlib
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


STAMP = "particlesim-sources.sha256"
# modules outside fast/ whose functions fast/'s cached kernels compile in (relative to the
# package): their edits make that machine code stale too
LAW_SOURCES = ("forces/anchor.py", "forces/spring.py")


def sources_digest(folder: Path, extra: tuple[Path, ...] = ()) -> str:
    """A hash of every module in ``folder`` (particlesim/fast) and of the files ``extra``:
    names and bytes."""
    h = hashlib.sha256()
    for f in (*sorted(folder.glob("*.py")), *extra):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def numba_cache_folder(source_dir: Path, numba_dir: str | None) -> Path:
    """Where numba's ``cache=True`` keeps the machine code of the modules in ``source_dir``:
    their ``__pycache__``, or with ``NUMBA_CACHE_DIR`` its subfolder named as numba names it
    (the folder's name and a SHA-1 of its absolute path)."""
    if not numba_dir:
        return source_dir / "__pycache__"
    full = str(source_dir.resolve())
    return Path(numba_dir) / f"{Path(full).name}_{hashlib.sha1(full.encode()).hexdigest()}"


def drop_stale_machine_code(folder: Path, digest: str) -> bool:
    """Remove numba's cached machine code in ``folder`` unless it was made from the sources
    ``digest`` names; True when something was removed. Numba keys each cached function on its
    own file's time stamp only, not on the files of the compiled functions it calls, so after
    an edit of, say, implicit_precondition.py, implicit_steps.py's cached code would still run
    the old preconditioner (the generated kernels are safe: their cache key hashes every file
    they are built from)."""
    stamp = folder / STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    if not usable(folder):
        return False
    removed = False
    for f in (*folder.glob("*.nbi"), *folder.glob("*.nbc")):
        try:
            f.unlink()
            removed = True
        except OSError:  # another process got there first
            pass
    tmp = folder / f".{STAMP}.{os.getpid()}"
    try:
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:  # pragma: no cover - a folder that stopped being writable
        pass
    return removed


def prepare_numba_cache() -> None:
    """Make numba's ``cache=True`` work here (call before numba is imported), and drop cached
    machine code that other edited modules of fast/ made stale (:func:`drop_stale_machine_code`)."""
    here = Path(__file__).resolve().parent
    _choose_numba_cache(here)
    laws = tuple(here.parent / rel for rel in LAW_SOURCES)
    drop_stale_machine_code(
        numba_cache_folder(here, os.environ.get(NUMBA_ENV)), sources_digest(here, laws)
    )


def _choose_numba_cache(here: Path) -> None:
    given = os.environ.get(NUMBA_ENV)
    if given and usable(Path(given)):
        return
    in_tree = here / "__pycache__"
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
