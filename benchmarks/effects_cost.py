"""A scene pays only for what it lists: step cost against the registry, and nbody sources.

Run:  python benchmarks/effects_cost.py [--n 100000] [--nbody 10000] [--sources 5]

1. Gravity only, n = 10^5 particles, rk4: microseconds per step with (a) the registry as
   shipped, (b) a registry trimmed to `gravity` alone, (c) the registry plus 40 extra dummy
   force types and 20 dummy collider types. Each runs in a fresh interpreter so the scene model
   is built from that registry. The ratios should be 1 to timing noise: the System holds only
   the listed forces. (d) lists a second force (drag) to show the measurement does see what is
   listed.
2. nbody with n = 10^4: one force evaluation with all pairs against one with 5 sources; the
   ratio should be about 5 / 10^4 (the pairs evaluated), plus the O(n) work around them.
Timings are the minimum over repeats (the machine may be shared).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap
import time

CHILD = textwrap.dedent(
    """
    import json, sys, time
    mode, n, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    import particlesim.forces as forces
    import particlesim.colliders as colliders
    if mode == "trimmed":
        for key in list(forces.FORCE_PARAMS):
            if key != "gravity":
                del forces.FORCE_PARAMS[key]
        colliders.COLLIDER_PARAMS.clear()
        colliders.COLLIDER_PARAMS["plane"] = colliders.plane.PlaneParams
    elif mode == "extra":
        from typing import Literal
        from particlesim.forces.drag import DragParams
        from particlesim.colliders.plane import PlaneParams
        for i in range(40):
            name = f"dummy{i}"
            forces.FORCE_PARAMS[name] = type(
                f"Dummy{i}", (DragParams,), {"__annotations__": {"type": Literal[name]}}
            )
        for i in range(20):
            name = f"dummy_collider{i}"
            colliders.COLLIDER_PARAMS[name] = type(
                f"DummyCollider{i}", (PlaneParams,), {"__annotations__": {"type": Literal[name]}}
            )
    import particlesim
    extra = "  - {type: drag, k: 0.1}\\n" if mode == "listed" else ""
    text = (
        f"duration: 1000.0\\nh: 1.0e-3\\nsolver: rk4\\nparticles:\\n"
        f"  - generate: {{count: {n}, seed: 1, position: {{distribution: uniform, "
        f"low: [0, 0, 0], high: [1, 1, 1]}}}}\\n"
        f"forces:\\n  - {{type: gravity, g: [0, 0, -9.81]}}\\n" + extra
    )
    setup = particlesim.load(text, text=True)
    registry = len(forces.FORCE_PARAMS) + len(colliders.COLLIDER_PARAMS)
    st = setup.make_stepper()
    st.advance(3)  # warm up
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        st.advance(steps)
        best = min(best, (time.perf_counter() - t0) / steps)
    print(json.dumps({"us": 1e6 * best, "registry": registry, "forces": len(setup.system.forces)}))
    """
)


def step_cost(mode: str, n: int, steps: int) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, mode, str(n), str(steps)],
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def nbody_cost(n: int, sources: int, repeats: int) -> tuple[float, float]:
    import numpy as np

    from particlesim.forces import BuildContext
    from particlesim.forces.nbody import NBodyParams

    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, n))
    ctx = BuildContext(n=n, d=3, m=np.ones(n), x0=x, v0=0 * x)
    full = NBodyParams(type="nbody", softening=0.01).build(ctx)
    few = NBodyParams(type="nbody", softening=0.01, sources=list(range(sources))).build(ctx)
    F = np.zeros_like(x)

    def best(f, reps: int) -> float:
        t = float("inf")
        for _ in range(reps):
            t0 = time.perf_counter()
            f.accumulate(x, x, F)
            t = min(t, time.perf_counter() - t0)
        return t

    return best(full, 2), best(few, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--nbody", type=int, default=10_000)
    ap.add_argument("--sources", type=int, default=5)
    args = ap.parse_args()

    print(f"1. gravity-only scene, n = {args.n}, rk4, µs per step (best of 5 x {args.steps} steps)")
    rows = [
        ("(a) registry as shipped", step_cost("shipped", args.n, args.steps)),
        ("(b) registry = gravity (+ plane)", step_cost("trimmed", args.n, args.steps)),
        ("(c) registry + 60 dummy effects", step_cost("extra", args.n, args.steps)),
        ("(d) as (a), drag listed too", step_cost("listed", args.n, args.steps)),
    ]
    base = rows[0][1]["us"]
    print(f"  {'case':34s} {'registry':>8s} {'listed':>6s} {'µs/step':>10s} {'/ (a)':>7s}")
    for name, r in rows:
        print(
            f"  {name:34s} {int(r['registry']):8d} {int(r['forces']):6d} "
            f"{r['us']:10.1f} {r['us'] / base:7.3f}"
        )

    n, s = args.nbody, args.sources
    t_full, t_few = nbody_cost(n, s, 20)
    print(f"\n2. nbody, n = {n}: one force evaluation (best of repeats)")
    print(f"  all pairs        {1e3 * t_full:10.2f} ms   ({n}×{n} pairs)")
    print(f"  {s} sources        {1e3 * t_few:10.3f} ms   ({n}×{s} pairs)")
    print(f"  ratio            {t_few / t_full:10.2e}   (pairs ratio {s / n:.1e})")


if __name__ == "__main__":
    main()
