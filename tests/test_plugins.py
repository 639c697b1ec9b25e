"""A new force, collider and solver are one new file each plus one registration line.

tests/plugins/ holds three such files (a ``push`` force, a ``ceiling`` collider, Heun's method)
and :mod:`tests.plugins.registration` the registration lines. In a fresh interpreter that runs
those lines, and nothing else changed, the plug-ins are validated in scenes, explained,
simulated, drawn by ``animate``, walked by the registry tests (which then run on them), and
appear in the README tables the generator writes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import yaml
from PIL import Image

from particlesim.registry import example_scene
from tests.conftest import ROOT

REGISTER = "import tests.plugins.registration"


def _python(*args: str, cwd=ROOT) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


def test_registry_tests_run_on_registered_plugins():
    res = _python(
        "-m", "pytest", "-rA", "-n", "0", "-p", "no:cacheprovider", "-p", "tests.plugins.registration",
        "tests/test_registry.py", "tests/test_fuzz_scenes.py",
        "-k", "push or ceiling or heun or all-all or fuzzed_keys",
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    passed = {line.split("::")[-1] for line in res.stdout.splitlines()
              if line.startswith("PASSED ")}  # fmt: skip
    expected = {
        f"{test}[{section}-{name}]"
        for test in (
            "test_each_effect_declares_its_readme_row_and_an_example",
            "test_each_effect_runs_explains_and_draws_itself",
            "test_profiling_changes_no_attribute_and_no_decision",
        )
        for section, name in (("forces", "push"), ("colliders", "ceiling"))
    } | {
        "test_profiling_changes_no_attribute_and_no_decision[all-all]",
        "test_each_solver_runs_the_example_scene[heun]",
        "test_each_conservative_force_is_minus_the_gradient_of_its_potential[push]",
        "test_each_force_jacobian_product_matches_its_force[push]",
        "test_the_fuzzed_keys_cover_every_registered_effect",
    }
    assert passed == expected, res.stdout


def test_readme_tables_gain_the_plugins_and_the_check_sees_a_stale_readme():
    res = _python(
        "-c",
        f"{REGISTER}\nfrom particlesim.readme_tables import render\n"
        "print(render(open('README.md', encoding='utf-8').read()))",
    )
    assert res.returncode == 0, res.stderr
    text = res.stdout
    assert "| `push` | `a: [..]` (m/s²), `particles` (default all) | F = m a |" in text
    assert "| `ceiling` | `y` (m) | a horizontal plane at height y" in text
    assert "| `heun` | 2 | 2 | explicit RK | explicit trapezoidal rule; two stages |" in text
    stale = _python(
        "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", "-p", "tests.plugins.registration",
        "tests/test_registry.py::test_readme_tables_are_the_registries",
    )  # fmt: skip
    assert stale.returncode == 1 and "particlesim.readme_tables" in stale.stdout


def test_cli_explains_runs_and_animates_the_plugins(tmp_path):
    scene = example_scene(
        forces=[{"type": "push", "a": [0.0, 40.0]}],
        colliders=[{"type": "ceiling", "y": 2.0}],
        solver="heun",
        duration=0.5,
        h=0.01,
    )
    path = tmp_path / "plug.yaml"
    path.write_text(yaml.safe_dump(scene))
    cli = f"{REGISTER}\nimport sys\nfrom particlesim.cli.app import main\nsys.argv[0] = 'p'\nmain()"
    explained = _python("-c", cli, "explain", str(path))
    assert explained.returncode == 0, explained.stderr
    assert "solver heun" in explained.stdout
    assert "push" in explained.stdout and "ceiling" in explained.stdout
    out = tmp_path / "out"
    ran = _python("-c", cli, "run", str(path), "--out", str(out), "--json", "--no-plots",
                  "--animate")  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    summary = json.loads(ran.stdout)
    assert summary["solver"] == "heun" and summary["collisions"] > 0  # they hit the ceiling
    with h5py.File(out / "trajectory.h5") as f:
        y = f["particles/all/position/value"][:, :, 1]
        drawn = json.loads(f["parameters/particlesim"].attrs["drawables"])
    assert y.max() <= 2.0 + 1e-9
    assert [d["shape"] for d in drawn] == ["tethers", "wall"]
    # the animation shades the ceiling's solid side: above y = 2 is grey, below is white
    info = json.loads(_python("-c", cli, "animate", str(out / "trajectory.h5"), "--json").stdout)
    with Image.open(info["path"]) as im:
        rgb = np.asarray(im.convert("RGB")).astype(int)
    column = rgb[:, rgb.shape[1] // 2]  # top to bottom: solid ceiling first, free space below
    grey = np.linalg.norm(column - [0xB9, 0xB9, 0xB9], axis=1) < 60
    white = np.all(column > 245, axis=1)
    assert grey[: len(column) // 3].any() and white[len(column) // 2 :].any()
