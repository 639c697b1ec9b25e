"""`particlesim convergence` end to end: observed orders on the bundled Kepler scene, the round-off
floor on the harmonic oscillator, the plotted data, --check, adaptive and refusing solvers, the
numerical reference."""

import csv
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.analysis.convergence import measure
from particlesim.analysis.order import ASYMPTOTIC, FLOOR
from particlesim.build import load
from particlesim.cli.app import app
from particlesim.cli.convergence_cmd import bundled_scene
from particlesim.output.convergence_plots import plot_convergence
from particlesim.solvers import SOLVERS, SolverInfo, Stepper
from particlesim.solvers.explicit_rk import rk_factory
from particlesim.solvers.tableau import ButcherTableau
from tests.conftest import CONFIGS, scene_text

runner = CliRunner()
KEPLER = CONFIGS / "kepler_orbit.yaml"
SIX = {"euler": 1, "midpoint": 2, "rk3": 3, "rk4": 4, "symplectic_euler": 1, "verlet": 2}

# 1-D oscillator, omega = 2, for 1 s (not a whole period, so no symmetry cancels the error)
HARMONIC = scene_text(
    """
    duration: 1.0
    h: 0.03125
    particles:
      - {position: [1.0], velocity: [0.0], mass: 1.0}
    forces:
      - {type: anchor, point: [0.0], k: 4.0}
    reference: {type: harmonic}
    """
)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def kepler_run(tmp_path_factory):
    """The six textbook solvers on the bundled scene, 1024 ... 8192 steps."""
    out = tmp_path_factory.mktemp("kepler")
    T = load(str(KEPLER)).duration
    args = ["convergence", KEPLER, "--levels", 4, "--h0", T / 1024, "--repeats", 1, "--out", out]
    for name in SIX:
        args += ["--solver", name]
    res = invoke(*args, "--json", "--check")
    assert res.exit_code == 0, res.output
    return out, json.loads(res.stdout)


def test_bundled_kepler_scene_gives_the_declared_orders(kepler_run):
    _, data = kepler_run
    assert data["scene"] == "kepler_orbit"
    assert data["reference"]["type"] == "kepler" and data["reference"]["analytic"]
    assert data["reference"]["e"] == pytest.approx(0.5)
    got = {s["solver"]: s for s in data["solvers"]}
    assert set(got) == set(SIX)
    for name, order in SIX.items():
        s = got[name]
        assert s["order"] == order
        assert s["observed_order"] == pytest.approx(order, abs=0.2), name
        # the local error of one step is one order higher
        assert s["observed_local_order"] == pytest.approx(order + 1, abs=0.2), name
        assert s["check"] == "pass"
        rows = s["rows"]
        assert [r["steps"] for r in rows] == [1024, 2048, 4096, 8192]
        for key in (
            "h",
            "steps",
            "force_evaluations",
            "wall_time_s",
            "cpu_time_s",
            "engine",
            "error",
            "error_per_second",
            "local_error",
        ):
            assert all(r[key] is not None for r in rows), key
        # one implementation for every row of a solver, the one the solver records
        assert {(r["engine"], r["threads"]) for r in rows} == {(s["engine"], s["threads"])}
        assert all(
            r["error_per_second"] == pytest.approx(r["error"] / data["duration"]) for r in rows
        )
        assert s["best_h"] == min(rows, key=lambda r: r["error"])["h"]
    # cost bookkeeping: evaluations per step as registered (verlet: one more for the first step)
    assert got["rk4"]["rows"][0]["force_evaluations"] == 4 * 1024
    assert got["verlet"]["rows"][0]["force_evaluations"] == 1024 + 1


