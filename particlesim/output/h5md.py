"""Trajectory files in the H5MD 1.1 layout (de Buyl, Colberg & Höfling, CPC 185 (2014) 1546).

Layout::

    h5md/                       attrs version=[1, 1]; author/ (name), creator/ (name, version);
                                modules/units/ (version=[1, 0], system="SI")
    particles/all/position/     value (frames, n, d) [m], step (frames,), time (frames,) [s]
    particles/all/velocity/     the same, value [m s-1]
    particles/all/mass          (n,) [kg]
    particles/all/charge        (n,) [C], only when some particle is charged
    particles/all/box/          attrs dimension=d, boundary=["none"] * d
    connectivity/springs        (P, 2) particle index pairs of the scene's springs, attr
                                particles_group (a reference to particles/all); only with springs
    observables/<name>/         value, step, time for kinetic, potential and total energy;
                                dissipated_energy (J, when the scene has non-conservative
                                effects) and collisions (impacts since the previous frame, when
                                it has colliders)
    parameters/particlesim/     attrs: scene text, resolved scene, solver, h, versions, status

Strings in the ``h5md`` group and ``box@boundary`` are fixed-length, as H5MD 1.1 asks; every
dimensionful dataset carries a ``unit`` attribute of the H5MD units module (fixed-length ASCII:
``m``, ``s``, ``m s-1``, ``kg``, ``C``, ``J``), so readers such as MDAnalysis can convert them.

Datasets are created once, chunked and resizable; frames are buffered and appended in blocks
(every ``flush_frames`` frames or ``flush_seconds`` seconds, whichever comes first).

Crash safety: while frames are being appended the file is in HDF5's single-writer/multiple-reader
(SWMR) mode, in which the library orders its metadata writes so that the file on disk is always
consistent (HDF5 User Guide, "Single Writer / Multiple Reader"). Each block is written and
flushed, and only then is the scalar dataset ``parameters/particlesim/committed_frames`` set to
the new frame count and flushed again: a process killed at any moment (even by SIGKILL) leaves a
``.partial`` file that opens (with ``swmr=True``, see :func:`open_h5`) and whose first
``committed_frames`` frames are complete. Attributes cannot change in SWMR mode, so parameters set
during the run are kept and written when the file is closed (reopened normally), before it is
renamed from ``<name>.partial`` to its final name.
"""

from __future__ import annotations

import functools
import json
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from particlesim.output.sizes import ENERGY_NAMES, SCALAR_CHUNK, frames_per_chunk
from particlesim.state import FloatArray, positions, velocities

SCHEMA_VERSION = 1
_BUFFER_BYTES = 32 << 20
#: units (H5MD units module, SI) of the observables; one without an entry is dimensionless
OBSERVABLE_UNITS = {
    "kinetic_energy": "J",
    "potential_energy": "J",
    "total_energy": "J",
    "dissipated_energy": "J",
}
AUTHOR_ENV = "PARTICLESIM_AUTHOR"


def fixed_string(text: str, encoding: str = "utf-8") -> np.ndarray:
    """``text`` as a fixed-length HDF5 string (scalar), as H5MD asks for its string attributes."""
    raw = text.encode(encoding)
    return np.array(raw, dtype=h5py.string_dtype(encoding, max(1, len(raw))))


def _set_unit(obj: h5py.Dataset, unit: str) -> None:
    obj.attrs["unit"] = fixed_string(unit, "ascii")


