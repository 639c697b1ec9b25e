"""Every benchmark script runs, in its tiny smoke version, and prints its table with the
particlesim rows (and the peers' rows where scipy / rebound are installed), so the scripts
cannot rot. No timing is asserted here: speed is shown by the benchmarks themselves."""

from __future__ import annotations

import importlib.util

from benchmarks import (
    bench_convergence_timing,
    bench_field,
    bench_kepler,
    bench_nbody,
    bench_small,
    bench_startup,
    effects_cost,
)

HAVE_SCIPY = importlib.util.find_spec("scipy") is not None
HAVE_REBOUND = importlib.util.find_spec("rebound") is not None


def rows(table: str) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip("|").split("|")]
        for line in table.splitlines()
        if line.startswith("| ") and not line.startswith("| ---")
    ][1:]


def test_small_scenes_benchmark():
    out = rows(bench_small.run(smoke=True))
    names = {r[1] for r in out}
    assert {"particlesim rk4 (compiled)", "particlesim rk4 (numpy)"} <= names
    assert ("scipy RK45 (per accepted step)" in names) == HAVE_SCIPY
    assert all(float(r[2]) > 0 for r in out)


def test_kepler_benchmark():
    out = rows(bench_kepler.run(smoke=True))
    names = {r[0] for r in out}
    assert {"particlesim rk4 (compiled)", "particlesim rk45 (compiled)"} <= names
    assert ("REBOUND IAS15" in names) == HAVE_REBOUND
    assert ("scipy DOP853" in names) == HAVE_SCIPY
    assert all(float(r[2]) <= 1e-6 for r in out)  # each reached the smoke target error


def test_nbody_benchmark():
    out = rows(bench_nbody.run(smoke=True))
    names = {r[1] for r in out}
    assert any(n.startswith("particlesim verlet step (compiled") for n in names)
    assert "particlesim verlet, energy every 5 steps (compiled)" in names
    assert ("REBOUND basic, leapfrog step" in names) == HAVE_REBOUND
    assert ("REBOUND basic leapfrog, sim.energy() every 5 steps" in names) == HAVE_REBOUND


def test_field_benchmark():
    out = rows(bench_field.run(smoke=True))
    names = [r[0] for r in out]
    assert any(n.startswith("numpy copy") for n in names)  # the bandwidth, measured here
    for scene in ("field", "fountain"):
        assert any(n.startswith(f"{scene}: rk4 step (compiled") for n in names), names
        assert f"{scene}: rk4 step (numpy)" in names
    assert any(n.startswith("fountain: `particlesim run` per step") for n in names)


def test_effects_cost_walks_the_registries():
    from particlesim.colliders import COLLIDER_PARAMS
    from particlesim.forces import FORCE_PARAMS

    out = rows(effects_cost.run(smoke=True))
    assert [r[0] for r in out] == [*FORCE_PARAMS, *COLLIDER_PARAMS]
    assert all(r[4] in ("compiled", "numpy") and r[6] == "numpy" for r in out)


def test_convergence_timing_benchmark():
    out = rows(bench_convergence_timing.run(smoke=True))
    assert {r[0] for r in out} == {"rk4", "verlet"} and len(out) == 8


def test_startup_benchmark():
    out = rows(bench_startup.run(smoke=True))
    assert out[0][0] == "particlesim --help"
    assert len(out) == 2 and all(float(r[1]) > 0 for r in out)
    assert float(out[1][3]) > 0  # setup_time_s of the compiled run: loading the kernels
