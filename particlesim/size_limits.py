"""Size limits: refuse, before anything runs or is written, scenes too big to be meant.

Three checks, each a :class:`~particlesim.config.errors.SceneError` (exit code 3) whose one line
gives the numbers and the way to proceed:

* the step count duration / h above a limit (default :data:`DEFAULT_MAX_STEPS`; the CLI's
  ``--max-steps`` raises it);
* the trajectory file, estimated from the frame count and the particle count
  (:class:`~particlesim.output.sizes.TrajectoryLayout`, the estimate ``particlesim explain``
  shows), larger than the free space of the disk it goes to;
* the particles' arrays (state, solver stages, force buffers), estimated from the particle count
  before any is drawn, larger than the memory available.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from particlesim.config.errors import Problem, SceneError
from particlesim.output.sizes import TrajectoryLayout

if TYPE_CHECKING:
    from particlesim.config.load import SceneSource
    from particlesim.config.scene import Scene

DEFAULT_MAX_STEPS = 100_000_000

# Room for what is written besides the trajectory: trajectory.png and energy.png (and slack).
PLOTS_ALLOWANCE_BYTES = 2 << 20
# (d, n) float64 arrays alive during a run, counted generously: state and output buffers,
# up to 4 RK stages of (2, d, n), force accumulator, the writer's buffered frames are separate.
ARRAYS_PER_PARTICLE_COORDINATE = 16


def _human(nbytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(nbytes) < 1000 or unit == "PB":
            return f"{nbytes:.3g} {unit}" if unit != "B" else f"{int(nbytes)} B"
        nbytes /= 1000
    return f"{nbytes:.3g} PB"  # pragma: no cover


def step_count(duration: float, h: float) -> float:
    """duration / h as the solver will take it (a float: it may be astronomically large)."""
    with_overflow = duration / h if h > 0 else math.inf
    return float(math.ceil(with_overflow)) if math.isfinite(with_overflow) else math.inf


def estimate_output_bytes(layout: TrajectoryLayout, steps: float, every: int) -> float:
    """Bytes the run's folder will need: ``trajectory.h5`` for ``steps`` steps recorded every
    ``every`` (:meth:`TrajectoryLayout.estimate`, the figure ``particlesim explain`` shows)
    plus :data:`PLOTS_ALLOWANCE_BYTES`; infinite for an infinite step count."""
    if not math.isfinite(steps):
        return math.inf
    return float(layout.estimate(int(steps), every)["bytes"]) + PLOTS_ALLOWANCE_BYTES


def free_bytes(path: Path) -> int:
    """Free space of the file system that holds ``path`` (or its nearest existing parent)."""
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


def available_memory() -> int | None:
    """Memory available to a new allocation (Linux MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):  # pragma: no cover - non-POSIX
        return None


DEFAULT_MAX_MEMBERS = 10_000  # members of one sweep


def _folder_bytes(path: Path) -> int:
    """Bytes that ``--force`` would free in ``path``: particlesim's own files only."""
    from particlesim.outdir import MEMBERS_DIR, OWN_FILES

    if not path.is_dir():
        return 0
    total = 0
    for p in path.iterdir():
        if p.name in OWN_FILES and p.is_file() and not p.is_symlink():
            total += p.stat().st_size
        elif p.name == MEMBERS_DIR and p.is_dir() and not p.is_symlink():
            total += sum(_folder_bytes(m) for m in p.iterdir() if m.is_dir())
    return total


def check_member_count(count: int, source: Problem) -> None:
    """Refuse a sweep of more than :data:`DEFAULT_MAX_MEMBERS` members, before any is built;
    ``source`` is the located problem to word (its message is replaced)."""
    if count > DEFAULT_MAX_MEMBERS:
        raise SceneError(
            [
                Problem(
                    source.file,
                    source.line,
                    source.column,
                    source.path,
                    f"the grid has {count:.4g} members, more than the limit of "
                    f"{DEFAULT_MAX_MEMBERS}; use fewer values per key or split the sweep",
                )
            ]
        )


def check_sweep_output(
    member_bytes: list[float], where: Problem, out_dir: Path, force: bool = False
) -> None:
    """Refuse a sweep whose members' files together (``member_bytes``, each as ``run``
    estimates it) would not fit in the free space under ``out_dir``."""
    need = sum(member_bytes)
    free = free_bytes(out_dir) + (_folder_bytes(out_dir) if force else 0)
    if need > free:
        raise SceneError(
            [
                Problem(
                    where.file,
                    where.line,
                    where.column,
                    where.path,
                    f"the {len(member_bytes)} members' output is estimated at {_human(need)} "
                    f"but only {_human(free)} are free under {out_dir}; record fewer frames "
                    "(set: {output.every: N}), use fewer members, or write elsewhere with --out DIR",
                )
            ]
        )


