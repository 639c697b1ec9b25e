"""Every benchmark script runs, in its tiny smoke version, and prints its table with the
particlesim rows (and the peers' rows where scipy / rebound are installed), so the scripts
cannot rot. No timing is asserted here: speed is shown by the benchmarks themselves."""

from __future__ import annotations

import importlib.util

from benchmarks import bench_field, bench_kepler, bench_nbody, bench_small, bench_startup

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
    assert {"particlesim compiled", "particlesim numpy (blocks)"} <= names
    assert ("REBOUND basic" in names) == HAVE_REBOUND


def test_field_benchmark():
    out = rows(bench_field.run(smoke=True))
    names = [r[0] for r in out]
    assert "particlesim rk4 step (compiled, fused)" in names
    assert all(float(r[1]) > 0 for r in out)


def test_startup_benchmark():
    out = rows(bench_startup.run(smoke=True))
    assert out[0][0] == "particlesim --help"
    assert len(out) == 2 and all(float(r[1]) > 0 for r in out)
    assert float(out[1][3]) > 0  # setup_time_s of the compiled run: loading the kernels
