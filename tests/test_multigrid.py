"""The implicit solvers' multigrid preconditioner (fast/implicit_hierarchy.py,
fast/implicit_precondition.py) on cloths: a symmetric positive definite operator close to A^-1,
and CG through it reaching the requested tolerance in the true residual."""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest

import particlesim.fast.implicit_hierarchy as hierarchy
from particlesim.build import load
from particlesim.fast.implicit_hierarchy import aggregate, build_hierarchy
from particlesim.implementation import Engine
from particlesim.solvers.contacts import Held
from particlesim.solvers.implicit import BackwardEulerStepper


def cloth_text(n: int, jacobian: str = "definite", cg_tol: float = 1e-8) -> str:
    """An n x n hanging cloth like the benchmark's (structural and shear springs, 1 kg),
    two corners pinned, gravity and a light wind, backward Euler at h = 1/60 s."""
    return f"""
name: cloth{n}
duration: 10.0
h: 0.016666666666666666
solver: {{name: backward_euler, jacobian: {jacobian}, cg_tol: {cg_tol}}}
particles:
  - lattice: {{name: cloth, shape: [{n}, {n}], origin: [-0.5, 0.0, 0.0],
               span: [[1.0, 0.0, 0.0], [0.0, 0.3, -0.954]], total_mass: 1.0,
               fixed: [[0, 0], [-1, 0]]}}
forces:
  - {{type: gravity, g: [0.0, 0.0, -9.81]}}
  - {{type: spring, topology: {{lattice: cloth, links: [structural, shear]}}, k: 2000.0,
     damping: 0.5}}
  - {{type: wind, velocity: [0.0, 1.0, 0.0], k: 0.0004}}
"""


def swung(n: int, steps: int, **kw):
    """The compiled backward Euler stepper of the cloth after ``steps`` steps (swinging,
    folded), and its setup; multigrid however small the cloth (the scenes below
    MULTIGRID_MIN particles use block Jacobi)."""
    return swung_scene(cloth_text(n, **kw), steps)


def swung_scene(text: str, steps: int):
    """:func:`swung` for the scene ``text``."""
    setup = load(text, text=True)
    setup.engine = Engine("compiled")
    with mock.patch.object(hierarchy, "MULTIGRID_MIN", 64):
        stepper = setup.make_stepper()
    assert stepper.hv.ndim == 2  # multigrid
    stepper.advance(steps)
    assert stepper.failure is None
    return setup, stepper


def test_aggregates_of_a_lattice_are_roots_with_their_neighbours():
    """Standard aggregation on a 12 x 12 lattice with diagonals (8 neighbours): roots 3 apart,
    each with its whole neighbourhood (3 x 3 patches, 2 x 2 at a corner); the inactive node
    is left out; leftovers join a neighbour (a far-edge aggregate grows to at most 16 here);
    every aggregate is connected."""
    n = 12
    idx = np.arange(n * n).reshape(n, n)
    pairs = [
        (idx[:-1].ravel(), idx[1:].ravel()),
        (idx[:, :-1].ravel(), idx[:, 1:].ravel()),
        (idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()),
        (idx[:-1, 1:].ravel(), idx[1:, :-1].ravel()),
    ]
    u = np.concatenate([p[0] for p in pairs] + [p[1] for p in pairs])
    v = np.concatenate([p[1] for p in pairs] + [p[0] for p in pairs])
    active = np.ones(n * n, dtype=bool)
    active[-1] = False
    agg, count = aggregate(n * n, u, v, active)
    assert agg[-1] == -1 and (agg[:-1] >= 0).all()
    sizes = np.bincount(agg[:-1], minlength=count)
    assert count <= n * n // 4 and sizes.max() <= 16
    grid = agg.reshape(n, n)
    assert (grid[:2, :2] == grid[0, 0]).all() and (grid[:2, 2:5] == grid[0, 3]).all()
    assert (grid[2:5, 2:5] == grid[3, 3]).all()
    for g in range(count):  # connected: grown from one member through the edges
        members = set(np.flatnonzero(agg == g).tolist())
        seen, todo = set(), [min(members)]
        while todo:
            i = todo.pop()
            if i in seen:
                continue
            seen.add(i)
            todo.extend(int(j) for j in v[u == i] if int(j) in members)
        assert seen == members


def test_small_scenes_use_block_jacobi_large_ones_multigrid():
    for n, kind in ((16, 1), (48, 2)):
        setup = load(cloth_text(n), text=True)
        springs = setup.system.forces[1]
        free = (~setup.system.fixed).astype(float)
        hi, hb, hv, lc = hierarchy.preconditioner_arrays(setup.system.n, springs.i, springs.j, free)
        assert hv.ndim == kind


