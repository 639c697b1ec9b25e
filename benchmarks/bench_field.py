"""Target 4: one RK4 step on 10^6 particles (3-D) in uniform gravity with linear drag, against
the machine's single-thread streaming bandwidth measured in the same process.

Compulsory traffic per particle and step: read x, v (48 B) and m (8 B), write the new x, v
(48 B): 104 B. Bandwidth is the best of a numpy copy (16 B per element moved) and a numpy
triad a = b + s c (24 B per element), both on arrays as large as the state, counting the bytes
the operation names (no write-allocate traffic; the step is counted the same way). Target: the
step takes at most 2x the compulsory time (at least 50 % of the bandwidth).
``python -m benchmarks.bench_field [--smoke]``.
"""

from __future__ import annotations

import numpy as np

from benchmarks._common import interleaved, main, make_stepper, report
from particlesim.build import load

SCENE = """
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


def run(smoke: bool = False) -> str:
    n = 10_000 if smoke else 1_000_000
    rounds = 3 if smoke else 11
    setup = load(SCENE.format(n=n), text=True)
    y0 = setup.state.y
    fast = make_stepper(setup, compiled=True)
    ref = make_stepper(setup, compiled=False)
    assert getattr(fast, "field", False), "the fused field-force kernel should run this scene"
    elements = y0.size + n  # state and masses
    a = np.random.default_rng(0).random(elements)
    b = np.empty_like(a)
    c = np.random.default_rng(1).random(elements)

    def copy():
        np.copyto(b, a)

    def triad():
        np.multiply(c, 1.5, out=b)
        np.add(b, a, out=b)

    variants = {
        "numpy copy": copy,
        "numpy triad": triad,
        "particlesim rk4 step (compiled, fused)": lambda: fast.advance(1),
        "particlesim rk4 step (numpy)": lambda: ref.advance(1),
    }
    med = interleaved(variants, rounds)
    bandwidth = max(16 * elements / med["numpy copy"], 24 * elements / med["numpy triad"])
    compulsory = 104 * n / bandwidth
    rows = [
        ["numpy copy", med["numpy copy"] * 1e3, 16 * elements / med["numpy copy"] / 1e9, ""],
        ["numpy triad", med["numpy triad"] * 1e3, 24 * elements / med["numpy triad"] / 1e9, ""],
        ["compulsory traffic (104 B/particle) at that bandwidth", compulsory * 1e3, "", "1.00"],
    ]
    for name in ("particlesim rk4 step (compiled, fused)", "particlesim rk4 step (numpy)"):
        t = med[name]
        rows.append([name, t * 1e3, 104 * n / t / 1e9, f"{t / compulsory:.2f}"])
    return report(
        f"Target 4: RK4 step, {n} particles, gravity + drag; target ≤ 2× compulsory time",
        ["variant", "ms", "GB/s (counted bytes)", "× compulsory time"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
