"""Per-particle scenes against the machine's streaming bandwidth, measured in the same run.

Two scenes, stepped by rk4 on the compiled engine (and, for reference, on numpy):

* **field**: 10^6 particles in 3-D, uniform gravity + linear drag; target: a step takes at
  most 1.5x its compulsory memory traffic at the streaming bandwidth;
* **fountain**: the bundled fountain (2-D, gravity + quadratic drag + 4 planes with
  restitution and friction) with 10^6 droplets, timed once the droplets are bouncing (after
  1.5 s of the run); target at most 3x. Also through ``particlesim run`` (its wall_time_s per
  step: recording and the bookkeeping included).

Compulsory traffic of a step: read x and v, write x and v, read m: (4d + 1) x 8 bytes per
particle (104 B in 3-D, 72 B in 2-D). Streaming bandwidth: the best of a numpy copy
(16 B per element moved), a numpy triad a = b + s c (24 B) and a compiled copy on every thread
the kernels use, each on arrays of at least 256 MB (caches cannot hold them), counting the
bytes the operation names. Wall-clock medians of interleaved rounds; the machine may be shared
(compare the ratios within one table). ``python -m benchmarks.bench_field [--smoke]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks._common import (
    ROOT,
    main,
    make_stepper,
    report,
    streaming_bandwidth,
    wall_interleaved,
)
from particlesim.build import load

FIELD = """
duration: 1.0
h: 1.0e-4
solver: rk4
particles:
  - generate:
      count: {n}
      seed: 1
      position: {{distribution: uniform, low: [0, 0, 0], high: [1, 1, 1]}}
      velocity: {{distribution: normal, mean: [0, 0, 0], std: 1.0}}
      mass: {{distribution: uniform, low: 0.5, high: 1.5}}
forces:
  - {{type: gravity, g: [0.0, 0.0, -9.81]}}
  - {{type: drag, k: 0.1}}
"""
FOUNTAIN = str(ROOT / "configs" / "fountain.yaml")


def compulsory_bytes(d: int) -> int:
    return 8 * (4 * d + 1)


def run_through_cli(n: int, steps: int) -> tuple[float, str]:
    """``particlesim run`` on the fountain with n droplets for ``steps`` steps after 1.5 s:
    wall_time_s per step (the JSON summary's, setup excluded), and the engine that ran it."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "particlesim", "run", FOUNTAIN, "--json", "--no-plots"]
        cmd += ["--out", str(Path(tmp) / "o"), "--duration", str(steps * 1e-3)]
        cmd += ["--set", f"particles.0.generate.count={n}", "--set", f"output.every={steps}"]
        done = subprocess.run(cmd, capture_output=True, text=True, check=True, env=os.environ)
    s = json.loads(done.stdout.splitlines()[-1])
    return s["wall_time_s"] / s["steps"], f"{s['engine']}, {s['threads']} threads"


def run(smoke: bool = False) -> str:
    n = 10_000 if smoke else 1_000_000
    rounds = 3 if smoke else 9
    bw_rows, bandwidth, threads = streaming_bandwidth(smoke=smoke, rounds=rounds)
    rows = [[name, f"{gbs / 1e9:.2f} GB/s", "", ""] for name, gbs in bw_rows]
    # field: gravity + linear drag, 3-D
    field = load(FIELD.format(n=n), text=True)
    fast_f, ref_f = make_stepper(field, compiled=True), make_stepper(field, compiled=False)
    # fountain: 10^6 droplets, bouncing
    fountain = load(FOUNTAIN, overrides={"particles.0.generate.count": n})
    fast_w = make_stepper(fountain, compiled=True)
    ref_w = make_stepper(fountain, compiled=False)
    warm = 50 if smoke else 1500
    fast_w.advance(warm)  # 1.5 s: the droplets have reached the walls and the floor
    ref_w.y[...] = fast_w.y  # the numpy reference from the same (bouncing) state
    variants = {
        "field compiled": lambda: fast_f.advance(1),
        "fountain compiled": lambda: fast_w.advance(1),
    }
    med = wall_interleaved(variants, rounds)
    ref_rounds = 2 if smoke else 3
    med.update(
        wall_interleaved(
            {"field numpy": lambda: ref_f.advance(1), "fountain numpy": lambda: ref_w.advance(1)},
            ref_rounds,
        )
    )
    cli_step, cli_engine = run_through_cli(n, 20 if smoke else 200)
    collisions = sum(c.collisions for c in fountain.system.post_step)
    for label, scene, target, st_fast in (
        ("field (gravity + drag, 3-D)", field, 1.5, fast_f),
        ("fountain (gravity + quadratic drag + 4 planes, 2-D)", fountain, 3.0, fast_w),
    ):
        d = scene.state.d
        compulsory = compulsory_bytes(d) * n / bandwidth
        key = label.split()[0]
        rows.append([f"{key}: compulsory traffic ({compulsory_bytes(d)} B/particle)",
                     f"{compulsory * 1e3:.3f} ms", "1.00", ""])  # fmt: skip
        t = med[f"{key} compiled"]
        met = "met" if t <= target * compulsory else "NOT met"
        engine = f"compiled, {st_fast.threads} threads" if st_fast.threads else "compiled"
        rows.append([f"{key}: rk4 step ({engine})", f"{t * 1e3:.3f} ms",
                     f"{t / compulsory:.2f}", f"≤ {target}x: {met}"])  # fmt: skip
        t = med[f"{key} numpy"]
        rows.append([f"{key}: rk4 step (numpy)", f"{t * 1e3:.3f} ms", f"{t / compulsory:.2f}", ""])
        if key == "fountain":
            rows.append([f"fountain: `particlesim run` per step ({cli_engine})",
                         f"{cli_step * 1e3:.3f} ms", f"{cli_step / compulsory:.2f}", ""])  # fmt: skip
    return report(
        f"{n} particles, rk4: time per step against the compulsory memory traffic "
        f"(bandwidth {bandwidth / 1e9:.2f} GB/s, {threads} threads; "
        f"{collisions} impacts in the compiled fountain's steps)",
        ["variant", "time", "× compulsory", "target"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
