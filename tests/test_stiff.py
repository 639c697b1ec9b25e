"""Issue 13: compiled implicit solvers, pins, lattices, and the implicit energy bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

import particlesim
from particlesim.config.errors import SceneError
from particlesim.fast.implicit import implicit_stepper
from particlesim.forces.anchor import Anchor
from particlesim.forces.drag import LinearDrag
from particlesim.forces.gravity import UniformGravity
from particlesim.forces.spring import DampedSprings
from particlesim.forces.wind import Wind
from particlesim.implementation import Engine
from particlesim.solvers import SOLVERS
from particlesim.solvers.base import FixedStepper
from particlesim.solvers.implicit import BackwardEulerStepper, ImplicitMidpointStepper
from particlesim.state import pack
from particlesim.system import System

IMPLICIT = ("backward_euler", "implicit_midpoint")


def random_system(seed: int, n: int = 6, d: int = 3, pinned: bool = False):
    """Random damped springs (all stretched), an anchor, gravity, drag and wind."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d))
    v = 0.3 * rng.normal(size=(n, d))
    m = rng.uniform(0.5, 2.0, size=n)
    pairs = [(i, i + 1) for i in range(n - 1)] + [(0, n - 1), (1, n - 2)]
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    dist = np.linalg.norm(x[i] - x[j], axis=1)
    forces = [
        UniformGravity(np.array([0.0, -9.81, 0.3][:d]), m),
        DampedSprings(
            i, j, rng.uniform(50, 200, len(i)), rng.uniform(0.1, 1.0, len(i)), 0.8 * dist
        ),
        Anchor(np.array([0]), np.zeros(d), 80.0, 0.2, 0.0),
        Anchor(np.array([2, 3]), np.ones(d), 60.0, 0.0, 0.4),
        LinearDrag(0.05),
        Wind(np.array([1.0, 0.0, -0.5][:d]), 0.02, 0.01, np.array([1, 4])),
    ]
    fixed = np.zeros(n, dtype=bool)
    if pinned:
        fixed[[1, 4]] = True
        v[fixed] = 0.0
    return System(forces, m, d, fixed=fixed), pack(x, v)


def total_force(system: System, x, v):
    out = np.zeros_like(x)
    return system.force(x, v, out).copy()


def dense_jacobians(system: System, x, v, eps: float = 1e-6):
    """K = dF/dx and D = dF/dv (dn x dn, flattened row-major over (d, n)) by central
    differences of the numpy forces: independent of any jvp."""
    size = x.size
    K = np.zeros((size, size))
    D = np.zeros((size, size))
    for k in range(size):
        e = np.zeros(size)
        e[k] = eps
        e = e.reshape(x.shape)
        K[:, k] = (
            (total_force(system, x + e, v) - total_force(system, x - e, v)) / (2 * eps)
        ).ravel()
        D[:, k] = (
            (total_force(system, x, v + e) - total_force(system, x, v - e)) / (2 * eps)
        ).ravel()
    return K, D


def dense_backward_euler(system: System, y, h):
    x0, v0 = y[0], y[1]
    K, D = dense_jacobians(system, x0, v0)
    M = np.diag(np.tile(system.m, system.d))
    free = np.tile(~system.fixed, system.d)
    A = M - h * D - h * h * K
    b = h * (total_force(system, x0, v0).ravel() + h * K @ v0.ravel())
    # the filtered system: pinned particles' velocity change is 0
    dv = np.zeros_like(b)
    dv[free] = np.linalg.solve(A[np.ix_(free, free)], b[free])
    v1 = v0 + dv.reshape(v0.shape)
    return np.stack([x0 + h * v1, v1])


def dense_midpoint(system: System, y, h):
    """The implicit midpoint rule solved by dense Newton with the FD Jacobian."""
    x0, v0 = y[0], y[1]
    M = np.diag(np.tile(system.m, system.d))
    free = np.tile(~system.fixed, system.d)
    vm = v0.copy()
    for _ in range(50):
        xm = x0 + 0.5 * h * vm
        F = total_force(system, xm, vm).ravel()
        G = M @ (vm - v0).ravel() - 0.5 * h * F
        K, D = dense_jacobians(system, xm, vm)
        J = M - 0.5 * h * D - 0.25 * h * h * K
        step = np.zeros_like(G)
        step[free] = np.linalg.solve(J[np.ix_(free, free)], -G[free])
        vm = vm + step.reshape(vm.shape)
        if np.max(np.abs(step)) < 1e-14 * max(1.0, np.max(np.abs(vm))):
            break
    return np.stack([x0 + h * vm, 2 * vm - v0])


