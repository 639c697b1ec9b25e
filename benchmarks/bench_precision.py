"""Issue #17, the precision frontier: particlesim's ias15 against REBOUND's IAS15, scipy's DOP853
and Radau (and particlesim's dop853), all in the same run.

1. Work-precision (final position error against CPU time) on Kepler e = 0.5 over 10 orbits
   (closed-form reference; the error is the RMS over 4 starts, the orbit turned about z, since
   near round-off one run's error is a draw: 5e-15 in one setting, 5e-14 in the next) and on a 7-body cluster with close encounters (reference: REBOUND's
   IAS15 and particlesim's ias15 at epsilon 1e-12, whose disagreement is reported as the floor
   below which errors are not resolved). Each method sweeps its tolerance (epsilon / rtol);
   each setting is timed (median CPU time over interleaved rounds, compilation excluded).
2. Time to reach an error, 1e-7 .. 1e-14: for each method the least time among its settings
   whose error is at most that, as a ratio to REBOUND IAS15's (<= 1.0: particlesim is ahead).
3. Brouwer's law: the relative energy error over 10^4 orbits of Kepler e = 0.5 and over many
   orbits of a Sun-Jupiter-Saturn system (10^5 Jupiter orbits at full size), RMS over several
   runs with slightly different starts, with the fitted growth exponent (random walk: 1/2).

``python -m benchmarks.bench_precision [--smoke]``; times are CPU seconds of this process (the
machine may be shared, see _common), the ratios compare runs of the same process.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks._common import cpu_time, have, main, report
from particlesim.build import Setup, load
from particlesim.references.kepler import two_body

Run = Callable[[], np.ndarray]  # one run to the end: final positions (n, d)
TARGETS = [1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12, 1e-13, 1e-14]
IAS15 = "REBOUND IAS15"
KEPLER_STARTS = 4  # Kepler's error: RMS over the orbit turned 0, 1, 2, 3 sevenths of a turn


# -- the problems ---------------------------------------------------------------------------


def kepler_scene(orbits: float) -> str:
    return f"""
duration: {2 * math.pi * orbits!r}
h: 1.0e-3
solver: ias15
particles:
  - {{position: [-0.25, 0.0, 0.0], velocity: [0.0, -0.8660254037844386, 0.0], mass: 0.5}}
  - {{position: [0.25, 0.0, 0.0], velocity: [0.0, 0.8660254037844386, 0.0], mass: 0.5}}
forces:
  - {{type: nbody, G: 1.0}}
"""


def cluster_state(n: int = 7, seed: int = 11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A cold 7-body cluster (G = 1, masses 0.5 .. 1.5, positions in a unit ball, small
    velocities): it collapses and its bodies pass close to each other (closest approach printed
    with the results). Centre of mass at rest at the origin. Returns x (n, 3), v (n, 3), m (n,)."""
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.5, 1.5, n)
    x = rng.uniform(-1, 1, (n, 3))
    v = 0.2 * rng.normal(size=(n, 3))
    x -= (m[:, None] * x).sum(0) / m.sum()
    v -= (m[:, None] * v).sum(0) / m.sum()
    return x, v, m


def scene_from(x: np.ndarray, v: np.ndarray, m: np.ndarray, duration: float) -> str:
    lines = [f"duration: {duration!r}", "h: 1.0e-3", "solver: ias15", "particles:"]
    for xi, vi, mi in zip(x, v, m, strict=True):
        pos = ", ".join(repr(float(c)) for c in xi)
        vel = ", ".join(repr(float(c)) for c in vi)
        lines.append(f"  - {{position: [{pos}], velocity: [{vel}], mass: {float(mi)!r}}}")
    lines += ["forces:", "  - {type: nbody, G: 1.0}"]
    return "\n".join(lines) + "\n"


# -- the methods ----------------------------------------------------------------------------


