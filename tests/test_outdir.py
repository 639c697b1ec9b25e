"""Nothing a user types loses their data: names are names, --force removes only particlesim's
own files, forbidden folders, the output-folder lock (issue #14, point 1).

The sandbox: a fake home folder and a working folder full of the user's files (a scene, other
files, earlier results made by hand), HOME and the working folder monkeypatched; every hostile
name and path is tried with --force, and afterwards every one of the user's files must be there,
unchanged.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.config.load import read_scene_text, validate_scene
from particlesim.config.names import MAX_NAME_LENGTH, escape, name_problem
from particlesim.outdir import (
    MARKER,
    OutputExistsError,
    OutputFolder,
    OutputFolderError,
    OutputLockedError,
    forbidden_reason,
)
from tests.conftest import CONFIGS

runner = CliRunner()

SCENE = """\
name: {name}
duration: 0.05
h: 0.01
particles:
  - {{position: [1.0], velocity: [0.0]}}
forces:
  - {{type: anchor, point: [0.0], k: 4.0}}
"""

HOSTILE_NAMES = [
    "'..'",
    "'.'",
    "'../..'",
    "'../../x'",
    "'/'",
    "'/tmp'",
    "''",
    "' '",
    '"a\\0b"',
    '"\\e[31mred"',
    '"x\\ty"',
    "'a/../..'",
    "'a\\\\..'",
    "'" + "n" * (MAX_NAME_LENGTH + 1) + "'",
]


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    """A home folder and a working folder with the user's files; returns (work, home, files)."""
    home = tmp_path / "home"
    work = home / "project"  # the usual layout: the working folder is below home
    (work / "notes").mkdir(parents=True)
    files = {
        home / "thesis.tex": "my thesis",
        work / "scene.yaml": "my scene",
        work / "notes" / "todo.txt": "todo",
        work / "trajectory.h5": "not particlesim's",
        work / "notes" / "energy.png": "a picture of my own",
        tmp_path / "elsewhere.txt": "outside",
    }
    for p, text in files.items():
        p.write_text(text)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(work)
    return work, home, files


def intact(files: dict[Path, str]) -> bool:
    return all(p.is_file() and p.read_text() == text for p, text in files.items())


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_a_hostile_name_is_refused_located_and_nothing_is_touched(sandbox, name):
    work, _, files = sandbox
    scene = work / "hostile.yaml"
    scene.write_text(SCENE.format(name=name))
    files[scene] = scene.read_text()
    res = invoke("run", scene, "--force", "--no-plots")
    assert res.exit_code == 3, res.output
    assert res.stderr.startswith(f"error: {scene}:1:") and " name: " in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert "\x1b" not in res.stderr and "\x00" not in res.stderr  # escaped in the message
    assert intact(files)
    assert not (work / "results").exists()


@pytest.mark.parametrize(
    "out",
    [".", "", "..", "../..", "~", "{home}", "{work}", "{work}/notes/..", "notes", "notes/.."],
)
def test_forbidden_or_foreign_output_folders_are_refused_with_force(sandbox, out):
    work, home, files = sandbox
    out = out.replace("{home}", str(home)).replace("{work}", str(work))
    out = out.replace("~", str(home)) if out == "~" else out
    res = invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--force", "--no-plots")
    assert res.exit_code == 2, res.output
    assert res.stderr.startswith("error: ") and "Traceback" not in res.output
    assert intact(files)


def test_force_removes_only_particlesims_own_files(sandbox):
    work, _, files = sandbox
    out = work / "results" / "h"
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out).exit_code == 0
    assert (out / MARKER).is_file() and (out / "trajectory.png").is_file()
    mine = out / "my_notes.txt"
    mine.write_text("keep me")
    (out / "sub").mkdir()
    (out / "sub" / "trajectory.h5").write_text("mine too")
    res = invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots")
    assert res.exit_code == 2 and "--force" in res.stderr
    res = invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots", "--force")
    assert res.exit_code == 0, res.output
    assert mine.read_text() == "keep me"
    assert (out / "sub" / "trajectory.h5").read_text() == "mine too"
    assert not (out / "trajectory.png").exists()  # the earlier run's plot is gone
    assert (out / "trajectory.h5").is_file()
    assert intact(files)