def check_convergence_steps(
    duration: float,
    h0: float,
    levels: int,
    source: SceneSource,
    max_steps: float | None = DEFAULT_MAX_STEPS,
    refine: int = 1,
) -> None:
    """Refuse a convergence study whose finest step h0 / 2^(levels-1) (or its numerical
    reference, ``refine`` times finer) takes more than ``max_steps`` steps."""
    finest = h0 / 2.0 ** (levels - 1)
    steps = step_count(duration, finest) * refine
    if max_steps is not None and steps > max_steps:
        shown = f"{steps:.3g}" if math.isfinite(steps) else "too many"
        ref = f" (its numerical reference {refine}x finer)" if refine > 1 else ""
        fit = levels
        while fit > 2 and step_count(duration, h0 / 2.0 ** (fit - 1)) * refine > max_steps:
            fit -= 1
        raise SceneError(
            [
                source.problem(
                    ("h",),
                    f"--levels {levels} from h0 = {h0:g} s: the finest step {finest:.3g} s{ref} "
                    f"takes {shown} steps over {duration:g} s, more than the limit of "
                    f"{max_steps:.3g}; use --levels {fit} or fewer, a larger --h0, or pass "
                    f"--max-steps {_ceil_int(steps)}",
                )
            ]
        )


def check_steps(
    duration: float, h: float, source: SceneSource, max_steps: float | None = DEFAULT_MAX_STEPS
) -> None:
    """Refuse a run of more than ``max_steps`` steps (None: no limit); located at ``h``."""
    steps = step_count(duration, h)
    if max_steps is not None and steps > max_steps:
        shown = f"{steps:.3g}" if math.isfinite(steps) else "too many"
        raise SceneError(
            [
                source.problem(
                    ("h",),
                    f"{shown} steps (duration {duration:g} s / h {h:g} s) exceed the "
                    f"limit of {max_steps:.3g}; to run it anyway pass --max-steps "
                    f"{_ceil_int(steps)}, or use a larger h or a shorter duration",
                )
            ]
        )


def _ceil_int(x: float) -> str:
    return str(math.ceil(x)) if math.isfinite(x) else "N"


def check_disk(
    layout: TrajectoryLayout,
    steps: float,
    every: int,
    source: SceneSource,
    out_dir: Path,
    force: bool = False,
) -> None:
    """Refuse a run whose trajectory file (``steps`` steps recorded every ``every``) would not
    fit on the output disk; with ``force`` the files already in ``out_dir`` count as free."""
    need = estimate_output_bytes(layout, steps, every)
    free = free_bytes(out_dir) + (_folder_bytes(out_dir) if force else 0)
    if need > free:
        frames = math.floor(steps / every) + 2 if math.isfinite(steps) else math.inf
        fewer = _every_that_fits(layout, steps, free)
        proceed = (
            f"record fewer frames (output.every = {fewer} or more would fit) or write elsewhere "
            "with --out DIR"
            if fewer is not None
            else "write elsewhere with --out DIR or free some space"
        )
        raise SceneError(
            [
                source.problem(
                    ("output", "every"),
                    f"the output is estimated at {_human(need)} ({frames:.3g} frames of "
                    f"{layout.n} particles in {layout.d}-D, every = {every}) but only "
                    f"{_human(free)} are free under {out_dir}; {proceed}",
                )
            ]
        )


def _every_that_fits(layout: TrajectoryLayout, steps: float, free: float) -> int | None:
    """The smallest ``every`` whose file fits in ``free`` bytes, or None if none does."""
    if not math.isfinite(steps):
        return None
    lo, hi = 1, max(1, int(steps))
    if estimate_output_bytes(layout, steps, hi) > free:
        return None
    while lo < hi:  # the estimate only shrinks as every grows
        mid = (lo + hi) // 2
        if estimate_output_bytes(layout, steps, mid) <= free:
            hi = mid
        else:
            lo = mid + 1
    return lo


def check_size(
    *,
    duration: float,
    h: float,
    every: int,
    layout: TrajectoryLayout,
    source: SceneSource,
    out_dir: Path,
    max_steps: float | None = DEFAULT_MAX_STEPS,
    force: bool = False,
) -> None:
    """All run-size checks for a run writing into ``out_dir``; raises SceneError."""
    check_steps(duration, h, source, max_steps)
    check_disk(layout, step_count(duration, h), every, source, out_dir, force)


def check_memory(scene: Scene, src: SceneSource) -> None:
    """Refuse, before drawing any particle, a scene whose arrays cannot fit in memory."""
    avail = available_memory()
    if avail is None:
        return
    n = scene.particle_count
    d = scene.dimension
    need = n * d * 8 * ARRAYS_PER_PARTICLE_COORDINATE
    if need > avail:
        # imported here: this module is imported by the CLI for its defaults, and the scene
        # model (pydantic, every registry) costs about a second that `--help` must not pay
        from particlesim.config.scene import GenerateBlock

        where: tuple[str | int, ...] = ("particles",)
        biggest = max(
            (
                (e.generate.count, i)
                for i, e in enumerate(scene.particles)
                if isinstance(e, GenerateBlock)
            ),
            default=None,
        )
        if biggest is not None:
            where = ("particles", biggest[1], "generate", "count")
        raise SceneError(
            [
                src.problem(
                    where,
                    f"{n} particles need about {_human(need)} of memory but only "
                    f"{_human(avail)} are available; use fewer particles",
                )
            ]
        )
