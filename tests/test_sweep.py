"""`particlesim sweep`: sweep files, members, executors (local and Dask), resume, checks, reports."""

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
from concurrent.futures import Executor, Future
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.sweep import load_sweep, open_executor, run_sweep
from particlesim.sweep.checks import evaluate, observed_order
from particlesim.sweep.spec import CheckSpec
from tests.conftest import CONFIGS

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def write_sweep(tmp_path: Path, body: str, name: str = "sweep.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body).strip() + "\n")
    return p


# A small sweep on the 1-D harmonic oscillator (omega = 2), a quarter period: 4 members.
SMALL = f"""
scene: {CONFIGS / "harmonic.yaml"}
set: {{duration: 0.7853981633974483, output.every: 5}}
grid:
  solver: [rk4, verlet]
  h: [0.02, 0.01]
checks:
  - {{metric: max_relative_energy_error, max: 1.0e-3, where: {{solver: verlet}}}}
"""

VOLATILE = ("wall_time_s", "setup_time_s", "output", "plots")


def stable(rows):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in rows]


def trajectories(out: Path, rows):
    data = {}
    for r in rows:
        with h5py.File(out / "members" / r["member"] / "trajectory.h5") as f:
            data[r["member"]] = (
                f["particles/all/position/value"][()],
                f["particles/all/velocity/value"][()],
            )
    return data


# -- sweep files ---------------------------------------------------------------------------


