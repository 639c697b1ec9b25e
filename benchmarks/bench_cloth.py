"""Issue 13's targets: stiff cloth and chain steps with the implicit solvers.

* a hanging N x N cloth (structural + shear damped springs, k = 2000 N/m, c = 0.5 N s/m, total
  mass 1 kg, two top corners held by stiff anchors, gravity), ``backward_euler`` at h = 1/60 s,
  per step, against a scipy.sparse reference step of the same linearized system written here:
  assemble the 3x3 spring and anchor blocks (CSR), solve (M - h D - h^2 K) dv = h (f + h K v)
  with Jacobi-preconditioned CG (scipy.sparse.linalg.cg, rtol 1e-8), x += h (v + dv). Targets:
  32 x 32 at most 0.3x the reference step; 64 x 64 in real time (at most 16.7 ms per step);
* the bundled ``configs/stiff_chain.yaml`` with ``implicit_midpoint``: at most 1 ms per step.

Both sides step the same cloth from the same state, the reference advancing its own copy, for
the same number of steps, in the same process, interleaved (CPU time, medians; the 32 x 32
solve is serial, like scipy's). Every cloth is timed after its first second (``SETTLE``
steps, untimed): it falls from rest, flat and unstretched, and the solves are easy then (the
64 x 64 one takes a third of the iterations a step it takes swinging afterwards). The 64 x 64
cloth is timed twice: in its first swing (from step 62), the hardest solves of its run, and
after 10 s (``LATE`` steps), its swing damped, hanging stretched; the steps in between are
timed as one run each, so the three rows together cover its first 11 s. particlesim runs with ``cg_tol = 1e-8`` like the reference. The
64 x 64 cloth's multigrid solve runs over threads: it is timed in wall time, on one thread and
on every core this process may use, interleaved (its results do not depend on the thread
count). ``python -m benchmarks.bench_cloth [--smoke]``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks._common import (
    expect_engine,
    have,
    interleaved,
    main,
    report,
    wall_interleaved,
    wall_time,
)
from particlesim.build import Setup, load
from particlesim.implementation import Engine, resolve_threads

H = 1.0 / 60.0
K_SPRING = 2000.0
C_SPRING = 0.5
K_ANCHOR = 1.0e4
SETTLE = 60  # steps (1 s) before the cloths are timed: the fall from rest, then the swing
LATE = 600  # steps (10 s) before the large cloth is timed once more, its swing damped


def cloth_scene(n: int, solver: str = "backward_euler", cg_tol: float = 1e-8) -> str:
    """The benchmark cloth as scene text: n x n particles on a 1 m square in the vertical x-z
    plane, top corners anchored (stiff anchors at their initial positions), gravity."""
    return f"""
name: cloth{n}
duration: 100.0
h: {H!r}
solver: {{name: {solver}, cg_tol: {cg_tol!r}, jacobian: definite}}
particles:
  - lattice: {{name: cloth, shape: [{n}, {n}], origin: [-0.5, 0.0, 0.0],
               span: [[1.0, 0.0, 0.0], [0.0, 0.3, -0.954]], total_mass: 1.0}}
forces:
  - {{type: gravity, g: [0.0, 0.0, -9.81]}}
  - {{type: spring, topology: {{lattice: cloth, links: [structural, shear]}},
     k: {K_SPRING}, damping: {C_SPRING}}}
  - {{type: anchor, particles: [0], point: [-0.5, 0.0, 0.0], k: {K_ANCHOR}}}
  - {{type: anchor, particles: [{(n - 1) * n}], point: [0.5, 0.0, 0.0], k: {K_ANCHOR}}}
