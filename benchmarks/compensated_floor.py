"""Convergence with and without compensated (Kahan) summation, down to the round-off floor.

Runs x'' = -4 x (anchor, k = 4, m = 1) from x = 1 to t = 1 with fixed-step solvers at
N = 2^4 ... 2^MAX steps, plain and with ``compensated: true``, and prints the error at t = 1
(against cos 2t) as a table with the same-run ratio plain / compensated; with ``--plot PATH`` it
also draws the convergence plot (log error against log h). At large N the plain curve turns up
(round-off of y + h*sum(b k) accumulates ~ N eps) while the compensated one stays near eps.

    python benchmarks/compensated_floor.py --max-exp 16 --plot results/compensated_floor.png
"""

from __future__ import annotations

import argparse

import numpy as np

from particlesim.build import load

SCENE = """
duration: 1.0
h: 0.1
solver: rk4
particles:
  - {position: [1.0], velocity: [0.0], mass: 1.0}
forces:
  - {type: anchor, point: [0.0], k: 4.0}
"""


def error(solver: str, steps: int, compensated: bool) -> float:
    setup = load(SCENE, text=True, overrides={"solver": solver})
    st = setup.solver.make(
        setup.system, setup.state.y, 0.0, 1.0, 1.0 / steps, compensated=compensated
    )
    st.advance(steps)
    x, v = st.y[0, 0, 0], st.y[1, 0, 0]
    return float(max(abs(x - np.cos(2.0)), abs(v + 2 * np.sin(2.0)) / 2))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--solvers", default="rk4,yoshida4,verlet")
    p.add_argument("--max-exp", type=int, default=15)
    p.add_argument("--plot", default=None, help="write the convergence plot (PNG) here")
    args = p.parse_args()
    solvers = args.solvers.split(",")
    steps = [2**k for k in range(4, args.max_exp + 1)]
    results: dict[str, tuple[list[float], list[float]]] = {}
    print(f"{'solver':10} {'N':>7} {'h':>10} {'plain':>10} {'compensated':>12} {'ratio':>7}")
    for solver in solvers:
        plain, comp = [], []
        for n in steps:
            a, b = error(solver, n, False), error(solver, n, True)
            plain.append(a)
            comp.append(b)
            print(f"{solver:10} {n:7d} {1 / n:10.3e} {a:10.3e} {b:12.3e} {a / max(b, 1e-300):7.1f}")
        results[solver] = (plain, comp)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        h = 1.0 / np.asarray(steps, float)
        for i, (solver, (plain, comp)) in enumerate(results.items()):
            color = f"C{i}"
            ax.loglog(h, plain, "o-", color=color, label=f"{solver}")
            ax.loglog(h, comp, "s--", color=color, label=f"{solver}, compensated")
        ax.axhline(np.finfo(float).eps, color="grey", lw=0.8, ls=":", label="machine epsilon")
        ax.set_xlabel("step size h [s]")
        ax.set_ylabel("error at t = 1 s")
        ax.set_title("x'' = -4x: round-off floor, plain vs compensated summation")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
