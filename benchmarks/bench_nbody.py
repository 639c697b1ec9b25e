"""n-body against REBOUND doing the same work.

1. One force evaluation at n = 500 and 2000: particlesim's compiled engine (one Verlet step:
   one evaluation, the drift and kicks are O(n)) against REBOUND ``gravity="basic"`` (its
   direct O(n^2) sum) timed the same way, one leapfrog step. Target: at most 0.35x REBOUND's.
2. A whole run, n = 2000: Verlet (REBOUND: leapfrog), 50 steps, the total energy every 5
   steps (particlesim: the energy observer of ``particlesim run``, which also tracks the
   energy after every step; REBOUND: ``sim.energy()``). Target: at most 0.5x REBOUND's time.
   Also the numpy engine, and ``particlesim run`` end to end (its wall_time_s: integration,
   energies and the HDF5 writing, not the set-up).

Same initial state (a Gaussian cluster, softening 0.01, G = 1), the first step compiled or
loaded before timing. Wall-clock medians of interleaved rounds; the machine may be shared.
``python -m benchmarks.bench_nbody [--smoke]``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import have, main, make_stepper, ratio, report, wall_interleaved
from particlesim.build import Setup, load
from particlesim.energy import EnergyObserver
from particlesim.engine import integrate

EPS = 0.01
SCENE = """
duration: {duration}
h: 1.0e-3
solver: verlet
particles:
  - generate:
      count: {n}
      seed: 3
      position: {{distribution: normal, mean: [0, 0, 0], std: 1.0}}
      velocity: {{distribution: normal, mean: [0, 0, 0], std: 0.1}}
      mass: {mass}
forces:
  - {{type: nbody, G: 1.0, softening: {eps}}}
output:
  every: 5
"""


def scene(n: int, steps: int) -> str:
    return SCENE.format(n=n, duration=steps * 1e-3, mass=1.0 / n, eps=EPS)


def rebound_sim(setup: Setup) -> Any:
    import rebound

    sim = rebound.Simulation()
    sim.gravity = "basic"
    sim.integrator = "leapfrog"
    sim.softening = EPS
    sim.dt = setup.h
    x, v, m = setup.state.x, setup.state.v, setup.state.m
    for i in range(setup.state.n):
        sim.add(m=m[i], x=x[i, 0], y=x[i, 1], z=x[i, 2], vx=v[i, 0], vy=v[i, 1], vz=v[i, 2])
    return sim


STEPS_PER_CALL = 5  # consecutive steps per timed call, as a run takes them


def one_evaluation(sizes: list[int], rounds: int) -> list[list[Any]]:
    """One force evaluation = one Verlet / leapfrog step (its drift and kicks are O(n)), timed
    as STEPS_PER_CALL consecutive steps per call and divided: a single step timed right after
    another variant's would also count waking the compiled engine's idle threads, which a run
    (steps back to back) never pays. REBOUND runs one thread (its pip build has no OpenMP); the
    compiled engine is shown on every core (its default) and on one."""
    rows = []
    k = STEPS_PER_CALL
    for n in sizes:
        setup = load(scene(n, 10**6), text=True)
        fast = make_stepper(setup, compiled=True)
        all_threads = fast.threads
        setup.threads = 1
        single = make_stepper(setup, compiled=True)
        ref = make_stepper(setup, compiled=False)
        variants = {
            f"particlesim verlet step (compiled, {all_threads} threads)": lambda f=fast: f.advance(
                k
            ),
            "particlesim verlet step (compiled, 1 thread)": lambda f=single: f.advance(k),
            "particlesim verlet step (numpy)": lambda r=ref: r.advance(k),
        }
        if have("rebound"):
            sim = rebound_sim(setup)
            variants["REBOUND basic, leapfrog step"] = lambda s=sim: s.steps(k)
        med = {name: t / k for name, t in wall_interleaved(variants, rounds).items()}
        peer = med.get("REBOUND basic, leapfrog step")
        for name, t in med.items():
            target = ""
            if "compiled" in name and peer:
                target = "≤ 0.35x: " + ("met" if t <= 0.35 * peer else "NOT met")
            rows.append([f"one evaluation, n = {n}", name, t * 1e3, ratio(t, peer), target])
    return rows


def whole_run(n: int, steps: int, rounds: int) -> list[list[Any]]:
    setup = load(scene(n, steps), text=True)

    def particlesim(compiled: bool, every: int = 5, energy: bool = True) -> Any:
        def go() -> None:
            st = make_stepper(setup, compiled=compiled)
            integrate(st, every, [EnergyObserver(st)] if energy else [])
            assert st.steps == steps

        return go

    # what recording the energy at every frame costs (issue: at most 10 % of the steps between
    # frames): the same run with the observer every 5 steps, every step, and without it
    variants = {
        "particlesim verlet, energy every 5 steps (compiled)": particlesim(True),
        "particlesim verlet, energy every step (compiled)": particlesim(True, every=1),
        "particlesim verlet, no energy observer (compiled)": particlesim(True, energy=False),
    }
    if have("rebound"):

        def reb() -> None:
            sim = rebound_sim(setup)
            energies = [sim.energy()]
            for _ in range(steps // 5):
                sim.steps(5)
                energies.append(sim.energy())

        variants["REBOUND basic leapfrog, sim.energy() every 5 steps"] = reb
    med = wall_interleaved(variants, rounds)
    med.update(
        wall_interleaved(
            {"particlesim verlet, energy every 5 steps (numpy)": particlesim(False)},
            max(1, rounds // 3),
        )
    )
    with tempfile.TemporaryDirectory() as tmp:
        text = Path(tmp) / "nbody.yaml"
        text.write_text(scene(n, steps))
        cmd = [sys.executable, "-m", "particlesim", "run", str(text), "--json", "--no-plots"]
        times = []
        for i in range(max(1, rounds // 2)):
            out = Path(tmp) / f"o{i}"
            done = subprocess.run(
                [*cmd, "--out", str(out)], capture_output=True, text=True, check=True
            )
            times.append(json.loads(done.stdout.splitlines()[-1])["wall_time_s"])
        med["`particlesim run` (wall_time_s: integration, energies, HDF5)"] = float(
            np.median(times)
        )
    peer = med.get("REBOUND basic leapfrog, sim.energy() every 5 steps")
    rows = []
    for name, t in med.items():
        target = ""
        if "energy every 5 steps (compiled)" in name and peer:
            target = "≤ 0.5x: " + ("met" if t <= 0.5 * peer else "NOT met")
        rows.append([f"whole run, n = {n}, {steps} steps", name, t * 1e3, ratio(t, peer), target])
    return rows


def run(smoke: bool = False) -> str:
    sizes = [50, 200] if smoke else [500, 2000]
    rounds = 3 if smoke else 9
    rows = one_evaluation(sizes, rounds)
    rows += whole_run(200 if smoke else 2000, 10 if smoke else 50, rounds)
    return report(
        "n-body against REBOUND (ms)",
        ["case", "variant", "ms", "× REBOUND", "target"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
