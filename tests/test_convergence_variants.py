"""Solver variants in `particlesim convergence`: the same solver swept twice with different
options (``--solver rk4 --solver 'rk4:compensated=true'``), labelled distinctly in the JSON, the
CSV and the plots; variant specs parsed with the project's YAML 1.2 rules and validated like the
scene's ``solver:`` mapping; bad specs are one located line."""

import csv
import json

import pytest
from typer.testing import CliRunner

from particlesim.analysis.convergence import measure
from particlesim.analysis.order import ASYMPTOTIC, EPS, FLOOR
from particlesim.analysis.variants import SolverVariant, parse_variant
from particlesim.build import load
from particlesim.cli.app import app
from particlesim.config.errors import SceneError
from particlesim.output.convergence_plots import plot_convergence
from tests.conftest import CONFIGS, scene_text

runner = CliRunner()
FLOOR_SCENE = CONFIGS / "harmonic_floor.yaml"


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def floor_run(tmp_path_factory):
    """rk4 plain and compensated on x'' = -4 x for 1 s, 64 ... 65536 steps (h = 2^-6 ... 2^-16 s;
    the truncation error 1.5e-8 h^4/h0^4 reaches round-off near 2^11 steps). Both on the numpy
    engine: the comparison is of the update's rounding, so both variants must round alike."""
    out = tmp_path_factory.mktemp("floor")
    res = invoke(
        "convergence",
        FLOOR_SCENE,
        "--engine",
        "numpy",
        "--solver",
        "rk4",
        "--solver",
        "rk4:compensated=true",
        "--levels",
        11,
        "--repeats",
        1,
        "--out",
        out,
        "--json",
        "--check",
    )
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data == json.loads((out / "convergence.json").read_text())
    return out, data


def test_compensated_variant_lowers_the_round_off_floor(floor_run):
    """The plain update y + h sum(b k) rounds every step, and below h ~ 2^-11 s those rounding
    errors (growing with the step count, ~ eps per step) exceed the truncation error; Kahan
    summation carries the lost bits to the next step, so the compensated run stays within about
    one ulp of x(1) = cos 2. Checked on the series error_per_second.png is drawn from: above the
    floor both variants are the same method (order 4, equal errors); on it the compensated
    variant's error is at least 10x lower than the plain one's at the finest h, where the plain
    error has grown to many ulps (a single floor level can land near 0 by luck: plain rk4 reads
    5e-16 at 2^14 steps, so no claim is made on the plain variant's minimum)."""
    out, data = floor_run
    drawn = plot_convergence(data, out)[out / "error_per_second.png"]
    lines = {d["solver"]: d for d in drawn if "solver" in d}
    assert set(lines) == {"rk4", "rk4:compensated=true"}
    plain, comp = lines["rk4"], lines["rk4:compensated=true"]
    assert plain["options"] == {} and comp["options"] == {"compensated": True}
    assert plain["label"] != comp["label"] and "compensated=true" in comp["label"]
    # every level drawn (no zero errors dropped): the floor is visible on the log plot
    assert len(plain["x"]) == len(comp["x"]) == 11
    duration = data["duration"]
    # truncation-dominated levels: the same errors (the option changes round-off only)
    for a, b in zip(plain["y"][:4], comp["y"][:4], strict=True):
        assert b == pytest.approx(a, rel=1e-3)
    # the floor: plain sits well above eps, compensated within a few eps of |x(1)| ~ 0.42
    assert plain["y"][-1] * duration > 5 * EPS
    assert max(comp["y"][-3:]) * 10 <= plain["y"][-1]
    assert min(comp["y"]) * duration <= 2 * EPS
    by = {s["solver"]: s for s in data["solvers"]}
    for s in by.values():
        roles = [r["role"] for r in s["rows"]]
        assert roles[:4] == [ASYMPTOTIC] * 4 and roles[-1] == FLOOR
        assert s["observed_order"] == pytest.approx(4, abs=0.2) and s["check"] == "pass"
    assert by["rk4:compensated=true"]["best_error"] < by["rk4"]["best_error"]
    assert by["rk4:compensated=true"]["rows"][-1]["error"] * 10 <= by["rk4"]["rows"][-1]["error"]