@pytest.mark.parametrize("solver", IMPLICIT)
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("pinned", [False, True])
def test_implicit_step_equals_dense_reference(solver, seed, pinned):
    """One step of each engine against a dense-matrix step with a finite-difference Jacobian
    (backward Euler: its linear system; implicit midpoint: its nonlinear equation)."""
    system, y = random_system(seed, pinned=pinned)
    h = 0.05
    ref = (dense_backward_euler if solver == "backward_euler" else dense_midpoint)(system, y, h)
    options = {"cg_tol": 1e-13, "jacobian": "exact"}
    numpy_stepper = SOLVERS[solver].make(system, y, 0.0, h, h, **options)
    compiled = implicit_stepper(solver, system, y, 0.0, h, h, options)
    assert compiled.compiled
    for st in (numpy_stepper, compiled):
        st.advance(1)
        assert st.failure is None
        # backward Euler: the FD Jacobian's error (~1e-9 relative) enters the step linearly;
        # implicit midpoint: the converged solution does not depend on the Jacobian
        tol = 1e-7 if solver == "backward_euler" else 1e-10
        np.testing.assert_allclose(st.y, ref, rtol=0, atol=tol * max(1.0, np.abs(ref).max()))
    np.testing.assert_allclose(compiled.y, numpy_stepper.y, rtol=0, atol=1e-11)


def test_a_broken_jacobian_fails_the_dense_reference():
    """The comparison above can fail: drop the springs' damping from the compiled operator
    (a wrong D) and backward Euler's step moves away from the dense reference."""
    system, y = random_system(0)
    h = 0.05
    ref = dense_backward_euler(system, y, h)
    compiled = implicit_stepper(
        "backward_euler", system, y, 0.0, h, h, {"cg_tol": 1e-13, "jacobian": "exact"}
    )
    compiled.program.sp_c[:] = 0.0  # the kernels read these arrays: D_p = 0 and no damping force
    compiled.advance(1)
    assert np.abs(compiled.y - ref).max() > 1e-4


SPRINGY = """
duration: 0.05
h: {h}
solver: {solver}
particles:
  - {{position: [0.0, 0.0, 0.0], fixed: true}}
  - {{position: [1.0, 0.0, 0.0], velocity: [0.0, 0.5, 0.0]}}
  - {{position: [1.0, 1.0, 0.0]}}
  - {{position: [0.0, 1.0, 0.2], fixed: true}}
forces:
  - {{type: gravity, g: [0.0, -9.81, 0.0]}}
  - {{type: spring, pairs: [[0, 1], [1, 2], [2, 3], [0, 2]], k: 400.0}}
  - {{type: anchor, particles: [0, 2], point: [0.5, 0.5, 0.0], k: 30.0}}
"""


def make(setup, engine: str):
    """The run's stepper on ``engine`` (the implicit solvers: compiled there, always)."""
    setup.engine = Engine(engine)
    st = setup.make_stepper()
    if setup.solver.name in IMPLICIT:
        assert getattr(st, "compiled", False) == (engine == "compiled")
    return st


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
@pytest.mark.parametrize("solver", list(SOLVERS))
def test_pinned_particles_stay_put_to_the_bit(solver, engine):
    setup = particlesim.load(SPRINGY.format(h=1e-3, solver=solver), text=True)
    fixed = setup.system.fixed
    assert fixed.tolist() == [True, False, False, True]
    y0 = setup.state.y.copy()
    st = make(setup, engine)
    st.advance(50)
    assert st.failure is None
    assert np.array_equal(st.y[:, :, fixed], y0[:, :, fixed])  # to the bit
    assert np.abs(st.y[0][:, ~fixed] - y0[0][:, ~fixed]).max() > 1e-4  # the others move


def test_a_fixed_particle_with_a_velocity_is_a_located_error():
    text = SPRINGY.format(h=1e-3, solver="rk4").replace(
        "{position: [0.0, 0.0, 0.0], fixed: true}",
        "{position: [0.0, 0.0, 0.0], velocity: [1, 0, 0], fixed: true}",
    )
    with pytest.raises(SceneError) as err:
        particlesim.load(text, text=True)
    assert "particles[0].velocity: a fixed particle never moves" in str(err.value.problems[0])


