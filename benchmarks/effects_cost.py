"""What each effect costs, and that a scene pays only for what it lists.

Run:  python benchmarks/effects_cost.py [--smoke] [--registry]

1. Every registered effect (walking ``FORCE_PARAMS`` and ``COLLIDER_PARAMS``), alone in a 3-D
   scene of n particles stepped by rk4, on the compiled engine and on the numpy reference:
   nanoseconds per particle-evaluation it adds to a scene without forces (the step time with
   the effect minus the step time of the bare scene, divided by n x 4 evaluations; a collider
   acts once per step, so its cost is per particle-step). Pair laws (nbody, coulomb) cost
   O(n) per particle: they are measured at a smaller n and also given per pair. The table
   says which engine actually ran (a scene the compiled engine does not support runs numpy).
2. (``--registry``) gravity only, n = 10^5 particles, rk4: microseconds per step with the
   registry as shipped, trimmed to ``gravity`` alone, and with 60 extra dummy effects, each in
   a fresh interpreter: the ratios are 1 to timing noise, the System holds only the listed
   effects; and nbody with 5 sources among 10^4 particles against all pairs.
Times are wall-clock medians (the machine may be shared: compare within one table).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import textwrap
import time
from typing import Any

from benchmarks._common import report

# One example of each registered effect (3-D), as a scene entry. A newly registered effect
# without an example here makes this benchmark stop and say so.
PAIR_LAWS = {"nbody", "coulomb"}
FORCE_EXAMPLES: dict[str, str] = {
    "gravity": "{type: gravity, g: [0.0, 0.0, -9.81]}",
    "drag": "{type: drag, k: 0.1}",
    "spring": "{type: spring, pairs: PAIRS, k: 50.0, damping: 0.1}",
    "anchor": "{type: anchor, point: [0.5, 0.5, 0.5], k: 2.0, damping: 0.1, rest_length: 0.2}",
    "nbody": "{type: nbody, G: 1.0e-6, softening: 0.01}",
    "quadratic_drag": "{type: quadratic_drag, c: 0.01}",
    "wind": "{type: wind, velocity: [1.0, 0.0, 0.0], k: 0.1, c: 0.01}",
    "vortex": "{type: vortex, center: [0.5, 0.5, 0.0], axis: [0.0, 0.0, 1.0], strength: 1.0, core: 0.1}",
    "coulomb": "{type: coulomb, k: 1.0e-6, softening: 0.01}",
}
COLLIDER_EXAMPLES: dict[str, str] = {
    "plane": "{type: plane, point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0], restitution: 0.7, friction: 0.2}",
    "sphere": "{type: sphere, center: [0.5, 0.5, 0.5], radius: 0.3, restitution: 0.9}",
}

SCENE = """
duration: 1000.0
h: 1.0e-3
solver: rk4
particles:
  - generate:
      count: {n}
      seed: 1
      position: {{distribution: uniform, low: [0, 0, 0.05], high: [1, 1, 1]}}
      velocity: {{distribution: normal, mean: [0, 0, 0], std: 0.3}}
      mass: {{distribution: uniform, low: 0.5, high: 1.5}}
      charge: {charge}
{effects}"""


def scene_text(n: int, force: str | None = None, collider: str | None = None) -> str:
    effects = ""
    if force is not None:
        entry = FORCE_EXAMPLES[force]
        if "PAIRS" in entry:  # a chain through every particle
            entry = entry.replace("PAIRS", json.dumps([[i, i + 1] for i in range(n - 1)]))
        effects += f"forces:\n  - {entry}\n"
    if collider is not None:
        effects += f"colliders:\n  - {COLLIDER_EXAMPLES[collider]}\n"
    return SCENE.format(n=n, charge=1.0e-3 if force == "coulomb" else 0.0, effects=effects)


def step_time(text: str, engine: str, steps: int, rounds: int) -> tuple[float, str]:
    """Median wall seconds per rk4 step of the scene, and the engine that ran it."""
    from particlesim.build import load
    from particlesim.implementation import make_stepper

    setup = load(text, text=True)
    st, impl = make_stepper(
        setup.solver, setup.system, setup.state.y, 0.0, setup.duration, setup.h,
        setup.solver_options, engine=engine,
    )  # fmt: skip
    st.advance(2)  # warm up (caches, first-touch of the buffers)
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        st.advance(steps)
        times.append((time.perf_counter() - t0) / steps)
    return statistics.median(times), impl.engine.value


def effect_table(smoke: bool) -> str:
    from particlesim.colliders import COLLIDER_PARAMS
    from particlesim.forces import FORCE_PARAMS

    missing = [k for k in FORCE_PARAMS if k not in FORCE_EXAMPLES]
    missing += [k for k in COLLIDER_PARAMS if k not in COLLIDER_EXAMPLES]
    if missing:
        raise SystemExit(f"effects_cost.py: add an example of {', '.join(missing)}")
    n_point = 2_000 if smoke else 200_000
    n_pair = 200 if smoke else 2_000
    steps, rounds = (2, 3) if smoke else (10, 5)
    rows: list[list[Any]] = []
    base: dict[tuple[int, str], float] = {}
    effects = [("force", k) for k in FORCE_PARAMS] + [("collider", k) for k in COLLIDER_PARAMS]
    for kind, name in effects:
        n = n_pair if name in PAIR_LAWS else n_point
        per = 4 * n if kind == "force" else n  # rk4: 4 evaluations per step
        unit = "particle-evaluation" if kind == "force" else "particle-step"
        cells: list[Any] = [name, kind, n]
        for engine in ("compiled", "numpy"):
            if (n, engine) not in base:
                base[n, engine] = step_time(scene_text(n), engine, steps, rounds)[0]
            text = scene_text(n, **({"force": name} if kind == "force" else {"collider": name}))
            t, ran = step_time(text, engine, steps, rounds)
            added = max(t - base[n, engine], 0.0)
            cells += [1e9 * added / per, ran]
        pairs = (
            f"{1e9 * (cells[3] * 1e-9 * per) / (n * n * 4):.3g} ns/pair"
            if name in PAIR_LAWS
            else ""
        )
        rows.append(cells + [unit, pairs])
    return report(
        "Cost of each registered effect (rk4, 3-D; added to a scene without forces)",
        ["effect", "kind", "n", "compiled ns", "ran", "numpy ns", "ran", "per", "note"],
        rows,
    )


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

    def best(f: Any, reps: int) -> float:
        t = float("inf")
        for _ in range(reps):
            t0 = time.perf_counter()
            f.accumulate(x, x, F)
            t = min(t, time.perf_counter() - t0)
        return t

    return best(full, 2), best(few, repeats)


def registry_tables(n: int, steps: int, nb: int, sources: int) -> str:
    rows = [
        ["(a) registry as shipped", step_cost("shipped", n, steps)],
        ["(b) registry = gravity (+ plane)", step_cost("trimmed", n, steps)],
        ["(c) registry + 60 dummy effects", step_cost("extra", n, steps)],
        ["(d) as (a), drag listed too", step_cost("listed", n, steps)],
    ]
    base = rows[0][1]["us"]
    out = report(
        f"A gravity-only scene, n = {n}, rk4: µs per step (best of 5 x {steps} steps)",
        ["case", "registry", "listed", "µs/step", "/ (a)"],
        [[name, int(r["registry"]), int(r["forces"]), r["us"], r["us"] / base] for name, r in rows],
    )
    t_full, t_few = nbody_cost(nb, sources, 20)
    out += report(
        f"nbody (numpy reference), n = {nb}: one force evaluation (best of repeats)",
        ["case", "ms", "pairs"],
        [
            ["all pairs", 1e3 * t_full, f"{nb}×{nb}"],
            [f"{sources} sources", 1e3 * t_few, f"{nb}×{sources}"],
            ["ratio", t_few / t_full, f"pairs ratio {sources / nb:.1e}"],
        ],
    )
    return out


def run(smoke: bool = False, registry: bool = False) -> str:
    out = effect_table(smoke)
    if registry:
        out += registry_tables(2_000 if smoke else 100_000, 2 if smoke else 10, 10_000, 5)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (what the tests run)")
    ap.add_argument("--registry", action="store_true", help="also the registry-size tables")
    a = ap.parse_args()
    run(a.smoke, a.registry)