def compiled(solver: str, setup: Setup, T: float, options: dict[str, float]) -> Any:
    """A compiled stepper through the implementation chooser (it must not fall back)."""
    from particlesim.implementation import make_stepper
    from particlesim.solvers import get_solver

    st, impl = make_stepper(
        get_solver(solver), setup.system, setup.state.y, 0.0, T, 1e-3, options, engine="compiled",
        threads=1,
    )  # fmt: skip
    if impl.engine.value != "compiled":
        raise RuntimeError(f"{solver} ran on numpy: {impl.note}")
    return st


def ours(setup: Setup, epsilon: float) -> Run:
    T = setup.duration

    def go() -> np.ndarray:
        st = compiled("ias15", setup, T, {"epsilon": epsilon})
        st.advance(1 << 62)
        return st.y[0].T.copy()

    return go


def ours_dop853(setup: Setup, rtol: float) -> Run:
    T = setup.duration

    def go() -> np.ndarray:
        st = compiled("dop853", setup, T, {"rtol": rtol, "atol": rtol})
        st.advance(1 << 62)
        return st.y[0].T.copy()

    return go


def rebound_sim(x: np.ndarray, v: np.ndarray, m: np.ndarray, epsilon: float) -> Any:
    import rebound

    sim = rebound.Simulation()
    sim.G = 1.0
    for xi, vi, mi in zip(x, v, m, strict=True):
        sim.add(m=float(mi), x=xi[0], y=xi[1], z=xi[2], vx=vi[0], vy=vi[1], vz=vi[2])
    sim.integrator = "ias15"
    sim.integrator.epsilon = epsilon
    sim.dt = 1e-3
    return sim


def reb(x: np.ndarray, v: np.ndarray, m: np.ndarray, T: float, epsilon: float) -> Run:
    def go() -> np.ndarray:
        sim = rebound_sim(x, v, m, epsilon)
        sim.integrate(T, exact_finish_time=1)
        return np.array([[p.x, p.y, p.z] for p in sim.particles])

    return go


def scipy_run(
    x: np.ndarray, v: np.ndarray, m: np.ndarray, T: float, method: str, rtol: float
) -> Run:
    from scipy.integrate import solve_ivp

    n = len(m)
    y0 = np.concatenate([x.ravel(), v.ravel()])

    def f(t: float, y: np.ndarray) -> np.ndarray:
        pos = y[: 3 * n].reshape(n, 3)
        d = pos[None, :, :] - pos[:, None, :]  # (i, j, 3): x_j - x_i
        r2 = np.einsum("ijk,ijk->ij", d, d)
        np.fill_diagonal(r2, np.inf)
        acc = np.einsum("ij,ijk->ik", m[None, :] * r2**-1.5, d)
        return np.concatenate([y[3 * n :], acc.ravel()])

    def go() -> np.ndarray:
        sol = solve_ivp(f, (0.0, T), y0, method=method, rtol=rtol, atol=rtol * 1e-3)
        return sol.y[: 3 * n, -1].reshape(n, 3)

    return go


# -- measuring ------------------------------------------------------------------------------


def time_runs(runs: dict[str, Run], rounds: int, budget: float = 2.0) -> dict[str, float]:
    """Median CPU time of each run over ``rounds`` rounds (interleaved, after the warm-up run
    the caller made); a run longer than ``budget`` / rounds seconds gets fewer rounds (at
    least one), so the slow peers (scipy's Radau at tight rtol) do not dominate the benchmark."""
    samples: dict[str, list[float]] = {k: [] for k in runs}
    for r in range(rounds):
        for k, fn in runs.items():
            if r > 0 and sum(samples[k]) > budget:
                continue
            samples[k].append(cpu_time(fn))
    return {k: statistics.median(s) for k, s in samples.items()}


Methods = dict[str, list[tuple[float, Run]]]
Error = Callable[[np.ndarray], float]