"""


class ScipyReferenceStep:
    """The reference backward Euler step with scipy.sparse (see the module docstring).

    Reads the spring and anchor parameters of ``setup``'s forces; ``y`` (2, 3, n) is its own
    state, advanced in place by :meth:`step`.
    """

    def __init__(self, setup: Setup, rtol: float = 1e-8):
        import scipy.sparse as sp
        from scipy.sparse.linalg import cg

        self.sp, self.cg = sp, cg
        forces = setup.system.forces
        self.g = forces[0].mg  # (3, n) N
        springs = forces[1]
        self.i, self.j = springs.i, springs.j
        self.k, self.c, self.r = springs.k, springs.c, springs.r
        self.anchors = [(int(f.idx[0]), f.point[:, 0], f.k) for f in forces[2:]]
        self.m = setup.system.m
        self.n = len(self.m)
        self.y = setup.state.y.copy()
        self.rtol = rtol
        self.iterations = 0
        # CSR pattern of the 3x3 blocks: (a,a), (b,b), (a,b), (b,a) of every spring
        p = np.arange(3)
        rows_blk = np.concatenate([self.i, self.j, self.i, self.j])
        cols_blk = np.concatenate([self.i, self.j, self.j, self.i])
        self.rows = (3 * rows_blk[:, None, None] + p[None, :, None] + 0 * p[None, None, :]).ravel()
        self.cols = (3 * cols_blk[:, None, None] + 0 * p[None, :, None] + p[None, None, :]).ravel()

    def blocks(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Spring forces on the first particles (P, 3) and the blocks K_p, D_p (P, 3, 3)."""
        xs, vs = x.T, v.T  # (n, 3)
        l = xs[self.i] - xs[self.j]
        ld = vs[self.i] - vs[self.j]
        dist = np.linalg.norm(l, axis=1)
        u = l / dist[:, None]
        uu = u[:, :, None] * u[:, None, :]
        eye = np.eye(3)[None]
        rate = np.einsum("pd,pd->p", ld, u)
        f = -(self.k * (dist - self.r) + self.c * rate)[:, None] * u
        # Baraff-Witkin's definite Jacobian: transverse stiffness 1 - r/|l| clamped at 0, the
        # damping's position derivative dropped (particlesim's jacobian: definite)
        t = np.maximum(1 - self.r / dist, 0.0)[:, None, None]
        kel = -self.k[:, None, None] * (t * eye + (1 - t) * uu)
        dmp = -self.c[:, None, None] * uu
        return f, kel, dmp

    def step(self) -> None:
        sp, n, h = self.sp, self.n, H
        x, v = self.y[0], self.y[1]
        f_pair, kp, dp = self.blocks(x, v)
        f = self.g.T.copy()  # (n, 3)
        np.add.at(f, self.i, f_pair)
        np.subtract.at(f, self.j, f_pair)
        kblk = np.concatenate([kp, kp, -kp, -kp])
        dblk = np.concatenate([dp, dp, -dp, -dp])
        a_rows, a_cols, a_vals = [], [], []
        for idx, point, k in self.anchors:
            f[idx] -= k * (x[:, idx] - point)
            for c in range(3):
                a_rows.append(3 * idx + c)
                a_cols.append(3 * idx + c)
                a_vals.append(-k)
        shape = (3 * n, 3 * n)
        K = sp.coo_matrix(
            (
                np.concatenate([kblk.ravel(), a_vals]),
                (np.concatenate([self.rows, a_rows]), np.concatenate([self.cols, a_cols])),
            ),
            shape=shape,
        ).tocsr()
        D = sp.coo_matrix((dblk.ravel(), (self.rows, self.cols)), shape=shape).tocsr()
        mass = np.repeat(self.m, 3)
        A = sp.diags(mass) - h * D - (h * h) * K
        vf = v.T.reshape(-1)
        b = h * (f.reshape(-1) + h * (K @ vf))
        inv_diag = 1.0 / A.diagonal()
        count = [0]

        def counted(_: np.ndarray) -> None:
            count[0] += 1

        dv, info = self.cg(
            A,
            b,
            rtol=self.rtol,
            atol=0.0,
            maxiter=10 * 3 * n,
            M=sp.diags(inv_diag),
            callback=counted,
        )
        if info != 0:
            raise RuntimeError(f"scipy cg did not converge (info {info})")
        self.iterations += count[0]
        v1 = vf + dv
        self.y[1] = v1.reshape(n, 3).T
        self.y[0] = x + h * self.y[1]


