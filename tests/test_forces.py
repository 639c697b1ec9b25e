"""Forces against analytic values, Newton's third law, and F = -grad U."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particlesim.forces import FORCE_PARAMS, BuildContext
from particlesim.forces.anchor import AnchorParams
from particlesim.forces.drag import DragParams
from particlesim.forces.gravity import GravityParams
from particlesim.forces.nbody import NBodyParams
from particlesim.forces.spring import SpringParams


def ctx_for(x, v=None, m=None):
    d, n = x.shape
    m = np.ones(n) if m is None else m
    v = np.zeros_like(x) if v is None else v
    return BuildContext(n=n, d=d, m=m, x0=x.copy(), v0=v.copy())


def numeric_gradient(force, x, eps=1e-6):
    grad = np.zeros_like(x)
    for idx in np.ndindex(*x.shape):
        xp, xm = x.copy(), x.copy()
        xp[idx] += eps
        xm[idx] -= eps
        grad[idx] = (force.potential(xp) - force.potential(xm)) / (2 * eps)
    return grad


def conservative_cases(rng, d, n):
    m = rng.uniform(0.5, 2.0, n)
    x = rng.uniform(-1, 1, (d, n))
    pairs = [[i, (i + 1) % n] for i in range(n - 1)]
    ctx = ctx_for(x, m=m)
    return (
        x,
        ctx,
        [
            GravityParams(type="gravity", g=list(rng.normal(size=d))).build(ctx),
            SpringParams(
                type="spring", pairs=pairs, k=list(rng.uniform(1, 50, len(pairs))), rest_length=0.3
            ).build(ctx),
            AnchorParams(type="anchor", point=list(rng.normal(size=d)), k=3.0).build(ctx),
            AnchorParams(
                type="anchor", particles=[0], point=[0.0] * d, k=3.0, rest_length=0.2
            ).build(ctx),
            NBodyParams(type="nbody", G=0.7, softening=0.1).build(ctx),
            NBodyParams(type="nbody", G=1.3, softening=0.0).build(ctx),
        ],
    )


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 3), st.integers(2, 6), st.integers(0, 2**32 - 1))
def test_force_is_minus_gradient_of_potential(d, n, seed):
    rng = np.random.default_rng(seed)
    x, ctx, forces = conservative_cases(rng, d, n)
    for f in forces:
        assert f.has_potential and not f.velocity_dependent
        F = f.force(x, np.zeros_like(x))
        # central differences: relative error O((eps / r)^2) for a potential varying on the
        # scale r of the closest pair (unsoftened nbody), so eps follows r; round-off
        # ~ U eps_mach / eps stays far below the tolerance
        diff = x[:, :, None] - x[:, None, :]
        gaps = np.sqrt(np.einsum("dij,dij->ij", diff, diff))[np.triu_indices(n, 1)]
        eps = max(1e-12, min(1e-6, 1e-4 * float(gaps.min())))
        np.testing.assert_allclose(
            F, -numeric_gradient(f, x, eps), rtol=1e-5, atol=1e-6 * (1 + np.abs(F).max())
        )


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 3), st.integers(2, 7), st.integers(0, 2**32 - 1))
def test_internal_forces_obey_newtons_third_law(d, n, seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (d, n))
    v = rng.normal(size=(d, n))
    ctx = ctx_for(x, v, rng.uniform(0.5, 2, n))
    pairs = [[i, j] for i in range(n) for j in range(i + 1, n)][: 2 * n]
    for params in (
        SpringParams(type="spring", pairs=pairs, k=20.0, damping=0.7),
        NBodyParams(type="nbody", G=1.0, softening=0.05),
    ):
        f = params.build(ctx)
        F = f.force(x, v)
        np.testing.assert_allclose(F.sum(axis=1), 0.0, atol=1e-12 * (1 + np.abs(F).max()))


def test_gravity_and_drag_analytic():
    x = np.array([[0.0, 1.0], [2.0, 3.0]])
    v = np.array([[1.0, -2.0], [0.5, 0.0]])
    m = np.array([2.0, 3.0])
    ctx = ctx_for(x, v, m)
    g = GravityParams(type="gravity", g=[0.0, -9.81]).build(ctx)
    np.testing.assert_allclose(g.force(x, v), [[0, 0], [-19.62, -29.43]])
    assert g.potential(x) == pytest.approx(9.81 * (2 * 2.0 + 3 * 3.0))
    drag = DragParams(type="drag", k=0.4).build(ctx)
    np.testing.assert_allclose(drag.force(x, v), -0.4 * v)
    assert drag.velocity_dependent and not drag.has_potential


def test_damped_spring_witkin_baraff_form():
    x = np.array([[0.0, 3.0], [0.0, 4.0]])  # |l| = 5
    v = np.array([[0.0, 1.0], [0.0, 0.0]])
    ctx = ctx_for(x, v)
    s = SpringParams(type="spring", pairs=[[0, 1]], k=10.0, damping=2.0, rest_length=4.0).build(ctx)
    F = s.force(x, v)
    l = x[:, 0] - x[:, 1]
    ldot = v[:, 0] - v[:, 1]
    want = -(10.0 * (5.0 - 4.0) + 2.0 * np.dot(ldot, l) / 5.0) * l / 5.0
    np.testing.assert_allclose(F[:, 0], want)
    np.testing.assert_allclose(F[:, 1], -want)
    # default rest length is the initial distance: no force at rest
    s0 = SpringParams(type="spring", pairs=[[0, 1]], k=10.0).build(ctx)
    np.testing.assert_allclose(s0.force(x, np.zeros_like(x)), 0.0, atol=1e-15)


def test_anchor_linear_and_damped():
    x = np.array([[1.0, -2.0]])
    v = np.array([[0.5, 1.0]])
    ctx = ctx_for(x, v)
    a = AnchorParams(type="anchor", particles=[1], point=[1.0], k=4.0, damping=0.5).build(ctx)
    np.testing.assert_allclose(a.force(x, v), [[0.0, -4.0 * (-3.0) - 0.5 * 1.0]])


def test_nbody_matches_direct_sum_and_two_body_law():
    rng = np.random.default_rng(3)
    n, d = 40, 3
    x = rng.normal(size=(d, n))
    m = rng.uniform(0.1, 1, n)
    f = NBodyParams(type="nbody", G=2.0, softening=0.01).build(ctx_for(x, m=m))
    want = np.zeros((d, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                r = x[:, j] - x[:, i]
                want[:, i] += 2.0 * m[i] * m[j] * r / (r @ r + 1e-4) ** 1.5
    np.testing.assert_allclose(f.force(x, x * 0), want, rtol=1e-12, atol=1e-12)
    # two bodies at distance 2: |F| = G m1 m2 / r^2
    x2 = np.array([[0.0, 2.0]])
    f2 = NBodyParams(type="nbody", G=1.0).build(ctx_for(x2, m=np.array([3.0, 5.0])))
    np.testing.assert_allclose(f2.force(x2, x2 * 0), [[15.0 / 4, -15.0 / 4]])
    assert f2.potential(x2) == pytest.approx(-15.0 / 2)


def test_nbody_memory_is_bounded():
    import tracemalloc

    n = 3000  # an (d, n, n) temporary would be 216 MB
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, n))
    f = NBodyParams(type="nbody", softening=0.1).build(ctx_for(x))
    F = np.zeros_like(x)
    tracemalloc.start()
    f.accumulate(x, x, F)
    f.potential(x)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 16e6


def test_every_force_declares_its_contract():
    for kind, model in FORCE_PARAMS.items():
        assert model.model_fields["type"].annotation.__args__ == (kind,)
