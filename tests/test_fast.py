"""The compiled fast paths agree with the numpy references to round-off, on random inputs.

Kernels: the compiled derivative of a random system (every force kind, 1-3 dimensions, random
parameters, random state) equals ``System.derive`` to a relative 1e-12 of the largest term; a
parameter perturbed by 1e-9 must fail that comparison (the tolerance can see a wrong kernel).
Steppers: every registered fixed-step solver, compiled and numpy, from the same random state,
agree step for step, take the same number of derivative evaluations, and fail identically.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particlesim.build import load
from particlesim.fast import force_program, supported
from particlesim.fast.kernels import derivative
from particlesim.fast.steppers import (
    BLOCK,
    FIELD_BLOCK,
    CompiledRKStepper,
    CompiledSplittingStepper,
)
from particlesim.forces.anchor import Anchor
from particlesim.forces.drag import LinearDrag
from particlesim.forces.gravity import UniformGravity
from particlesim.forces.nbody import NBodyGravity
from particlesim.forces.spring import DampedSprings
from particlesim.implementation import Engine, make_stepper
from particlesim.solvers import SOLVERS
from particlesim.solvers.base import SolverInfo
from particlesim.solvers.explicit_rk import ExplicitRKStepper, rk_factory
from particlesim.solvers.symplectic import SplittingStepper
from particlesim.solvers.tableau import ButcherTableau
from particlesim.system import System
from tests.conftest import ROOT

RTOL = 1e-12  # relative to the largest entry: a few hundred ulps of summation-order difference


def stepper(info: SolverInfo, system, y0, t0, t_end, h, *, compiled: bool, **options):
    """A stepper from the implementation chooser on one engine."""
    engine = Engine.COMPILED if compiled else Engine.NUMPY
    st_, _ = make_stepper(info, system, y0, t0, t_end, h, options, engine=engine, threads=1)
    return st_


def tableau_info(tab: ButcherTableau) -> SolverInfo:
    """A registry entry for a tableau that is not registered (as ``register`` would make it)."""
    from dataclasses import replace

    return replace(SOLVERS["rk4"], name=tab.name, method={"tableau": tab}, make=rk_factory(tab))


def random_system(
    rng: np.random.Generator, d: int, n: int, kinds: list[str], damped: bool = True
) -> System:
    m = rng.uniform(0.5, 2.0, n)
    forces = []
    for kind in kinds:
        if kind == "gravity":
            forces.append(UniformGravity(rng.normal(size=d), m))
        elif kind == "drag":
            forces.append(LinearDrag(float(rng.uniform(0, 1))))
        elif kind == "anchor_all":
            forces.append(
                Anchor(
                    None,
                    rng.normal(size=d),
                    float(rng.uniform(1, 10)),
                    float(rng.uniform(0, 1)) if damped else 0.0,
                    float(rng.choice([0.0, rng.uniform(0.1, 1)])),
                )
            )
        elif kind == "anchor_some":
            idx = rng.choice(n, size=max(1, n // 2), replace=False)
            forces.append(
                Anchor(
                    idx,
                    rng.normal(size=d),
                    float(rng.uniform(1, 10)),
                    float(rng.uniform(0, 1)) if damped else 0.0,
                    float(rng.choice([0.0, rng.uniform(0.1, 1)])),
                )
            )
        elif kind == "spring":
            p = max(1, n)
            i = rng.integers(0, n, p)
            j = (i + rng.integers(1, n, p)) % n  # j != i
            c = rng.uniform(0, 1, p) if damped else np.zeros(p)
            forces.append(DampedSprings(i, j, rng.uniform(1, 50, p), c, rng.uniform(0, 1, p)))
        elif kind == "nbody":
            forces.append(NBodyGravity(float(rng.uniform(0.5, 2)), float(rng.uniform(0, 0.1)), m))
    return System(forces, m, d)


def random_state(rng: np.random.Generator, d: int, n: int) -> np.ndarray:
    return rng.normal(size=(2, d, n))


def compiled_derivative(system: System, y: np.ndarray) -> np.ndarray:
    prog = force_program(system)
    assert prog is not None
    out = np.empty_like(y)
    derivative(y, system.m, system.inv_m, prog.args(), out)
    return out


def assert_round_off(got: np.ndarray, want: np.ndarray) -> None:
    scale = float(np.max(np.abs(want)))
    np.testing.assert_allclose(got, want, rtol=0, atol=RTOL * scale)


KINDS = ["gravity", "drag", "anchor_all", "anchor_some", "spring", "nbody"]


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    d=st.integers(1, 3),
    n=st.integers(2, 40),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=5),
)
def test_compiled_derivative_matches_numpy(seed, d, n, kinds):
    rng = np.random.default_rng(seed)
    system = random_system(rng, d, n, kinds)
    y = random_state(rng, d, n)
    assert_round_off(compiled_derivative(system, y), system(0.0, y))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("d", [1, 2, 3])
def test_each_kernel_alone_matches_numpy(kind, d):
    rng = np.random.default_rng(3)
    system = random_system(rng, d, 17, [kind])
    y = random_state(rng, d, 17)
    assert_round_off(compiled_derivative(system, y), system(0.0, y))


@pytest.mark.parametrize("kind", KINDS)
def test_a_perturbed_parameter_fails_the_comparison(kind):
    """A kernel that is wrong by 1e-9 in one parameter must not pass the round-off check."""
    rng = np.random.default_rng(5)
    system = random_system(rng, 3, 17, [kind])
    y = random_state(rng, 3, 17)
    prog = force_program(system)
    assert prog is not None
    for name in ("g", "drag", "an_k", "ai_k", "sp_k", "nb_gm"):
        value = getattr(prog, name)
        if np.size(value) and np.any(value != 0):
            setattr(prog, name, value * (1 + 1e-9))
    out = np.empty_like(y)
    derivative(y, system.m, system.inv_m, prog.args(), out)
    with pytest.raises(AssertionError):
        assert_round_off(out, system(0.0, y))


def test_nbody_coincident_particles_give_nonfinite_like_numpy():
    m = np.ones(3)
    system = System([NBodyGravity(1.0, 0.0, m)], m, 2)
    y = np.zeros((2, 2, 3))
    y[0, 0] = [0.0, 0.0, 1.0]  # particles 0 and 1 coincide
    with np.errstate(divide="ignore", invalid="ignore"):
        want = system(0.0, y)
        got = compiled_derivative(system, y)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))


# -- steppers ------------------------------------------------------------------------------------
# every explicit fixed-step solver: the RK tableaux and the splitting methods (the compiled loops)
FIXED = [name for name, info in SOLVERS.items() if not info.adaptive and not info.implicit]


def pair(name: str, system_factory, y0: np.ndarray, t_end: float, h: float):
    """(compiled, numpy) steppers of one solver over two identical systems."""
    info = SOLVERS[name]
    s_fast, s_ref = system_factory(), system_factory()
    fast = stepper(info, s_fast, y0, 0.0, t_end, h, compiled=True)
    ref = stepper(info, s_ref, y0, 0.0, t_end, h, compiled=False)
    assert isinstance(fast, (CompiledRKStepper, CompiledSplittingStepper))
    assert isinstance(ref, (ExplicitRKStepper, SplittingStepper))
    return fast, ref, s_fast, s_ref


def conservative_kinds(name: str, kinds: list[str]) -> list[str]:
    return [k for k in kinds if k != "drag"] if SOLVERS[name].symplectic else kinds


@pytest.mark.parametrize("name", FIXED)
@pytest.mark.parametrize(
    "kinds,n",
    [
        (["gravity", "drag"], 2 * FIELD_BLOCK + 37),  # the fused field kernel, several blocks
        (["gravity", "drag", "anchor_all"], 2 * BLOCK + 37),  # blocked general kernel
        (["gravity", "spring", "anchor_some"], 12),
        (["nbody"], 9),
        (["gravity", "drag", "nbody", "spring", "anchor_all", "anchor_some"], 7),
    ],
)
def test_compiled_steppers_match_numpy(name, kinds, n):
    damped = not SOLVERS[name].symplectic
    kinds = conservative_kinds(name, kinds)
    d = 3 if n > 20 else 2
    rng = np.random.default_rng(11)
    seed = int(rng.integers(2**31))
    y0 = 0.3 * random_state(rng, d, n)
    y0[0] += 3 * np.arange(n)  # keep n-body pairs apart

    def make():
        return random_system(np.random.default_rng(seed), d, n, kinds, damped=damped)

    # 0.0105 / 0.001: 10 steps of h and a shortened last one
    fast, ref, s_fast, s_ref = pair(name, make, y0, 0.0105, 0.001)
    if kinds == ["gravity", "drag"] and isinstance(fast, CompiledRKStepper):
        assert fast.field and fast.generated  # the generated field-force kernel is under test
    for chunk in (1, 3, 100):  # uneven chunks: the loop resumes where it stopped
        fast.advance(chunk)
        ref.advance(chunk)
        assert (fast.steps, fast.t) == (ref.steps, ref.t)
        assert_round_off(fast.y, ref.y)
        assert s_fast.evaluations == s_ref.evaluations
        # the energy the drag and damping took out, by the method's own stage quadrature
        assert fast.dissipated == pytest.approx(ref.dissipated, rel=1e-10, abs=1e-300)
    if any(f.dissipative for f in s_ref.forces):
        assert ref.dissipated > 0
    assert fast.done and ref.done and fast.t == 0.0105 and fast.steps == 11


def test_evaluation_counts_on_the_fast_path():
    setup = load("configs/cluster.yaml")
    st_ = stepper(SOLVERS["verlet"], setup.system, setup.state.y, 0.0, 0.05, 0.01, compiled=True)
    st_.advance(2)
    st_.advance(3)
    assert setup.system.evaluations == 5 + 1  # steps + 1: the cache spans advance calls
    setup = load("configs/chain.yaml")
    st_ = stepper(SOLVERS["rk4"], setup.system, setup.state.y, 0.0, 0.05, 0.01, compiled=True)
    st_.advance(5)
    assert setup.system.evaluations == 4 * 5


DIVERGING = """
duration: 1.0
h: 0.5
solver: euler
particles:
  - {position: [1.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [0.0, 1.0], velocity: [0.0, 0.0], mass: 1.0}
forces:
  - {type: anchor, particles: [1], point: [0.0, 0.0], k: 1.0e300}
"""


@pytest.mark.parametrize("name", ["euler", "rk4", "verlet"])
def test_failure_semantics_match_numpy(name):
    setup = load(DIVERGING, text=True)
    y0 = setup.state.y
    fast, ref, s_fast, s_ref = pair(name, lambda: load(DIVERGING, text=True).system, y0, 10.0, 0.5)
    with np.errstate(over="ignore", invalid="ignore"):
        fast.advance(20)
        ref.advance(20)
    assert ref.failure is not None and fast.failure is not None
    assert fast.failure == ref.failure
    assert fast.failure.particles == [1]
    assert (fast.steps, fast.t) == (ref.steps, ref.t)
    np.testing.assert_array_equal(fast.y, ref.y)  # the last finite state is kept
    assert np.isfinite(fast.y).all()
    assert s_fast.evaluations == s_ref.evaluations
    steps = fast.steps
    fast.advance(5)  # a failed stepper stays where it is
    assert fast.steps == steps


@pytest.mark.parametrize("name", ["euler", "rk4"])
def test_field_kernel_failure_semantics_match_numpy(name):
    """Drag so strong that explicit steps overflow: same failing step, particles, kept state."""
    n = FIELD_BLOCK + 11
    m = np.ones(n)
    y0 = np.zeros((2, 2, n))
    y0[1, 0, 5] = 1.0  # only particle 5 moves, so only it diverges

    def make():
        return System([UniformGravity(np.zeros(2), m), LinearDrag(1e200)], m, 2)

    fast, ref, s_fast, s_ref = pair(name, make, y0, 10.0, 1.0)
    assert fast.field
    with np.errstate(over="ignore", invalid="ignore"):
        fast.advance(10)
        ref.advance(10)
    assert fast.failure is not None and fast.failure == ref.failure
    assert fast.failure.particles == [5]
    np.testing.assert_array_equal(fast.y, ref.y)
    assert s_fast.evaluations == s_ref.evaluations


def test_single_step_api_matches_numpy():
    rng = np.random.default_rng(2)
    system = random_system(rng, 2, 5, ["gravity", "spring", "drag"])
    y = random_state(rng, 2, 5)
    fast = stepper(SOLVERS["rk4"], system, y, 0.0, 1.0, 0.1, compiled=True)
    ref = stepper(SOLVERS["rk4"], system, y, 0.0, 1.0, 0.1, compiled=False)
    a, b = np.empty_like(y), np.empty_like(y)
    y_copy = y.copy()
    fast._step(y, a, 0.0, 0.05)
    ref._step(y, b, 0.0, 0.05)
    np.testing.assert_array_equal(y, y_copy)
    assert_round_off(a, b)


def dense_tableau(stages: int) -> ButcherTableau:
    """A consistent explicit tableau with every coefficient nonzero (more than four terms per
    stage: the loops' multi-sweep paths). Not of any particular order: only agreement counts."""
    rng = np.random.default_rng(stages)
    a = [[Fraction(int(rng.integers(1, 9)), 16) for _ in range(i)] for i in range(stages)]
    c = [sum(row, Fraction(0)) for row in a]
    b = [Fraction(int(rng.integers(1, 9)), 16) for _ in range(stages)]
    return ButcherTableau.from_rows("dense", 1, a, b, c, check=False)


@pytest.mark.parametrize("kinds", [["gravity", "drag", "anchor_field"], ["spring", "gravity"]])
def test_dense_tableau_compiled_matches_numpy(kinds):
    tab = dense_tableau(7)
    n = 2 * FIELD_BLOCK + 5 if "drag" in kinds else 6
    rng = np.random.default_rng(4)
    y0 = random_state(rng, 3, n)

    def make():
        r = np.random.default_rng(9)
        m = r.uniform(0.5, 2.0, n)
        if "spring" in kinds:
            return random_system(r, 3, n, ["spring", "gravity"])
        return System(
            [
                UniformGravity(r.normal(size=3), m),
                LinearDrag(0.3),
                Anchor(None, r.normal(size=3), 2.0, 0.1, 0.0),
            ],
            m,
            3,
        )

    s_fast, s_ref = make(), make()
    fast = stepper(tableau_info(tab), s_fast, y0, 0.0, 0.05, 0.01, compiled=True)
    ref = stepper(tableau_info(tab), s_ref, y0, 0.0, 0.05, 0.01, compiled=False)
    assert isinstance(fast, CompiledRKStepper) and fast.field == ("drag" in kinds)
    fast.advance(5)
    ref.advance(5)
    assert_round_off(fast.y, ref.y)
    assert s_fast.evaluations == s_ref.evaluations == 7 * 5
    assert fast.dissipated == pytest.approx(ref.dissipated, rel=1e-10, abs=1e-300)


@pytest.mark.parametrize("tab", [SOLVERS["rk4"].method["tableau"], dense_tableau(6)])
def test_generic_field_kernel_when_no_cache_folder_is_writable(tab, tmp_path, monkeypatch):
    """Without a writable cache folder the generated kernel cannot be stored: the generic fused
    kernel runs instead, and agrees with numpy as well."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("PARTICLESIM_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setattr("particlesim.fast.fieldgen._LOADED", {})
    n = 2 * FIELD_BLOCK + 3
    rng = np.random.default_rng(8)
    y0 = random_state(rng, 3, n)

    def make():
        r = np.random.default_rng(1)
        m = r.uniform(0.5, 2.0, n)
        return System([UniformGravity(r.normal(size=3), m), LinearDrag(0.2)], m, 3)

    s_fast, s_ref = make(), make()
    fast = stepper(tableau_info(tab), s_fast, y0, 0.0, 0.03, 0.01, compiled=True)
    ref = stepper(tableau_info(tab), s_ref, y0, 0.0, 0.03, 0.01, compiled=False)
    assert isinstance(fast, CompiledRKStepper) and fast.field and fast.generated is None
    fast.advance(3)
    ref.advance(3)
    assert_round_off(fast.y, ref.y)
    assert fast.dissipated == pytest.approx(ref.dissipated, rel=1e-10)


# -- when the fast path is (not) taken ------------------------------------------------------------
class ScaledDrag(LinearDrag):
    """A subclass: a kernel keyed by exact class must not claim it."""


def test_unknown_forces_and_extra_parameters_fall_back_to_numpy():
    m = np.ones(2)
    assert supported(LinearDrag(0.1))
    assert not supported(ScaledDrag(0.1))
    selective = UniformGravity(np.array([0.0, -1.0]), m)
    selective.particles = np.array([0])  # a parameter the kernel does not know
    assert not supported(selective)
    for forces in ([ScaledDrag(0.1)], [LinearDrag(0.1), selective]):
        system = System(forces, m, 2)
        assert force_program(system) is None
        st_, impl = make_stepper(
            SOLVERS["rk4"], system, np.zeros((2, 2, 2)), 0.0, 1.0, 0.1, engine=Engine.COMPILED
        )
        assert isinstance(st_, ExplicitRKStepper) and impl.engine is Engine.NUMPY
        assert "has no compiled kernel" in (impl.note or "")


class Recorder:
    def apply(self, y_old, y_new, t, h):
        pass


def test_post_step_effects_and_options_fall_back_to_numpy():
    m = np.ones(1)
    system = System([LinearDrag(0.1)], m, 1, post_step=[Recorder()])
    assert force_program(system) is None
    plain = System([LinearDrag(0.1)], m, 1)
    y = np.zeros((2, 1, 1))
    assert isinstance(
        stepper(SOLVERS["rk4"], plain, y, 0.0, 1.0, 0.1, compiled=True), CompiledRKStepper
    )
    st_ = stepper(SOLVERS["rk4"], plain, y, 0.0, 1.0, 0.1, compiled=True, compensated=True)
    assert isinstance(st_, ExplicitRKStepper)


def test_environment_chooses_the_engine_never_the_run_length(monkeypatch):
    """PARTICLESIM_ENGINE picks the engine; the choice does not depend on the run's length
    (the old automatic switch kept short runs on numpy: a 10-step and a 10^6-step run)."""
    m = np.ones(1)
    system = System([LinearDrag(0.1)], m, 1)
    y = np.zeros((2, 1, 1))
    rk4 = SOLVERS["rk4"]
    for env, engine in (
        ("numpy", Engine.NUMPY),
        ("compiled", Engine.COMPILED),
        (None, Engine.COMPILED),
    ):
        if env is None:
            monkeypatch.delenv("PARTICLESIM_ENGINE", raising=False)
        else:
            monkeypatch.setenv("PARTICLESIM_ENGINE", env)
        for t_end in (0.01, 1e3):
            st_, impl = make_stepper(rk4, system, y, 0.0, t_end, 1e-3)
            assert impl.engine is engine and impl.note is None
            want = CompiledRKStepper if engine is Engine.COMPILED else ExplicitRKStepper
            assert type(st_) is want
    monkeypatch.setenv("PARTICLESIM_ENGINE", "numba")
    with pytest.raises(ValueError, match="PARTICLESIM_ENGINE: unknown engine 'numba'"):
        make_stepper(rk4, system, y, 0.0, 1.0, 1e-3)


@pytest.mark.parametrize(
    "scene",
    ["projectile", "projectile_drag", "harmonic", "spring_pendulum", "kepler", "chain", "cluster"],
)
def test_every_bundled_scene_has_kernels(scene):
    """A canary: if a force class gains a parameter, its kernel stops claiming it (safely) and
    this test says which scene lost its fast path."""
    setup = load(f"configs/{scene}.yaml")
    assert force_program(setup.system) is not None, [
        type(f).__name__ for f in setup.system.forces if not supported(f)
    ]


def test_cli_and_build_do_not_import_numba():
    """`particlesim --help` stays fast: numba loads only when a compiled stepper is made."""
    import subprocess
    import sys

    code = (
        "import sys, particlesim.cli.app, particlesim.build\n"
        "from particlesim.build import load\n"
        "load('configs/projectile.yaml')\n"
        "print('numba' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("scene", ["chain", "cluster", "projectile_drag"])
def test_cli_run_compiled_and_numpy_write_the_same_trajectory(scene, tmp_path):
    """End to end through `particlesim run`: --engine compiled and numpy give the same frames, the
    same evaluation count and the same energy bookkeeping (to round-off), and the compiled run's
    kernel loading is counted in setup_time_s."""
    import json
    import os
    import subprocess
    import sys

    from particlesim.output.h5md import read_trajectory

    runs = {}
    for flag in ("compiled", "numpy"):
        out = tmp_path / flag
        cmd = [sys.executable, "-m", "particlesim", "run", str(ROOT / "configs" / f"{scene}.yaml")]
        cmd += ["--duration", "0.2", "--no-plots", "--json", "--out", str(out), "--engine", flag]
        env = {k: v for k, v in os.environ.items() if k != "PARTICLESIM_ENGINE"}
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        runs[flag] = (
            json.loads(done.stdout.splitlines()[-1]),
            read_trajectory(out / "trajectory.h5"),
        )
    (fast, tf), (ref, tr) = runs["compiled"], runs["numpy"]
    assert (fast["engine"], ref["engine"]) == ("compiled", "numpy")
    assert fast["steps"] == ref["steps"] and fast["force_evaluations"] == ref["force_evaluations"]
    np.testing.assert_array_equal(tf["step"], tr["step"])
    for key in ("position", "velocity"):
        assert_round_off(tf[key], tr[key])
    assert fast["energy_final"] == pytest.approx(ref["energy_final"], rel=1e-10)
    if "energy_dissipated" in ref:
        assert fast["energy_dissipated"] == pytest.approx(ref["energy_dissipated"], rel=1e-9)
    assert fast["setup_time_s"] > ref["setup_time_s"]  # numba and the cached kernels load here


ADAPTIVE = [name for name, info in SOLVERS.items() if "pair" in info.method]  # embedded pairs


@pytest.mark.parametrize("name", ADAPTIVE)
@pytest.mark.parametrize(
    "kinds,rtol", [(["nbody"], 1e-9), (["gravity", "drag", "spring", "anchor_some"], 1e-7)]
)
def test_compiled_adaptive_matches_numpy(name, kinds, rtol):
    """Each embedded pair (rk45; dop853 with its combined estimator) with the compiled
    controller: the same accepted and rejected steps and evaluations as the numpy stepper.
    The error estimate is a difference of nearly equal stage sums, so its round-off is amplified by 1/rtol (the first step's norms differ by ~1e-9 relative at rtol
    1e-9, in the numpy stepper too when its sums are reordered); step sizes and states therefore
    agree to that amplified round-off, and at the end (same t) to well within the tolerance."""
    from particlesim.fast.steppers import CompiledAdaptiveStepper
    from particlesim.solvers.adaptive import AdaptiveRKStepper, CombinedEstimateStepper

    n, d = 6, 2
    rng = np.random.default_rng(21)
    y0 = 0.3 * random_state(rng, d, n)
    y0[0] += 2 * np.arange(n)

    def make():
        return random_system(np.random.default_rng(5), d, n, kinds)

    s_fast, s_ref = make(), make()
    opts = {"rtol": rtol, "atol": rtol * 1e-2}
    # a few dozen steps at least: the 8th-order pair crosses the n-body case in 8 steps of 2 s
    T = 8.0 if SOLVERS[name].order > 5 and kinds == ["nbody"] else 2.0
    fast = stepper(SOLVERS[name], s_fast, y0, 0.0, T, 0.1, compiled=True, **opts)
    ref = stepper(SOLVERS[name], s_ref, y0, 0.0, T, 0.1, compiled=False, **opts)
    numpy_class = CombinedEstimateStepper if name == "dop853" else AdaptiveRKStepper
    assert isinstance(fast, CompiledAdaptiveStepper) and type(ref) is numpy_class
    for chunk in (1, 7, 10**6):
        fast.advance(chunk)
        ref.advance(chunk)
        assert fast.stats == ref.stats and fast.steps == ref.steps
        assert s_fast.evaluations == s_ref.evaluations
        assert fast.t == pytest.approx(ref.t, rel=1e-5)
    assert fast.done and ref.done and fast.t == ref.t == T and fast.stats["accepted"] > 10
    scale = float(np.max(np.abs(ref.y)))
    np.testing.assert_allclose(fast.y, ref.y, rtol=0, atol=10 * rtol * scale)
    assert fast.dissipated == pytest.approx(ref.dissipated, rel=10 * rtol, abs=1e-300)


@pytest.mark.parametrize("name", ADAPTIVE)
def test_compiled_adaptive_failure_matches_numpy(name):
    """A head-on collision without softening: both stop below min_step, at the same step and
    time, naming the same particles."""
    text = """
duration: 5.0
h: 0.01
solver: rk45
particles:
  - {position: [-1.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
  - {position: [1.0, 0.0], velocity: [0.0, 0.0], mass: 1.0}
forces:
  - {type: nbody, G: 1.0}
"""
    runs = []
    for fast in (True, False):
        setup = load(text, text=True)
        st = stepper(
            SOLVERS[name],
            setup.system,
            setup.state.y,
            0.0,
            5.0,
            0.01,
            compiled=fast,
            rtol=1e-8,
            atol=1e-10,
            min_step=None,
            max_step=None,
        )
        with np.errstate(all="ignore"):
            st.advance(10**6)
        runs.append(st)
    fast, ref = runs
    assert ref.failure is not None and fast.failure is not None
    assert fast.failure.step == ref.failure.step and fast.stats == ref.stats
    assert fast.failure.particles == ref.failure.particles
    assert fast.failure.t == pytest.approx(ref.failure.t, rel=1e-12)
