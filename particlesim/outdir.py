"""Output folders: what particlesim may write into, what ``--force`` may remove, one writer.

Every output folder particlesim creates or writes into (a run's, a sweep's and each of its
members', a convergence study's) holds a marker file, :data:`MARKER`, saying which command
wrote it. ``--force`` removes only the files particlesim writes (:data:`OWN_FILES`, and the
``members/`` subfolders that carry their own marker), only in a folder that carries the marker;
everything else is left as it is. The working folder, its ancestors, the home folder and its
ancestors are never used as an output folder, and neither is an empty or ``.`` ``--out``.

A folder that already holds someone else's files is written into (where nothing clashes) but
never marked, so a later ``--force`` removes nothing there. The lock is an exclusive ``flock`` on
the folder itself, held from before the folder is looked at until the command is done, so a second run into the same folder fails at once with
:class:`OutputLockedError`, before it touches anything.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType

MARKER = ".particlesim"

# What particlesim writes into its folders (runs, sweep members, sweeps, convergence studies).
RUN_FILES = (
    "trajectory.h5",
    "trajectory.h5.partial",
    "trajectory.h5.partial.new",
    "trajectory.h5.reserve",
    "trajectory.png",
    "energy.png",
    "animation.gif",
    "summary.json",
    "summary.json.tmp",
    "error.txt",
)
SWEEP_FILES = (
    "summary.csv",
    "summary.md",
    "summary.csv.tmp",
    "summary.md.tmp",
    "sweep.png",
)
CONVERGENCE_FILES = (
    "convergence.json",
    "convergence.csv",
    "convergence.json.partial",
    "convergence.csv.partial",
    "error_per_second.png",
    "work_precision.png",
    "error_over_time.png",
)
OWN_FILES = frozenset(RUN_FILES + SWEEP_FILES + CONVERGENCE_FILES)
MEMBERS_DIR = "members"  # a sweep's member folders, each with its own marker


class OutputFolderError(OSError):
    """An output folder that must not be used (exit 2 in the CLI)."""


class OutputExistsError(OutputFolderError, FileExistsError):
    """The output folder already holds results and overwriting was not asked for."""


class OutputLockedError(OutputFolderError):
    """Another particlesim process is writing into the output folder."""


def _resolved(p: Path) -> Path:
    return Path(os.path.realpath(os.path.abspath(p)))


def _is_within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def forbidden_reason(out: str | Path) -> str | None:
    """Why ``out`` can never be an output folder (the working folder, an ancestor of it, the
    home folder or an ancestor of it, an empty path), or None."""
    raw = os.fspath(out)
    if raw.strip() in ("", "."):
        return f"the output folder {raw!r} is the working folder"
    target = _resolved(Path(raw))
    cwd = _resolved(Path.cwd())
    if _is_within(cwd, target):
        what = "the working folder" if target == cwd else "a folder above the working folder"
        return f"the output folder {raw} is {what} ({target})"
    home = os.environ.get("HOME")
    if home:
        h = _resolved(Path(home))
        if _is_within(h, target):
            what = "the home folder" if target == h else "a folder above the home folder"
            return f"the output folder {raw} is {what} ({target})"
    return None


def _entries(folder: Path) -> list[str]:
    try:
        return sorted(e for e in os.listdir(folder) if e != MARKER)
    except FileNotFoundError:
        return []


def _is_marked_folder(p: Path) -> bool:
    return p.is_dir() and not p.is_symlink() and (p / MARKER).is_file()


def remove_own_files(folder: Path) -> list[Path]:
    """Remove what particlesim wrote in ``folder`` (which carries the marker); returns the paths
    removed. Symbolic links are removed as links, never followed; member folders are emptied
    only when they carry a marker themselves, and removed when nothing else is left in them."""
    removed: list[Path] = []
    for name in _entries(folder):
        p = folder / name
        if name in OWN_FILES and (p.is_symlink() or p.is_file()):
            p.unlink()
            removed.append(p)
        elif name == MEMBERS_DIR and p.is_dir() and not p.is_symlink():
            for sub in sorted(p.iterdir()):
                if _is_marked_folder(sub):
                    removed += remove_own_files(sub)
                    _rmdir_if_only_marker(sub)
            try:
                p.rmdir()
            except OSError:
                pass  # something not ours is left in it
    return removed


def _rmdir_if_only_marker(folder: Path) -> None:
    if not _entries(folder):
        try:
            (folder / MARKER).unlink()
            folder.rmdir()
        except OSError:
            pass


def mark_folder(folder: Path, kind: str) -> None:
    """Create ``folder`` with a marker if it has none (a sweep member's folder that failed
    before its run claimed it: it is inside the sweep's folder, so it is particlesim's)."""
    folder.mkdir(parents=True, exist_ok=True)
    marker = folder / MARKER
    if not marker.exists() and not marker.is_symlink():
        from particlesim import __version__

        marker.write_text(json.dumps({"particlesim": __version__, "kind": kind}) + "\n")


class OutputFolder:
    """An output folder held for writing: created, marked, locked (a context manager).

    ``OutputFolder.claim(out, kind, force=..., own=...)`` checks and takes the folder:

    * refuses a forbidden folder (see :func:`forbidden_reason`) and a path that is a file;
    * takes the lock (:class:`OutputLockedError` if another process holds it);
    * when the folder already holds files particlesim would write (``own``, default
      :data:`OWN_FILES`; for a run any entry counts): without ``force``
      :class:`OutputExistsError`; with ``force`` it removes them
      (:func:`remove_own_files`) if the folder carries the marker, and refuses otherwise (a
      folder particlesim did not create).

    ``keep=True`` (``sweep --resume``) keeps an earlier result instead of refusing it.
    """

    def __init__(self, path: Path, fd: int | None, kind: str, created: list[Path] | None = None):
        self.path = path
        self._fd = fd
        self.kind = kind
        self.created = created or []  # the folders this claim made, outermost first

    @classmethod
    def claim(
        cls,
        out: str | Path,
        kind: str,
        *,
        force: bool = False,
        keep: bool = False,
        own: Iterable[str] | None = None,
        hint: str = "use --force to overwrite or --out DIR",
    ) -> OutputFolder:
        reason = forbidden_reason(out)
        if reason is not None:
            raise OutputFolderError(f"{reason}; choose another --out DIR")
        path = Path(out)
        if path.exists() and not path.is_dir():
            raise OutputFolderError(f"cannot write to {path}: it is a file, not a folder")
        created = [p for p in (path, *path.parents) if not p.exists()][::-1]
        path.mkdir(parents=True, exist_ok=True)
        flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0)
        folder = cls(path, os.open(path, flags), kind, created)
        try:
            folder._lock()
            marker = path / MARKER
            if marker.is_symlink() or (marker.exists() and not marker.is_file()):
                raise OutputFolderError(f"{marker} is not a particlesim marker file")
            had_marker = marker.is_file()
            # other particlesim folders inside (a run's convergence/ study) are left alone
            entries = [e for e in _entries(path) if not _is_marked_folder(path / e)]
            clash = entries if own is None else [e for e in entries if e in set(own)]
            if clash and not keep:
                if not force:
                    raise OutputExistsError(f"output folder {path} already holds results; {hint}")
                if not had_marker:
                    raise OutputFolderError(
                        f"output folder {path} was not created by particlesim (it has no "
                        f"{MARKER} marker), so --force will not remove anything in it; "
                        "choose another --out DIR or empty it yourself"
                    )
                remove_own_files(path)
            if had_marker or not entries:  # a folder that holds others' files is never marked
                folder._write_marker()
        except BaseException:
            folder.release(discard=True)
            raise
        return folder

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return
        assert self._fd is not None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = ""
            try:
                info = json.loads((self.path / MARKER).read_text() or "{}")
                if isinstance(info, dict) and "pid" in info:
                    owner = f" (process {int(info['pid'])})"
            except (OSError, ValueError, TypeError):
                pass
            raise OutputLockedError(
                f"another particlesim run is writing into {self.path}{owner}; wait for it to "
                "finish or choose another --out DIR"
            ) from None
        except OSError:  # a file system without locks (some network mounts): go on unlocked
            pass

    def _write_marker(self) -> None:
        from particlesim import __version__

        info = {"particlesim": __version__, "kind": self.kind, "pid": os.getpid()}
        (self.path / MARKER).write_text(json.dumps(info, sort_keys=True) + "\n")

    def release(self, discard: bool = False) -> None:
        """Give up the lock (the marker stays: the folder is particlesim's). ``discard``: also
        remove the folders this claim created if nothing but the marker was written in them
        (a command that failed before writing leaves nothing behind)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if discard:
            for folder in reversed(self.created):
                if _entries(folder):
                    break
                try:
                    (folder / MARKER).unlink(missing_ok=True)
                    folder.rmdir()
                except OSError:
                    break
            self.created = []

    def __enter__(self) -> OutputFolder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release(discard=exc_type is not None)