@functools.lru_cache(maxsize=1)
def _git_user_name() -> str | None:
    import subprocess

    try:
        out = subprocess.run(
            ["git", "config", "--get", "user.name"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    name = out.stdout.strip()
    return name if out.returncode == 0 and name else None


def default_author() -> str:
    """The ``h5md/author@name`` of a run: ``$PARTICLESIM_AUTHOR``, else git's ``user.name``,
    else ``$USER``, else "unknown"."""
    for name in (os.environ.get(AUTHOR_ENV), _git_user_name(), os.environ.get("USER")):
        if name and name.strip():
            return name.strip()
    return "unknown"


def _versions() -> dict[str, str]:
    import matplotlib
    import pydantic

    from particlesim import __version__

    return {
        "particlesim": __version__,
        "numpy": np.__version__,
        "h5py": h5py.__version__,
        "hdf5": h5py.version.hdf5_version,
        "pydantic": pydantic.__version__,
        "matplotlib": matplotlib.__version__,
    }


class TrajectoryWriter:
    """Observer that appends frames (positions, velocities, energies) to an H5MD file.

    ``energy(y) -> (kinetic, potential)`` gives each recorded frame's energies, and each of
    ``observables`` (name -> a function of no arguments giving a number; ``collisions`` is
    stored as int64, the rest as float64) its value. The writer only writes: the run's energy
    statistics are the energy observer's (:mod:`particlesim.energy`).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        n: int,
        d: int,
        masses: FloatArray,
        energy: Callable[[FloatArray], tuple[float, float]],
        parameters: dict[str, Any],
        flush_frames: int | None = None,
        flush_seconds: float = 10.0,
        crash_safe: bool = True,
        observables: dict[str, Callable[[], float]] | None = None,
        charges: FloatArray | None = None,
        author: str | None = None,
        connectivity: dict[str, np.ndarray] | None = None,
    ):
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.n, self.d = n, d
        self.energy = energy
        self.observables = dict(observables or {})
        self._buf_obs: dict[str, list[float]] = {name: [] for name in self.observables}
        frame_bytes = max(1, 2 * n * d * 8)
        self.block = flush_frames or int(max(1, min(1024, _BUFFER_BYTES // frame_bytes)))
        self.flush_seconds = flush_seconds
        self._last_flush = time.monotonic()
        self._buf_y: list[FloatArray] = []
        self._buf_step: list[int] = []
        self._buf_t: list[float] = []
        self._buf_e: list[tuple[float, float]] = []
        # crash_safe=False: plain HDF5 writing, a SIGKILLed file may not open (benchmarks only)
        self.crash_safe = crash_safe
        self._pending: dict[str, Any] = {}
        self._swmr = False
        self._writing = self.partial  # the file's name while it is being written
        self.frames = 0
        self.author = author if author is not None else default_author()
        self.failed = False  # a write failed (see flush / close)
        self.committed_count = 0  # frames declared complete on disk
        self._failure = OutputWriteError("")
        self.reserve = self.path.with_name(self.path.name + ".reserve")
        _make_reserve(self.reserve)
        self._open(masses, parameters, charges, connectivity or {})

    # -- file structure ---------------------------------------------------------------------
    def _open(
        self,
        masses: FloatArray,
        parameters: dict[str, Any],
        charges: FloatArray | None,
        connectivity: dict[str, np.ndarray],
    ) -> None:
        from particlesim import __version__

        versions = json.dumps(_versions())  # (imports matplotlib: before the file exists)
        # Built under a temporary name: the .partial appears only once it is crash-consistent.
        making = self.partial.with_name(self.partial.name + ".new")
        f = h5py.File(making, "w", libver="latest")
        self.file = f
        h5 = f.create_group("h5md")
        h5.attrs["version"] = np.array([1, 1], dtype=np.int32)
        h5.create_group("author").attrs["name"] = fixed_string(self.author)
        creator = h5.create_group("creator")
        creator.attrs["name"] = fixed_string("particlesim")
        creator.attrs["version"] = fixed_string(__version__)
        units = h5.create_group("modules/units")
        units.attrs["version"] = np.array([1, 0], dtype=np.int32)
        units.attrs["system"] = fixed_string("SI", "ascii")
        part = f.create_group("particles/all")
        box = part.create_group("box")
        box.attrs["dimension"] = np.int32(self.d)
        box.attrs["boundary"] = np.array(["none"] * self.d, dtype=h5py.string_dtype("ascii", 4))
        _set_unit(part.create_dataset("mass", data=np.asarray(masses, dtype=np.float64)), "kg")
        if charges is not None:
            charge = part.create_dataset("charge", data=np.asarray(charges, dtype=np.float64))
            _set_unit(charge, "C")
        for name, pairs in connectivity.items():
            links = f.require_group("connectivity").create_dataset(
                name, data=np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
            )
            links.attrs["particles_group"] = part.ref
        chunk_frames = frames_per_chunk(self.n, self.d)
        self.elements: dict[str, h5py.Dataset] = {}
        for name in ("position", "velocity"):
            g = part.create_group(name)
            self.elements[name] = g.create_dataset(
                "value",
                shape=(0, self.n, self.d),
                maxshape=(None, self.n, self.d),
                chunks=(chunk_frames, self.n, self.d),
                dtype=np.float64,
            )
            _set_unit(self.elements[name], "m" if name == "position" else "m s-1")
            self._time_sets(g)
        obs = f.create_group("observables")
        for name in (*ENERGY_NAMES, *self.observables):
            g = obs.create_group(name)
            self.elements[name] = g.create_dataset(
                "value",
                shape=(0,),
                maxshape=(None,),
                chunks=(SCALAR_CHUNK,),
                dtype="i8" if name == "collisions" else "f8",
            )
            if name in OBSERVABLE_UNITS:
                _set_unit(self.elements[name], OBSERVABLE_UNITS[name])
            self._time_sets(g)
        params = f.create_group("parameters/particlesim")
        params.attrs["schema_version"] = SCHEMA_VERSION
        params.attrs["versions"] = versions
        self.committed = params.create_dataset("committed_frames", data=np.int64(0))
        self.params = params
        self.set_parameters(parameters)
        self.set_parameters({"status": "running", "frames": 0})
        f.flush()
        # From here on no object or attribute may be created: see the module docstring.
        if self.crash_safe:
            f.swmr_mode = True
            self._swmr = True
        f.flush()
        try:
            os.replace(making, self.partial)  # the open file keeps working under its new name
            self._writing = self.partial
        except OSError:  # pragma: no cover - systems that cannot rename an open file
            self._writing = making

    @staticmethod
    def _time_sets(g: h5py.Group) -> None:
        g.create_dataset(
            "step", shape=(0,), maxshape=(None,), chunks=(SCALAR_CHUNK,), dtype=np.int64
        )
        time = g.create_dataset(
            "time", shape=(0,), maxshape=(None,), chunks=(SCALAR_CHUNK,), dtype=np.float64
        )
        _set_unit(time, "s")

    def set_parameters(self, values: dict[str, Any]) -> None:
        """Store values as attributes of ``parameters/particlesim`` (dicts/lists as JSON).

        While frames are being appended (SWMR mode) the values are kept and written on close.
        """
        if self._swmr:
            self._pending.update(values)
            return
        for key, val in values.items():
            if isinstance(val, (dict, list, tuple)):
                val = json.dumps(val, default=str)
            elif val is None:
                val = "null"
            self.params.attrs[key] = val

    # -- observer ---------------------------------------------------------------------------
    def record(self, step: int, t: float, y: FloatArray) -> None:
        ke, pe = self.energy(y)
        for name, fn in self.observables.items():
            self._buf_obs[name].append(fn())
        self._buf_y.append(y.copy())
        self._buf_step.append(step)
        self._buf_t.append(t)
        self._buf_e.append((ke, pe))
        if (
            len(self._buf_y) >= self.block
            or time.monotonic() - self._last_flush > self.flush_seconds
        ):
            self.flush()

    def flush(self) -> None:
        """Append buffered frames and flush the file to disk.

        A write that fails (the disk is full, an I/O error) raises :class:`OutputWriteError`
        (one line) and marks the writer failed: :meth:`close` then saves what it can."""
        if self.failed:
            raise self._failure
        try:
            self._flush()
        except (OSError, RuntimeError) as exc:  # h5py raises RuntimeError for some write errors
            self.failed = True
            self._failure = _write_failure(self._writing, exc)
            raise self._failure from None

    def _flush(self) -> None:
        k = len(self._buf_y)
        if k:
            start, stop = self.frames, self.frames + k
            ys = np.stack(self._buf_y)  # (k, 2, d, n)
            steps = np.asarray(self._buf_step, dtype=np.int64)
            times = np.asarray(self._buf_t, dtype=np.float64)
            e = np.asarray(self._buf_e, dtype=np.float64)
            values = {
                "position": positions(ys),
                "velocity": velocities(ys),
                "kinetic_energy": e[:, 0],
                "potential_energy": e[:, 1],
                "total_energy": e[:, 0] + e[:, 1],
            }
            for name, vals in self._buf_obs.items():
                values[name] = np.asarray(vals)
                vals.clear()
            for name, ds in self.elements.items():
                ds.resize(stop, axis=0)
                ds[start:stop] = values[name]
                g = ds.parent
                for key, arr in (("step", steps), ("time", times)):
                    g[key].resize(stop, axis=0)
                    g[key][start:stop] = arr
            self.frames = stop
            self._buf_y.clear()
            self._buf_step.clear()
            self._buf_t.clear()
            self._buf_e.clear()
            # data first, then the count that declares it complete
            if self.crash_safe:
                self.file.flush()
            self.committed[()] = self.frames
            self.committed_count = self.frames
        self.file.flush()
        self._last_flush = time.monotonic()

    def close(self, status: str, extra: dict[str, Any] | None = None) -> Path:
        """Write what is buffered, set ``status``, close and rename to the final name.

        Never needs exclusive access: a reader holding the file in SWMR mode (as the README
        suggests for watching a run) does not stop it (HDF5's lock is only taken where it is
        free; the output folder's own lock already keeps to one writer). If writing failed
        (:attr:`failed`: the disk is full), the reserve (see :meth:`_open`) is given back so
        that HDF5 can close the file, the ``.partial`` is kept with status ``error`` and the
        frames committed so far, and :class:`OutputWriteError` says so in one line."""
        if not self.failed:
            try:
                self.flush()
            except OutputWriteError:
                pass
        if self.failed:
            self._release_reserve()
            self._drop_buffers()
            status = "error"
            try:
                self.file.flush()  # what HDF5 still holds, now that there is room
            except Exception:
                pass
        try:
            self.file.close()
        except Exception as exc:
            _UNCLOSED.add(str(self._writing))
            raise _write_failure(self._writing, exc) from None
        self._swmr = False
        pending = {**self._pending, "frames": self.frames, "status": status, **(extra or {})}
        if self.failed:
            pending["message"] = str(self._failure)
        self._pending = {}
        try:
            with _reopen(self._writing) as f:
                self.file = f
                self.params = f["parameters/particlesim"]
                self.set_parameters(pending)
        except (OSError, RuntimeError) as exc:
            if not self.failed:
                raise _write_failure(self._writing, exc) from None
        if self.failed:
            raise OutputWriteError(
                f"{self._failure}; kept the {self.committed_count} complete frames in "
                f"{self._writing} (status error)"
            )
        os.replace(self._writing, self.path)
        self._release_reserve()
        return self.path

    def _drop_buffers(self) -> None:
        for buf in (self._buf_y, self._buf_step, self._buf_t, self._buf_e):
            buf.clear()
        for vals in self._buf_obs.values():
            vals.clear()

    def _release_reserve(self) -> None:
        try:
            self.reserve.unlink(missing_ok=True)
        except OSError:  # pragma: no cover - best effort
            pass

    def abort(self) -> None:
        """Close without renaming (keeps the ``.partial`` file as it is)."""
        self._release_reserve()
        try:
            self.file.close()
        except Exception:  # pragma: no cover - best effort
            _UNCLOSED.add(str(self._writing))


# Room kept free on the output disk while a run writes: when the disk fills up, this file is
# deleted so that HDF5 can write its last metadata and close the file cleanly (a file HDF5
# cannot close crashes the interpreter at exit).
RESERVE_BYTES = 4 << 20
_UNCLOSED: set[str] = set()  # files HDF5 could not close (see unclosed_files)


def unclosed_files() -> list[str]:
    """Trajectory files HDF5 failed to close in this process. HDF5 retries closing them when
    the interpreter exits and can crash doing so; the CLI then leaves with os._exit."""
    return sorted(_UNCLOSED)


class OutputWriteError(OSError):
    """Writing a trajectory failed (disk full, I/O error); its text is one line."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


def _write_failure(path: Path, exc: BaseException) -> OutputWriteError:
    """One line for an HDF5 write error: ``writing X failed: No space left on device``."""
    import re

    text = " ".join(str(exc).split())
    found = re.search(r"error message = '([^']*)'", text)
    reason = found.group(1) if found else _h5_reason(exc)
    if isinstance(exc, OSError) and exc.strerror and not found:
        reason = exc.strerror
    return OutputWriteError(f"writing {path} failed: {reason}")


@contextmanager
def _reopen(path: Path) -> Iterator[h5py.File]:
    """``path`` opened for writing its final attributes; a reader holding it (SWMR) keeps
    HDF5's lock, so without the lock when it is taken (this process is the only writer: the
    output folder is locked, see particlesim.outdir)."""
    try:
        f = h5py.File(path, "r+")
    except OSError as exc:
        if "lock" not in str(exc):
            raise
        f = h5py.File(path, "r+", locking=False)
    try:
        yield f
    finally:
        f.close()


def _make_reserve(path: Path) -> None:
    """Set :data:`RESERVE_BYTES` of disk aside (best effort: skipped where it does not fit or
    the file system cannot allocate)."""
    try:
        fd = os.open(path, os.O_CREAT | os.O_WRONLY | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError:
        return
    try:
        if hasattr(os, "posix_fallocate"):
            os.posix_fallocate(fd, 0, RESERVE_BYTES)
        else:  # pragma: no cover - not POSIX
            os.ftruncate(fd, RESERVE_BYTES)
    except OSError:
        os.close(fd)
        path.unlink(missing_ok=True)
        return
    os.close(fd)


class TrajectoryFileError(OSError):
    """A file that is not a readable particlesim trajectory."""


@contextmanager
def open_h5(path: str | Path) -> Iterator[h5py.File]:
    """Open a trajectory for reading, also one whose writer was killed (a ``.partial``).

    A file closed properly opens normally. A file still open for writing, or left by a killed
    writer, is marked "open for write" by HDF5; only then is it opened in SWMR read mode
    instead, which is safe because the writer keeps it consistent (see the module docstring).
    Any other failure (a truncated or corrupt file, not HDF5 at all) is a
    :class:`TrajectoryFileError` at once, and so is an HDF5 error raised while the file is
    being read inside the ``with`` block (a damaged dataset or attribute).
    """
    p = Path(path)
    if not p.exists():
        partial = p.with_name(p.name + ".partial")
        if partial.exists():
            raise TrajectoryFileError(
                f"{p}: file not found, but {partial} exists (a run that is still going, or was "
                "killed): inspect or use that file"
            )
        raise TrajectoryFileError(f"{p}: file not found")
    if p.is_dir():
        raise TrajectoryFileError(f"{p}: is a folder, not a trajectory file")
    try:
        f = h5py.File(p, "r")
    except OSError as first:
        if _OPEN_FOR_WRITE not in str(first):  # truncated, corrupt, not HDF5: no retry
            raise TrajectoryFileError(
                f"{p}: not a readable HDF5 file ({_h5_reason(first)})"
            ) from None
        try:
            f = h5py.File(p, "r", swmr=True)
        except OSError as exc:
            raise TrajectoryFileError(
                f"{p}: not a readable HDF5 file ({_h5_reason(exc)})"
            ) from None
    try:
        try:
            if "parameters/particlesim" not in f or "particles/all/position/value" not in f:
                raise TrajectoryFileError(f"{p}: not a particlesim trajectory file")
            yield f
        except TrajectoryFileError:
            raise
        except (OSError, RuntimeError, KeyError, ValueError, TypeError) as exc:
            # h5py raises these for damaged metadata or data (KeyError: a missing dataset)
            raise TrajectoryFileError(f"{p}: damaged trajectory file ({_h5_reason(exc)})") from None
    finally:
        try:
            f.close()
        except Exception:  # pragma: no cover - closing a damaged file
            pass


_OPEN_FOR_WRITE = "already open for write"  # HDF5's words for a file whose writer is active


def _h5_reason(exc: BaseException) -> str:
    """HDF5's message without h5py's "Unable to synchronously open file (...)" wrapping."""
    text = " ".join(str(exc).split())
    inner = text[text.find("(") + 1 : text.rfind(")")] if "(" in text and text.endswith(")") else ""
    return inner or text or type(exc).__name__


def committed_frames(f: h5py.File) -> int:
    """Frames known to be complete: the committed count, capped by every dataset's length."""
    lengths = [f["particles/all/position/value"].shape[0]]
    for group in ("particles/all/position", "particles/all/velocity"):
        for key in ("value", "step", "time"):
            lengths.append(f[f"{group}/{key}"].shape[0])
    for name in f["observables"]:
        lengths.append(f[f"observables/{name}/value"].shape[0])
    n = min(lengths)
    params = f["parameters/particlesim"]
    if "committed_frames" in params:
        n = min(n, int(params["committed_frames"][()]))
    return n


def read_trajectory(path: str | Path) -> dict[str, Any]:
    """Read a trajectory file into plain arrays (for plots, reports and tests).

    For a ``.partial`` file only the committed frames are returned (see :func:`committed_frames`).
    """
    with open_h5(path) as f:
        nf = committed_frames(f)
        part = f["particles/all"]
        out: dict[str, Any] = {
            "position": part["position/value"][:nf],
            "velocity": part["velocity/value"][:nf],
            "step": part["position/step"][:nf],
            "time": part["position/time"][:nf],
            "mass": part["mass"][()],
            "parameters": read_parameters(f),
        }
        for name in f["observables"]:
            out[name] = f[f"observables/{name}/value"][:nf]
    return out


def read_parameters(f: h5py.File) -> dict[str, Any]:
    """The attributes of ``parameters/particlesim`` as plain Python values (JSON left as text)."""
    return {k: _attr(v) for k, v in f["parameters/particlesim"].attrs.items()}


def _attr(value: Any) -> Any:
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
