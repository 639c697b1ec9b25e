"""What a trajectory file holds: scene, solver, frames, status, last time, energy error.

Works on finished files and on ``.partial`` files left by a killed run, for which it says how
much was recovered (the committed frames, see :mod:`particlesim.output.h5md`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from particlesim import jsonutil
from particlesim.output.h5md import committed_frames, open_h5, read_parameters


@dataclass
class FileReport:
    """The facts ``particlesim inspect`` prints (also its ``--json`` keys)."""

    file: str
    partial: bool  # the writer never closed the file (killed, or still running)
    status: str  # completed, diverged, interrupted, error; "incomplete" for an unclosed file
    name: str | None
    scene_file: str | None
    solver: str | None
    h: float | None
    duration: float | None
    every: int | None
    particles: int
    dimension: int
    frames: int  # complete frames (for a .partial: the recovered ones)
    frames_on_disk: int  # frames whose rows exist, complete or not
    first_time: float | None
    last_step: int | None
    last_time: float | None
    progress: float | None  # (last_time - first_time) / duration
    energy_initial: float | None
    energy_final: float | None
    max_relative_energy_error: float | None
    message: str
    stop_signal: str | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return jsonutil.dumps(self.to_dict())

    def lines(self) -> list[str]:
        """The human-readable report, one fact per line."""
        out = [f"{self.file}"]
        scene = self.name or "?"
        if self.scene_file:
            scene += f" (from {self.scene_file})"
        out.append(f"  scene      {scene}")
        out.append(f"  particles  {self.particles} in {self.dimension}-D")
        if self.solver is not None:
            out.append(
                f"  solver     {self.solver}, h = {self.h:g} s, duration {self.duration:g} s, "
                f"every = {self.every}"
            )
        status = self.status
        if self.stop_signal:
            status += f" (by {self.stop_signal})"
        out.append(f"  status     {status}")
        if self.last_time is None:
            out.append("  frames     0")
        else:
            pct = (
                f" ({100 * self.progress:.1f} % of the duration)"
                if self.progress is not None
                else ""
            )
            out.append(
                f"  frames     {self.frames}, last at step {self.last_step}, "
                f"t = {self.last_time:.6g} s{pct}"
            )
        if self.max_relative_energy_error is not None:
            out.append(
                f"  energy     {self.energy_initial:.9g} -> {self.energy_final:.9g} J, "
                f"max relative error {self.max_relative_energy_error:.3e}"
            )
        if self.partial:
            out.append(
                f"  recovered  {self.frames} complete frames of {self.frames_on_disk} on disk; "
                "the writer did not finish (killed, or still running)"
            )
        if self.message:
            out.append(f"  message    {self.message}")
        return out


def _opt(params: dict[str, Any], key: str, kind: type) -> Any:
    value = params.get(key)
    return kind(value) if isinstance(value, (int, float, str)) else None


def inspect_file(path: str | Path) -> FileReport:
    """Read what ``path`` holds; raises TrajectoryFileError if it is not a readable trajectory."""
    from particlesim.energy import relative_energy_error

    p = Path(path)
    with open_h5(p) as f:
        params = read_parameters(f)
        k = committed_frames(f)
        pos = f["particles/all/position"]
        on_disk = int(pos["value"].shape[0])
        n, d = int(pos["value"].shape[1]), int(pos["value"].shape[2])
        steps = pos["step"][:k]
        times = pos["time"][:k]
        energy = (
            f["observables/total_energy/value"][:k] if "observables/total_energy" in f else None
        )
        ke = (
            f["observables/kinetic_energy/value"][:k] if "observables/kinetic_energy" in f else None
        )
        pe = (
            f["observables/potential_energy/value"][:k]
            if "observables/potential_energy" in f
            else None
        )
    raw_status = str(params.get("status", "unknown"))
    partial = raw_status == "running" or p.name.endswith(".partial")
    status = "incomplete" if raw_status == "running" else raw_status
    duration = _opt(params, "duration", float)
    first_time = float(times[0]) if k else None
    last_time = float(times[-1]) if k else None
    progress = None
    if duration and first_time is not None and last_time is not None:
        progress = (last_time - first_time) / duration
    e0 = e1 = err = None
    if energy is not None and len(energy):
        e0, e1 = float(energy[0]), float(energy[-1])
        magnitude = (
            float(np.max(np.abs(ke) + np.abs(pe))) if ke is not None and pe is not None else 0.0
        )
        err = float(relative_energy_error(float(np.max(np.abs(energy - e0))), e0, magnitude))
    stored = params.get("max_relative_energy_error")
    if err is not None and isinstance(stored, (int, float)) and not partial:
        err = float(stored)  # the run's own statistic: over every step, not only the frames
    message = params.get("message")
    signal = params.get("stop_signal")
    return FileReport(
        file=str(p),
        partial=partial,
        status=status,
        name=_opt(params, "name", str),
        scene_file=_opt(params, "scene_file", str),
        solver=_opt(params, "solver", str),
        h=_opt(params, "h", float),
        duration=duration,
        every=_opt(params, "every", int),
        particles=n,
        dimension=d,
        frames=k,
        frames_on_disk=on_disk,
        first_time=first_time,
        last_step=int(steps[-1]) if k else None,
        last_time=last_time,
        progress=progress,
        energy_initial=e0,
        energy_final=e1,
        max_relative_energy_error=err,
        message=message if isinstance(message, str) and message != "null" else "",
        stop_signal=signal if isinstance(signal, str) and signal != "null" else None,
    )
