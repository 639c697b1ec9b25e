"""`particlesim solvers` walks the registry."""

import json

from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.solvers import SOLVERS

runner = CliRunner()


def test_solvers_lists_every_registered_solver():
    res = runner.invoke(app, ["solvers"])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[0].split()[:3] == ["name", "order", "evals/step"]
    names = [line.split()[0] for line in lines[1 : 1 + len(SOLVERS)]]
    assert names == list(SOLVERS)
    row = {line.split()[0]: line for line in lines[1 : 1 + len(SOLVERS)]}
    assert "2.828" in row["rk4"] and "none" in row["euler"] and "unbounded" in row["backward_euler"]
    assert "implicit, symplectic" in row["implicit_midpoint"] and "adaptive" in row["rk45"]
    assert "rtol=1e-06" in row["rk45"] and "compensated=False" in row["verlet"]


def test_solvers_json():
    res = runner.invoke(app, ["solvers", "--json"])
    rows = {r["name"]: r for r in json.loads(res.stdout)}
    assert set(rows) == set(SOLVERS)
    for name, info in SOLVERS.items():
        r = rows[name]
        assert (r["order"], r["evals_per_step"], r["kind"]) == (
            info.order,
            info.evals_per_step,
            info.kinds(),
        )
    assert rows["yoshida4"]["order"] == 4 and rows["yoshida4"]["evals_per_step"] == 3
    assert rows["implicit_midpoint"]["stability_limit_imag"] is None
    assert rows["rk45"]["options"] == {
        "rtol": 1e-6,
        "atol": 1e-9,
        "min_step": None,
        "max_step": None,
    }
