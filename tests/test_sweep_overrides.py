"""`sweep --set` and `sweep -O` apply to every member, like `run --set` / `run -O`."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.cli.common import scene_overrides
from particlesim.sweep import load_sweep
from tests.conftest import CONFIGS

runner = CliRunner()

SWEEP = f"""scene: {CONFIGS / "harmonic.yaml"}
set: {{duration: 0.5, output.every: 5}}
grid:
  solver: [rk4, midpoint]
  h: [0.02, 0.01]
"""


def test_set_and_solver_options_reach_every_member(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SWEEP)
    sweep = load_sweep(
        path,
        scene_overrides(assignments=["duration=0.25", "forces.0.k=9.0"]),
        scene_overrides(solver_options=["compensated=true"]),
    )
    assert len(sweep.members) == 4
    for m in sweep.members:
        assert m.scene["duration"] == 0.25 and m.scene["forces"][0]["k"] == 9.0
        assert m.scene["solver"]["name"] == m.values["solver"]
        assert m.scene["solver"]["compensated"] is True
    plain = load_sweep(path)
    assert {m.name for m in plain.members}.isdisjoint(m.name for m in sweep.members)


def test_the_cli_takes_them_and_refuses_a_grid_key(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SWEEP)
    out = tmp_path / "o"
    res = runner.invoke(
        app,
        ["sweep", str(path), "--out", str(out), "--json", "-j", "1", "--set", "duration=0.1",
         "-O", "compensated=true"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["members"]
    assert len(rows) == 4 and all(r["status"] == "completed" for r in rows)
    assert all(r["t_final"] == 0.1 for r in rows)
    res = runner.invoke(app, ["sweep", str(path), "--out", str(tmp_path / "x"), "--set", "h=0.1"])
    assert res.exit_code == 3 and "'h' is a grid key" in res.stderr
    res = runner.invoke(app, ["sweep", str(path), "--out", str(tmp_path / "x"), "-O", "rtol=1"])
    assert res.exit_code == 3 and "unknown option 'rtol'" in res.stderr