def test_members_are_the_grid_product_named_by_the_resolved_scene(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    assert sweep.keys == ["solver", "h"]
    assert [m.values for m in sweep.members] == [
        {"solver": "rk4", "h": 0.02},
        {"solver": "rk4", "h": 0.01},
        {"solver": "verlet", "h": 0.02},
        {"solver": "verlet", "h": 0.01},
    ]
    names = [m.name for m in sweep.members]
    assert len(set(names)) == 4 and all(len(n) == 10 for n in names)
    # reproducible: another file with the same members in another order gives the same names
    other = SMALL.replace("[rk4, verlet]", "[verlet, rk4]").replace(
        "[0.02, 0.01]", "[1.0e-2, 2.0e-2]"
    )
    again = load_sweep(write_sweep(tmp_path, other, "other.yaml"))
    by_values = {(m.values["solver"], m.values["h"]): m.name for m in again.members}
    assert {(m.values["solver"], m.values["h"]): m.name for m in sweep.members} == by_values
    # the member's resolved scene carries the overrides
    m = sweep.members[3]
    assert m.scene["solver"] == "verlet" and m.scene["h"] == 0.01
    assert m.scene["duration"] == pytest.approx(np.pi / 4)


def test_grid_as_a_list_of_blocks(tmp_path):
    body = f"""
    scene: {CONFIGS / "harmonic.yaml"}
    grid:
      - {{solver: [euler], h: [0.001, 0.0005]}}
      - {{solver: [rk4], h: [0.01]}}
      - {{forces.0.k: [1.0, 9.0]}}
    """
    sweep = load_sweep(write_sweep(tmp_path, body))
    assert sweep.keys == ["solver", "h", "forces.0.k"]
    assert [m.values for m in sweep.members] == [
        {"solver": "euler", "h": 0.001},
        {"solver": "euler", "h": 0.0005},
        {"solver": "rk4", "h": 0.01},
        {"forces.0.k": 1.0},
        {"forces.0.k": 9.0},
    ]
    assert sweep.members[4].scene["forces"][0]["k"] == 9.0


def problems_of(tmp_path, body):
    path = write_sweep(tmp_path, body)
    with pytest.raises(SceneError) as exc:
        load_sweep(path)
    return [str(p).replace(str(path), "SWEEP") for p in exc.value.problems]


def test_bad_grid_value_is_located_in_the_sweep_file_naming_the_scene_key(tmp_path):
    body = f"""
    scene: {CONFIGS / "kepler.yaml"}
    grid:
      solver: [rk4]
      forces.0.G: [1.0, abc]
    """
    assert problems_of(tmp_path, body) == [
        "SWEEP:4:21: grid.forces.0.G[1]: forces[0].G: expected a number (got 'abc')"
    ]


@pytest.mark.parametrize(
    "body, expected",
    [
        (
            "scene: {scene}\ngrid: {{solver: [rk4]}}\nchecks: [{{metrc: steps, max: 1}}]",
            "SWEEP:3:11: checks[0].metrc: unknown key 'metrc'; did you mean 'metric'?",
        ),
        (
            "scene: {scene}\ngird: {{solver: [rk4]}}",
            "SWEEP:2:1: gird: unknown key 'gird'; did you mean 'grid'?",
        ),
        (
            "scene: {scene}\ngrid: {{solver: rk4}}",
            "SWEEP:2:8: grid.solver: a grid key takes a list of values, got 'rk4'; "
            "write ['rk4'] or put a single value under 'set'",
        ),
        (
            "scene: {scene}\ngrid: {{solver: [rk4, rk5]}}",
            "SWEEP:2:22: grid.solver[1]: solver: unknown solver 'rk5'",
        ),
        (
            "scene: {scene}\ngrid: {{solver: [rk4]}}\nchecks: [{{metric: steps, max: 1, where: {{h: 0.1}}}}]",
            "SWEEP:3:42: checks[0].where.h: 'h' is not a grid key",
        ),
        (
            "scene: {scene}\ngrid: {{solver: [rk4]}}\nchecks: [{{metric: steps, max: 1, where: {{solver: rk3}}}}]",
            "SWEEP:3:42: checks[0].where.solver: 'rk3' is not among the grid's values of solver "
            "('rk4'): the check would match nothing",
        ),
        (
            "scene: {scene}\ngrid: {{solver: [rk4]}}\nchecks: [{{metric: observed_order, min: 3}}]",
            "SWEEP:3:11: checks[0].metric: observed_order needs at least two step sizes in the grid (grid.h)",
        ),
        (
            "scene: {scene}\ngrid: {{solver: [rk4]}}\nchecks: [{{metric: stepz}}]",
            "SWEEP:3:11: checks[0].metric: unknown metric 'stepz'",
        ),
        (
            "scene: {scene}\ngrid: {{h: [0.01, 1.0e-2]}}",
            "SWEEP:2:18: grid: members {'h': 0.01} and {'h': 0.01} resolve to the same scene",
        ),
        ("scene: nowhere.yaml\ngrid: {{h: [0.1]}}", "SWEEP:1:1: scene: scene file"),
        (
            "scene: {scene}\nset: {{h: 0.1}}\ngrid: {{h: [0.1]}}",
            "SWEEP:2:7: set.h: 'h' is also a grid key; give it in one place",
        ),
        (
            "scene: {scene}\ngrid: {{forces.9.k: [1.0]}}",
            "SWEEP:2:21: grid.forces.9.k[0]: forces[9]: index 9",
        ),
    ],
)
def test_sweep_file_problems(tmp_path, body, expected):
    body = body.format(scene=CONFIGS / "harmonic.yaml")
    problems = problems_of(tmp_path, body)
    assert any(p.startswith(expected) for p in problems), problems


def test_bad_sweep_exits_3_and_writes_nothing(tmp_path):
    path = write_sweep(tmp_path, f"scene: {CONFIGS / 'harmonic.yaml'}\ngrid: {{h: [-1.0]}}")
    res = invoke("sweep", path, "--out", tmp_path / "out")
    assert res.exit_code == 3
    assert res.stderr.strip() == (
        f"error: {path}:2:12: grid.h[0]: h: expected a number > 0 (got -1.0)"
    )
    assert not (tmp_path / "out").exists()


def test_every_bundled_sweep_is_valid():
    files = sorted((CONFIGS / "sweeps").glob("*.yaml"))
    assert files
    for f in files:
        sweep = load_sweep(f)
        assert sweep.members and sweep.checks
    ci = load_sweep(CONFIGS / "sweeps" / "solvers_kepler.yaml")
    seed = {"euler", "midpoint", "rk3", "rk4", "symplectic_euler", "verlet"}
    assert {m.values["solver"] for m in ci.members} >= seed


def test_error_against_the_scene_reference(tmp_path):
    """harmonic.yaml names its closed form: x(t) = cos(2 t), v(t) = -2 sin(2 t)."""
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    with open_executor("dask", 2, processes=False) as ex:
        res = run_sweep(sweep, ex, tmp_path / "out")
    for r in res.rows:
        with h5py.File(tmp_path / "out" / "members" / r["member"] / "trajectory.h5") as f:
            x = f["particles/all/position/value"][-1, 0, 0]
            v = f["particles/all/velocity/value"][-1, 0, 0]
            t = f["particles/all/position/time"][-1]
        assert r["reference"] == "harmonic"
        assert r["error"] == pytest.approx(abs(x - np.cos(2 * t)), rel=1e-9, abs=1e-300)
        assert r["velocity_error"] == pytest.approx(abs(v + 2 * np.sin(2 * t)), rel=1e-9)
    err = {(r["solver"], r["h"]): r["error"] for r in res.rows}
    # halving h: rk4's error falls ~16x, verlet's ~4x
    assert 12 < err[("rk4", 0.02)] / err[("rk4", 0.01)] < 20
    assert 3.5 < err[("verlet", 0.02)] / err[("verlet", 0.01)] < 4.5
    assert "| error |" in (tmp_path / "out" / "summary.md").read_text().splitlines()[2]


def test_a_member_the_reference_does_not_fit_is_a_sweep_error(tmp_path):
    body = f"""
    scene: {CONFIGS / "harmonic.yaml"}
    grid:
      forces.0.rest_length: [0.0, 0.5]
    """
    assert problems_of(tmp_path, body) == [
        "SWEEP:3:31: grid.forces.0.rest_length[1]: forces[0].rest_length: the harmonic "
        "reference needs anchors with rest_length 0 (a linear spring to the point)"
    ]


# -- checks --------------------------------------------------------------------------------


def test_observed_order_recovers_the_slope():
    h = [0.04, 0.02, 0.01]
    assert observed_order(h, [3.0 * x**4 for x in h]) == pytest.approx(4.0, abs=1e-12)


def test_checks_select_members_and_test_bounds():
    keys = ["solver", "h"]
    rows = [
        {
            "member": f"m{i}",
            "solver": s,
            "h": h,
            "status": "completed",
            "steps": 1,
            "error": 2.0 * h**p,
        }
        for i, (s, p, h) in enumerate(
            (s, p, h) for s, p in (("a", 2), ("b", 1)) for h in (0.1, 0.05, 0.025)
        )
    ]
    checks = [
        CheckSpec(metric="observed_order", min=1.8, where={"solver": "a"}),
        CheckSpec(metric="observed_order", min=1.8),  # b has order 1: violated
        CheckSpec(metric="error", max=1e-2, where={"solver": "a", "h": 0.025}),
        CheckSpec(metric="error", max=1e-3, where={"solver": "a", "h": 0.025}),  # 1.25e-3
    ]
    res = evaluate(checks, rows, keys)
    assert [r.passed for r in res] == [True, False, True, False]
    assert res[1].violations[0]["solver"] == "b"
    assert res[1].violations[0]["value"] == pytest.approx(1.0)
    assert res[3].violations[0]["member"] == "m2"
    rows[0]["status"] = "diverged"
    assert not evaluate(checks[:1], rows, keys)[0].passed  # a member that did not complete


# -- running -------------------------------------------------------------------------------


def test_local_and_dask_executors_give_identical_results(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    with open_executor("local", 2) as ex:
        local = run_sweep(sweep, ex, tmp_path / "local")
    with open_executor("dask", 2, processes=False) as ex:
        dask = run_sweep(sweep, ex, tmp_path / "dask")
    assert local.passed and dask.passed
    assert stable(local.rows) == stable(dask.rows)
    a, b = trajectories(tmp_path / "local", local.rows), trajectories(tmp_path / "dask", dask.rows)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name][0], b[name][0])
        np.testing.assert_array_equal(a[name][1], b[name][1])
    # and a member is exactly `particlesim run` with the same overrides
    m = sweep.members[1]
    res = invoke(
        "run", CONFIGS / "harmonic.yaml", "--set", "duration=0.7853981633974483",
        "--set", "output.every=5", "--solver", "rk4", "--h", "0.01",
        "--out", tmp_path / "single", "--no-plots",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    with h5py.File(tmp_path / "single" / "trajectory.h5") as f:
        np.testing.assert_array_equal(f["particles/all/position/value"][()], a[m.name][0])


def test_sweep_command_writes_reports_and_resumes(tmp_path):
    path = write_sweep(tmp_path, SMALL)
    out = tmp_path / "out"
    res = invoke("sweep", path, "--out", out, "--jobs", "1", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["passed"] and len(doc["members"]) == 4 and doc["reused"] == []
    for f in ("summary.csv", "summary.json", "summary.md", "sweep.png"):
        assert (out / f).is_file()
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    header = list(rows[0])
    assert header[:5] == ["member", "solver", "h", "name", "status"]
    assert header.count("solver") == 1
    assert "max_relative_energy_error" in header and "force_evaluations" in header
    assert [r["solver"] for r in rows] == ["rk4", "rk4", "verlet", "verlet"]
    md = (out / "summary.md").read_text()
    assert md.count("| completed |") == 4 and "| pass |" in md
    for r in doc["members"]:
        member_dir = out / "members" / r["member"]
        assert json.loads((member_dir / "summary.json").read_text())["status"] == "completed"
        assert (member_dir / "trajectory.h5").is_file()

    # the same command again refuses to overwrite; --resume reuses every finished member
    assert invoke("sweep", path, "--out", out).exit_code == 2
    first = doc["members"][0]["member"]
    h5 = out / "members" / first / "trajectory.h5"
    mtime = os.stat(h5).st_mtime_ns
    res = invoke("sweep", path, "--out", out, "--resume", "--json")
    assert res.exit_code == 0, res.output
    again = json.loads(res.stdout)
    assert sorted(again["reused"]) == sorted(r["member"] for r in doc["members"])
    assert stable(again["members"]) == stable(doc["members"])
    assert os.stat(h5).st_mtime_ns == mtime

    # a member whose file is gone, or whose summary says it failed, is run again
    second = doc["members"][1]["member"]
    h5.unlink()
    summary2 = out / "members" / second / "summary.json"
    summary2.write_text(json.dumps({"member": second, "status": "failed"}))
    res = invoke("sweep", path, "--out", out, "--resume", "--json")
    assert res.exit_code == 0, res.output
    third = json.loads(res.stdout)
    assert sorted(set(r["member"] for r in doc["members"]) - set(third["reused"])) == sorted(
        [first, second]
    )
    assert h5.is_file()
    assert stable(third["members"]) == stable(doc["members"])


def test_failed_check_and_diverged_member_exit_5_and_the_others_go_on(tmp_path):
    # a stiff anchor (omega = 1e4): rk4 with h = 1e-3 (h omega = 10 > 2 sqrt 2) grows by |R(10i)| ~ 400
    # a step and overflows within 200 steps; h = 1e-4 (h omega = 1) is stable
    body = f"""
    scene: {CONFIGS / "harmonic.yaml"}
    set: {{forces.0.k: 1.0e8, duration: 0.2, output.every: 100}}
    grid:
      h: [1.0e-3, 1.0e-4]
    checks:
      - {{metric: max_relative_energy_error, max: 1.0e-20, where: {{h: 1.0e-4}}}}
    """
    path = write_sweep(tmp_path, body)
    res = invoke("sweep", path, "--out", tmp_path / "out", "--jobs", "1")
    assert res.exit_code == 5, res.output
    doc = json.loads((tmp_path / "out" / "summary.json").read_text())
    statuses = {r["h"]: r["status"] for r in doc["members"]}
    assert statuses == {1e-3: "diverged", 1e-4: "completed"}
    assert not doc["passed"] and not doc["checks"][0]["passed"]
    err = res.stderr
    assert "h=0.001) diverged: diverged at step" in err
    assert "error: check failed: max_relative_energy_error <= 1e-20 where h=0.0001:" in err


def test_dask_command_against_a_running_scheduler(tmp_path):
    from distributed import LocalCluster

    path = write_sweep(tmp_path, SMALL)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
        host="127.0.0.1", dashboard_address=None,
    ) as cluster:  # fmt: skip
        res = invoke(
            "sweep", path, "--executor", "dask", "--scheduler", cluster.scheduler_address,
            "--out", tmp_path / "out", "--json",
        )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["members"]) == 4