def test_hierarchy_coarsens_and_leaves_pinned_particles_out():
    setup = load(cloth_text(24), text=True)
    springs = setup.system.forces[1]
    free = (~setup.system.fixed).astype(float)
    h = build_hierarchy(setup.system.n, springs.i, springs.j, free)
    assert h.levels >= 3
    assert 0 < h.coarse <= 40
    # a cloth without enough particles is block Jacobi (one level)
    small = load(cloth_text(6), text=True)
    sp = small.system.forces[1]
    assert build_hierarchy(small.system.n, sp.i, sp.j, np.ones(small.system.n)).levels == 1


@pytest.fixture(scope="module")
def dense_16():
    """A and B as dense matrices on the free coordinates of a swung 16 x 16 cloth."""
    _, stepper = swung(16, 30)
    n = stepper.system.n
    free = ~stepper.system.fixed
    cols = np.flatnonzero(np.repeat(free, 3))  # particle-major coordinates i*3 + c
    eye = np.zeros((len(cols), n, 3))
    eye.reshape(len(cols), -1)[np.arange(len(cols)), cols] = 1.0
    a, b, direct = stepper.operator_products(eye)
    A = a.reshape(len(cols), -1)[:, cols].T
    B = b.reshape(len(cols), -1)[:, cols].T
    return A, B, direct


def test_preconditioner_is_symmetric_positive_definite(dense_16):
    A, B, direct = dense_16
    assert direct  # the coarsest level was factored
    assert np.abs(A - A.T).max() <= 1e-13 * np.abs(A).max()  # definite Jacobian: symmetric
    assert np.abs(B - B.T).max() <= 1e-12 * np.abs(B).max()
    assert np.linalg.eigvalsh(0.5 * (B + B.T)).min() > 0.0


def test_preconditioned_operator_is_well_conditioned(dense_16):
    """The eigenvalues of B A (those of L^T A L, B = L L^T) lie in (0, 1] and their
    spread is small: kappa(B A) <= 8 where block Jacobi alone has hundreds (checked too)."""
    A, B, _ = dense_16
    L = np.linalg.cholesky(0.5 * (B + B.T))
    lam = np.linalg.eigvalsh(L.T @ A @ L)
    assert lam.min() > 0.0
    assert lam.max() <= 1.0 + 1e-10  # a symmetric V-cycle: 0 < lambda(B A) <= 1
    assert lam.max() / lam.min() <= 8.0  # 3.95 measured
    # the same cloth with block Jacobi (3x3 diagonal blocks of A inverted)
    blocks = np.zeros_like(A)
    for i in range(0, A.shape[0], 3):
        blocks[i : i + 3, i : i + 3] = np.linalg.inv(A[i : i + 3, i : i + 3])
    Lj = np.linalg.cholesky(blocks)
    lam_j = np.linalg.eigvalsh(Lj.T @ A @ Lj)
    assert lam_j.max() / lam_j.min() > 40 * lam.max() / lam.min()


def _pattern(ptr: np.ndarray, col: np.ndarray):
    """P's pattern as a dense 0/1 mask (3 n, 3 m) (block row i: the aggregates
    col[ptr[i]:ptr[i + 1]]), and the projection onto the matrices of that pattern whose block
    rows sum to 0 (each row's mean block over its entries subtracted)."""
    n, m = len(ptr) - 1, int(col.max()) + 1
    mask = np.zeros((3 * n, 3 * m))
    for i in range(n):
        for J in col[ptr[i] : ptr[i + 1]]:
            mask[3 * i : 3 * i + 3, 3 * J : 3 * J + 3] = 1.0

    def project(u: np.ndarray) -> np.ndarray:
        u = u * mask
        for i in range(n):
            cols = col[ptr[i] : ptr[i + 1]]
            if len(cols):
                mean = sum(u[3 * i : 3 * i + 3, 3 * J : 3 * J + 3] for J in cols) / len(cols)
                for J in cols:
                    u[3 * i : 3 * i + 3, 3 * J : 3 * J + 3] -= mean
        return u

    return mask, project