def _per_step(stepper, steps: int, rounds: int, extra: dict | None = None) -> dict[str, float]:
    """Median CPU seconds per step of ``stepper`` (and of the ``extra`` variants, each taking
    ``steps`` steps per round), interleaved."""
    variants = {"particlesim": lambda: stepper.advance(steps)}
    variants.update(extra or {})
    t = interleaved(variants, rounds)
    return {k: v / steps for k, v in t.items()}


def _engine(setup: Setup, engine: str, settle: int = 0):
    """The stepper of ``setup`` on ``engine``, compiled, after one step and ``settle`` more
    (all outside the timings)."""
    setup.engine = Engine(engine)
    stepper, impl = setup.choose_stepper()
    expect_engine(stepper, impl, engine == "compiled")
    stepper.advance(1 + settle)  # compile / load the kernels, first linearization
    return stepper


def _threads(stepper) -> str:
    """'1 thread' or 'k threads': what the stepper's solve ran on."""
    return f"{stepper.threads} thread" + ("s" if stepper.threads != 1 else "")


def _its(stepper, before: tuple[int, int]) -> float:
    its, steps = before
    return (stepper.stats.get("cg_iterations", 0) - its) / max(stepper.steps - steps, 1)


def _real_time_rows(
    label: str,
    tol: float,
    runs: dict,
    seconds: dict,
    steps: int,
    before: dict,
) -> list[list[object]]:
    """The large cloth's rows against real time: per thread count of ``runs`` (once where
    both ran serially, a small smoke cloth), ms a step from ``seconds`` over ``steps``, and
    CG iterations a step since ``before``."""
    out: list[list[object]] = []
    shown = set()
    for threads, st in runs.items():
        if st.threads in shown:
            continue
        shown.add(st.threads)
        ms = 1e3 * seconds[threads] / steps
        out.append(
            [
                label,
                f"backward_euler, compiled, cg_tol {tol:g}, {_threads(st)} (wall time)",
                ms,
                _its(st, before[threads]),
                f"{ms / 16.7:.2f}x real time",
                "<= 16.7 ms",
            ]
        )
    return out


