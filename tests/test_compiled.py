"""The compiled engine (generated kernels) agrees with the numpy reference, walking the registries.

* Forces: for every registered force (random parameters and selections, 1-3 dimensions, random
  states), the generated kernel's F/m, non-conservative power, kinetic and potential energy
  equal the numpy force's to round-off, alone and in random combinations; a parameter
  perturbed by 1e-9 fails the comparison (the tolerance sees a wrong kernel); F = -grad U of the
  compiled potential wherever the force has one.
* Steppers: every registered explicit, splitting and adaptive solver, compiled and numpy, from
  the same random state, agree step for step (state, time, evaluations, dissipated energy,
  energies) and fail identically (step, time, particles, last finite state kept); compensated
  runs agree too; results are bit-identical for 1 and 2 threads.
* Post-step hook, cache keys (an edited law source gives a new kernel) and the read-only cache.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particlesim.build import load
from particlesim.fast import generate as gen
from particlesim.fast import lines as gen_lines
from particlesim.fast.compiled import Kernels, compiled_stepper
from particlesim.forces import FORCE_PARAMS, BuildContext
from particlesim.laws import PostLaw
from particlesim.solvers import SOLVERS
from particlesim.system import System

RTOL = 1e-12  # relative to the largest entry: summation-order differences only


def _selection(s: np.random.Generator, n: int) -> list[int] | str:
    pick = s.integers(1, 3)
    if pick == 1:
        size = int(s.integers(1, n))  # never all of them (that is no selection)
        return sorted(int(i) for i in s.choice(n, size=size, replace=False))
    return "some"


def _vec(rng: np.random.Generator, d: int, scale: float = 1.0) -> list[float]:
    return [float(c) for c in rng.normal(scale=scale, size=d)]


def _maybe(r: np.random.Generator, s: np.random.Generator, low: float, high: float) -> float:
    """0 or a random value in [low, high): whether it is 0 is structure (s), the value is r's."""
    return 0.0 if s.random() < 0.5 else float(r.uniform(low, high))


# One random scene entry per registered force kind (a new force must add its maker here). ``r``
# draws the values, ``s`` the structure: every discrete choice (selections, spring pairs, a
# coefficient that is zero or not) decides which code the generated kernel holds, so a test
# that fixes ``s`` and varies ``r`` compiles one kernel and checks it on many values.
MAKERS = {
    "gravity": lambda r, s, d, n: {"g": _vec(r, d, 5.0), "particles": _selection(s, n)},
    "drag": lambda r, s, d, n: {"k": float(r.uniform(0, 1)), "particles": _selection(s, n)},
    "quadratic_drag": lambda r, s, d, n: {
        "c": float(r.uniform(0, 1)),
        "particles": _selection(s, n),
    },
    "wind": lambda r, s, d, n: {
        "velocity": _vec(r, d),
        "k": float(r.uniform(0, 1)),
        "c": _maybe(r, s, 0.1, 1),
        "particles": _selection(s, n),
    },
    "vortex": lambda r, s, d, n: {
        "center": _vec(r, d),
        "strength": float(r.normal()),
        "core": float(r.uniform(0.1, 1)),
        "falloff": float(s.choice([0.0, 1.0, 2.0])) + float(r.uniform(0, 1)) * s.integers(0, 2),
        **({"axis": _vec(r, 3)} if d == 3 else {}),
        "particles": _selection(s, n),
    },
    "anchor": lambda r, s, d, n: {
        "point": _vec(r, d),
        "k": float(r.uniform(1, 10)),
        "damping": _maybe(r, s, 0, 1),
        "rest_length": _maybe(r, s, 0.1, 1),
        "particles": _selection(s, n),
    },
    "spring": lambda r, s, d, n: {
        "pairs": [[int(i), int((i + s.integers(1, n)) % n)] for i in s.integers(0, n, n)],
        "k": float(r.uniform(1, 50)),
        "damping": _maybe(r, s, 0, 1),
        "rest_length": float(r.uniform(0, 1)),
    },
    "nbody": lambda r, s, d, n: {
        "G": float(r.uniform(0.5, 2)),
        "softening": float(r.uniform(0, 0.1)),
        "particles": _selection(s, n),
        "sources": _selection(s, n),
    },
    "coulomb": lambda r, s, d, n: {
        "k": float(r.uniform(0.5, 2)),
        "softening": float(r.uniform(0, 0.1)),
        "particles": _selection(s, n),
    },
}