CLOTH = """
duration: {T}
h: {h}
solver: {{name: {solver}, jacobian: definite, cg_tol: 1.0e-10}}
particles:
  - lattice: {{name: cloth, shape: [{n}, {n}], origin: [-0.5, 0.0, 0.0],
               span: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], total_mass: 0.5,
               fixed: [[0, 0], [-1, 0]]}}
forces:
  - {{type: gravity, g: [0.0, 0.0, -9.81]}}
  - {{type: spring, topology: {{lattice: cloth, links: [structural, shear]}}, k: 300.0, damping: 0.5}}
  - {{type: spring, topology: {{lattice: cloth, links: [bending]}}, k: 20.0, damping: 0.05}}
  - {{type: drag, k: 0.05}}
"""


def test_lattice_and_topology_build_the_cloth_links():
    setup = particlesim.load(CLOTH.format(T=1, h=0.01, solver="backward_euler", n=5), text=True)
    assert setup.state.n == 25
    structural_shear, bending = setup.system.forces[1], setup.system.forces[2]
    assert len(structural_shear.i) == 2 * 5 * 4 + 2 * 4 * 4  # 40 structural + 32 shear
    assert len(bending.i) == 2 * 5 * 3
    assert setup.system.fixed.nonzero()[0].tolist() == [0, 20]  # lattice [0, 0] and [4, 0]
    assert sorted(setup.groups["cloth"].tolist()) == list(range(25))
    # rest lengths are the initial spacings: the structural links 1/4 m apart
    np.testing.assert_allclose(np.sort(structural_shear.r)[:40], 0.25)
    x = setup.state.x
    np.testing.assert_allclose(x[24], [0.5, 0.0, -1.0])  # lattice [4, 4]: origin + both spans


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("links: [bending]", "links: [bendin]", "forces[2].topology.links[0]: "),
        (
            "topology: {lattice: cloth, links: [bending]}",
            "topology: {lattice: clth, links: [bending]}",
            "forces[2].topology.lattice: unknown lattice 'clth' (lattices: cloth)",
        ),
        (
            "fixed: [[0, 0], [-1, 0]]",
            "fixed: [[0, 0], [5, 0]]",
            "particles[0].lattice.fixed[1]: lattice index [5, 0] is outside the shape [5, 5]",
        ),
        (
            "total_mass: 0.5",
            "total_mass: 0.5, mass: 1",
            "particles[0].lattice.total_mass: give mass",
        ),
        (
            "span: [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]",
            "span: [[1.0, 0.0, 0.0]]",
            "particles[0].lattice.span: expected one vector per lattice axis (2), got 1",
        ),
    ],
)
def test_lattice_errors_are_located(old, new, message):
    text = CLOTH.format(T=1, h=0.01, solver="backward_euler", n=5)
    assert old in text
    with pytest.raises(SceneError) as err:
        particlesim.load(text.replace(old, new), text=True)
    lines = [str(p) for p in err.value.problems]
    assert any(message in line for line in lines), lines
    assert all(line.startswith("<scene>:") for line in lines)


def test_cloth_rest_sag_agrees_with_a_much_smaller_step():
    """The hanging cloth comes to rest at the same sag with h = 1/60 s and h = 1/600 s
    (backward Euler's fixed point is F(x) = 0 whatever h; it only gets there differently)."""
    sags = []
    for h, steps in ((1 / 60, 300), (1 / 600, 3000)):
        setup = particlesim.load(CLOTH.format(T=5.0, h=h, solver="backward_euler", n=6), text=True)
        st = implicit_stepper(
            "backward_euler", setup.system, setup.state.y, 0.0, 5.0, h, dict(setup.solver_options)
        )
        st.advance(steps)
        assert st.failure is None
        assert np.abs(st.y[1]).max() < 1e-3  # at rest
        sags.append(-st.y[0][2].min())
    assert sags[0] > 1.0  # it sagged below its initial 1 m drop
    assert sags[0] == pytest.approx(sags[1], rel=1e-4)


