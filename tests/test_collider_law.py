"""The colliders' law, written once: its Python form and its compiled pass equal the numpy
reference (``Collider.apply``) to round-off on random states, for every registered shape."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import particlesim
from particlesim.colliders import COLLIDER_PARAMS
from particlesim.colliders.base import Collider
from particlesim.colliders.plane import Plane
from particlesim.colliders.sphere import Sphere
from particlesim.laws import PostLaw
from particlesim.registry import example_of, example_scene

# -- random scenes ----------------------------------------------------------------------------


def unit(rng: np.random.Generator, d: int) -> np.ndarray:
    u = rng.normal(size=d)
    return u / np.linalg.norm(u)


def make_collider(
    kind: str,
    d: int,
    n: int,
    rng: np.random.Generator,
    m: np.ndarray,
    sel: bool,
    e: float,
    mu: float,
) -> Collider:
    """A random plane (one- or two-sided) or sphere (obstacle or container)."""
    idx = np.sort(rng.choice(n, size=max(1, n // 2), replace=False)) if sel else None
    if kind in ("plane", "sheet"):
        normal = unit(rng, d) * rng.uniform(0.5, 2.0)  # not normalized: the plane does it
        point = rng.uniform(-0.5, 0.5, d)
        side = None
        if kind == "sheet":
            count = n if idx is None else len(idx)
            side = np.where(rng.random(count) < 0.5, -1.0, 1.0)
        return Plane(point, normal, m, idx, e, mu, side)
    center = rng.uniform(-0.5, 0.5, d)
    return Sphere(center, rng.uniform(0.2, 1.5), kind == "container", m, idx, e, mu)


def surface_point(col: Collider, rng: np.random.Generator, d: int, n: int) -> np.ndarray:
    """Points (d, n) near the collider's surface (where the interesting cases are)."""
    if isinstance(col, Plane):
        base = rng.uniform(-1, 1, (d, n))
        s = (col.n[:, 0] @ base) - col.offset
        return base - col.n * s
    rel = rng.normal(size=(d, n))
    return col.c + col.r * rel / np.linalg.norm(rel, axis=0)