def test_every_registered_force_has_a_maker_and_a_law():
    assert set(MAKERS) == set(FORCE_PARAMS)


def build_system(
    rng: np.random.Generator,
    d: int,
    n: int,
    kinds: list[str],
    everyone: bool = False,
    selected: bool = False,
    structure: np.random.Generator | None = None,
) -> System:
    """A system of the given force kinds with random parameters (``everyone``: no
    selections, every particle feels and exerts every force). ``structure`` draws the discrete
    choices (default: ``rng`` draws everything)."""
    s = rng if structure is None else structure
    m = rng.uniform(0.5, 2.0, n)
    q = s.choice([-1.0, 0.0, 1.0, 2.5], size=n) * rng.uniform(0.5, 1.5, n)
    q[0] = 0.0  # some particle neutral: coulomb always has a selection of receivers
    x0 = rng.normal(size=(d, n))
    some = np.sort(s.choice(n, size=max(1, n // 2), replace=False))
    ctx = BuildContext(n=n, d=d, m=m, x0=x0, v0=x0 * 0, q=q, groups={"some": some})
    forces = []
    for kind in kinds:
        if kind == "vortex" and d == 1:
            continue
        spec = {"type": kind, **MAKERS[kind](rng, s, d, n)}
        if everyone or not selected:
            spec = {key: val for key, val in spec.items() if key not in ("particles", "sources")}
        forces.append(FORCE_PARAMS[kind].model_validate(spec).build(ctx))
    return System(forces, m, d)


def compiled_eval(system: System, y: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """(F/m (d, n), power, kinetic, potential) from the generated kernels."""
    k = Kernels(system, 1, None)
    out = np.empty_like(y[0])
    power = k.module.accel(y[0], y[1], system.m, system.inv_m, k.prm, out)
    kin, pot = k.energies(y)
    return out, float(power), kin, pot


def reference_eval(system: System, y: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    out = np.empty_like(y[0])
    system.power = 0.0
    system.accelerate(y[0], y[1], out)
    return out, system.power, system.kinetic_energy(y), system.potential_energy(y)


def assert_close(got: float | np.ndarray, want: float | np.ndarray, scale: float) -> None:
    np.testing.assert_allclose(got, want, rtol=0, atol=RTOL * max(scale, 1e-300))


def check_system(system: System, y: np.ndarray) -> None:
    a, p, kin, pot = compiled_eval(system, y)
    ra, rp, rkin, rpot = reference_eval(system, y)
    assert_close(a, ra, float(np.max(np.abs(ra), initial=0.0)))
    # powers and potentials are sums of terms of either sign: compare against their sizes
    terms = np.abs(ra * y[1] * system.m).sum() + abs(rp)
    assert_close(p, rp, float(terms))
    assert_close(kin, rkin, rkin)
    assert_close(pot, rpot, float(abs(rpot) + np.abs(a * y[0] * system.m).sum() + 1.0))


ALL = sorted(FORCE_PARAMS)
CONSERVATIVE = ["anchor", "coulomb", "gravity", "nbody", "spring"]  # forces with a potential


# (d, selections, structure seed, n): each one generated kernel, checked on many random values
STRUCTURE_CASES = [(1, False, 0, 9), (2, True, 1, 17), (3, True, 2, 30)]


@pytest.mark.parametrize(("d", "selected", "structure", "n"), STRUCTURE_CASES)
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_every_force_compiled_equals_reference(d, selected, structure, n, seed):
    """Every registered force together in one scene (parameters and states random, the
    structure — selections, spring pairs, which coefficients are zero — fixed per case, so
    that each case compiles one kernel); a wrong parameter of any of them fails this
    comparison (test_a_wrong_parameter_fails_the_comparison)."""
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(2, d, n))
    system = build_system(
        rng, d, n, ALL, everyone=not selected, selected=selected,
        structure=np.random.default_rng(structure),
    )  # fmt: skip
    check_system(system, y)


def all_pairs_system(kind: str, d: int, n: int, seed: int) -> System:
    """One all-pairs law (nbody, or coulomb with every particle charged) among n particles:
    from SYMMETRIC_MIN_N particles the kernel visits each unordered pair once."""
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.5, 2.0, n)
    q = rng.choice([-1.0, 1.0], size=n) * rng.uniform(0.5, 1.5, n)
    x0 = rng.normal(size=(d, n))
    ctx = BuildContext(n=n, d=d, m=m, x0=x0, v0=x0 * 0, q=q, groups={})
    spec = {"type": kind, "softening": float(rng.uniform(0.01, 0.1))}
    return System([FORCE_PARAMS[kind].model_validate(spec).build(ctx)], m, d)


@pytest.mark.parametrize("n", [gen_lines.SYMMETRIC_MIN_N, 300])
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("kind", ["nbody", "coulomb"])
def test_symmetric_pair_pass_equals_reference(kind, d, n):
    """Each pair visited once, its reaction added to the source (Newton's third law), in
    blocks of rows (two at n = 300) summed in block order: forces, potential energy."""
    system = all_pairs_system(kind, d, n, seed=n + d)
    k = Kernels(system, 1, None)
    assert any("pair_sym_row" in b for b in k.plan.bindings), "all pairs: the symmetric pass"
    rng = np.random.default_rng(7)
    for _ in range(3):
        check_system(system, rng.normal(size=(2, d, n)))


def test_symmetric_pair_pass_is_bit_identical_for_any_thread_count():
    """Several row blocks (fixed by n, not by the thread count), the threaded variant."""
    import particlesim.fast.compiled as compiled

    n = 600
    assert len(gen_lines.symmetric_bounds(n)) - 1 > 2
    assert n * n >= compiled.PARALLEL_PAIRS
    system = all_pairs_system("nbody", 3, n, seed=1)
    y0 = np.random.default_rng(3).normal(size=(2, 3, n))
    runs = []
    for threads in (1, 2):
        st_ = compiled_stepper(SOLVERS["rk4"], system, y0, 0.0, 0.1, 0.01, {}, threads=threads)
        st_.advance(10)
        runs.append(st_.y.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("n", [5, 40, 301])
def test_symmetric_bounds_share_the_pairs_evenly(n):
    b = gen_lines.symmetric_bounds(n)
    assert b[0] == 0 and b[-1] == n and np.all(np.diff(b) > 0)
    rows = n - 1 - np.arange(n)  # pairs (i, j > i) of row i
    pairs = np.array([rows[lo:hi].sum() for lo, hi in zip(b[:-1], b[1:], strict=True)])
    assert pairs.sum() == n * (n - 1) // 2
    assert pairs.max() - pairs.min() <= 2 * n  # each cut within one row of an equal share


@pytest.mark.parametrize("kind", ["gravity", "quadratic_drag", "vortex", "anchor", "nbody", "wind"])
def test_a_wrong_parameter_fails_the_comparison(kind):
    rng = np.random.default_rng(3)
    system = build_system(rng, 3, 6, ALL, selected=True)  # the kernel of the registry test
    y = rng.normal(size=(2, 3, 6))
    a, *_ = compiled_eval(system, y)
    force = next(f for f in system.forces if f.kind == kind)
    if kind == "gravity":
        force.mg = force.mg * (1 + 1e-9)  # type: ignore[attr-defined]
    elif kind == "nbody":
        force.kernel.c *= 1 + 1e-9  # type: ignore[attr-defined]
    else:
        name = {"quadratic_drag": "c", "vortex": "strength", "anchor": "k", "wind": "k"}[kind]
        setattr(force, name, getattr(force, name) * (1 + 1e-9))
    ra, *_ = reference_eval(system, y)
    with pytest.raises(AssertionError):
        assert_close(a, ra, float(np.max(np.abs(ra))))


@pytest.mark.parametrize("d", [2, 3])
def test_compiled_force_is_minus_gradient_of_compiled_potential(d):
    rng = np.random.default_rng(11 + d)
    n = 5
    system = build_system(rng, d, n, CONSERVATIVE, everyone=True)
    y = rng.normal(size=(2, d, n))
    y[1] = 0.0  # no velocity: damping terms vanish, F is the conservative force
    k = Kernels(system, 1, None)
    acc = np.empty_like(y[0])
    k.module.accel(y[0], y[1], system.m, system.inv_m, k.prm, acc)
    force = acc * system.m
    eps = 1e-6
    grad = np.zeros_like(y[0])
    for c in range(d):
        for i in range(n):
            yp, ym = y.copy(), y.copy()
            yp[0, c, i] += eps
            ym[0, c, i] -= eps
            grad[c, i] = (k.energies(yp)[1] - k.energies(ym)[1]) / (2 * eps)
    scale = float(np.max(np.abs(force))) + 1.0
    np.testing.assert_allclose(-grad, force, rtol=0, atol=1e-6 * scale)


# -- steppers --------------------------------------------------------------------------------
COMPILED_SOLVERS = [  # the methods given as data (ias15 has its own loop: tests/test_gauss_radau.py)
    name
    for name, info in SOLVERS.items()
    if any(key in (info.method or {}) for key in ("tableau", "ops", "pair"))
]


def stepper_pair(name, make_system, y0, t_end, h, **options):
    info = SOLVERS[name]
    s_c, s_r = make_system(), make_system()
    c = compiled_stepper(info, s_c, y0, 0.0, t_end, h, options, threads=1)
    r = info.make(s_r, y0, 0.0, t_end, h, **options)
    return c, r, s_c, s_r


def assert_state(got: np.ndarray, want: np.ndarray) -> None:
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-11 * float(np.max(np.abs(want))))


# one fixed structure per solver family (so each family compiles once), random values
FAMILY_KINDS = {
    "explicit": ["gravity", "drag", "spring", "nbody", "anchor"],
    "adaptive": ["gravity", "drag", "spring", "nbody", "anchor"],
    "symplectic": ["gravity", "nbody", "spring", "vortex"],
}


@pytest.mark.parametrize(
    ("name", "local"),
    [(name, False) for name in COMPILED_SOLVERS]
    + [("rk4", True), ("midpoint", True), ("verlet", True)],  # the fused pass; a point scene
)
@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_compiled_steppers_equal_numpy(name, local, seed):
    """Coupled scenes (stage arrays) and point-law scenes (the fused pass for tableaux); the
    structure (selections, pairs) fixed per family, the values random."""
    info = SOLVERS[name]
    n = 9
    if local:
        kinds = ["gravity", "vortex", "anchor"]
        if not info.requires_velocity_independent:
            kinds += ["quadratic_drag", "wind"]
    else:
        kinds = FAMILY_KINDS[info.family]
    d = 2
    rng = np.random.default_rng(seed)
    state = rng.bit_generator.state

    def make() -> System:
        r = np.random.default_rng()
        r.bit_generator.state = state
        system = build_system(r, d, n, kinds, selected=True, structure=np.random.default_rng(5))
        if info.requires_velocity_independent:
            for f in system.forces:  # undamped, for the splitting methods
                if f.kind in ("spring", "anchor"):
                    f.c = f.c * 0.0  # type: ignore[attr-defined]
                    f.velocity_dependent = False  # type: ignore[misc]
        return system

    y0 = 0.3 * rng.normal(size=(2, d, n))
    y0[0] += 2.0 * np.arange(n)[None, :] / n  # keep pair distances away from zero
    c, r, s_c, s_r = stepper_pair(name, make, y0, 0.05, 0.004)
    # An adaptive pair's error estimate is a difference of nearly equal stages, so the round-off
    # of two summation orders in the forces (about 1e-16 of a stage) reaches the estimate, and so
    # the next step size, at about 1e-16 * |k| / |err| (up to ~1e-8 here): the step sequences
    # agree in count, and in t and state to 1e-6. A wrong coefficient or controller formula
    # changes a step by O(h) = 4e-3 and the count of steps.
    rel = 1e-6 if info.family == "adaptive" else 1e-11
    with np.errstate(all="ignore"):
        for chunk in (1, 3, 100):
            c.advance(chunk)
            r.advance(chunk)
            assert c.steps == r.steps
            if info.family == "adaptive":
                assert c.t == pytest.approx(r.t, rel=rel, abs=1e-300)
            else:
                assert c.t == r.t
            assert (c.failure is None) == (r.failure is None)
            if r.failure is not None:
                break
            np.testing.assert_allclose(c.y, r.y, rtol=0, atol=rel * float(np.max(np.abs(r.y))))
            assert s_c.evaluations == s_r.evaluations
            scale = abs(r.dissipated) + float(np.sum(s_r.m * r.y[1] ** 2)) + 1e-300
            assert abs(c.dissipated - r.dissipated) <= max(1e-10, rel) * scale
    kin, pot = c.energies()  # the compiled energies of the compiled state
    assert kin == pytest.approx(s_r.kinetic_energy(c.y), rel=1e-10, abs=1e-12)
    assert pot == pytest.approx(s_r.potential_energy(c.y), rel=1e-9, abs=1e-9)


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


@pytest.mark.parametrize("name", ["rk4", "verlet"])
def test_failure_contract_matches_numpy(name):
    setup = load(DIVERGING, text=True)
    c, r, s_c, s_r = stepper_pair(
        name, lambda: load(DIVERGING, text=True).system, setup.state.y, 10.0, 0.5
    )
    with np.errstate(all="ignore"):
        c.advance(20)
        r.advance(20)
    assert r.failure is not None and c.failure == r.failure
    assert c.failure.particles == [1]
    assert (c.steps, c.t) == (r.steps, r.t)
    np.testing.assert_array_equal(c.y, r.y)  # the last finite state is kept
    assert s_c.evaluations == s_r.evaluations
    steps = c.steps
    c.advance(5)
    assert c.steps == steps


@pytest.mark.parametrize("name", ["rk4", "verlet"])
def test_compensated_runs_agree(name):
    rng = np.random.default_rng(5)
    y0 = rng.normal(size=(2, 2, 4))

    def make() -> System:
        return build_system(np.random.default_rng(9), 2, 4, ["anchor", "gravity"])

    c, r, *_ = stepper_pair(name, make, y0, 0.5, 1e-3, compensated=True)
    c.advance(10**6)
    r.advance(10**6)
    assert c.steps == r.steps == 500
    assert_state(c.y, r.y)


def test_results_are_bit_identical_for_any_thread_count(monkeypatch):
    import particlesim.fast.compiled as compiled

    monkeypatch.setattr(compiled, "PARALLEL_POINTS", 0)  # the threaded variant at this size
    rng = np.random.default_rng(2)
    n = 3 * gen.BLOCK + 5
    y0 = rng.normal(size=(2, 2, n))
    runs = []
    for threads in (1, 2):
        system = build_system(np.random.default_rng(4), 2, n, ["gravity", "quadratic_drag"])
        st_ = compiled_stepper(SOLVERS["rk4"], system, y0, 0.0, 0.1, 0.01, {}, threads=threads)
        st_.advance(10)
        runs.append((st_.y.copy(), st_.dissipated))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


# -- the post-step hook ------------------------------------------------------------------------
def floor_candidate(a0, a1, a2, b0, b1, b2, level):  # type: ignore[no-untyped-def]
    return b1 < level


def floor_respond(  # type: ignore[no-untyped-def]
    x00, x01, x02, v00, v01, v02, x10, x11, x12, v10, v11, v12, h, m, level
):
    """Mirror the end point in the floor y = level, reverse the normal velocity."""
    return x10, 2 * level - x11, x12, v10, -v11, v12, 1, 0.0


class Floor:
    """A test post-step effect with a compiled law and a numpy apply (the reference)."""

    kind = "floor"

    def __init__(self, level: float) -> None:
        self.level = level
        self.collisions = 0
        self.dissipated = 0.0

    def apply(self, y_old, y_new, t, h):  # type: ignore[no-untyped-def]
        hit = y_new[0, 1] < self.level
        if not hit.any():
            return False
        y_new[0, 1, hit] = 2 * self.level - y_new[0, 1, hit]
        y_new[1, 1, hit] *= -1
        self.collisions += int(hit.sum())
        return True

    def law(self) -> PostLaw:
        return PostLaw(floor_candidate, floor_respond, (self.level,))


@pytest.mark.parametrize("name", ["verlet", "rk45"])
def test_post_step_hook_matches_the_reference(name):
    rng = np.random.default_rng(8)
    n = 7
    y0 = rng.normal(size=(2, 2, n))
    y0[0, 1] = np.abs(y0[0, 1]) + 0.1

    def make() -> System:
        m = np.ones(n)
        g = FORCE_PARAMS["gravity"].model_validate({"type": "gravity", "g": [0.0, -9.81]})
        ctx = BuildContext(n=n, d=2, m=m, x0=y0[0], v0=y0[1])
        return System([g.build(ctx)], m, 2, post_step=[Floor(0.0)])

    c, r, s_c, s_r = stepper_pair(name, make, y0, 1.0, 0.01)
    c.advance(10**6)
    r.advance(10**6)
    assert c.steps == r.steps
    assert_state(c.y, r.y)
    assert s_c.post_step[0].collisions == s_r.post_step[0].collisions > 0


# -- cache -------------------------------------------------------------------------------------
def test_editing_a_law_source_changes_the_kernel_key(tmp_path, monkeypatch):
    import importlib
    import sys

    mod = tmp_path / "my_law_module.py"
    mod.write_text("def f(x):\n    return x + 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    first = gen.source_key("text", [importlib.import_module("my_law_module").f])
    mod.write_text("def f(x):\n    return x + 2.0\n")
    sys.modules.pop("my_law_module")
    second = gen.source_key("text", [importlib.import_module("my_law_module").f])
    assert first != second
    assert gen.source_key("text", [importlib.import_module("my_law_module").f]) == second


def test_every_generator_file_is_in_the_kernel_key(monkeypatch):
    """The generated text is written by several files of fast/: each one that
    particlesim.fast.generate reaches by its imports (and the loop templates) is hashed into the
    key, so editing any of them compiles afresh instead of loading a stale kernel."""
    import ast
    from pathlib import Path

    from particlesim.fast import kernel_cache

    folder = Path(kernel_cache.__file__).parent
    reached: set[str] = set()
    todo = ["generate.py"]
    while todo:
        name = todo.pop()
        if name in reached:
            continue
        reached.add(name)
        for node in ast.walk(ast.parse((folder / name).read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                "particlesim.fast."
            ):
                todo.append(node.module.rpartition(".")[2] + ".py")
    reached.discard("cache.py")  # where the cache folder is, not what the kernels are
    assert reached | {"loops.py"} <= set(kernel_cache.GENERATOR_FILES)

    real = kernel_cache.file_bytes
    base = kernel_cache.source_key("text", [])
    for name in kernel_cache.GENERATOR_FILES:
        edited = str(folder / name)
        monkeypatch.setattr(
            kernel_cache, "file_bytes", lambda p, e=edited: real(p) + (b"#" if p == e else b"")
        )
        assert kernel_cache.source_key("text", []) != base, name
    monkeypatch.setattr(kernel_cache, "file_bytes", real)
    assert kernel_cache.source_key("text", []) == base


def test_unwritable_cache_falls_back_to_a_temporary_folder(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("")  # a file where the folder should be: cannot be created
    monkeypatch.setenv("PARTICLESIM_CACHE_DIR", str(blocked))
    folder = gen.cache_dir()
    assert folder.is_dir() and not str(folder).startswith(str(blocked))


def test_a_force_without_a_law_is_unsupported():
    from particlesim.forces.base import Force

    class Odd(Force):
        kind = "odd"

        def accumulate(self, x, v, F):  # type: ignore[no-untyped-def]
            F += 1.0

    system = System([Odd()], np.ones(2), 2)
    with pytest.raises(gen.Unsupported, match="odd"):
        compiled_stepper(SOLVERS["rk4"], system, np.zeros((2, 2, 2)), 0.0, 1.0, 0.1, {})


def test_the_laws_run_as_python():
    """The debugging path: a law is a plain function."""
    from particlesim.forces.quadratic_drag import quadratic_drag_force

    f0, f1, f2, p = quadratic_drag_force(0.0, 0.0, 0.0, 3.0, 4.0, 0.0, 1.0, 0.5)
    assert (f0, f1, f2) == (-7.5, -10.0, -0.0) and p == pytest.approx(-62.5)
    assert math.isclose(p, -0.5 * 5.0**3)


BOX = """
duration: 1.5
h: 2.0e-3
solver: rk4
particles:
  - generate:
      count: 40
      seed: 3
      position: {distribution: ball, center: [0.0, 0.6], radius: 0.3}
      velocity: {distribution: normal, mean: [0.0, 2.0], std: [3.0, 2.0]}
      mass: 0.01
forces:
  - {type: gravity, g: [0.0, -9.81]}
  - {type: quadratic_drag, c: 1.0e-4}
colliders:
  - {type: plane, point: [0.0, 0.0], normal: [0.0, 1.0], restitution: 0.7, friction: 0.2}
  - {type: plane, point: [-1.0, 0.0], normal: [1.0, 0.0], restitution: 0.7, friction: 0.2}
  - {type: plane, point: [1.0, 0.0], normal: [-1.0, 0.0], restitution: 0.7, friction: 0.2}
  - {type: sphere, center: [0.3, 0.4], radius: 0.15, restitution: 0.9, particles: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]}
"""


@pytest.mark.parametrize("name", ["rk4", "rk45"])
def test_colliders_through_the_compiled_steppers(name):
    """The registered colliders' laws in the generated loops: same bounces, counts and
    dissipated energy as the numpy reference (the fused pass for rk4, midpoint)."""
    setup = load(BOX, text=True)
    c, r, s_c, s_r = stepper_pair(
        name, lambda: load(BOX, text=True).system, setup.state.y, 1.5, 2e-3
    )
    for _ in range(5):
        c.advance(150)
        r.advance(150)
        assert (c.steps, c.t) == (r.steps, r.t)
        np.testing.assert_allclose(c.y, r.y, rtol=0, atol=1e-8)
    for ec, er in zip(s_c.post_step, s_r.post_step, strict=True):
        assert ec.collisions == er.collisions
        assert ec.dissipated == pytest.approx(er.dissipated, rel=1e-8, abs=1e-12)
    assert sum(e.collisions for e in s_r.post_step) > 20


# -- through the implementation chooser and the CLI ---------------------------------------------
def test_every_bundled_scene_runs_compiled():
    """Every effect of every bundled scene has a compiled law (no scene falls back)."""
    from particlesim.implementation import Engine, make_stepper
    from tests.conftest import ROOT

    for path in sorted((ROOT / "configs").glob("*.yaml")):
        setup = load(str(path))
        gen.make_plan(setup.system)  # raises Unsupported naming the effect without a law
        if setup.solver.family == "explicit" and setup.system.n <= 64:
            st_, impl = make_stepper(
                setup.solver,
                setup.system,
                setup.state.y,
                0.0,
                1e-3,
                1e-3,
                {},
                engine=Engine.COMPILED,
            )
            assert impl.engine is Engine.COMPILED and impl.note is None, path.name


def dense_tableau(stages: int):  # type: ignore[no-untyped-def]
    """A consistent explicit tableau with every coefficient nonzero (more than four terms per
    stage). Not of any particular order: only agreement counts."""
    from fractions import Fraction

    from particlesim.solvers.tableau import ButcherTableau

    rng = np.random.default_rng(stages)
    a = [[Fraction(int(rng.integers(1, 9)), 16) for _ in range(i)] for i in range(stages)]
    c = [sum(row, Fraction(0)) for row in a]
    b = [Fraction(int(rng.integers(1, 9)), 16) for _ in range(stages)]
    return ButcherTableau.from_rows("dense", 1, a, b, c, check=False)


def test_a_dense_tableau_through_the_fused_pass():
    from dataclasses import replace

    from particlesim.solvers.explicit_rk import rk_factory

    tab = dense_tableau(6)
    info = replace(SOLVERS["rk4"], name="dense", method={"tableau": tab}, make=rk_factory(tab))
    rng = np.random.default_rng(1)
    y0 = rng.normal(size=(2, 2, 5))

    def make() -> System:
        return build_system(np.random.default_rng(2), 2, 5, ["gravity", "quadratic_drag"])

    s_c, s_r = make(), make()
    c = compiled_stepper(info, s_c, y0, 0.0, 0.05, 0.01, {}, threads=1)
    r = info.make(s_r, y0, 0.0, 0.05, 0.01)
    c.advance(10)
    r.advance(10)
    assert c.steps == r.steps == 5 and s_c.evaluations == s_r.evaluations == 30
    assert_state(c.y, r.y)


def test_nbody_coincident_particles_give_nonfinite_like_numpy():
    from particlesim.forces.nbody import NBodyGravity

    m = np.ones(3)
    system = System([NBodyGravity(1.0, 0.0, m)], m, 2)
    y = np.zeros((2, 2, 3))
    y[0, 0] = [0.0, 0.0, 1.0]  # particles 0 and 1 coincide
    with np.errstate(divide="ignore", invalid="ignore"):
        want, *_ = reference_eval(system, y)
        got, *_ = compiled_eval(system, y)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want))


def test_cli_and_build_do_not_import_numba():
    """`particlesim --help` stays fast: numba loads only when a compiled stepper is made."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    code = (
        "import sys, particlesim.cli.app, particlesim.build, particlesim.fast\n"
        "from particlesim.build import load\n"
        "load('configs/projectile.yaml')\n"
        "print('numba' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("scene", ["chain", "fountain", "projectile_drag"])
def test_cli_run_compiled_and_numpy_write_the_same_trajectory(scene, tmp_path):
    """End to end through `particlesim run`: --engine compiled and numpy give the same frames,
    evaluation count and energy bookkeeping (to round-off); kernel loading is set-up time."""
    import json
    import os
    import subprocess
    import sys

    from particlesim.output.h5md import read_trajectory
    from tests.conftest import ROOT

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
        np.testing.assert_allclose(tf[key], tr[key], rtol=0, atol=1e-9 * np.abs(tr[key]).max())
    assert fast["energy_final"] == pytest.approx(ref["energy_final"], rel=1e-9)
    if "energy_dissipated" in ref:
        assert fast["energy_dissipated"] == pytest.approx(ref["energy_dissipated"], rel=1e-8)
    assert fast["setup_time_s"] > ref["setup_time_s"]  # numba and the cached kernels load here