def work_precision(
    methods: Methods,
    error: Error,
    rounds: int,
    more: list[tuple[Methods, Error]] = (),  # type: ignore[assignment]
) -> dict[str, list[tuple[float, float, float]]]:
    """{method: [(setting, error, seconds)]}: every setting run once for its error (and to warm
    up), then all settings of all methods timed together, interleaved. ``more``: the same
    methods from other starts with their own references; the error is then the RMS over all
    starts (near round-off a single run's error is a draw), the time the first start's."""
    errs: dict[tuple[str, float], float] = {}
    runs: dict[str, Run] = {}
    for name, settings in methods.items():
        for i, (s, fn) in enumerate(settings):
            e = [error(fn())] + [err_k(meth_k[name][i][1]()) for meth_k, err_k in more]
            errs[(name, s)] = float(np.sqrt(np.mean(np.square(e))))
            runs[f"{name}|{s!r}"] = fn
    times = time_runs(runs, rounds)
    out: dict[str, list[tuple[float, float, float]]] = {}
    for name, settings in methods.items():
        out[name] = [(s, errs[(name, s)], times[f"{name}|{s!r}"]) for s, _ in settings]
    return out


def time_to_reach(points: list[tuple[float, float, float]], target: float) -> float | None:
    """Least time among the settings whose error is at most ``target`` (None: none reaches it)."""
    ok = [t for _, e, t in points if e <= target]
    return min(ok) if ok else None


def wp_tables(title: str, res: dict[str, list[tuple[float, float, float]]], floor: float) -> str:
    rows = [
        [name, f"{s:.0e}", f"{e:.2e}", f"{t * 1e3:.3g}"] for name, pts in res.items() for s, e, t in pts
    ]  # fmt: skip
    out = report(f"{title}: work-precision", ["method", "epsilon / rtol", "error", "CPU ms"], rows)
    headers = ["error <=", *[n for n in res if n != IAS15]]
    ratio_rows = []
    for target in TARGETS:
        if target < floor:
            continue
        ref = time_to_reach(res.get(IAS15, []), target)
        if ref is None:
            continue
        cells: list[object] = [f"{target:.0e}"]
        for name in headers[1:]:
            t = time_to_reach(res[name], target)
            cells.append("not reached" if t is None else f"{t / ref:.2f}")
        ratio_rows.append(cells)
    out += report(f"{title}: time to reach the error, x {IAS15}'s", headers, ratio_rows)
    return out


def note(text: str) -> str:
    """A line of prose between the tables: printed, and returned for ``run``'s text."""
    print(text + "\n")
    return f"\n{text}\n\n"


# -- Brouwer's law --------------------------------------------------------------------------


def energy(x: np.ndarray, v: np.ndarray, m: np.ndarray) -> float:
    """Kinetic + potential energy (G = 1), pairs summed once; x, v (n, d)."""
    ke = 0.5 * float(np.sum(m * np.sum(v * v, axis=1)))
    pe = 0.0
    for i in range(len(m)):
        for j in range(i + 1, len(m)):
            pe -= m[i] * m[j] / float(np.linalg.norm(x[j] - x[i]))
    return ke + pe


def energy_series_ours(x, v, m, T: float, samples: np.ndarray, epsilon: float) -> np.ndarray:
    setup = load(scene_from(x, v, m, T), text=True)
    e0 = energy(x, v, m)
    st = compiled("ias15", setup, T, {"epsilon": epsilon})
    out = []
    for ts in samples:
        while st.t < ts and not st.done:  # run on to the first step at or after ts
            st.advance(64)
        out.append(abs(energy(st.y[0].T, st.y[1].T, m) / e0 - 1))
    return np.array(out)


def energy_series_reb(x, v, m, T: float, samples: np.ndarray, epsilon: float) -> np.ndarray:
    sim = rebound_sim(x, v, m, epsilon)
    e0 = sim.energy()
    out = []
    for ts in samples:
        sim.integrate(ts, exact_finish_time=0)
        out.append(abs(sim.energy() / e0 - 1))
    return np.array(out)


