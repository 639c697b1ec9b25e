"""rk45 against scipy's RK45 (the same Dormand-Prince 5(4) pair) on eccentric Kepler orbits.

For e in {0.5, 0.9, 0.99} and rtol in {1e-6, 1e-8, 1e-10} (atol = rtol / 100), one orbit from
pericentre: derivative evaluations, accepted/rejected steps (ours), and the closing error of the
positions after one period, with the same-run ratios ours / scipy. Needs the ``bench`` extra
(``pip install -e ".[bench]"``); scipy is never a runtime dependency.

    python benchmarks/adaptive_vs_scipy.py
"""

from __future__ import annotations

import sys
import time

import numpy as np

from particlesim.build import load
from particlesim.solvers import SOLVERS


def kepler_text(e: float) -> str:
    r, v = 1.0 - e, float(np.sqrt((1 + e) / (1 - e)))
    return f"""
duration: {2 * np.pi!r}
h: 1.0e-3
solver: rk45
particles:
  - {{position: [{-r / 2!r}, 0.0], velocity: [0.0, {-v / 2!r}], mass: 0.5}}
  - {{position: [{r / 2!r}, 0.0], velocity: [0.0, {v / 2!r}], mass: 0.5}}
forces:
  - {{type: nbody, G: 1.0}}
"""


def main() -> None:
    try:
        from scipy.integrate import solve_ivp
    except ImportError:
        sys.exit("scipy is not installed: pip install -e '.[bench]'")
    print(
        f"{'e':>5} {'rtol':>7} | {'evals':>6} {'acc':>5} {'rej':>4} {'error':>9} {'ms':>6} | "
        f"{'scipy evals':>11} {'error':>9} {'ms':>6} | {'evals ratio':>11} {'error ratio':>11}"
    )
    for e in (0.5, 0.9, 0.99):
        for rtol in (1e-6, 1e-8, 1e-10):
            setup = load(kepler_text(e), text=True)
            y0 = setup.state.y.copy()
            ev0 = setup.system.evaluations
            t0 = time.perf_counter()
            st = SOLVERS["rk45"].make(
                setup.system, y0, 0.0, setup.duration, setup.h, rtol=rtol, atol=rtol / 100
            )
            st.advance(10**9)
            ours_ms = 1e3 * (time.perf_counter() - t0)
            ours_evals = setup.system.evaluations - ev0
            ours_err = float(np.max(np.abs(st.y[0] - y0[0])))

            def f(t: float, y: np.ndarray, system=setup.system, shape=y0.shape) -> np.ndarray:
                return system(t, y.reshape(shape)).ravel()

            t0 = time.perf_counter()
            sol = solve_ivp(
                f, (0.0, setup.duration), y0.ravel(), method="RK45", rtol=rtol, atol=rtol / 100
            )
            sp_ms = 1e3 * (time.perf_counter() - t0)
            sp_err = float(np.max(np.abs(sol.y[:, -1].reshape(y0.shape)[0] - y0[0])))
            print(
                f"{e:5.2f} {rtol:7.0e} | {ours_evals:6d} {st.stats['accepted']:5d} "
                f"{st.stats['rejected']:4d} {ours_err:9.2e} {ours_ms:6.1f} | {sol.nfev:11d} "
                f"{sp_err:9.2e} {sp_ms:6.1f} | {ours_evals / sol.nfev:11.2f} "
                f"{ours_err / sp_err:11.2f}"
            )


if __name__ == "__main__":
    main()
