"""The implementation chooser: --engine / --threads and their environment variables, what the
summary and the file record, and where the compiled engine hands a scene to numpy."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.build import load
from particlesim.cli.app import app
from particlesim.implementation import (
    ENGINE_ENV,
    THREADS_ENV,
    Engine,
    Implementation,
    available_cores,
    make_stepper,
    resolve_engine,
    resolve_threads,
)
from particlesim.solvers import SOLVERS
from tests.conftest import CONFIGS, ROOT

runner = CliRunner()


def invoke(*args, env=None):
    return runner.invoke(app, [str(a) for a in args], env=env)


def test_engine_from_argument_then_environment_then_default(monkeypatch):
    monkeypatch.delenv(ENGINE_ENV, raising=False)
    assert resolve_engine(None) is Engine.COMPILED
    assert resolve_engine("numpy") is Engine.NUMPY
    assert resolve_engine(" Compiled ") is Engine.COMPILED
    monkeypatch.setenv(ENGINE_ENV, "numpy")
    assert resolve_engine(None) is Engine.NUMPY
    assert resolve_engine("compiled") is Engine.COMPILED  # the argument wins
    monkeypatch.setenv(ENGINE_ENV, "fast")
    with pytest.raises(ValueError, match="PARTICLESIM_ENGINE: unknown engine 'fast'"):
        resolve_engine(None)
    with pytest.raises(ValueError, match="--engine: unknown engine 'auto'"):
        resolve_engine("auto")  # the old automatic switch is gone


def test_threads_from_argument_then_environment_then_all_cores(monkeypatch):
    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert resolve_threads(None) == available_cores() >= 1
    assert resolve_threads(3) == 3
    monkeypatch.setenv(THREADS_ENV, "2")
    assert resolve_threads(None) == 2
    assert resolve_threads(1) == 1
    for bad in ("0", "-1", "two", "1.5"):
        monkeypatch.setenv(THREADS_ENV, bad)
        with pytest.raises(ValueError, match="PARTICLESIM_THREADS: expected a positive whole"):
            resolve_threads(None)
    with pytest.raises(ValueError, match="--threads"):
        resolve_threads(0)


def test_the_choice_depends_on_the_scene_not_the_run_length():
    """One scene, one solver: the same implementation for a 10-step and a 10^5-step run; a
    compiled stepper and a numpy one agree to round-off."""
    setup = load(str(CONFIGS / "projectile.yaml"))
    info = SOLVERS["rk4"]
    y0 = setup.state.y
    got = {}
    for engine in (Engine.COMPILED, Engine.NUMPY):
        for t_end in (0.01, 100.0):
            st, impl = make_stepper(
                info, setup.system, y0, 0.0, t_end, 1e-3, {}, engine=engine, threads=1
            )
            assert impl.engine is engine and impl.note is None
            st.advance(10)
            got[engine, t_end] = st.y.copy()
    np.testing.assert_allclose(got[Engine.COMPILED, 0.01], got[Engine.NUMPY, 0.01], rtol=1e-13)
    assert impl == Implementation(Engine.NUMPY, 1, None)


@pytest.mark.parametrize(
    "overrides,reason",
    [
        ({"solver": "backward_euler", "solver.compensated": True}, "compensated"),
    ],
)
def test_numpy_runs_what_the_compiled_engine_cannot_and_says_why(overrides, reason):
    setup = load(str(CONFIGS / "chain.yaml"), overrides=overrides)
    setup.engine = Engine.COMPILED
    st, impl = setup.choose_stepper()
    assert impl.engine is Engine.NUMPY and reason in (impl.note or "")
    assert type(st).__module__.startswith("particlesim.solvers")


def test_cli_records_the_engine_in_the_summary_and_the_file(tmp_path):
    for engine in ("compiled", "numpy"):
        out = tmp_path / engine
        res = invoke(
            "run", CONFIGS / "projectile.yaml", "--engine", engine, "--threads", "1",
            "--out", out, "--json", "--no-plots",
        )  # fmt: skip
        assert res.exit_code == 0, res.output
        summary = json.loads(res.stdout)
        assert (summary["engine"], summary["threads"], summary["engine_note"]) == (engine, 1, None)
        with h5py.File(out / "trajectory.h5") as f:
            attrs = f["parameters/particlesim"].attrs
            assert (attrs["engine"], int(attrs["threads"])) == (engine, 1)


def test_cli_says_when_a_scene_runs_on_numpy(tmp_path, monkeypatch):
    """A scene the compiled engine refuses runs on numpy; the summary, the text and the file
    say why."""
    import particlesim.fast

    def refuse(*args, **kwargs):
        raise particlesim.fast.Unsupported("no kernel for this test")

    monkeypatch.setattr(particlesim.fast, "compiled_stepper", refuse)
    out = tmp_path / "o"
    res = invoke("run", CONFIGS / "projectile.yaml", "--out", out, "--no-plots")
    assert res.exit_code == 0, res.output
    assert "(numpy)" in res.stdout and "numpy engine: no kernel for this test" in res.stdout
    with h5py.File(out / "trajectory.h5") as f:
        attrs = f["parameters/particlesim"].attrs
        assert (attrs["engine"], attrs["engine_note"]) == ("numpy", "no kernel for this test")


@pytest.mark.parametrize(
    "args,env,message",
    [
        (["--engine", "fast"], {}, "'fast' is not one of"),
        (["--threads", "0"], {}, "--threads"),
        ([], {ENGINE_ENV: "auto"}, "PARTICLESIM_ENGINE: unknown engine 'auto'"),
        ([], {THREADS_ENV: "many"}, "PARTICLESIM_THREADS: expected a positive whole number"),
    ],
)
def test_bad_engine_or_threads_is_a_usage_error(tmp_path, args, env, message):
    res = invoke("run", CONFIGS / "projectile.yaml", *args, "--out", tmp_path / "o", env=env)
    assert res.exit_code == 2
    assert message in res.output
    assert not (tmp_path / "o").exists()  # nothing written


def test_importing_the_compiled_engine_does_not_import_numba():
    code = "import sys, particlesim.fast, particlesim.implementation; print('numba' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "False"


def test_first_compile_is_announced_once(tmp_path):
    """With an empty numba cache the run says "compiling kernels for this scene, once" on
    stderr; the second run loads the cached kernels and says nothing."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop(ENGINE_ENV, None)
    said = []
    for i in range(2):
        cmd = [sys.executable, "-m", "particlesim", "run", str(CONFIGS / "projectile.yaml")]
        cmd += ["--out", str(tmp_path / f"o{i}"), "--no-plots", "--json"]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        said.append(done.stderr.count("compiling kernels for this scene, once"))
        assert json.loads(done.stdout)["engine"] == "compiled"
    assert said == [1, 0]