def test_compiled_and_numpy_cloth_agree_with_a_sphere_collider():
    text = (
        CLOTH.format(T=0.5, h=1 / 60, solver="backward_euler", n=5).replace(
            "[0.0, 0.0, -1.0]]",
            "[0.0, 1.0, 0.0]]",  # a horizontal sheet, falling onto the sphere
        )
        + "colliders:\n  - {type: sphere, center: [0.0, 0.5, -0.5], radius: 0.3, friction: 0.3}\n"
    )
    a = particlesim.load(text, text=True)
    b = particlesim.load(text, text=True)
    na = SOLVERS["backward_euler"].make(
        a.system, a.state.y, 0.0, a.duration, a.h, **a.solver_options
    )
    cb = implicit_stepper(
        "backward_euler", b.system, b.state.y, 0.0, b.duration, b.h, dict(b.solver_options)
    )
    na.advance(100)
    cb.advance(100)
    assert na.failure is None and cb.failure is None and cb.done
    assert sum(e.collisions for e in b.system.post_step) > 0
    np.testing.assert_allclose(cb.y, na.y, rtol=0, atol=1e-7)
    assert cb.energy_dissipated == pytest.approx(na.energy_dissipated, rel=1e-6)


CHAIN = """
duration: 2.0
h: 0.02
solver: {solver}
particles:
  - {{position: [0.0, 0.0]}}
  - {{position: [1.0, 0.0]}}
  - {{position: [2.0, 0.3]}}
  - {{position: [3.0, 0.0]}}
  - {{position: [4.2, 0.0]}}
  - {{position: [5.0, 0.0]}}
forces:
  - {{type: spring, pairs: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]], k: 1.0e4, damping: {c}, rest_length: 1.0}}
  - {{type: anchor, particles: [0], point: [0, 0], k: 1.0e4, damping: {c}}}
"""


class TrapezoidMidpoint(ImplicitMidpointStepper):
    """A deliberately wrong quadrature: the trapezoid rule on the step's ends."""

    _dissipated_in_step = FixedStepper._dissipated_in_step


def _errors(stepper, system):
    e0 = system.kinetic_energy(stepper.y) + system.potential_energy(stepper.y)
    energy = balance = closing = 0.0
    while not stepper.done:
        stepper.advance(1)
        e = system.kinetic_energy(stepper.y) + system.potential_energy(stepper.y)
        energy = max(energy, abs(e - e0))
        balance = max(balance, abs(e + stepper.energy_dissipated - e0))
        closing = max(
            closing, abs(e + stepper.energy_dissipated + stepper.numerical_dissipation - e0)
        )
    return energy / e0, balance / e0, closing / e0


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_damped_chain_balance_at_h_omega_4_stays_within_the_conservative_error(engine):
    """k = 1e4, m = 1 (omega = 2 sqrt(k/m) = 200 rad/s, h omega = 4), c = 1: the implicit
    midpoint rule's K + U + dissipated stays within its own conservative energy error (the
    same chain undamped); the trapezoid rule on the step's ends does not."""
    results = {}
    for c in (0.0, 1.0):
        setup = particlesim.load(CHAIN.format(solver="implicit_midpoint", c=c), text=True)
        st = make(setup, engine)
        results[c] = _errors(st, setup.system)
    conservative = results[0.0][0]
    damped_balance = results[1.0][1]
    assert 1e-3 < conservative < 0.5
    assert damped_balance <= 1.5 * conservative
    setup = particlesim.load(CHAIN.format(solver="implicit_midpoint", c=1.0), text=True)
    wrong = TrapezoidMidpoint(setup.system, setup.state.y, 0.0, 2.0, 0.02)
    assert _errors(wrong, setup.system)[1] > 5 * conservative


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_backward_euler_numerical_damping_is_reported_separately(engine):
    """Backward Euler loses most of the chain's energy numerically: that is its conservative
    energy error, it is in ``numerical_dissipation`` and not in the physical dissipation, and
    K + U + dissipated + numerical closes to the nonlinearity of the springs."""
    out = {}
    for c in (0.0, 1.0):
        setup = particlesim.load(CHAIN.format(solver="backward_euler", c=c), text=True)
        st = make(setup, engine)
        out[c] = (_errors(st, setup.system), st)
    (energy0, _, closing0), st0 = out[0.0]
    (_, balance1, closing1), st1 = out[1.0]
    assert st0.energy_dissipated == 0.0 and st0.numerical_dissipation > 0.5 * 419
    assert balance1 <= 1.05 * energy0  # within the method's conservative energy error
    assert closing0 < 0.05 and closing1 < 0.05  # the numerical damping accounts for the rest