def random_step(
    col: Collider, rng: np.random.Generator, d: int, n: int, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Start and end states (2, d, n) of steps near the surface: approaching, leaving, resting,
    fast enough to tunnel, sliding (nearly), or starting behind."""
    on = surface_point(col, rng, d, n)
    # the surface's normal (for a two-sided plane: its normal's side, whichever the particle's)
    nrm = np.broadcast_to(col.n, (d, n)) if isinstance(col, Plane) else col.normal(on, slice(None))
    kind = rng.integers(0, 5, n)
    speed = np.where(kind == 3, 1e3, rng.uniform(0, 3, n))  # kind 3: far faster than the gap
    v0 = rng.normal(size=(d, n)) * speed
    acc = rng.normal(size=(d, n)) * rng.uniform(0, 20, n)
    y0 = np.empty((2, d, n))
    y0[0] = on + nrm * rng.uniform(-0.02, 0.3, n) * (kind != 2)  # kind 2: on the surface
    y0[1] = np.where(kind == 2, 0.0, v0)
    # kind 2 rests: pressed onto the surface; kind 4: sliding along it
    acc = np.where(kind == 2, -nrm * rng.uniform(0, 20, n), acc)
    # kind 4 slides along it, with a small definite normal speed either way: an exactly
    # tangential velocity has a normal component of +-1e-16 whose sign (which summation order
    # decides, numpy's SIMD one depending on the arrays' alignment) picks impact or contact
    slide = v0 - nrm * np.einsum("dk,dk->k", nrm, v0)
    slide += nrm * np.where(rng.random(n) < 0.5, -1.0, 1.0) * rng.uniform(1e-3, 1e-2, n)
    y0[1] = np.where(kind == 4, slide, y0[1])
    y1 = np.empty_like(y0)
    y1[1] = y0[1] + h * acc
    y1[0] = y0[0] + h * y0[1] + 0.5 * h * h * acc
    return y0, y1


scenes = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**32 - 1),
        "e": st.sampled_from([0.0, 0.3, 0.7, 1.0]),
        "mu": st.sampled_from([0.0, 0.2, 1.5]),
        "h": st.sampled_from([1e-3, 1e-2, 0.1]),
    }
)


def build(structure: list[tuple[str, bool]], d: int, n: int, p: dict) -> tuple:
    rng = np.random.default_rng(p["seed"])
    m = rng.uniform(0.5, 2.0, n)
    cols = [make_collider(k, d, n, rng, m, sel, p["e"], p["mu"]) for k, sel in structure]
    # each collider gets a share of the particles near its own surface
    parts = [random_step(c, rng, d, n, p["h"]) for c in cols]
    pick = rng.integers(0, len(cols), n)
    y0 = np.choose(pick, [q[0] for q in parts])
    y1 = np.choose(pick, [q[1] for q in parts])
    return cols, m, np.ascontiguousarray(y0), np.ascontiguousarray(y1)


# -- the three implementations ----------------------------------------------------------------


def run_reference(cols: list[Collider], y0: np.ndarray, y1: np.ndarray, h: float):
    """numpy: Collider.apply, one collider after the other (the --engine numpy path)."""
    out = y1.copy()
    before = [(c.collisions, c.dissipated) for c in cols]
    changed = False
    for c in cols:
        changed |= c.apply(y0, out, 0.0, h)
    hits = [c.collisions - b[0] for c, b in zip(cols, before, strict=True)]
    diss = [c.dissipated - b[1] for c, b in zip(cols, before, strict=True)]
    for c, (k, e) in zip(cols, before, strict=True):
        c.collisions, c.dissipated = k, e
    return out, changed, hits, diss


def at(value: object, p: int) -> float:
    return float(value[p]) if isinstance(value, np.ndarray) else float(value)  # type: ignore[index]


def run_python(cols: list[Collider], y0: np.ndarray, y1: np.ndarray, h: float, m: np.ndarray):
    """The law functions called as plain Python (the debugging path), particle by particle."""
    laws: list[PostLaw] = [c.law() for c in cols]
    d, n = y0.shape[1], y0.shape[2]
    out = y1.copy()
    hits, diss = [0] * len(cols), [0.0] * len(cols)
    changed = False

    def pad(a: np.ndarray) -> list[float]:
        return [float(a[c]) if c < d else 0.0 for c in range(3)]

    for p in range(n):
        a, u = pad(y0[0, :, p]), pad(y0[1, :, p])
        b, w = pad(out[0, :, p]), pad(out[1, :, p])
        for k, law in enumerate(laws):
            if law.particles is not None and p not in set(law.particles.tolist()):
                continue
            params = [at(v, p) for v in law.params]
            if law.candidate(*a, *b, *params):
                changed = True
                r = law.respond(*a, *u, *b, *w, h, float(m[p]), *params)
                b, w = list(r[:3]), list(r[3:6])
                hits[k] += r[6]
                diss[k] += r[7]
        out[0, :, p] = b[:d]
        out[1, :, p] = w[:d]
    return out, changed, hits, diss


def run_compiled(cols: list[Collider], y0: np.ndarray, y1: np.ndarray, h: float, m: np.ndarray):
    """The compiled post-step pass of the generated kernels (what every compiled stepper runs
    after a step), all colliders at once."""
    from particlesim.fast.compiled import Kernels
    from particlesim.system import System

    d = y0.shape[1]
    kernels = Kernels(System([], m, d, post_step=cols), 1, None)
    out = y1.copy()
    before = [(c.collisions, c.dissipated) for c in cols]
    changed = kernels.call(
        "post_pass", y0, out, h, kernels.system.m, kernels.prm, np.zeros((2, d, 1))
    )
    kernels.collect()  # the pass's tallies, added to the colliders
    hits = [c.collisions - b[0] for c, b in zip(cols, before, strict=True)]
    diss = [c.dissipated - b[1] for c, b in zip(cols, before, strict=True)]
    return out, bool(changed), hits, diss


def energy_scale(y0: np.ndarray, y1: np.ndarray, out: np.ndarray, m: np.ndarray, h: float) -> float:
    """Sum of the magnitudes of the terms of the dissipated energy (J): round-off is relative to it."""
    acc = (y1[1] - y0[1]) / h
    ke = 0.5 * np.sum(m * ((y1[1] ** 2).sum(0) + (out[1] ** 2).sum(0)))
    pe = np.sum(m * np.abs(acc * (out[0] - y1[0])).sum(0))
    return float(ke + pe)


def assert_same(ref, got, y0, y1, m, h) -> None:
    out_r, changed_r, hits_r, diss_r = ref
    out_g, changed_g, hits_g, diss_g = got
    # Both find the crossing on the step's path to the distance's round-off (|f| <= 8e-16 of
    # the coordinates) by the same regula falsi, but from iterates that differ by round-off,
    # so the hit time agrees to tol / |df/dtheta|: for a grazing approach that is far above one
    # ulp, and a corrected state (fast particles, friction) agrees to ~1e-13 of the largest
    # entry. 1e-12 of it is still a million times below what a wrong coefficient changes.
    scale = 1.0 + np.abs(y1).max()
    np.testing.assert_allclose(out_g, out_r, rtol=0, atol=1e-12 * scale)
    assert changed_g == changed_r
    assert hits_g == hits_r
    tol = 1e-14 * energy_scale(y0, y1, out_r, m, h) + 1e-300
    np.testing.assert_allclose(diss_g, diss_r, rtol=0, atol=tol)


STRUCTURES = {
    # every shape and option: one-/two-sided planes, obstacles and containers, selections
    "3d": (3, [("sheet", True), ("sphere", False), ("container", True), ("plane", False)]),
    "2d": (2, [("plane", False), ("sheet", False), ("sphere", True), ("container", False)]),
    "1d": (1, [("plane", True), ("sphere", False), ("container", False)]),
}


def registered(name: str, n: int = 200) -> Collider:
    """The collider ``name`` as its registry example builds it, in the registry's example scene
    with n particles of random masses."""
    block = {
        "count": n,
        "seed": 1,
        "position": {"distribution": "uniform", "low": [-1.0, -1.0], "high": [1.0, 1.0]},
        "mass": {"distribution": "uniform", "low": 0.5, "high": 2.0},
    }
    entry = example_of("colliders", name)["colliders"][0]
    scene = example_scene(colliders=[entry], particles=[{"generate": block}])
    setup = particlesim.load(yaml.safe_dump(scene), text=True)
    (col,) = setup.system.post_step
    assert isinstance(col, Collider)
    return col


def steps_near(col: Collider, rng: np.random.Generator, d: int, n: int, h: float):
    """Steps (2, d, n) near any collider's surface, found through its public geometry only:
    random points projected onto the surface along its normal, then moved off, into and along
    it (see random_step)."""
    x = rng.uniform(-8.0, 8.0, (d, n))
    nrm = col.normal(x, slice(None))
    on = x - nrm * col.distance(x, slice(None))
    nrm = col.normal(on, slice(None))
    gap = rng.uniform(-0.02, 0.3, n)
    start = on + nrm * gap
    v0 = rng.normal(size=(d, n)) * rng.uniform(0, 3, n)
    # a quarter head into the surface fast enough to reach it within the step (impacts at any h)
    into = rng.random(n) < 0.25
    v0 = np.where(into, v0 - nrm * (np.abs(gap) / h * rng.uniform(1.5, 3.0, n) + 0.1), v0)
    acc = rng.normal(size=(d, n)) * 10.0 - nrm * rng.uniform(0, 20, n)
    y0 = np.stack([start, v0])
    y1 = np.stack([start + h * v0 + 0.5 * h * h * acc, v0 + h * acc])
    return np.ascontiguousarray(y0), np.ascontiguousarray(y1)


@pytest.mark.parametrize("name", sorted(COLLIDER_PARAMS))
@settings(max_examples=20, deadline=None)
@given(p=scenes)
def test_every_registered_collider_law_equals_its_reference(name, p):
    # walks the registry: a new collider is held to its numpy reference the moment it is
    # registered (its law() returns a PostLaw whose Python form must reproduce apply())
    col = registered(name)
    law = col.law()
    assert isinstance(law, PostLaw)
    rng = np.random.default_rng(p["seed"])
    n = len(col.m_all)
    m = col.m_all
    cols = [col]
    y0, y1 = steps_near(col, rng, 2, n, p["h"])
    ref = run_reference(cols, y0, y1, p["h"])
    assert ref[1] and sum(ref[2]) > 0  # candidates and impacts among the random steps
    assert_same(ref, run_python(cols, y0, y1, p["h"], m), y0, y1, m, p["h"])


@pytest.mark.parametrize("structure", sorted(STRUCTURES))
@settings(max_examples=30, deadline=None)
@given(p=scenes)
def test_python_law_equals_the_numpy_reference(structure, p):
    d, shapes = STRUCTURES[structure]
    cols, m, y0, y1 = build(shapes, d, 40, p)
    ref = run_reference(cols, y0, y1, p["h"])
    assert ref[1] and sum(ref[2]) > 0  # candidates and impacts among the random steps
    assert_same(ref, run_python(cols, y0, y1, p["h"], m), y0, y1, m, p["h"])


@pytest.mark.parametrize("structure", ["3d", "2d"])
@settings(max_examples=40, deadline=None)
@given(p=scenes)
def test_compiled_pass_equals_the_numpy_reference(structure, p):
    d, shapes = STRUCTURES[structure]
    cols, m, y0, y1 = build(shapes, d, 200, p)
    ref = run_reference(cols, y0, y1, p["h"])
    assert_same(ref, run_compiled(cols, y0, y1, p["h"], m), y0, y1, m, p["h"])


def test_random_steps_reach_every_branch():
    # the random steps above do exercise impacts, contacts and tunnelling through an obstacle
    d, shapes = STRUCTURES["3d"]
    cols, m, y0, y1 = build(shapes, d, 400, {"seed": 5, "e": 0.5, "mu": 0.2, "h": 0.01})
    obstacle = cols[1]
    assert isinstance(obstacle, Sphere) and not obstacle.inside
    outside = (obstacle.distance(y0[0], slice(None)) > 0) & (
        obstacle.distance(y1[0], slice(None)) > 0
    )
    through, _ = obstacle.passes_through(y0[0][:, outside], y1[0][:, outside])
    assert through.sum() >= 5  # both ends outside, the segment through it
    out, changed, hits, diss = run_reference(cols, y0, y1, 0.01)
    assert changed and all(k > 5 for k in hits)
    moved = np.any(out != y1, axis=(0, 1))
    assert 0.2 < moved.mean() < 0.95  # both corrected and untouched particles
    # resting contacts: started on a surface at rest, corrected without an impact
    rest = np.all(y0[1] == 0.0, axis=0) & moved
    assert rest.sum() >= 5