def run(smoke: bool = False) -> str:
    small, large = (6, 8) if smoke else (32, 64)
    steps, rounds = (2, 1) if smoke else (10, 5)
    settle = 2 if smoke else SETTLE
    late = settle + 1 + steps * (rounds + 1) + 2 if smoke else LATE  # after the swing window
    rows: list[list[object]] = []
    # target 1: small x small cloth against the scipy.sparse reference, and the numpy engine
    setup = load(cloth_scene(small), text=True)
    setup.threads = 1  # like scipy's solve: one thread (CPU time)
    compiled = _engine(setup, "compiled", settle)
    extra = {}
    ref = None
    if have("scipy"):
        ref = ScipyReferenceStep(setup)
        ref.y[...] = compiled.y  # from the same state
        ref.step()
        extra["scipy"] = lambda: [ref.step() for _ in range(steps)]
    before = (compiled.stats["cg_iterations"], compiled.steps)
    ref_its0 = ref.iterations if ref is not None else 0
    t = _per_step(compiled, steps, rounds, extra)
    springs = len(setup.system.forces[1].i)
    label = f"{small}x{small} cloth ({small * small} particles, {springs} springs)"
    ref_ms = 1e3 * t["scipy"] if ref is not None else None
    ref_its = (ref.iterations - ref_its0) / (steps * (rounds + 1)) if ref is not None else None
    rows.append(
        [
            label,
            "backward_euler, compiled, 1 thread",
            1e3 * t["particlesim"],
            _its(compiled, before),
            f"{1e3 * t['particlesim'] / ref_ms:.3f}x scipy.sparse" if ref_ms else "n/a",
            "<= 0.3x",
        ]
    )
    if ref is not None:
        rows.append([label, "scipy.sparse reference (Jacobi PCG)", ref_ms, ref_its, "1", ""])
    numpy_setup = load(cloth_scene(small), text=True)
    numpy_stepper = _engine(numpy_setup, "numpy", settle)
    before = (numpy_stepper.stats["cg_iterations"], numpy_stepper.steps)
    tn = _per_step(numpy_stepper, 1 if not smoke else 1, 1 if not smoke else 1)
    rows.append(
        [
            label,
            "backward_euler, numpy",
            1e3 * tn["particlesim"],
            _its(numpy_stepper, before),
            f"{1e3 * tn['particlesim'] / ref_ms:.3f}x scipy.sparse" if ref_ms else "n/a",
            "",
        ]
    )
    # target 2: large x large cloth in real time (the reference's tolerance, and a game's), on
    # one thread and on every thread this process may use, wall time, interleaved (the same
    # cloth from the same state on both; the results do not depend on the thread count)
    cores = resolve_threads(None)
    for tol in (1e-8, 1e-3):
        runs = {}
        for threads in sorted({1, cores}):
            big = load(cloth_scene(large, cg_tol=tol), text=True)
            big.threads = threads
            runs[threads] = _engine(big, "compiled", settle)
        springs = len(big.system.forces[1].i)
        label = f"{large}x{large} cloth ({large * large} particles, {springs} springs)"
        # twice: in the cloth's first swing, and once it has settled (the swing damped); the
        # steps in between timed too (one run each: hundreds of steps), so the three rows
        # together are the cloth's first 11 s
        for when, upto in (("swinging", None), ("settled", late)):
            if upto is not None:
                before = {k: (st.stats["cg_iterations"], st.steps) for k, st in runs.items()}
                first = next(iter(runs.values())).steps + 1
                between = {
                    k: wall_time(lambda st=st, upto=upto: st.advance(upto - st.steps))
                    for k, st in runs.items()
                }
                rows += _real_time_rows(
                    f"{label}, in between (steps {first}-{upto}, one run)",
                    tol, runs, between, upto - first + 1, before,
                )  # fmt: skip
            before = {k: (st.stats["cg_iterations"], st.steps) for k, st in runs.items()}
            first = next(iter(runs.values())).steps + 1
            tb = wall_interleaved(
                {k: (lambda st=st: st.advance(steps)) for k, st in runs.items()}, rounds
            )
            last = next(iter(runs.values())).steps
            rows += _real_time_rows(
                f"{label}, {when} (steps {first}-{last})", tol, runs, tb, steps, before
            )
    # no target: the bundled cloth.yaml at large x large, draping over its sphere (its
    # contacts held in the solve: more solves a step, the multigrid set up for the filtered
    # system), wall time on every core, timed once the drape has begun
    drape = load("cloth", overrides={"particles.0.lattice.shape": [large, large]})
    drape.threads = cores
    st = _engine(drape, "compiled")
    st.advance(2 if smoke else 44)  # the cloth reaches the sphere after about 15 steps
    sphere = drape.system.post_step[0]
    before = (st.stats["cg_iterations"], st.steps)
    n = 2 if smoke else 30
    td = wall_interleaved({"drape": lambda: st.advance(n)}, 1 if smoke else 2)["drape"]
    rows.append(
        [
            f"cloth.yaml at {large}x{large}, draping ({len(sphere.held)} contacts held)",
            f"backward_euler, compiled, cg_tol 1e-8, {_threads(st)} (wall time)",
            1e3 * td / n,
            _its(st, before),
            "",
            "",
        ]
    )
    # target 3: the bundled stiff chain with implicit_midpoint
    chain = load(
        str(Path(__file__).resolve().parent.parent / "configs" / "stiff_chain.yaml"),
        overrides={"duration": 1000.0},  # enough steps for every round
    )
    st = _engine(chain, "compiled")
    before = (st.stats["cg_iterations"], st.steps)
    n = 20 if smoke else 200
    tc = _per_step(st, n, rounds)
    rows.append(
        [
            "stiff_chain.yaml (8 beads)",
            "implicit_midpoint, compiled",
            1e3 * tc["particlesim"],
            _its(st, before),
            "",
            "<= 1 ms",
        ]
    )
    return report(
        "Implicit steps (ms per step, median: CPU time, wall time where marked; h = 1/60 s for "
        "the cloths, 0.02 s for the chain)",
        ["scene", "solver", "ms / step", "CG its / step", "ratio", "target"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
