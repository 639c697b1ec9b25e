"""One sweep member, run in a worker: a normal ``particlesim run`` into its own folder.

The task is small and picklable (scene text, overrides as plain key/value pairs, output folder),
so it travels to a process pool or a Dask worker alike; the worker rebuilds the scene, checks
that it resolves to the member's name, runs it, writes ``summary.json`` beside
``trajectory.h5`` and returns the summary row. Nothing a member does can stop the others: any
exception becomes a row with ``status: failed`` and the message.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

FINISHED = ("completed", "diverged")  # deterministic outcomes: --resume keeps these
SUMMARY = "summary.json"


@dataclass(frozen=True)
class MemberTask:
    """What a worker needs to run one member."""

    name: str
    scene_file: str
    scene_text: str
    overrides: tuple[tuple[str, Any], ...]
    out_dir: str
    plots: bool = False
    max_steps: float | None = None  # None: run's default limit
    engine: str | None = None  # "compiled" / "numpy" (None: the worker's environment, default)
    threads: int | None = None  # threads per member (None: the worker's environment, all cores)


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=str))
    os.replace(tmp, path)


def reference_metrics(setup: Any, trajectory: Path) -> dict[str, Any]:
    """Error of the final recorded state against the scene's ``reference:`` solution.

    ``error`` is the largest position error over particles (m) and ``velocity_error`` the
    largest velocity error (m/s), both at the last recorded time, measured as in
    ``particlesim convergence`` (:func:`particlesim.analysis.errors.state_error`). Scenes
    without a ``reference`` key give no columns (a numerical reference is a run of its own and
    is only computed when the scene asks for it).
    """
    params = getattr(setup.scene, "reference", None)
    if params is None:
        return {}
    import numpy as np

    from particlesim.analysis.errors import state_error
    from particlesim.output.h5md import committed_frames, open_h5
    from particlesim.references import make_reference
    from particlesim.state import pack

    with open_h5(trajectory) as f:
        last = committed_frames(f) - 1
        x = f["particles/all/position/value"][last]  # (n, d)
        v = f["particles/all/velocity/value"][last]
        t = float(f["particles/all/position/time"][last])
    y = pack(x, v)
    ref = make_reference(setup, finest_h=setup.h)
    y_ref = ref.states(np.array([t]))[0]
    err, verr = state_error(y, y_ref)
    return {"reference": params.type, "error": err, "velocity_error": verr}


def run_member(task: MemberTask) -> dict[str, Any]:
    """Run one member; returns ``{"member", "status", ...run summary..., "error"?}``."""
    with _listening_to_ctrl_c():
        return _run_member(task)


@contextmanager
def _listening_to_ctrl_c() -> Iterator[None]:
    """In a worker process that ignores SIGINT (it inherits that from the sweep while idle),
    turn Ctrl-C into KeyboardInterrupt while a member runs: the run stops and keeps its data."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.SIG_IGN
    ):
        yield
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_member(task: MemberTask) -> dict[str, Any]:
    out = Path(task.out_dir)
    t0 = time.perf_counter()
    row: dict[str, Any] = {"member": task.name}
    try:
        import numpy as np

        from particlesim.build import build
        from particlesim.config.load import read_scene_text, validate_scene
        from particlesim.config.overrides import Origin, apply, make_override
        from particlesim.runner import run
        from particlesim.size_limits import DEFAULT_MAX_STEPS
        from particlesim.sweep.spec import scene_hash

        src = read_scene_text(task.scene_text, task.scene_file)
        src = apply(src, [make_override(k, v, Origin(f"override {k}")) for k, v in task.overrides])
        scene = validate_scene(src)
        name = scene_hash(scene.model_dump(mode="json"))
        if name != task.name:
            raise RuntimeError(f"member {task.name} resolved to scene {name} on the worker")
        setup = build(scene, src)
        if task.engine is not None:
            from particlesim.implementation import Engine

            setup.engine = Engine(task.engine)
        setup.threads = task.threads
        summary = run(
            setup,
            out,
            plots=task.plots,
            force=True,
            setup_time_s=time.perf_counter() - t0,
            max_steps=task.max_steps if task.max_steps is not None else DEFAULT_MAX_STEPS,
        )
        row.update(summary.to_dict())
        if summary.status == "completed":
            try:
                with np.errstate(all="ignore"):
                    row.update(reference_metrics(setup, Path(summary.output)))
            except Exception as exc:  # the run stands; only its error is unknown
                row["message"] = f"no error against the reference: {type(exc).__name__}: {exc}"
    except BaseException as exc:  # recorded; the sweep goes on with the other members
        if isinstance(exc, KeyboardInterrupt):
            row.update(status="interrupted", message="interrupted")
        else:
            row.update(status="failed", message=f"{type(exc).__name__}: {exc}")
        from particlesim.outdir import mark_folder

        mark_folder(out, "run")
        (out / "error.txt").write_text(traceback.format_exc())
    _write_json(out / SUMMARY, row)
    return row


def finished_row(out_dir: str | Path, name: str) -> dict[str, Any] | None:
    """The stored row of a member that finished earlier, or None if it must (re)run.

    Finished means: ``summary.json`` names this member with a deterministic outcome
    (completed or diverged) and ``trajectory.h5`` exists and records the same status (a
    folder alone, a ``.partial`` file or a failed or interrupted run does not count).
    """
    out = Path(out_dir)
    try:
        row = json.loads((out / SUMMARY).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(row, dict) or row.get("member") != name or row.get("status") not in FINISHED:
        return None
    try:
        import h5py

        with h5py.File(out / "trajectory.h5", "r") as f:
            status = f["parameters/particlesim"].attrs.get("status")
    except (OSError, KeyError):
        return None
    if isinstance(status, bytes):
        status = status.decode()
    return row if status == row["status"] else None
