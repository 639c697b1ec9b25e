"""How big ``trajectory.h5`` will be, from the layout the writer (:mod:`.h5md`) uses.

Beside the writer because it is the writer's arithmetic: the writer takes its chunk shapes
(:func:`frames_per_chunk`, :data:`SCALAR_CHUNK`) and energy datasets (:data:`ENERGY_NAMES`)
from here, so the estimate and the file cannot drift apart (datasets grow in whole chunks). Used by ``particlesim explain`` and by the disk check before a
run (:mod:`particlesim.size_limits`); it needs only sizes and observable names, no scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

ENERGY_NAMES = ("kinetic_energy", "potential_energy", "total_energy")
SCALAR_CHUNK = 1024  # frames per chunk of the per-frame scalar datasets (step, time, energies)
DISSIPATED = "dissipated_energy"
NUMERICAL = "numerical_dissipation"
COLLISIONS = "collisions"
_HDF5_OVERHEAD_BYTES = 32 << 10  # groups, attributes (scene text, versions), chunk indices


def frames_per_chunk(n: int, d: int) -> int:
    """Frames per chunk of the (frames, n, d) datasets: about 1 MB, at most 256 frames."""
    return int(max(1, min(256, (1 << 20) // max(1, n * d * 8))))


def recorded_observables(
    *, dissipative: bool, collides: bool, numerical: bool = False
) -> tuple[str, ...]:
    """The per-frame observables a run records besides the energies: ``dissipated_energy``
    when some effect is non-conservative or a collider acts, ``numerical_dissipation`` when
    the solver damps numerically (backward Euler), ``collisions`` when a collider acts."""
    names: list[str] = []
    if dissipative or collides:
        names.append(DISSIPATED)
    if numerical:
        names.append(NUMERICAL)
    if collides:
        names.append(COLLISIONS)
    return tuple(names)


def frame_count(steps: int, every: int) -> int:
    """Frames a run of ``steps`` steps records every ``every``: the initial one, one every
    ``every`` steps, and the last step when it is not on that grid."""
    return steps // every + 1 + (1 if steps % every else 0)


@dataclass(frozen=True)
class TrajectoryLayout:
    """What the file holds per frame: ``n`` particles in ``d`` dimensions, and the scalar
    observables ``observables`` (names) besides kinetic, potential and total energy."""

    n: int
    d: int
    observables: tuple[str, ...] = ()

    @property
    def scalars(self) -> int:
        return len(ENERGY_NAMES) + len(self.observables)

    @property
    def bytes_per_frame(self) -> int:
        """Bytes one frame adds: positions and velocities, every scalar, each with step + time."""
        return 2 * (self.n * self.d * 8 + 16) + self.scalars * (8 + 16)

    def file_bytes(self, frames: int) -> int:
        """Bytes of the file holding ``frames`` frames (datasets stored in whole chunks)."""
        big = frames_per_chunk(self.n, self.d)
        big_frames = -(-frames // big) * big
        small_frames = -(-frames // SCALAR_CHUNK) * SCALAR_CHUNK
        return (
            2 * big_frames * self.n * self.d * 8  # position and velocity values
            # their step/time, and every observable's value/step/time
            + (2 * 2 + 3 * self.scalars) * small_frames * 8
            + 16 * self.n  # mass (and charge)
            + _HDF5_OVERHEAD_BYTES
        )

    def estimate(self, steps: int, every: int) -> dict[str, Any]:
        """Frames and bytes for a run of ``steps`` steps recorded every ``every``."""
        frames = frame_count(steps, every)
        return {
            "frames": frames,
            "every": every,
            "bytes_per_frame": self.bytes_per_frame,
            "bytes": self.file_bytes(frames),
        }