def test_a_symlink_in_the_folder_is_removed_as_a_link_never_followed(sandbox):
    work, home, files = sandbox
    out = work / "results" / "h"
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots").exit_code == 0
    (out / "energy.png").symlink_to(home / "thesis.tex")
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--force").exit_code == 0
    assert intact(files)


def test_a_run_folder_keeps_a_convergence_study_inside_it(sandbox):
    work, _, _ = sandbox
    conv = work / "results" / "h" / "convergence"
    conv.mkdir(parents=True)
    (conv / MARKER).write_text("{}")
    (conv / "convergence.json").write_text("{}")
    out = work / "results" / "h"
    # only a particlesim folder inside: not a clash, and --force leaves it alone
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots").exit_code == 0
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--force").exit_code == 0
    assert (conv / "convergence.json").read_text() == "{}"


def test_sweep_and_convergence_apply_the_same_rules(sandbox):
    work, _, files = sandbox
    sweep = work / "s.yaml"
    sweep.write_text(f"scene: {CONFIGS / 'harmonic.yaml'}\nname: '..'\ngrid: {{h: [0.05]}}\n")
    files[sweep] = sweep.read_text()
    res = invoke("sweep", sweep, "--force", "-j", "1")
    assert res.exit_code == 3 and "s.yaml:2:" in res.stderr and "name" in res.stderr
    for out in (".", ".."):
        res = invoke("sweep", sweep, "--out", out, "--force", "-j", "1")
        assert res.exit_code in (2, 3), res.output
        res = invoke("convergence", "--levels", 2, "--out", out, "--force", "--no-plots")
        assert res.exit_code == 2, res.output
    # a foreign folder: convergence adds its files beside the user's (no clash) but never
    # marks it, so a later --force there still removes nothing
    notes = work / "notes"
    res = invoke("convergence", "--levels", 2, "--repeats", 1, "--out", notes, "--force")
    assert res.exit_code == 0, res.output
    assert (notes / "convergence.json").is_file() and not (notes / MARKER).exists()
    res = invoke("run", CONFIGS / "harmonic.yaml", "--out", notes, "--force", "--no-plots")
    assert res.exit_code == 2 and "not created by particlesim" in res.stderr
    res = invoke("convergence", "--levels", 2, "--repeats", 1, "--out", notes, "--force")
    assert res.exit_code == 2 and "not created by particlesim" in res.stderr
    conv = work / "c"
    args = ("convergence", "--levels", 2, "--repeats", 1, "--out", conv, "--no-plots")
    assert invoke(*args).exit_code == 0
    (conv / "mine.txt").write_text("mine")
    res = invoke(*args)
    assert res.exit_code == 2 and "--force" in res.stderr  # no silent overwrite
    assert invoke(*args, "--force").exit_code == 0
    assert (conv / "mine.txt").read_text() == "mine"
    assert intact(files)


def test_sweep_force_removes_members_but_not_the_users_files(sandbox):
    work, _, files = sandbox
    sweep = work / "s.yaml"
    sweep.write_text(f"scene: {CONFIGS / 'harmonic.yaml'}\ngrid: {{h: [0.05, 0.1]}}\n")
    out = work / "sw"
    assert invoke("sweep", sweep, "--out", out, "-j", "1").exit_code == 0
    members = sorted((out / "members").iterdir())
    assert len(members) == 2 and all((m / MARKER).is_file() for m in members)
    (out / "members" / "mine").mkdir()
    (out / "members" / "mine" / "summary.json").write_text("mine")
    (out / "readme.txt").write_text("mine")
    assert invoke("sweep", sweep, "--out", out, "-j", "1").exit_code == 2
    assert invoke("sweep", sweep, "--out", out, "-j", "1", "--force").exit_code == 0
    assert (out / "members" / "mine" / "summary.json").read_text() == "mine"
    assert (out / "readme.txt").read_text() == "mine"
    assert intact(files)


def test_run_from_a_file_with_a_crafted_stored_name(sandbox):
    import h5py

    work, _, files = sandbox
    out = work / "r"
    assert invoke("run", CONFIGS / "harmonic.yaml", "--out", out, "--no-plots").exit_code == 0
    crafted = work / "crafted.h5"
    crafted.write_bytes((out / "trajectory.h5").read_bytes())
    with h5py.File(crafted, "r+") as f:
        f["parameters/particlesim"].attrs["name"] = "../.."
    res = invoke("run", "--from", crafted, "--force", "--no-plots")
    assert res.exit_code == 3 and "stored name" in res.stderr, res.output
    with h5py.File(crafted, "r+") as f:
        attrs = f["parameters/particlesim"].attrs
        attrs["name"] = "ok"
        scene = json.loads(attrs["resolved_scene"])
        scene["name"] = ".."
        attrs["resolved_scene"] = json.dumps(scene)
    res = invoke("run", "--from", crafted, "--force", "--no-plots")
    assert res.exit_code == 3 and "name" in res.stderr, res.output
    assert intact(files)


