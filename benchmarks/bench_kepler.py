"""Target 2: accuracy per time on the bundled Kepler scene (configs/kepler.yaml: e = 0.5,
10 orbits): the CPU time to reach a final position error of at most 1e-9 (against the closed
form, particlesim.references.kepler).

For each method a calibration pass picks the cheapest setting that reaches the error (the
largest step h for fixed-step methods; the loosest tolerance for adaptive ones), then the runs
at that setting are timed, interleaved. ``python -m benchmarks.bench_kepler [--smoke]``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from benchmarks._common import have, interleaved, main, make_stepper, ratio, report
from particlesim.build import load
from particlesim.references.kepler import two_body


def run(smoke: bool = False) -> str:
    orbits = 0.5 if smoke else 10.0
    target = 1e-6 if smoke else 1e-9
    T = 2 * np.pi * orbits
    x_exact, _ = two_body(T, a=1.0, e=0.5, G=1.0, m1=0.5, m2=0.5)  # (2, 2)
    base = load("configs/kepler.yaml", overrides={"duration": T})
    x0, v0 = base.state.x.copy(), base.state.v.copy()

    def error(x: np.ndarray) -> float:
        return float(np.max(np.linalg.norm(x - x_exact, axis=1)))

    def particlesim(solver: str, h: float, fast: bool) -> Callable[[], float]:
        setup = load("configs/kepler.yaml", overrides={"duration": T, "solver": solver, "h": h})

        def go() -> float:
            st = make_stepper(setup, T, h, compiled=fast)
            st.advance(st.n_steps)
            return error(st.y[0].T)

        return go

    def calibrate(make: Callable[[float], Callable[[], float]], settings: list[float]):
        """The first setting (cheapest first) whose run reaches the target error."""
        for s in settings:
            fn = make(s)
            err = fn()
            if err <= target:
                return s, fn, err
        return None

    candidates: dict[str, tuple] = {}
    hs = [2e-3 * 0.85**k for k in range(25)]
    if smoke:
        hs = [2e-2 * 0.7**k for k in range(12)]
    found = calibrate(lambda h: particlesim("rk4", h, True), hs)
    if found:
        candidates["particlesim rk4 (compiled)"] = found

    def adaptive(name: str) -> Callable[[float], Callable[[], float]]:
        def make(rtol: float) -> Callable[[], float]:
            setup = load("configs/kepler.yaml", overrides={"duration": T, "solver": name})

            def go() -> float:
                st = make_stepper(setup, T, 1e-3, compiled=True, rtol=rtol, atol=rtol * 1e-2)
                st.advance(10**9)
                return error(st.y[0].T)

            return go

        return make

    for name in ("rk45", "dop853"):
        found = calibrate(adaptive(name), [10.0**-k for k in np.arange(6, 13.5, 0.125)])
        if found:
            candidates[f"particlesim {name} (compiled)"] = found
    if have("rebound"):
        import rebound

        def ias15(eps: float) -> Callable[[], float]:
            def go() -> float:
                sim = rebound.Simulation()
                sim.integrator = "ias15"
                sim.integrator.epsilon = eps
                for i in range(2):
                    sim.add(m=0.5, x=x0[i, 0], y=x0[i, 1], vx=v0[i, 0], vy=v0[i, 1])
                sim.integrate(T, exact_finish_time=1)
                return error(np.array([[p.x, p.y] for p in sim.particles]))

            return go

        found = calibrate(ias15, [10.0**-k for k in np.arange(3, 12, 0.125)])
        if found:
            candidates["REBOUND IAS15"] = found
    if have("scipy"):
        from scipy.integrate import solve_ivp

        s0 = np.concatenate([x0.reshape(-1), v0.reshape(-1)])

        def f(t, s):
            d = s[2:4] - s[0:2]
            a = 0.5 * d / (d @ d) ** 1.5  # G m_other = 0.5
            return np.concatenate([s[4:], a, -a])

        def dop853(rtol: float) -> Callable[[], float]:
            def go() -> float:
                r = solve_ivp(f, (0.0, T), s0, method="DOP853", rtol=rtol, atol=rtol * 1e-2)
                return error(r.y[:4, -1].reshape(2, 2))

            return go

        found = calibrate(dop853, [10.0**-k for k in np.arange(6, 14, 0.125)])
        if found:
            candidates["scipy DOP853"] = found
    rounds = 2 if smoke else 5
    med = interleaved({name: c[1] for name, c in candidates.items()}, rounds)
    rows = []
    for name, (setting, _, err) in candidates.items():
        t = med[name]
        r_ias = med.get("REBOUND IAS15")
        r_dop = med.get("scipy DOP853")
        rows.append(
            [
                name,
                f"{setting:.3g}",
                f"{err:.2e}",
                t * 1e3,
                ratio(t, r_ias),
                ratio(t, r_dop),
            ]
        )
    return report(
        f"Target 2: Kepler e = 0.5, {orbits:g} orbits, to position error ≤ {target:g}; "
        "target ≤ 1.0× IAS15 and ≤ 0.1× DOP853",
        ["method", "h / epsilon / rtol", "error", "ms", "× IAS15", "× DOP853"],
        rows,
    )


if __name__ == "__main__":
    main(run, __doc__)