def brouwer(
    title: str,
    state: Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    period: float,
    orbits: float,
    runs: int,
) -> str:
    """RMS over ``runs`` starts of |E/E0 - 1| at log-spaced times, and its fitted exponent."""
    T = period * orbits
    samples = period * np.logspace(0, math.log10(orbits), 25)
    series: dict[str, list[np.ndarray]] = {"particlesim ias15": []}
    seconds = {"particlesim ias15": 0.0}
    if have("rebound"):
        series[IAS15], seconds[IAS15] = [], 0.0
    for k in range(runs):
        x, v, m = state(k)
        seconds["particlesim ias15"] += cpu_time(
            lambda x=x, v=v, m=m: series["particlesim ias15"].append(
                energy_series_ours(x, v, m, T, samples, 1e-9)
            )
        )
        if IAS15 in series:
            seconds[IAS15] += cpu_time(
                lambda x=x, v=v, m=m: series[IAS15].append(
                    energy_series_reb(x, v, m, T, samples, 1e-9)
                )
            )
    rows = []
    for name, ss in series.items():
        rms = np.sqrt(np.mean(np.square(np.stack(ss)), axis=0))
        keep = (np.arange(len(samples)) >= len(samples) // 4) & (rms > 0)  # past the transient
        slope = (
            float(np.polyfit(np.log(samples[keep]), np.log(rms[keep]), 1)[0])
            if keep.sum() >= 3
            else math.nan
        )
        rows.append(
            [name, f"{orbits:.0e}", runs, f"{rms[-1]:.2e}", f"{rms.max():.2e}", f"{slope:.2f}",
             f"{seconds[name]:.1f}"]
        )  # fmt: skip
    return report(
        f"{title}: relative energy error (RMS over runs), epsilon = 1e-9",
        ["method", "orbits", "runs", "final", "max", "growth exponent", "CPU s"],
        rows,
    )


# -- the benchmark --------------------------------------------------------------------------


def run(smoke: bool = False) -> str:
    rounds = 1 if smoke else 5
    out = ""
    # 1. Kepler e = 0.5, 10 orbits
    orbits = 0.5 if smoke else 10.0
    setup = load(kepler_scene(orbits), text=True)
    T = setup.duration
    x0, v0, m = setup.state.x.copy(), setup.state.v.copy(), setup.system.m.copy()
    x_exact, _ = two_body(T, a=1.0, e=0.5, G=1.0, m1=0.5, m2=0.5)
    x_exact = np.hstack([x_exact, np.zeros((2, 1))])

    def kepler_error(x: np.ndarray) -> float:
        return float(np.max(np.linalg.norm(x - x_exact, axis=1)))

    eps_list = [1e-3, 1e-6, 1e-9] if smoke else [10.0**-k for k in range(2, 13)]
    rtol_list = [1e-6, 1e-9] if smoke else [10.0**-k for k in range(6, 14)]

    def kepler_methods(xs: np.ndarray, vs: np.ndarray) -> Methods:
        st = load(scene_from(xs, vs, m, T), text=True)
        meth: Methods = {
            "particlesim ias15": [(e, ours(st, e)) for e in eps_list],
            "particlesim dop853": [(r, ours_dop853(st, r)) for r in rtol_list],
        }
        if have("rebound"):
            meth[IAS15] = [(e, reb(xs, vs, m, T, e)) for e in eps_list]
        if have("scipy"):
            meth["scipy DOP853"] = [(r, scipy_run(xs, vs, m, T, "DOP853", r)) for r in rtol_list]
            radau = [1e-6] if smoke else [1e-6, 1e-8, 1e-10, 1e-12]
            meth["scipy Radau"] = [(r, scipy_run(xs, vs, m, T, "Radau", r)) for r in radau]
        return meth

    def rotated(k: int) -> tuple[Methods, Error]:
        """The same orbit turned by 2 pi k / 7 about z: another round-off sequence."""
        c, s_ = math.cos(2 * math.pi * k / 7), math.sin(2 * math.pi * k / 7)
        rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        exact_k = x_exact @ rot.T
        return kepler_methods(x0 @ rot.T, v0 @ rot.T), lambda x: float(
            np.max(np.linalg.norm(x - exact_k, axis=1))
        )

    starts = 1 if smoke else KEPLER_STARTS
    res = work_precision(
        kepler_methods(x0, v0), kepler_error, rounds, [rotated(k) for k in range(1, starts)]
    )
    out += note(f"Kepler: each error is the RMS over {starts} starts (the orbit turned about z)")
    out += wp_tables(f"Kepler e = 0.5, {orbits:g} orbits", res, 0.0)

    # 2. the 7-body cluster
    xc, vc, mc = cluster_state()
    Tc = 0.5 if smoke else 1.0  # one close passage (0.014) before t = 0.5
    csetup = load(scene_from(xc, vc, mc, Tc), text=True)
    ref_ours = ours(csetup, 1e-12)()
    ref = reb(xc, vc, mc, Tc, 1e-12)() if have("rebound") else ref_ours
    floor = float(np.max(np.linalg.norm(ref - ref_ours, axis=1)))

    def cluster_error(x: np.ndarray) -> float:
        return float(np.max(np.linalg.norm(x - ref, axis=1)))

    cmethods: dict[str, list[tuple[float, Run]]] = {
        "particlesim ias15": [(e, ours(csetup, e)) for e in eps_list],
        "particlesim dop853": [(r, ours_dop853(csetup, r)) for r in rtol_list],
    }
    if have("rebound"):
        cmethods[IAS15] = [(e, reb(xc, vc, mc, Tc, e)) for e in eps_list]
    if have("scipy"):
        cmethods["scipy DOP853"] = [(r, scipy_run(xc, vc, mc, Tc, "DOP853", r)) for r in rtol_list]
    cres = work_precision(cmethods, cluster_error, rounds)
    out += note(
        f"7-body cluster, {Tc:g} time units; reference: REBOUND IAS15 at epsilon 1e-12; "
        f"particlesim ias15 at 1e-12 differs from it by {floor:.1e} (errors below that are not "
        "resolved)"
    )
    out += wp_tables("7-body cluster with close encounters", cres, floor)

    # 3. Brouwer's law
    def kepler_start(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = 1.0 + 1e-10 * k  # slightly different starts: independent round-off sequences
        return x0 * s, v0 / math.sqrt(s), m

    out += brouwer(
        "Kepler e = 0.5", kepler_start, 2 * math.pi, 1e2 if smoke else 1e4, 2 if smoke else 8
    )

    def planets(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Sun, Jupiter, Saturn (G = 1, solar masses, AU; circular-ish orbits, slightly inclined)
        ms = np.array([1.0, 9.54e-4, 2.86e-4])
        a = np.array([0.0, 5.2, 9.58 * (1 + 1e-10 * k)])
        phase = np.array([0.0, 0.0, 1.0])
        x = np.zeros((3, 3))
        v = np.zeros((3, 3))
        for i in (1, 2):
            vc_ = math.sqrt((1.0 + ms[i]) / a[i])
            x[i] = a[i] * np.array([math.cos(phase[i]), math.sin(phase[i]), 0.01 * i])
            v[i] = vc_ * np.array([-math.sin(phase[i]), math.cos(phase[i]), 0.0])
        x -= (ms[:, None] * x).sum(0) / ms.sum()
        v -= (ms[:, None] * v).sum(0) / ms.sum()
        return x, v, ms

    p_jup = 2 * math.pi * 5.2**1.5
    out += brouwer("Sun-Jupiter-Saturn", planets, p_jup, 1e2 if smoke else 1e5, 2 if smoke else 8)
    return out


if __name__ == "__main__":
    main(run, __doc__)