def test_variant_labels_and_options_in_json_and_csv(floor_run):
    out, data = floor_run
    got = [(s["solver"], s["name"], s["options"]) for s in data["solvers"]]
    assert got == [("rk4", "rk4", {}), ("rk4:compensated=true", "rk4", {"compensated": True})]
    with (out / "convergence.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 22
    assert {(r["solver"], r["options"]) for r in rows} == {
        ("rk4", "{}"),
        ("rk4:compensated=true", '{"compensated": true}'),
    }
    assert {(r["engine"], r["threads"]) for r in rows} == {("numpy", "1")}  # asked: --engine numpy
    drawn = plot_convergence(data, out)
    eot = {d["solver"]: d for d in drawn[out / "error_over_time.png"]}
    assert set(eot) == {"rk4", "rk4:compensated=true"}
    wp = drawn[out / "work_precision.png"]
    assert {(d["solver"], d["axis"]) for d in wp} == {
        (n, a) for n in eot for a in ("cpu_time_s", "force_evaluations")
    }


def _scene_with(solver_mapping: str) -> str:
    return scene_text(
        f"""
        duration: 1.0
        h: 0.1
        solver: {solver_mapping}
        particles:
          - {{position: [1.0], velocity: [0.0], mass: 1.0}}
        """
    )


@pytest.mark.parametrize(
    "name, options",
    [
        ("rk45", "rtol=1e-8, atol=1e-10,max_step=1"),
        ("rk45", "atol=0x10"),  # YAML 1.2 core schema: a hexadecimal integer
        ("rk4", "compensated=yes"),
        ("rk4", "compensated=false"),
        ("rk4", "compensated=true"),
        ("rk4", "rtol=1e-8"),
        ("rk45", "compensated=true"),
        ("rk45", "rtol=-1"),
        ("rk45", "max_step=.inf"),
        ("implicit_midpoint", "tol=1e-10,compensated=true"),
    ],
)
def test_variant_options_are_validated_like_the_scene_mapping(name, options):
    """Each value is read as YAML 1.2 and checked by the solver's option model: the options,
    or the problems, are exactly those of ``solver: {name: NAME, KEY: VALUE, ...}`` in a scene,
    located at the --solver spec instead of a line of the file."""
    spec = f"{name}:{options}"
    mapping = "{name: " + name + ", " + options.replace("=", ": ") + "}"
    try:
        scene_options = load(_scene_with(mapping), text=True).solver_options
    except SceneError as exc:
        with pytest.raises(SceneError) as got:
            parse_variant(spec)
        expected = exc.problems
        assert [(p.path, p.message) for p in got.value.problems] == [
            (p.path, p.message) for p in expected
        ]
        for p in got.value.problems:
            assert str(p).startswith(f"--solver {spec}: solver.") and "\n" not in str(p)
        return
    v = parse_variant(spec)
    assert v.options == {k: scene_options[k] for k in v.options}
    assert v.label.startswith(name + ":") and len(v.options) == options.count("=")


def test_variant_labels_and_syntax():
    v = parse_variant("rk45:rtol=1e-8, atol=1e-10,max_step=1")
    assert v.options == {"rtol": 1e-8, "atol": 1e-10, "max_step": 1.0}
    assert v.label == "rk45:rtol=1e-08,atol=1e-10,max_step=1"
    assert parse_variant(" verlet ") == SolverVariant("verlet")
    assert parse_variant("rk4:compensated=false").label == "rk4:compensated=false"
    assert parse_variant("rk4:compensated=false") != parse_variant("rk4")
    with pytest.raises(SceneError) as exc:
        parse_variant("rk45:rtol=[1")  # an unreadable value: the YAML reader's message, located
    assert str(exc.value.problems[0]).startswith("--solver rk45:rtol=[1: solver.rtol: YAML syntax")
    for spec in ("rk5", "rk4:", "rk4:compensated", ":compensated=true", "rk4:a=1,a=2"):
        with pytest.raises(ValueError, match="--solver|unknown solver"):
            parse_variant(spec)


def test_cli_bad_variant_specs_are_one_located_line(tmp_path):
    """A malformed spec or an unknown solver is a usage error (2), like an unknown --solver
    name; an option the solver does not take or a bad value is an invalid solver setting (3),
    as in the scene's solver mapping and `run -O`; nothing is written either way."""
    for spec, code, start in (
        ("rk4:compensated", 2, "error: --solver rk4:compensated: expected KEY=VALUE"),
        ("rk4:", 2, "error: --solver rk4:: no options"),
        ("rk44:compensated=true", 2, "error: unknown solver 'rk44'"),
        ("rk4:compensated=maybe", 3, "error: --solver rk4:compensated=maybe: solver.compensated:"),
        ("rk4:compensate=true", 3, "error: --solver rk4:compensate=true: solver.compensate:"),
    ):
        out = tmp_path / "x"
        res = invoke("convergence", FLOOR_SCENE, "--solver", "rk4", "--solver", spec, "--out", out)
        assert res.exit_code == code, (spec, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(start), (spec, res.stderr)
        assert "Traceback" not in res.output and not out.exists()
    res = invoke("convergence", FLOOR_SCENE, "--solver", "rk4:compensate=true", "--out", out)
    assert "did you mean 'compensated'" in res.stderr


HARMONIC = scene_text(
    """
    duration: 1.0
    h: 0.0625
    particles:
      - {position: [1.0], velocity: [0.0], mass: 1.0}
    forces:
      - {type: anchor, point: [0.0], k: 4.0}
    reference: {type: harmonic}
    """
)


def test_api_accepts_specs_variants_and_mappings_and_adaptive_options():
    """measure() takes the same variants as the CLI; equal labels are measured once. An
    adaptive variant's rtol starts its tolerance sweep and its atol stays fixed."""
    setup = load(HARMONIC, text=True)
    res = measure(
        setup,
        [
            "rk4",
            {"name": "rk4", "compensated": True},
            "rk4:compensated=true",
            SolverVariant("rk45", {"rtol": 1e-5, "atol": 1e-12}),
        ],
        levels=3,
        repeats=1,
    )
    assert [s.solver for s in res.solvers] == [
        "rk4",
        "rk4:compensated=true",
        "rk45:rtol=1e-05,atol=1e-12",
    ]
    adaptive = res.solvers[2]
    assert [r.rtol for r in adaptive.rows] == pytest.approx([1e-5, 1e-6, 1e-7])
    assert "atol = 1e-12" in adaptive.note
    errors = [r.error for r in adaptive.rows]
    assert errors[0] > errors[-1]  # tighter tolerances, smaller errors
    with pytest.raises(SceneError):
        measure(setup, ["rk4", "rk4:compensated=2"], levels=2)
    with pytest.raises(ValueError, match="fewer than 2 levels"):
        measure(setup, ["rk45:rtol=1e-13"], levels=4)


def test_scene_options_stay_and_are_reported():
    """A scene with ``solver: {name: rk4, compensated: true}`` keeps that option for every rk4
    variant (as `run --solver rk4` keeps it): the plain label would hide it, so it is noted."""
    text = HARMONIC.replace("h: 0.0625", "h: 0.0625\nsolver: {name: rk4, compensated: true}")
    res = measure(load(text, text=True), ["rk4", "midpoint"], levels=2, repeats=1)
    rk4, midpoint = res.solvers
    assert "scene's own options for this solver: compensated=true" in rk4.note
    assert midpoint.note == ""  # another solver does not inherit rk4's options


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_rows_say_which_implementation_ran(monkeypatch, engine):
    """Wall times are only comparable on one implementation: every row of a study runs on the
    one asked for (never switched by the run's length) and records it; the compensated variant
    runs compiled too (Kahan summation is part of the generated engine)."""
    from particlesim.analysis.convergence import measure
    from particlesim.build import load
    from tests.conftest import CONFIGS

    monkeypatch.setenv("PARTICLESIM_ENGINE", engine)
    setup = load(str(CONFIGS / "harmonic_floor.yaml"))
    result = measure(setup, ["rk4", "rk4:compensated=true"], levels=3, repeats=1)
    plain, compensated = result.solvers
    assert len(plain.rows) == 3 and {r.engine for r in plain.rows} == {engine}
    assert plain.engine == engine and plain.engine_note is None
    assert {r.engine for r in compensated.rows} == {engine} and compensated.engine == engine
    assert compensated.engine_note is None