@pytest.mark.parametrize(
    "scene,overrides",
    [
        ("fountain.yaml", {"particles.0.generate.count": 5000, "duration": 0.05}),
        ("cluster.yaml", {"duration": 0.02}),
        ("chain.yaml", {"duration": 0.05}),
        ("projectile_drag.yaml", {"duration": 0.05}),
    ],
)
def test_results_are_bit_identical_for_any_thread_count(scene, overrides):
    """Each particle's sums are done by one thread in a fixed order: 1 and 2 threads give the
    same bits (state, evaluations, dissipated energy, collisions, energy statistics)."""
    import numba

    runs = []
    for threads in (1, 2):
        setup = load(str(CONFIGS / scene), overrides=overrides)
        st, impl = make_stepper(
            setup.solver, setup.system, setup.state.y, 0.0, setup.duration, setup.h,
            setup.solver_options, engine=Engine.COMPILED, threads=threads,
        )  # fmt: skip
        if impl.engine is Engine.COMPILED and getattr(st, "parallel", False):
            assert impl.threads == min(threads, numba.config.NUMBA_NUM_THREADS)
        st.start_energy_tracking()
        st.advance(10**9)
        runs.append(
            (
                st.y.copy(),
                st.steps,
                setup.system.evaluations,
                st.energy_dissipated,
                [c.collisions for c in setup.system.post_step],
                st.energy_max_deviation,
            )
        )
    one, two = runs
    np.testing.assert_array_equal(one[0], two[0])
    assert one[1:] == two[1:]