def test_fine_prolongator_is_the_energy_minimized_one():
    """The fine level's prolongator (fast/implicit_prolongator.py), computed at a
    linearization and kept for REFRESH of them, equals a numpy reference of its minimization
    on that linearization's A: CG from the tentative T on the energy trace(P^T A P) over P's
    pattern, every aggregated row's blocks summing to I (the translations kept), the scalar
    rows' Gershgorin bounds as preconditioner; its energy is below T's and the
    Jacobi-smoothed P = T - 2/3 D^-1 A T's."""
    from particlesim.fast.implicit_hierarchy import PDIAG
    from particlesim.fast.implicit_prolongator import ITERATIONS, REFRESH, kept

    _, stepper = swung(16, 30)
    n = stepper.system.n
    a, _, _ = stepper.operator_products(np.eye(3 * n).reshape(3 * n, n, 3))
    A = _as_matrix(a, n)
    fixed = np.repeat(stepper.system.fixed, 3)  # the set-up's pinned rows: I, no couplings
    A[fixed, :] = 0.0
    A[:, fixed] = 0.0
    A[fixed, fixed] = 1.0
    ptr, col, blocks, age = kept(stepper.hi, stepper.hb)
    age[0, 0, 0] = 0.0  # computed anew at the next linearization: this state's A
    stepper.advance(1)
    assert age[0, 0, 0] == REFRESH - 1
    mask, project = _pattern(ptr, col)
    m = mask.shape[1] // 3
    # T: the identity at each aggregated row's own aggregate (its P entry PDIAG)
    pdiag = stepper.hi[stepper.hi[2 * PDIAG] : stepper.hi[2 * PDIAG] + n]
    T = np.zeros_like(mask)
    for i in np.flatnonzero(pdiag >= 0):
        J = col[pdiag[i]]
        T[3 * i : 3 * i + 3, 3 * J : 3 * J + 3] = np.eye(3)
    g = np.abs(A).sum(axis=1)
    gi = (1.0 / np.where(g > 0, g, np.inf))[:, None]
    P, R, D, rz_old = T.copy(), project(-(A @ T)), np.zeros_like(T), 1.0
    for it in range(ITERATIONS):
        Z = gi * R
        rz = float((R * Z).sum())
        D = Z + (rz / rz_old) * D if it else Z
        rz_old = rz
        AD = project(A @ D)
        alpha = rz / float((D * AD).sum())
        P, R = P + alpha * D, R - alpha * AD
    ours = np.zeros_like(P)
    for i in range(n):
        for f in range(ptr[i], ptr[i + 1]):
            ours[3 * i : 3 * i + 3, 3 * col[f] : 3 * col[f] + 3] = blocks[f]
    assert np.abs(ours - P).max() <= 1e-9 * np.abs(P).max()
    # the translations kept: each aggregated row's blocks sum to I
    aggregated = np.repeat(pdiag >= 0, 3)
    assert aggregated.sum() > 0.9 * 3 * n
    rowsum = ours.reshape(3 * n, m, 3).sum(axis=1)
    assert np.abs(rowsum - np.tile(np.eye(3), (n, 1)))[aggregated].max() <= 1e-12
    # less energy than T and the Jacobi-smoothed prolongator of the same pattern
    Dinv = np.zeros_like(A)
    for i in range(0, 3 * n, 3):
        Dinv[i : i + 3, i : i + 3] = np.linalg.inv(A[i : i + 3, i : i + 3])
    jacobi = (T - 2.0 / 3.0 * Dinv @ (A @ T)) * mask

    def energy(p: np.ndarray) -> float:
        return float(np.trace(p.T @ A @ p))

    assert energy(ours) < 0.9 * energy(jacobi) < energy(T)


def _as_matrix(vecs: np.ndarray, n: int) -> np.ndarray:
    """The images of the 3 n unit vectors, (3 n, n, 3), as the (3 n, 3 n) matrix, particle-major
    rows."""
    return vecs.reshape(len(vecs), 3 * n).T


