"""Target 1: fixed-step rk4 on small scenes, per step, against scipy solve_ivp RK45 per
accepted step (same derivative written in numpy for scipy).

Scenes: one particle in gravity with linear drag, and three bodies with mutual gravity.
``python -m benchmarks.bench_small [--smoke]``.
"""

from __future__ import annotations

import numpy as np

from benchmarks._common import have, interleaved, main, make_stepper, ratio, report
from particlesim.build import load

ONE = """
duration: {T}
h: 1.0e-3
solver: rk4
particles:
  - {{position: [0.0, 0.0, 0.0], velocity: [7.0, 7.0, 0.0], mass: 1.0}}
forces:
  - {{type: gravity, g: [0.0, -9.81, 0.0]}}
  - {{type: drag, k: 0.5}}
"""

THREE = """
duration: {T}
h: 1.0e-3
solver: rk4
particles:
  - {{position: [0.97000436, -0.24308753, 0.0], velocity: [0.466203685, 0.43236573, 0.0], mass: 1.0}}
  - {{position: [-0.97000436, 0.24308753, 0.0], velocity: [0.466203685, 0.43236573, 0.0], mass: 1.0}}
  - {{position: [0.0, 0.0, 0.0], velocity: [-0.93240737, -0.86473146, 0.0], mass: 1.0}}
forces:
  - {{type: nbody, G: 1.0}}
"""


def rhs_one(t, s):
    """Hand-written numpy derivative of ONE for scipy: s = [x (3), v (3)], m = 1, k = 0.5."""
    v = s[3:]
    return np.concatenate([v, np.array([0.0, -9.81, 0.0]) - 0.5 * v])


def rhs_three(t, s):
    """Hand-written numpy derivative of THREE for scipy: s = [x (3, 3), v (3, 3)], G = m = 1."""
    x = s[:9].reshape(3, 3)
    dx = x[None, :, :] - x[:, None, :]  # x_j - x_i
    r2 = np.einsum("ijk,ijk->ij", dx, dx)
    np.fill_diagonal(r2, np.inf)
    a = np.einsum("ijk,ij->ik", dx, r2**-1.5)
    return np.concatenate([s[9:], a.reshape(-1)])


def run(smoke: bool = False) -> str:
    steps = 200 if smoke else 20000
    rounds = 2 if smoke else 7
    rows = []
    for label, text, f in (
        ("1 particle, gravity + drag", ONE, rhs_one),
        ("3 bodies, nbody", THREE, rhs_three),
    ):
        setup = load(text.format(T=steps * 1e-3), text=True)
        y0 = setup.state.y

        def particlesim_rk4(fast: bool, setup=setup, y0=y0):
            st = make_stepper(setup, compiled=fast)
            st.advance(st.n_steps)
            assert st.steps == steps

        variants = {
            "particlesim rk4 (compiled)": lambda f=particlesim_rk4: f(True),
            "particlesim rk4 (numpy)": lambda f=particlesim_rk4: f(False),
        }
        accepted = {}
        if have("scipy"):
            from scipy.integrate import solve_ivp

            s0 = np.concatenate([setup.state.x.reshape(-1), setup.state.v.reshape(-1)])
            np.testing.assert_allclose(  # the hand-written derivative is the scene's
                f(0.0, s0)[len(s0) // 2 :],
                setup.system(0.0, y0)[1].T.reshape(-1),
                rtol=1e-12,
            )

            def rk45(f=f, s0=s0, T=setup.duration, accepted=accepted):
                r = solve_ivp(f, (0.0, T), s0, method="RK45", rtol=1e-6, atol=1e-9)
                accepted["n"] = len(r.t) - 1

            variants["scipy RK45 (per accepted step)"] = rk45
        med = interleaved(variants, rounds)
        per_step = {k: v / steps for k, v in med.items()}
        if "scipy RK45 (per accepted step)" in med:
            per_step["scipy RK45 (per accepted step)"] = med[
                "scipy RK45 (per accepted step)"
            ] / max(accepted["n"], 1)
        ref = per_step.get("scipy RK45 (per accepted step)")
        for name, t in per_step.items():
            rows.append([label, name, t * 1e6, ratio(t, ref, "n/a (scipy not installed)")])
    return report(
        "Target 1: small scenes, time per step (µs); target ≤ 0.25× scipy RK45",
        ["scene", "variant", "µs / step", "× scipy RK45"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
