"""Animation cost against run length: time and memory depend on the frame budget, not the run.

Writes synthetic trajectories in the layout ``particlesim run`` writes (H5MD, same chunking),
of increasing length, animates each with the defaults (budget 300 frames, 640x480 GIF) and
prints wall time and peak Python-traced memory (tracemalloc sees numpy and h5py buffers), with
ratios to the shortest run, beside the size the full (frames, n, d) position array would take.

    python benchmarks/animation.py            # about a minute on a laptop
"""

from __future__ import annotations

import tempfile
import time
import tracemalloc
from pathlib import Path

import h5py
import numpy as np

from particlesim.output.animation import animate


def synthetic(path: Path, frames: int, n: int, d: int = 2) -> Path:
    """n particles on circles of different radii and speeds, ``frames`` recorded frames."""
    chunk = int(max(1, min(256, (1 << 20) // max(1, n * d * 8))))
    with h5py.File(path, "w", libver="latest") as f:
        part = f.create_group("particles/all")
        part.create_dataset("mass", data=np.linspace(1.0, 2.0, n))
        g = part.create_group("position")
        val = g.create_dataset(
            "value", (frames, n, d), maxshape=(None, n, d), chunks=(chunk, n, d), dtype="f8"
        )
        g.create_dataset("time", data=np.linspace(0.0, 10.0, frames))
        g.create_dataset("step", data=np.arange(frames, dtype=np.int64))
        radius = np.linspace(0.2, 1.0, n)
        omega = 2 * np.pi / (radius**1.5)
        block = max(1, (8 << 20) // (n * d * 8))
        for s in range(0, frames, block):
            t = np.linspace(0.0, 10.0, frames)[s : s + block, None]
            val[s : s + len(t), :, 0] = radius * np.cos(omega * t)
            val[s : s + len(t), :, 1] = radius * np.sin(omega * t)
        # the rest of the layout the writer makes (velocities left unwritten: no cost), so the
        # one trajectory reader (output.h5md.committed_frames) accepts the file
        vel = part.create_group("velocity")
        vel.create_dataset(
            "value", (frames, n, d), maxshape=(None, n, d), chunks=(chunk, n, d), dtype="f8"
        )
        vel["time"], vel["step"] = g["time"], g["step"]
        f.create_group("observables")
        p = f.create_group("parameters/particlesim")
        p.attrs["name"] = "bench"
        p.attrs["status"] = "completed"
        p.create_dataset("committed_frames", data=np.int64(frames))
    return path


def measure(path: Path, out: Path, **kw) -> tuple[float, float, float, int]:
    tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    info = animate(path, out, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return wall, cpu, peak / 2**20, info.frames


def main() -> None:
    cases = [(10**3, 2), (10**4, 2), (10**5, 2), (10**6, 2), (10**4, 1000)]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        animate(synthetic(root / "warm.h5", 10, 2), root / "warm.gif")  # imports, font cache
        rows = []
        for frames, n in cases:
            src = synthetic(root / f"r{frames}_{n}.h5", frames, n)
            wall, cpu, peak, drawn = measure(src, root / "a.gif")
            rows.append((frames, n, drawn, wall, cpu, peak, frames * n * 2 * 8 / 2**20))
        base_cpu, base_peak = rows[0][4], rows[0][5]
        print(
            "| recorded frames | particles | drawn | wall s | CPU s | CPU × shortest "
            "| peak traced MB | × shortest | full array MB |"
        )
        print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for frames, n, drawn, wall, cpu, peak, full in rows:
            print(
                f"| {frames:,} | {n:,} | {drawn} | {wall:.2f} | {cpu:.2f} | {cpu / base_cpu:.2f} "
                f"| {peak:.1f} | {peak / base_peak:.2f} | {full:.1f} |"
            )


if __name__ == "__main__":
    main()