def test_a_second_run_into_the_same_folder_fails_and_leaves_the_first_alone(tmp_path):
    out = tmp_path / "o"
    scene = tmp_path / "long.yaml"
    scene.write_text(
        (CONFIGS / "harmonic.yaml")
        .read_text()
        .replace("duration: 3.141592653589793", "duration: 1.0e4")
    )
    env = {**os.environ, "PARTICLESIM_ENGINE": "numpy"}
    cmd = [sys.executable, "-m", "particlesim", "run", str(scene), "--out", str(out), "--no-plots"]
    first = subprocess.Popen(
        [*cmd, "--h", "1e-3", "--set", "output.every=100000", "--set", "output.flush_frames=1"],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "trajectory.h5.partial").exists():
            assert first.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        second = subprocess.run([*cmd, "--force"], env=env, capture_output=True, text=True)
        assert second.returncode == 2, second.stderr
        assert "another particlesim run is writing into" in second.stderr
        assert (out / "trajectory.h5.partial").exists() and first.poll() is None
    finally:
        first.terminate()
        first.wait(60)
    assert first.returncode == 143  # the first ended as it would have, its data kept
    assert (out / "trajectory.h5").is_file()


def test_the_lock_is_held_for_the_whole_claim(tmp_path):
    out = tmp_path / "o"
    with OutputFolder.claim(out, "run"):
        with pytest.raises(OutputLockedError):
            OutputFolder.claim(out, "run", force=True)
    with OutputFolder.claim(out, "run", force=True):
        pass


def test_name_rules():
    for good in ("kepler", "a b", "über-orbit_2", "x" * MAX_NAME_LENGTH, "..a", "a.b"):
        assert name_problem(good) is None, good
    for bad in ("", " ", ".", "..", "a/b", "/abs", "a\\b", "a\x00", "\x1b[2J", "a\u202eb",
                "x" * (MAX_NAME_LENGTH + 1), " lead", "trail "):  # fmt: skip
        assert name_problem(bad) is not None, repr(bad)
    assert escape("a\x1b[31m\x00b\u202e") == "a\\x1b[31m\\x00b\\u202e"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=120))
def test_fuzz_any_accepted_name_is_one_folder_below_results(name):
    text = f"name: {json.dumps(name)}\n" + SCENE.split("\n", 1)[1].format()
    try:
        validate_scene(read_scene_text(text, "fuzz.yaml"))
    except SceneError as exc:
        assert len(exc.problems) == 1 and exc.problems[0].path == ("name",)
        return
    base = Path("/r/results")
    target = Path(os.path.normpath(base / name))
    assert target.parent == base and target.name == name  # exactly one folder, no traversal
    assert name.isprintable()


_SEGMENTS = st.sampled_from(["..", ".", "", "a", "notes", "results", "~", "project", "home"])


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    parts=st.lists(_SEGMENTS, max_size=5),
    absolute=st.sampled_from(["", "{tmp}", "{home}", "{work}"]),
)
def test_fuzz_output_paths_with_force_never_touch_the_users_files(sandbox, parts, absolute):
    work, home, files = sandbox
    prefix = {"": "", "{tmp}": str(home.parent), "{home}": str(home), "{work}": str(work)}[absolute]
    raw = os.path.join(prefix, *parts) if (prefix or parts) else ""
    before = set(Path(home.parent).rglob("*"))
    try:
        folder = OutputFolder.claim(raw, "run", force=True)
    except (OutputFolderError, OutputExistsError):
        pass
    else:
        with folder:
            target = Path(os.path.realpath(raw))
            assert forbidden_reason(raw) is None
            assert not (target == work or target in work.parents or target in home.parents)
            assert target != home
    assert intact(files)
    # nothing of the user's was removed (only folders and markers may have been added)
    assert before - set(Path(home.parent).rglob("*")) <= {
        p for p in before if p.name == MARKER or p.is_dir()
    }
