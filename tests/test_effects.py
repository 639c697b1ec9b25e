"""The new forces against analytic values, F = -grad U, their power, and particle selection."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particlesim.config.errors import ParamError
from particlesim.forces import BuildContext
from particlesim.forces.anchor import AnchorParams
from particlesim.forces.coulomb import CoulombParams
from particlesim.forces.drag import DragParams
from particlesim.forces.gravity import GravityParams
from particlesim.forces.nbody import NBodyParams
from particlesim.forces.quadratic_drag import QuadraticDragParams
from particlesim.forces.spring import SpringParams
from particlesim.forces.vortex import VortexParams
from particlesim.forces.wind import WindParams
from tests.test_forces import numeric_gradient


def ctx_for(x, v=None, m=None, q=None, groups=None):
    d, n = x.shape
    return BuildContext(
        n=n,
        d=d,
        m=np.ones(n) if m is None else m,
        x0=x.copy(),
        v0=np.zeros_like(x) if v is None else v.copy(),
        q=q,
        groups=groups or {},
    )


def test_quadratic_drag_and_wind_analytic():
    x = np.zeros((2, 2))
    v = np.array([[3.0, 0.0], [4.0, -2.0]])  # speeds 5 and 2
    ctx = ctx_for(x, v)
    f = QuadraticDragParams(type="quadratic_drag", c=0.1).build(ctx)
    np.testing.assert_allclose(f.force(x, v), -0.1 * np.array([5.0, 2.0]) * v)
    assert f.velocity_dependent and not f.has_potential
    w = WindParams(type="wind", velocity=[1.0, 0.0], k=0.5, c=0.2).build(ctx)
    rel = v - np.array([[1.0], [0.0]])
    speed = np.sqrt((rel**2).sum(axis=0))
    np.testing.assert_allclose(w.force(x, v), -(0.5 + 0.2 * speed) * rel)
    # a particle moving with the wind feels nothing
    vw = np.array([[1.0, 1.0], [0.0, 0.0]])
    np.testing.assert_allclose(w.force(x, vw), 0.0, atol=1e-15)
    with pytest.raises(ValueError, match="give k"):
        WindParams(type="wind", velocity=[1.0, 0.0])


def test_vortex_profile_direction_and_no_radial_part():
    r = np.array([0.05, 0.2, 1.0, 10.0])
    x = np.stack([r, np.zeros(4)])
    ctx = ctx_for(x)
    s, a = 2.0, 0.2
    for p in (0.0, 1.0, 2.0):
        f = VortexParams(type="vortex", center=[0, 0], strength=s, core=a, falloff=p).build(ctx)
        F = f.force(x, np.zeros_like(x))
        np.testing.assert_allclose(F[0], 0.0, atol=1e-15)  # tangential only (+y at +x)
        np.testing.assert_allclose(F[1], s * a**p * r / (r**2 + a**2) ** ((p + 1) / 2))
        assert F[1][1] == pytest.approx(s * 2 ** (-(p + 1) / 2))  # at r = core
    # 3-D about a tilted axis: F is perpendicular to the axis and to the radius
    rng = np.random.default_rng(1)
    x3 = rng.normal(size=(3, 20))
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    f3 = VortexParams(
        type="vortex", center=[0.5, 0, 0], axis=list(3 * axis), strength=1.5, core=0.3
    ).build(ctx_for(x3))
    F3 = f3.force(x3, 0 * x3)
    rel = x3 - np.array([[0.5], [0], [0]])
    perp = rel - np.outer(axis, axis @ rel)
    np.testing.assert_allclose(axis @ F3, 0.0, atol=1e-14)
    np.testing.assert_allclose(np.einsum("dn,dn->n", perp, F3), 0.0, atol=1e-14)
    rho = np.linalg.norm(perp, axis=0)
    np.testing.assert_allclose(np.linalg.norm(F3, axis=0), 1.5 * 0.3 * rho / (rho**2 + 0.09))
    with pytest.raises(ParamError):
        VortexParams(type="vortex", center=[0.0], strength=1, core=1).build(
            ctx_for(np.zeros((1, 1)))
        )


def test_coulomb_analytic_and_neutral_particles_cost_nothing():
    x = np.array([[0.0, 2.0, 5.0]])
    q = np.array([1.0, -3.0, 0.0])
    c = CoulombParams(type="coulomb", k=2.0).build(ctx_for(x, q=q))
    # opposite charges attract: |F| = k |q1 q2| / r^2 = 2 * 3 / 4
    np.testing.assert_allclose(c.force(x, 0 * x), [[1.5, -1.5, 0.0]])
    assert c.potential(x) == pytest.approx(2.0 * -3.0 / 2.0)
    assert c.kernel.n_recv == 2  # the neutral particle is not in the kernel at all


@settings(max_examples=20, deadline=None)
@given(st.integers(1, 3), st.integers(3, 7), st.integers(0, 2**32 - 1))
def test_pair_forces_are_minus_gradient(d, n, seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (d, n))
    m = rng.uniform(0.5, 2, n)
    q = rng.normal(size=n)
    q[0] = 0.0
    ctx = ctx_for(x, m=m, q=q)
    forces = [
        CoulombParams(type="coulomb", k=0.8, softening=0.1).build(ctx),
        CoulombParams(type="coulomb", particles=list(range(1, n)), softening=0.05).build(ctx),
        # all feel, the first two attract, and among themselves they attract each other too
        NBodyParams(type="nbody", softening=0.05, particles=[0, 1], sources=[0, 1]).build(ctx),
    ]
    for f in forces:
        F = f.force(x, 0 * x)
        np.testing.assert_allclose(
            F, -numeric_gradient(f, x), rtol=1e-5, atol=1e-6 * (1 + np.abs(F).max())
        )


def test_nbody_sources_match_the_direct_sum_and_potential_counts_pairs_once():
    rng = np.random.default_rng(4)
    d, n = 2, 30
    x = rng.normal(size=(d, n))
    m = rng.uniform(0.5, 2, n)
    src = [3, 7, 11]
    f = NBodyParams(type="nbody", G=1.5, softening=0.02, sources=src).build(ctx_for(x, m=m))
    want = np.zeros((d, n))
    u = 0.0
    for i in range(n):
        for j in src:
            if i != j:
                r = x[:, j] - x[:, i]
                want[:, i] += 1.5 * m[i] * m[j] * r / (r @ r + 4e-4) ** 1.5
                w = 1.5 * m[i] * m[j] / np.sqrt(r @ r + 4e-4)
                u -= w / 2 if i in src else w  # a source-source pair is met twice
    np.testing.assert_allclose(f.force(x, 0 * x), want, rtol=1e-12, atol=1e-12)
    assert f.potential(x) == pytest.approx(u, rel=1e-12)
    assert f.cost_class(n) == "O(n·sources) = 30×3"
    # sources = every particle in order is the all-pairs fast path
    g = NBodyParams(type="nbody", sources=list(range(n))).build(ctx_for(x, m=m))
    assert g.kernel.sources is None and g.kernel.receivers is None


def test_selection_acts_only_on_the_named_particles():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(3, 8))
    v = rng.normal(size=(3, 8))
    sel = [1, 4, 6]
    ctx = ctx_for(x, v, m=rng.uniform(1, 2, 8), groups={"g": np.array(sel)})
    for params in (
        GravityParams(type="gravity", g=[0, 0, -9.81], particles="g"),
        DragParams(type="drag", k=0.3, particles="g"),
        QuadraticDragParams(type="quadratic_drag", c=0.3, particles=sel),
        WindParams(type="wind", velocity=[1, 0, 0], k=0.2, c=0.1, particles="g"),
        VortexParams(type="vortex", center=[0, 0, 0], strength=1, core=0.5, particles=sel),
        AnchorParams(type="anchor", point=[0, 0, 0], k=2.0, damping=0.1, particles="g"),
    ):
        everyone = params.model_copy(update={"particles": None}).build(ctx).force(x, v)
        some = params.build(ctx).force(x, v)
        others = [i for i in range(8) if i not in sel]
        np.testing.assert_allclose(some[:, sel], everyone[:, sel], rtol=1e-14)
        assert np.all(some[:, others] == 0.0)


def test_unknown_group_is_a_param_error_with_a_hint():
    ctx = ctx_for(np.zeros((2, 3)), groups={"stars": np.array([0])})
    with pytest.raises(ParamError, match="unknown group 'star'.*did you mean 'stars'"):
        GravityParams(type="gravity", g=[0, 1], particles="star").build(ctx)


def test_power_is_the_work_rate_of_the_non_conservative_part():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(2, 6))
    v = rng.normal(size=(2, 6))
    ctx = ctx_for(x, v)
    cases = [
        (DragParams(type="drag", k=0.4), None),
        (QuadraticDragParams(type="quadratic_drag", c=0.2), None),
        (WindParams(type="wind", velocity=[2, 1], k=0.3, c=0.1), None),
        (VortexParams(type="vortex", center=[0, 0], strength=2, core=0.3), None),
        (AnchorParams(type="anchor", point=[0, 0], k=3, damping=0.7, rest_length=0.5), "k"),
        (SpringParams(type="spring", pairs=[[0, 1], [2, 3]], k=5, damping=0.4), "k"),
    ]
    for params, elastic in cases:
        f = params.build(ctx)
        F = np.zeros_like(x)
        p = f.accumulate_power(x, v, F)
        np.testing.assert_allclose(F, f.force(x, v), rtol=1e-14)  # the same force added
        if elastic is None:
            want = float(np.sum(F * v))  # no potential: all of F is non-conservative
        else:  # the damping part: the force minus the same force with damping 0
            undamped = params.model_copy(update={"damping": 0.0}).build(ctx)
            want = float(np.sum((F - undamped.force(x, v)) * v))
        assert p == pytest.approx(want, rel=1e-12)
        assert f.dissipative