def test_usage_errors(tmp_path):
    path = write_sweep(tmp_path, SMALL)
    assert invoke("sweep", path, "--executor", "slurm").exit_code == 2
    assert invoke("sweep", path, "--scheduler", "tcp://x:1").exit_code == 2
    assert invoke("sweep", path, "--resume", "--force").exit_code == 2


def test_ci_sweep_gate_catches_a_solver_that_lost_its_order(tmp_path, monkeypatch):
    """The rk4 gates of the CI sweep pass for rk4 and fail when rk4 is secretly Kutta's rk3."""
    import dataclasses

    from particlesim import solvers
    from particlesim.solvers.coefficients import RK3
    from particlesim.solvers.explicit_rk import rk_factory

    sweep = load_sweep(CONFIGS / "sweeps" / "solvers_kepler.yaml")
    sweep.members = [m for m in sweep.members if m.values["solver"] == "rk4"]

    def rk4_checks(out):
        # threads of this process, so the patched registry is what the members use
        with open_executor("dask", 2, processes=False) as ex:
            res = run_sweep(sweep, ex, out)
        return {c.description: c.passed for c in res.checks if "solver=rk4" in c.description}

    good = rk4_checks(tmp_path / "good")
    assert len(good) == 5 and all(good.values()), good
    broken = dataclasses.replace(solvers.SOLVERS["rk4"], make=rk_factory(RK3))
    monkeypatch.setitem(solvers.SOLVERS, "rk4", broken)
    bad = rk4_checks(tmp_path / "bad")
    assert not bad["observed_order(error) >= 3.8 where solver=rk4"]
    assert not bad["observed_order(max_relative_energy_error) >= 3.8 where solver=rk4"]
    assert not bad["error <= 2.7e-10 where solver=rk4, h=0.002"]
    assert not bad["max_relative_energy_error <= 4e-11 where solver=rk4, h=0.002"]


