"""The implicit solvers' multigrid solve over threads (fast/implicit_parallel.py): the fine
rows' split into interiors and separators (fast/implicit_hierarchy.split_rows), the product with
A by chunks of springs, and results that do not depend on the thread count."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import particlesim.fast.implicit_hierarchy as hierarchy
from particlesim.build import load
from particlesim.fast.implicit_hierarchy import build_hierarchy, split_rows, spring_order
from particlesim.fast.implicit_operator import assemble, matvec
from particlesim.fast.implicit_parallel import direction_product
from particlesim.implementation import Engine
from tests.test_multigrid import cloth_text, swung


def pattern(n: int, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The symmetric CSR pattern (sorted columns, the diagonal included) of a graph."""
    rows = np.concatenate([np.arange(n), u, v])
    cols = np.concatenate([np.arange(n), v, u])
    key = np.unique(rows * n + cols)
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(ptr, key // n + 1, 1)
    return np.cumsum(ptr), (key % n).astype(np.int64)


def split_violations(ptr: np.ndarray, col: np.ndarray, bounds: np.ndarray) -> list[str]:
    """What is wrong with ``bounds`` as a split of the pattern: every row in one part, the
    interiors not empty, no coupling between two interiors or two separators."""
    n = len(ptr) - 1
    wrong = []
    if bounds[0] != 0 or bounds[-1] != n or (np.diff(bounds) < 0).any():
        return ["the parts do not cover the rows in order"]
    if (bounds[1::2] <= bounds[0::2]).any():
        wrong.append("an empty interior")
    # each row's part: 2 q for interior q, 2 q - 1 for separator q
    part = np.repeat(np.arange(len(bounds) - 1), np.diff(bounds))
    row = np.repeat(np.arange(n), np.diff(ptr))
    a, b = part[row], part[col]
    if ((a != b) & (a % 2 == 0) & (b % 2 == 0)).any():
        wrong.append("two interiors coupled")
    if ((a != b) & (a % 2 == 1) & (b % 2 == 1)).any():
        wrong.append("two separators coupled")
    return wrong


def lattice_edges(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Structural and shear links of a rows x cols lattice numbered row by row."""
    idx = np.arange(rows * cols).reshape(rows, cols)
    pairs = [
        (idx[:, :-1], idx[:, 1:]),
        (idx[:-1, :], idx[1:, :]),
        (idx[:-1, :-1], idx[1:, 1:]),
        (idx[:-1, 1:], idx[1:, :-1]),
    ]
    return (
        np.concatenate([p[0].ravel() for p in pairs]),
        np.concatenate([p[1].ravel() for p in pairs]),
    )


def test_a_lattice_splits_into_four_interiors_and_one_row_separators():
    u, v = lattice_edges(64, 64)
    ptr, col = pattern(64 * 64, u, v)
    bounds = split_rows(ptr, col)
    assert len(bounds) == 2 * hierarchy.PARTS
    assert split_violations(ptr, col, bounds) == []
    seps = bounds[2::2] - bounds[1:-1:2]
    assert (seps == 64).all()  # one lattice row each
    # the checker is not vacuous: separators left out (cuts only) couple two interiors
    broken = bounds.copy()
    broken[2::2] = broken[1:-1:2]
    assert "two interiors coupled" in split_violations(ptr, col, broken)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 400),
    band=st.integers(1, 40),
    density=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_every_split_of_a_banded_graph_is_valid(n, band, density, seed):
    """Random graphs with edges at most ``band`` apart: the split found is always valid (or
    one part), and narrow bands are split."""
    rng = np.random.default_rng(seed)
    m = int(density * n * band)
    u = rng.integers(0, n, m)
    v = np.clip(u + rng.integers(1, band + 1, m), 0, n - 1)
    ptr, col = pattern(n, u, v)
    bounds = split_rows(ptr, col)
    assert split_violations(ptr, col, bounds) == []
    if n >= 4 * 64 and band <= 8:
        assert len(bounds) == 2 * hierarchy.PARTS


def test_a_graph_without_a_split_is_one_part():
    n = 300
    u, v = np.meshgrid(np.arange(n), np.arange(n))
    keep = u < v
    ptr, col = pattern(n, u[keep], v[keep])  # everything coupled to everything
    assert split_rows(ptr, col).tolist() == [0, n]


def cloth_stepper(n: int, threads: int, steps: int):
    setup = load(cloth_text(n), text=True)
    setup.engine = Engine("compiled")
    setup.threads = threads
    stepper, impl = setup.choose_stepper()
    assert stepper.hv.ndim == 2  # the multigrid (n * n >= MULTIGRID_MIN)
    stepper.advance(steps)
    assert stepper.failure is None
    return stepper, impl


@pytest.mark.skipif(
    numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread on this machine"
)
def test_results_do_not_depend_on_the_thread_count():
    one, impl_one = cloth_stepper(36, 1, 25)
    two, impl_two = cloth_stepper(36, 2, 25)
    assert (impl_one.threads, impl_two.threads) == (1, 2)
    assert two.threads == 2
    assert np.array_equal(one.y, two.y)
    assert one.stats["cg_iterations"] == two.stats["cg_iterations"]
    assert one.numerical_dissipation == two.numerical_dissipation


def test_small_scenes_solve_on_one_thread():
    setup = load(cloth_text(12), text=True)
    setup.engine = Engine("compiled")
    setup.threads = 2
    stepper, impl = setup.choose_stepper()
    assert stepper.hv.ndim == 1 and stepper.threads == 1 and impl.threads == 1


@numba.njit(cache=False)
def _products(x, v, tau, m, free, prog, hi, hv, p, out_serial, out_threads):
    f_const, fl_on, fl_k, fl_c, fl_w, an_i, an_p, an_k, an_c, an_r, sp_i, sp_j, sp_k, sp_c, sp_r = (
        prog
    )
    n = x.shape[1]
    diag = np.empty((n, 3, 3))
    offd = np.empty((sp_i.shape[0], 3, 3))
    none = n < 0
    assemble(
        x, v, tau, none, m, free, fl_on, fl_k, fl_c, fl_w, an_i, an_p, an_k, an_c, an_r, sp_i,
        sp_j, sp_k, sp_c, sp_r, none, x, x, diag, offd, hi, hv,
    )  # fmt: skip
    matvec(diag, offd, sp_i, sp_j, free, p, out_serial)
    # the threaded product with its first search direction p = s free (p is 0 where pinned)
    direction_product(diag, offd, sp_i, sp_j, free, hi, p, p.copy(), 0.0, True, out_threads)


@pytest.mark.parametrize("ordered", [True, False])
def test_the_product_by_chunks_of_springs_is_the_serial_product(ordered):
    """The threaded product with A (springs inside each chunk, then the rest) equals the
    serial one to round-off, with pinned particles, and with springs not in chunk order
    (then all of them go through the serial pass)."""
    _, stepper = swung(16, 20, jacobian="exact")
    prog = stepper.prog
    x, v = stepper.y[0].copy(), stepper.y[1].copy()
    n = stepper.system.n
    sp_i, sp_j = prog[10], prog[11]
    assert (spring_order(n, sp_i, sp_j, stepper.c_free) == np.arange(len(sp_i))).all()
    hi = stepper.hi
    if not ordered:
        order = np.random.default_rng(3).permutation(len(sp_i))
        prog = tuple(a[order] if k >= 10 else a for k, a in enumerate(prog))
        hi = build_hierarchy(n, prog[10], prog[11], stepper.c_free).hi
    p = np.random.default_rng(4).standard_normal((n, 3)) * stepper.c_free[:, None]
    out_s, out_t = np.empty_like(p), np.empty_like(p)
    _products(x, v, stepper.h, stepper.c_m, stepper.c_free, prog, hi, stepper.hv, p, out_s, out_t)
    assert np.abs(out_s).max() > 0
    assert np.abs(out_t - out_s).max() <= 1e-12 * np.abs(out_s).max()
    assert (out_t[stepper.system.fixed] == 0).all()