def test_csv_and_plots_hold_the_measured_lines(kepler_run):
    out, data = kepler_run
    for name in (
        "convergence.json",
        "convergence.csv",
        "error_per_second.png",
        "work_precision.png",
        "error_over_time.png",
    ):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "convergence.json").read_text()) == data
    with open(out / "convergence.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 * 4
    rk4 = [r for r in rows if r["solver"] == "rk4"]
    assert [float(r["error"]) for r in rk4] == [
        r["error"] for r in next(s for s in data["solvers"] if s["solver"] == "rk4")["rows"]
    ]
    # the plots, redrawn from the JSON: one line per solver with the fitted order in the legend,
    # and the dashed reference slopes h^1 ... h^4
    drawn = plot_convergence(data, out)
    eps = drawn[out / "error_per_second.png"]
    lines = {d["solver"]: d for d in eps if "solver" in d}
    assert set(lines) == set(SIX)
    for s in data["solvers"]:
        line = lines[s["solver"]]
        assert line["x"] == [r["h"] for r in s["rows"]]
        assert line["y"] == [r["error_per_second"] for r in s["rows"]]
        assert f"fitted {s['observed_order']:.2f}" in line["label"]
        slope = np.polyfit(np.log(line["x"]), np.log(line["y"]), 1)[0]
        assert slope == pytest.approx(SIX[s["solver"]], abs=0.25)
    guides = [d for d in eps if "slope" in d]
    assert [g["slope"] for g in guides] == [1, 2, 3, 4]
    for g in guides:
        assert np.log(g["y"][1] / g["y"][0]) / np.log(g["x"][1] / g["x"][0]) == pytest.approx(
            g["slope"]
        )
    wp = drawn[out / "work_precision.png"]
    assert {(d["solver"], d["axis"]) for d in wp} == {
        (n, a) for n in SIX for a in ("cpu_time_s", "force_evaluations")
    }
    for d in wp:
        s = next(s for s in data["solvers"] if s["solver"] == d["solver"])
        assert d["x"] == [r[d["axis"]] for r in s["rows"]]
    eot = {d["solver"]: d for d in drawn[out / "error_over_time.png"]}
    assert set(eot) == set(SIX)
    for name, d in eot.items():
        s = next(s for s in data["solvers"] if s["solver"] == name)
        series = s["error_over_time"]
        assert series["h"] == s["rows"][2]["h"]  # one common h: the middle level
        assert d["x"][-1] == pytest.approx(data["duration"])
        # the last sample is the end of that run: its error is the table's
        assert d["y"][-1] == pytest.approx(s["rows"][2]["error"], rel=1e-12)


def test_round_off_floor_on_the_harmonic_oscillator():
    # RK4 reaches round-off near 2^11 - 2^13 steps here; 2^5 ... 2^14 crosses it
    setup = load(HARMONIC, text=True)
    res = measure(setup, ["rk4"], levels=10, repeats=1)
    (s,) = res.solvers
    roles = [r.role for r in s.rows]
    errors = [r.error for r in s.rows]
    assert FLOOR in roles and roles[0] == ASYMPTOTIC
    first_floor = roles.index(FLOOR)
    assert all(r == FLOOR for r in roles[first_floor:])
    assert min(errors) < 1e-13
    assert s.observed_order == pytest.approx(4, abs=0.2)
    assert s.best_h == s.rows[int(np.argmin(errors))].h
    assert "round-off floor" in s.fit_note
    # a naive fit over every point would be far from 4: the floor detection matters
    h = [r.h for r in s.rows]
    assert abs(np.polyfit(np.log(h), np.log(errors), 1)[0] - 4) > 0.5


def test_check_fails_a_broken_solver(monkeypatch, tmp_path):
    broken = ButcherTableau.from_rows(
        "rk4_broken",
        4,
        [[], ["1/2"], [0, "1/3"], [0, 0, 1]],
        ["1/6", "1/3", "1/3", "1/6"],
        [0, "1/2", "1/3", 1],
        check=False,
    )
    info = SolverInfo("rk4_broken", 4, 4, "explicit", "RK4 with a32 wrong", rk_factory(broken))
    monkeypatch.setitem(SOLVERS, "rk4_broken", info)
    args = [
        "convergence",
        "-",
        "--solver",
        "rk4_broken",
        "--solver",
        "rk4",
        "--levels",
        4,
        "--repeats",
        1,
        "--out",
        tmp_path / "out",
        "--no-plots",
    ]
    scene = tmp_path / "h.yaml"
    scene.write_text(HARMONIC)
    args[1] = scene
    res = invoke(*args, "--check")
    assert res.exit_code == 6, res.output
    assert "order check failed: rk4_broken" in res.stderr and "rk4 (" not in res.stderr
    res = invoke(*args, "--json")
    assert res.exit_code == 2 and "already holds results" in res.stderr  # not replaced silently
    res = invoke(*args, "--json", "--force")
    assert res.exit_code == 0
    got = {s["solver"]: s for s in json.loads(res.stdout)["solvers"]}
    assert got["rk4_broken"]["check"] == "fail" and got["rk4"]["check"] == "pass"
    assert got["rk4_broken"]["observed_order"] < 3.8


class HeunEuler(Stepper):
    """A test-only adaptive solver: embedded Heun (2) / Euler (1) pair with step control."""

    def __init__(self, system, y0, t0, t_end, h, rtol=1e-6, atol=1e-6, **_):
        super().__init__(system, y0, t0, t_end)
        self.h, self.rtol, self.atol = h, rtol, atol

    def advance(self, n):
        f = self.system
        for _ in range(n):
            if self.done:
                return
            h = min(self.h, self.t_end - self.t)
            k1 = f(self.t, self.y)
            k2 = f(self.t + h, self.y + h * k1)
            y_new = self.y + 0.5 * h * (k1 + k2)
            err = np.max(np.abs(0.5 * h * (k2 - k1)) / (self.atol + self.rtol * np.abs(y_new)))
            if err <= 1:
                self.y, self.steps = y_new, self.steps + 1
                self.t = self.t_end if h == self.t_end - self.t else self.t + h
            self.h = h * min(5.0, max(0.2, 0.9 / math.sqrt(max(err, 1e-12))))


def test_adaptive_solvers_are_swept_over_the_tolerance(monkeypatch):
    info = SolverInfo("heun_euler", 2, 2, "adaptive", "test", HeunEuler, adaptive=True)
    monkeypatch.setitem(SOLVERS, "heun_euler", info)
    setup = load(HARMONIC, text=True)
    res = measure(setup, ["heun_euler"], levels=5, repeats=1)
    (s,) = res.solvers
    assert s.status == "measured" and s.check == "not checked"
    assert [r.rtol for r in s.rows] == pytest.approx([1e-3, 1e-4, 1e-5, 1e-6, 1e-7])
    steps = [r.steps for r in s.rows]
    assert steps == sorted(steps) and steps[-1] > 10 * steps[0]
    assert all(r.h == pytest.approx(1.0 / r.steps) for r in s.rows)  # the mean step
    assert all(r.local_error is None for r in s.rows)
    assert s.observed_order == pytest.approx(2, abs=0.3)
    assert s.error_over_time is not None and s.error_over_time["t"][-1] == pytest.approx(1.0)


def test_all_walks_the_registry_and_reports_refusals(tmp_path):
    scene = tmp_path / "drag.yaml"
    scene.write_text(
        (CONFIGS / "projectile_drag.yaml").read_text().replace("duration: 2.0", "duration: 0.5")
    )
    res = invoke(
        "convergence",
        scene,
        "--solver",
        "all",
        "--levels",
        2,
        "--h0",
        0.125,
        "--repeats",
        1,
        "--out",
        tmp_path / "o",
        "--json",
    )
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    got = {s["solver"]: s for s in data["solvers"]}
    assert list(got) == list(SOLVERS)
    assert data["reference"]["type"] == "projectile"
    for name, info in SOLVERS.items():
        if info.requires_velocity_independent:
            assert got[name]["status"] == "refused" and got[name]["rows"] == []
            assert "velocity" in got[name]["note"]
        else:
            assert got[name]["status"] == "measured" and len(got[name]["rows"]) == 2


def test_numerical_reference_agrees_with_the_analytic_one():
    setup = load(HARMONIC, text=True)
    analytic = measure(setup, ["midpoint"], levels=4, repeats=1)
    numerical = measure(
        setup,
        ["midpoint"],
        levels=4,
        repeats=1,
        reference=load(HARMONIC.replace("harmonic}", "numerical}"), text=True).scene.reference,
    )
    ref = numerical.reference
    assert ref["type"] == "numerical" and not ref["analytic"]
    fixed = [i for i in SOLVERS.values() if not i.adaptive]
    assert ref["solver_order"] == max(i.order for i in fixed)
    assert ref["h"] == pytest.approx(0.03125 / 8 / 4)
    # Richardson's estimate of the reference's own error is honest: it bounds the true one
    true_ref_err = abs(analytic.solvers[0].rows[-1].error - numerical.solvers[0].rows[-1].error)
    assert 0 < ref["estimated_error"] < 1e-9
    assert true_ref_err < 10 * ref["estimated_error"] + 1e-15
    for a, n in zip(analytic.solvers[0].rows, numerical.solvers[0].rows, strict=True):
        assert n.error == pytest.approx(a.error, rel=1e-4)
    assert numerical.solvers[0].observed_order == pytest.approx(2, abs=0.2)
    assert any("numerical reference" in note for note in numerical.notes)


def test_default_scene_and_usage_errors(tmp_path):
    assert bundled_scene() == KEPLER.resolve()
    res = invoke(
        "convergence", "--levels", 2, "--repeats", 1, "--out", tmp_path / "d", "--no-plots"
    )
    assert res.exit_code == 0, res.output
    assert "kepler_orbit" in res.stdout and "rk4" in res.stdout
    data = json.loads((tmp_path / "d" / "convergence.json").read_text())
    assert [s["solver"] for s in data["solvers"]] == ["rk4"]  # the scene's solver
    for bad in (
        ["--solver", "rk5"],
        ["--levels", 1],
        ["--h0", -1],
        ["--h0", 100],
    ):
        res = invoke("convergence", *bad, "--out", tmp_path / "x")
        assert res.exit_code == 2, (bad, res.output)
        assert res.stderr.startswith("error:") and "Traceback" not in res.output
    assert "did you mean 'verlet'" in invoke("convergence", "--solver", "verlett").stderr
    res = invoke("convergence", "--reference", "bogus", "--out", tmp_path / "x")
    assert res.exit_code == 2 and "'bogus' is not one of 'kepler'" in res.stderr
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = invoke("convergence", "--levels", 2, "--repeats", 1, "--out", blocker, "--no-plots")
    assert res.exit_code == 2 and res.stderr.startswith("error: cannot write to")


def test_interrupt_keeps_the_solvers_measured_so_far():
    setup = load(HARMONIC, text=True)

    def progress(msg):
        if msg.startswith("rk4"):
            raise KeyboardInterrupt

    res = measure(setup, ["midpoint", "rk4"], levels=3, repeats=1, progress=progress)
    assert res.interrupted
    assert res.solvers[0].status == "measured" and len(res.solvers[0].rows) == 3
    assert res.solvers[1].status == "interrupted"


def test_exact_solutions_are_recognised_not_flagged():
    # a parabola is integrated exactly by every RK method of order >= 2: errors are round-off
    text = (CONFIGS / "projectile.yaml").read_text().replace("duration: 2.0", "duration: 0.5")
    res = measure(load(text, text=True), ["midpoint", "euler"], levels=4, h0=0.0625, repeats=1)
    mid, eul = res.solvers
    assert mid.observed_order is None and mid.check == "pass" and "exact" in mid.fit_note
    assert all(r.role == FLOOR for r in mid.rows) and max(r.error for r in mid.rows) < 1e-13
    assert eul.observed_order == pytest.approx(1.0, abs=0.02)  # Euler's error is g h t / 2


def test_median_time_repeats_short_runs_only():
    from particlesim.analysis.timing import median_time

    calls = []

    def fake(duration):
        def run():
            calls.append(duration)
            return duration

        return run

    assert median_time(fake(0.01), min_total_s=0.5, max_repeats=25) == (0.01, 25)
    calls.clear()
    assert median_time(fake(0.2), min_total_s=0.5) == (0.2, 3)
    assert median_time(fake(2.0), first=1.0, min_total_s=0.5) == (1.0, 1)
    assert median_time(fake(2.0), first=1.0, repeats=3) == (2.0, 3)


def test_work_precision_plots_wall_time_for_threaded_lines(tmp_path):
    """CPU time sums over threads: a line that ran on several threads is plotted (like every
    other line of the figure) against wall time, on one thread against CPU time."""
    from particlesim.output.convergence_plots import plot_work_precision

    def data(threads: int) -> dict:
        rows = [
            {"h": h, "steps": 10, "force_evaluations": 40, "wall_time_s": 2.0 * h,
             "cpu_time_s": 3.0 * h, "error": h**4, "status": "completed", "role": "asymptotic"}
            for h in (0.1, 0.05, 0.025)
        ]  # fmt: skip
        solver = {"solver": "rk4", "order": 4, "family": "explicit", "status": "measured",
                  "engine": "compiled", "threads": threads, "rows": rows}  # fmt: skip
        return {
            "scene": "s",
            "reference": {"type": "kepler", "analytic": True},
            "solvers": [solver],
        }

    one = plot_work_precision(data(1), tmp_path / "one.png")
    two = plot_work_precision(data(2), tmp_path / "two.png")
    assert {d["axis"] for d in one} == {"cpu_time_s", "force_evaluations"}
    assert {d["axis"] for d in two} == {"wall_time_s", "force_evaluations"}