def test_preconditioner_of_a_system_filtered_at_held_contacts():
    """With contacts held (a patch of the cloth sticking, another sliding on a plane, a few
    on random normals), CG solves the filtered system S A S on the free directions, and the
    multigrid is set up for it: B maps into the free directions, is symmetric positive
    definite there, and B A has its eigenvalues in (0, 1] with a small spread there, where
    the preconditioner of the unfiltered A (the set-up that ignores the contacts) has a
    spread many times larger on the same system."""
    _, stepper = swung(16, 30)
    n = stepper.system.n
    rng = np.random.default_rng(11)
    z = stepper.y[0][2] + 1e-9 * rng.standard_normal(n)  # the lowest particles touch
    free = ~stepper.system.fixed
    order = [i for i in np.argsort(z) if free[i]]
    stick_idx, plane_idx, tilted_idx = order[:24], order[24:60], order[60:68]
    idx = np.array(stick_idx + plane_idx + tilted_idx)
    normal = np.zeros((3, len(idx)))
    normal[2] = 1.0
    tilted = rng.standard_normal((3, len(tilted_idx)))
    normal[:, -len(tilted_idx) :] = tilted / np.linalg.norm(tilted, axis=0)
    stick = np.arange(len(idx)) < len(stick_idx)
    k = len(idx)
    held = Held(idx, normal, np.zeros(k), stick, np.zeros((3, k)), np.zeros(k), np.zeros(k, int))
    # S: the projector onto the free directions; Q: an orthonormal basis of its range
    S = np.diag(np.repeat(free, 3).astype(float))
    for c, i in enumerate(idx):
        block = np.zeros((3, 3)) if stick[c] else np.eye(3) - np.outer(normal[:, c], normal[:, c])
        S[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = block
    w, V = np.linalg.eigh(S)
    Q = V[:, w > 0.5]
    eye = np.eye(3 * n).reshape(3 * n, n, 3)
    a, b, direct = stepper.operator_products(eye, held)
    _, b0, _ = stepper.operator_products(eye)
    assert direct  # the coarsest level, kept definite, was factored
    A, B, B0 = _as_matrix(a, n), _as_matrix(b, n), _as_matrix(b0, n)
    BQ = B @ Q
    assert np.abs(BQ - S @ BQ).max() <= 1e-12 * np.abs(BQ).max()  # into the free directions
    Af, Bf, B0f = Q.T @ A @ Q, Q.T @ BQ, Q.T @ B0 @ Q
    assert np.abs(Bf - Bf.T).max() <= 1e-12 * np.abs(Bf).max()

    def spread(prec: np.ndarray) -> tuple[float, float]:
        L = np.linalg.cholesky(0.5 * (prec + prec.T))
        lam = np.linalg.eigvalsh(L.T @ (0.5 * (Af + Af.T)) @ L)
        assert lam.min() > 0.0
        return float(lam.max()), float(lam.max() / lam.min())

    top, kappa = spread(Bf)
    assert top <= 1.0 + 1e-10  # a symmetric V-cycle of S A S
    assert kappa <= 8.0
    _, kappa0 = spread(B0f)
    assert kappa0 > 5 * kappa


@pytest.mark.parametrize("jacobian", ["definite", "auto"])
def test_cg_reaches_the_requested_tolerance_in_the_true_residual(jacobian):
    """Each compiled step's dv solves A dv = b to |A dv - b| <= cg_tol |b|, with A and b from
    the numpy implementation (matrix-free, the forces' own Jacobian products); and CG needs
    few iterations per step on a 24 x 24 cloth at cg_tol 1e-8."""
    tol = 1e-8
    setup, stepper = swung(24, 5, jacobian=jacobian, cg_tol=tol)
    reference = BackwardEulerStepper(
        setup.system, stepper.y.copy(), 0.0, 10.0, stepper.h, jacobian=jacobian
    )
    free = (~setup.system.fixed).astype(float)[None, :]
    worst = 0.0
    its0, steps0 = stepper.stats["cg_iterations"], stepper.steps
    for _ in range(8):
        x0, v0 = stepper.y[0].copy(), stepper.y[1].copy()
        retries = stepper.stats.get("definite_retries", 0)
        stepper.advance(1)
        # after negative curvature (auto) the step solved with the definite Jacobian
        retried = stepper.stats.get("definite_retries", 0) > retries
        dv = stepper.y[1] - v0
        h = stepper.h
        acc = np.empty_like(x0)
        setup.system.accelerate(x0, v0, acc)
        definite = jacobian == "definite"
        zero = np.zeros_like(v0)
        b = h * (setup.system.m * acc + reference.jvp(x0, v0, h * v0, zero, definite)) * free
        residual = reference.apply_A(x0, v0, h, dv, definite or retried) * free - b
        worst = max(worst, float(np.linalg.norm(residual) / np.linalg.norm(b)))
    assert worst <= tol
    per_step = (stepper.stats["cg_iterations"] - its0) / (stepper.steps - steps0)
    assert per_step <= 40


def test_a_pair_joined_twice_gives_the_preconditioner_of_the_summed_spring():
    """The fine level sums the couplings of springs that join the same pair (the first one
    written, the others added): the cloth with every spring split into two of half the
    stiffness and damping has the same operator and preconditioner, to round-off."""
    once = cloth_text(16)
    spring = (
        "  - {type: spring, topology: {lattice: cloth, links: [structural, shear]}, k: 2000.0,\n"
        "     damping: 0.5}\n"
    )
    assert spring in once
    half = spring.replace("2000.0", "1000.0").replace("0.5}", "0.25}")
    twice = once.replace(spring, half + half)
    rng = np.random.default_rng(3)
    products = []
    for text in (once, twice):
        setup, stepper = swung_scene(text, 20)
        if products:  # the same state in both, so the same linearization
            stepper.y[:] = products[0][0]
        vecs = rng.standard_normal((3, setup.system.n, 3)) * (~setup.system.fixed)[None, :, None]
        a, b, direct = stepper.operator_products(vecs if not products else products[0][1])
        assert direct
        products.append((stepper.y.copy(), vecs, a, b))
    (_, _, a1, b1), (_, _, a2, b2) = products
    assert np.abs(a2 - a1).max() <= 1e-12 * np.abs(a1).max()
    assert np.abs(b2 - b1).max() <= 1e-9 * np.abs(b1).max()
    assert np.abs(b1).max() > 0.0


def test_a_hierarchy_of_one_level_is_block_jacobi():
    """Where the particles do not coarsen (here: MIN_PARTICLES above the cloth's size), the
    multigrid preconditioner is block Jacobi: B r = D^-1 r with D the 3x3 diagonal blocks of
    A (and 0 on pinned particles)."""
    with mock.patch.object(hierarchy, "MIN_PARTICLES", 10**9):
        _, stepper = swung(12, 5)
    n = stepper.system.n
    free = ~stepper.system.fixed
    r = np.random.default_rng(5).standard_normal((1, n, 3)) * free[None, :, None]
    eye = np.zeros((3 * n, n, 3))
    eye.reshape(3 * n, -1)[np.arange(3 * n), np.arange(3 * n)] = 1.0
    a, b, direct = stepper.operator_products(np.concatenate([eye, r]))
    assert not direct
    A = a[:-1].reshape(3 * n, -1).T
    expected = np.zeros((n, 3))
    for i in np.flatnonzero(free):
        block = A[3 * i : 3 * i + 3, 3 * i : 3 * i + 3]
        expected[i] = np.linalg.solve(0.5 * (block + block.T), r[0, i])
    assert np.abs(b[-1] - expected).max() <= 1e-10 * np.abs(expected).max()


def test_backward_euler_starts_cg_from_the_last_steps_extrapolated():
    """Each backward Euler solve starts from 2 dv_1 - dv_2 of the last two steps, with the
    stopping rule of a start from 0: on the swinging cloth CG takes fewer iterations than
    from 0, and both runs agree to the solves' tolerance."""
    _, warm = swung(16, 30)
    _, cold = swung(16, 30)
    its = {"warm": warm.stats["cg_iterations"], "cold": cold.stats["cg_iterations"]}
    assert its["warm"] == its["cold"]
    for _ in range(20):
        cold.c_known[0] = 0  # no guess: CG from 0
        cold.advance(1)
        warm.advance(1)
    spent = {k: st.stats["cg_iterations"] - its[k] for k, st in (("warm", warm), ("cold", cold))}
    assert spent["warm"] < 0.9 * spent["cold"]
    v = cold.y[1]
    assert np.abs(warm.y[1] - v).max() <= 1e-6 * np.abs(v).max()


def test_the_fine_sweeps_read_the_blocks_of_this_linearization_packed():
    """The fine level's Gauss-Seidel sweeps read A's blocks packed, six numbers each
    (fast/implicit_parallel.packed_couplings): the blocks are symmetric, and after every
    linearization the packed copy holds their upper triangles, not an earlier step's."""
    from particlesim.fast.implicit_hierarchy import A_PTR, ROW_OFF
    from particlesim.fast.implicit_parallel import packed_couplings

    _, stepper = swung(16, 30)
    hi, hb = stepper.hi, stepper.hb
    n = int(hi[hi[2 * ROW_OFF] + 1])
    fine = int(hi[hi[2 * A_PTR] + n])  # the fine level's entries: blocks 0 .. fine - 1
    upper = np.triu_indices(3)
    before = None
    for _ in range(2):
        blocks = hb[:fine]
        assert np.array_equal(blocks, blocks.transpose(0, 2, 1))
        packed = packed_couplings(hi, hb)[: 6 * fine].reshape(fine, 6)
        assert np.array_equal(packed, blocks[:, upper[0], upper[1]])
        if before is not None:
            assert not np.array_equal(packed, before)  # a new linearization, repacked
        before = packed.copy()
        stepper.advance(1)
