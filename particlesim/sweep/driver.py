"""Run a sweep: submit every unfinished member to an executor, collect rows, check, report."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from particlesim.config.errors import Problem
from particlesim.outdir import MEMBERS_DIR, OutputExistsError, OutputFolder
from particlesim.sweep.checks import CheckResult, evaluate
from particlesim.sweep.member import MemberTask, finished_row, run_member
from particlesim.sweep.report import plot_sweep, write_summaries
from particlesim.sweep.spec import Member, Sweep


class SweepOutputExists(OutputExistsError):
    """The output folder holds an earlier sweep and neither --resume nor --force was given."""


@dataclass
class SweepResult:
    """Every member's row (in grid order), the checks and where the reports went."""

    sweep: Sweep
    out: Path
    rows: list[dict[str, Any]]
    checks: list[CheckResult]
    reused: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    interrupted: bool = False

    @property
    def failed_members(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r.get("status") != "completed"]

    @property
    def passed(self) -> bool:
        return (
            not self.interrupted and not self.failed_members and all(c.passed for c in self.checks)
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.sweep.name,
            "sweep": self.sweep.file,
            "scene": self.sweep.scene_source.file,
            "keys": self.sweep.keys,
            "out": str(self.out),
            "passed": self.passed,
            "interrupted": self.interrupted,
            "members": self.rows,
            "failed_members": [r["member"] for r in self.failed_members],
            "reused": self.reused,
            "checks": [c.to_dict() for c in self.checks],
        }


def default_out_dir(sweep: Sweep) -> Path:
    return Path("results") / "sweeps" / sweep.name


def prepare(out: Path, *, resume: bool, force: bool) -> OutputFolder:
    """Claim ``out`` (marked and locked, see :mod:`particlesim.outdir`); an earlier sweep there
    needs ``resume`` (keep) or ``force`` (remove what particlesim wrote)."""
    try:
        folder = OutputFolder.claim(
            out,
            "sweep",
            force=force,
            keep=resume,
            hint="use --resume to run only the unfinished members, --force to start over, "
            "or --out DIR",
        )
    except OutputExistsError as exc:
        raise SweepOutputExists(str(exc)) from None
    try:
        (out / MEMBERS_DIR).mkdir(parents=True, exist_ok=True)
    except BaseException:
        folder.release()
        raise
    return folder


def check_output_size(sweep: Sweep, out: Path, *, force: bool = False) -> None:
    """Refuse (SceneError, exit 3) a sweep whose members' files would not fit under ``out``."""
    from particlesim.size_limits import check_sweep_output

    where = Problem(sweep.file, *sweep.positions.lookup(("grid",)), ("grid",), "")
    check_sweep_output([m.output_bytes for m in sweep.members], where, out, force=force)


def task_for(
    sweep: Sweep,
    member: Member,
    out: Path,
    engine: str | None = None,
    threads: int | None = None,
) -> MemberTask:
    src = sweep.scene_source
    return MemberTask(
        engine=engine,
        threads=threads,
        name=member.name,
        scene_file=src.file,
        scene_text=src.text,
        overrides=tuple((ov.key, ov.value) for ov in member.overrides),
        out_dir=str((out / MEMBERS_DIR / member.name).resolve()),
        plots=sweep.model.plots,
        max_steps=sweep.max_steps,
    )


def _row(member: Member, keys: list[str], result: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"member": member.name}
    row.update({k: member.values[k] for k in keys})
    for k, v in result.items():
        if k not in row:
            row[k] = v
    return row


class SweepStop:
    """Set by a signal handler: the sweep stops submitting and cancels queued members.

    The first request lets running members finish (on a terminal, Ctrl-C reaches the worker
    processes too, so their runs stop at once and keep their data as ``interrupted``); a second
    request stops waiting for them.
    """

    def __init__(self) -> None:
        self.count = 0
        self.signum: int | None = None

    def request(self, signum: int | None = None) -> None:
        self.count += 1
        self.signum = signum if self.signum is None else self.signum


@contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Ignore SIGINT while submitting: worker processes started now inherit SIG_IGN and only
    listen to Ctrl-C while they run a member (see :func:`member.run_member`), so an idle or
    starting worker never dies with a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_sweep(
    sweep: Sweep,
    executor: Executor,
    out: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    on_member: Callable[[Member, dict[str, Any], bool], None] | None = None,
    stop: SweepStop | None = None,
    engine: str | None = None,
    threads: int | None = None,
) -> SweepResult:
    """Run the members of ``sweep`` on ``executor`` and write the reports into ``out``.

    With ``resume``, members whose folder holds a finished run (see
    :func:`~particlesim.sweep.member.finished_row`) are reused, not re-run. ``on_member(member,
    row, reused)`` is called as each member finishes (for progress displays). ``stop`` is
    polled a few times a second; once requested, queued members are cancelled and the
    summaries say ``interrupted``. ``engine`` / ``threads``: the implementation every member
    asks for (see :mod:`particlesim.implementation`; None: the workers' environment); each row
    records the one that ran it.
    """
    out = Path(out)
    check_output_size(sweep, out, force=force)
    with prepare(out, resume=resume, force=force):
        return _run_sweep(sweep, executor, out, resume, on_member, stop, engine, threads)


def _run_sweep(
    sweep: Sweep,
    executor: Executor,
    out: Path,
    resume: bool,
    on_member: Callable[[Member, dict[str, Any], bool], None] | None,
    stop: SweepStop | None,
    engine: str | None,
    threads: int | None,
) -> SweepResult:
    results: dict[str, dict[str, Any]] = {}
    reused: list[str] = []
    pending: dict[Future[dict[str, Any]], Member] = {}
    interrupted = False
    todo: list[tuple[Member, MemberTask]] = []
    for m in sweep.members:
        task = task_for(sweep, m, out, engine, threads)
        row = finished_row(task.out_dir, m.name) if resume else None
        if row is not None:
            results[m.name] = row
            reused.append(m.name)
            if on_member:
                on_member(m, row, True)
            continue
        todo.append((m, task))
    with _workers_ignore_sigint():
        for m, task in todo:
            pending[executor.submit(run_member, task)] = m
    not_done: set[Future[dict[str, Any]]] = set(pending)
    while not_done:
        done, not_done = wait(not_done, timeout=0.2, return_when=FIRST_COMPLETED)
        for fut in done:
            if fut.cancelled():
                continue
            m = pending[fut]
            try:
                row = fut.result()
            except Exception as exc:  # the worker itself died (killed, out of memory, ...)
                row = {
                    "member": m.name,
                    "status": "failed",
                    "message": f"worker failed: {type(exc).__name__}: {exc}",
                }
            results[m.name] = row
            if on_member:
                on_member(m, row, False)
        if stop is not None and stop.count:
            if not interrupted:
                interrupted = True
                for fut in not_done:
                    fut.cancel()
                not_done = {f for f in not_done if not f.cancelled()}
            if stop.count > 1:
                break
    rows = [_row(m, sweep.keys, results.get(m.name, {"status": "not run"})) for m in sweep.members]
    checks = evaluate(sweep.checks, rows, sweep.keys)
    result = SweepResult(sweep, out, rows, checks, reused, interrupted=interrupted)
    result.files = write_summaries(out, result.to_dict(), rows, sweep.keys, checks)
    png = plot_sweep(out, rows, sweep.name)
    if png is not None:
        result.files.append(png)
    return result