LINEAR = """
duration: 1.0
h: 0.05
solver: backward_euler
particles:
  - {position: [1.0, 0.0], velocity: [0.0, 2.0], mass: 1.5}
  - {position: [0.0, -1.0], velocity: [1.0, 0.0], mass: 0.5}
forces:
  - {type: anchor, point: [0, 0], k: 400.0, damping: 0.3}
  - {type: drag, k: 0.2}
  - {type: gravity, g: [0.0, -9.81]}
"""


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_backward_euler_books_close_to_round_off_for_linear_forces(engine):
    setup = particlesim.load(LINEAR, text=True)
    st = make(setup, engine)
    _, balance, closing = _errors(st, setup.system)
    assert balance > 0.1  # h omega = 0.8 to 1.4: a large numerical loss
    assert closing < 1e-12
    # and a deliberately wrong quadrature (the trapezoid on the ends) does not close
    setup = particlesim.load(LINEAR, text=True)

    class Wrong(BackwardEulerStepper):
        _dissipated_in_step = FixedStepper._dissipated_in_step

    w = Wrong(setup.system, setup.state.y, 0.0, 1.0, 0.05)
    assert _errors(w, setup.system)[2] > 1e-4


def test_run_summary_and_file_report_numerical_dissipation(tmp_path):
    import h5py

    setup = particlesim.load(LINEAR, text=True)
    summary = particlesim.run(setup, tmp_path / "be", plots=False)
    assert summary.numerical_dissipation is not None and summary.numerical_dissipation > 0
    with h5py.File(summary.output, "r") as f:
        series = f["observables/numerical_dissipation/value"][:]
        assert series[0] == 0.0 and series[-1] == pytest.approx(summary.numerical_dissipation)
        assert "numerical_dissipation" in f["parameters/particlesim"].attrs
    mid = particlesim.load(LINEAR.replace("backward_euler", "implicit_midpoint"), text=True)
    assert particlesim.run(mid, tmp_path / "mid", plots=False).numerical_dissipation is None


@pytest.mark.parametrize("solver", ["backward_euler", "implicit_midpoint"])
def test_compiled_implicit_kernels_fold_the_energy_statistics_of_every_step(solver):
    """Without post-step effects the compiled implicit kernels take many steps a call and fold
    each step's K + U (their compiled potential) into the per-step energy statistics: the
    same statistics as the numpy energies of every step, one step a call, and the same
    trajectory to the bit."""
    text = f"""
name: chain
duration: 1.0
h: 0.02
solver: {{name: {solver}}}
particles:
  - {{position: [0.0, 0.0], fixed: true}}
  - {{position: [0.1, -0.02]}}
  - {{position: [0.2, -0.05]}}
  - {{position: [0.3, -0.02], mass: 2.0}}
forces:
  - {{type: gravity, g: [0.0, -9.81]}}
  - {{type: spring, pairs: [[0, 1], [1, 2], [2, 3]], k: 400.0, damping: 0.3, rest_length: 0.1}}
  - {{type: anchor, particles: [3], point: [0.35, 0.0], k: 50.0, damping: 0.1}}
  - {{type: drag, k: 0.05}}
"""
    steppers = []
    for _ in range(2):
        setup = particlesim.load(text, text=True)
        setup.engine = Engine("compiled")
        st = setup.make_stepper()
        assert st.compiled and not setup.system.post_step
        st.start_energy_tracking()
        steppers.append((setup, st))
    (_, fused), (setup, ref) = steppers
    fused.advance(50)  # one call: the kernel folds the statistics
    stats = {"dev": 0.0, "bal": abs(ref.energy_dissipated), "scale": 0.0}
    e0 = ref.energy_e0
    for _ in range(50):  # one step a call, the statistics from numpy's energies
        track, ref.track_energy = ref.track_energy, False
        ref.advance(1)
        ref.track_energy = track
        ke, pe = setup.system.kinetic_energy(ref.y), setup.system.potential_energy(ref.y)
        stats["dev"] = max(stats["dev"], abs(ke + pe - e0))
        stats["bal"] = max(stats["bal"], abs(ke + pe + ref.energy_dissipated - e0))
        stats["scale"] = max(stats["scale"], abs(ke) + abs(pe))
    np.testing.assert_array_equal(fused.y, ref.y)
    assert fused.steps == ref.steps == 50
    assert fused.energy_dissipated == ref.energy_dissipated > 0.0
    tol = 1e-12 * stats["scale"]
    assert abs(fused.energy_max_deviation - stats["dev"]) <= tol
    assert abs(fused.energy_max_balance_deviation - stats["bal"]) <= tol
    assert fused.energy_max_scale == pytest.approx(stats["scale"], rel=1e-12)
    assert fused.energy_now == pytest.approx((ke, pe), rel=1e-12, abs=1e-12 * stats["scale"])
    assert stats["dev"] > 1e3 * tol  # the statistics are not trivially 0