class _DeadWorkers(Executor):
    """An executor whose workers all die: every future fails (as with BrokenProcessPool)."""

    def submit(self, fn, /, *args, **kwargs):
        fut: Future = Future()
        fut.set_exception(BrokenProcessPool("a worker process died"))
        return fut


def test_a_dead_worker_is_recorded_as_a_failed_member(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    res = run_sweep(sweep, _DeadWorkers(), tmp_path / "out")
    assert not res.passed
    assert {r["status"] for r in res.rows} == {"failed"}
    assert "worker failed: BrokenProcessPool" in res.rows[0]["message"]
    assert not res.checks[0].passed  # the check's members did not complete
    doc = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert len(doc["failed_members"]) == 4


def test_member_plots_when_asked(tmp_path):
    body = f"""
    scene: {CONFIGS / "harmonic.yaml"}
    grid: {{h: [0.05]}}
    plots: true
    """
    sweep = load_sweep(write_sweep(tmp_path, body))
    with open_executor("dask", 1, processes=False) as ex:
        res = run_sweep(sweep, ex, tmp_path / "out")
    (row,) = res.rows
    folder = tmp_path / "out" / "members" / row["member"]
    assert sorted(p.name for p in folder.glob("*.png")) == ["energy.png", "trajectory.png"]


def test_interrupted_sweep_keeps_finished_members_and_resumes(tmp_path):
    # six members of ~2 000 steps each; Ctrl-C (SIGINT to the process group) after the first
    body = f"""
    scene: {CONFIGS / "harmonic.yaml"}
    set: {{duration: 2.0, output.every: 1000}}
    grid:
      solver: [rk4, verlet, midpoint]
      h: [1.0e-3, 9.0e-4]
    """
    path = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "particlesim", "sweep", str(path), "--out", str(out), "-j", "1"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                            start_new_session=True)  # fmt: skip
    assert proc.stderr is not None
    first = proc.stderr.readline()
    assert first.startswith("[1/6]"), first
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    doc = json.loads((out / "summary.json").read_text())
    assert doc["interrupted"] and not doc["passed"]
    done = [r["member"] for r in doc["members"] if r["status"] == "completed"]
    assert 1 <= len(done) < 6
    res = invoke("sweep", path, "--out", out, "--resume", "--json", "-j", "1")
    assert res.exit_code == 0, res.output
    again = json.loads(res.stdout)
    assert set(done) <= set(again["reused"]) and len(again["reused"]) < 6
    assert all(r["status"] == "completed" for r in again["members"])
