"""A scene pays only for what it lists: spies on every effect, --profile, and explain."""

import json

import h5py
import pytest
from typer.testing import CliRunner

import particlesim
from particlesim.cli.app import app
from particlesim.colliders.base import Collider
from particlesim.forces.base import Force
from tests.conftest import CONFIGS, scene_text

runner = CliRunner()

LISTED = """
duration: 0.05
h: 0.001
particles:
  - {position: [0.0, 1.0], velocity: [1.0, 0.0]}
  - {position: [0.5, 0.0], velocity: [0.0, 0.0]}
forces:
  - {type: gravity, g: [0.0, -9.81]}
colliders:
  - {type: plane, point: [0, 0], normal: [0, 1]}
"""


def _all_subclasses(cls):
    out = set()
    for sub in cls.__subclasses__():
        out |= {sub} | _all_subclasses(sub)
    return out


def test_unlisted_effects_are_never_constructed_or_called(monkeypatch, tmp_path):
    import particlesim.colliders  # noqa: F401  (every registered effect is imported)
    import particlesim.forces  # noqa: F401

    counts: dict[str, int] = {}
    # the spies count the numpy methods: the numpy engine calls them (the compiled one runs
    # the effects' laws, fused)
    monkeypatch.setenv("PARTICLESIM_ENGINE", "numpy")

    def spy(cls, name):
        original = getattr(cls, name)

        def wrapper(self, *args, **kwargs):
            key = f"{cls.__name__}.{name}"
            counts[key] = counts.get(key, 0) + 1
            return original(self, *args, **kwargs)

        monkeypatch.setattr(cls, name, wrapper)

    classes = {
        c for c in _all_subclasses(Force) | _all_subclasses(Collider) if "Timed" not in c.__name__
    }
    assert len(classes) >= 11  # 9 forces, 2 colliders
    for cls in classes:
        for name in ("__init__", "accumulate", "accumulate_power", "apply", "potential"):
            if hasattr(cls, name):
                spy(cls, name)
    from particlesim.runner import run

    run(particlesim.load(scene_text(LISTED), text=True), tmp_path / "o", plots=False)
    used = {key.split(".")[0] for key in counts}
    assert used == {"UniformGravity", "Plane"}
    assert counts["UniformGravity.accumulate"] == 4 * 50 and counts["Plane.apply"] == 50


def test_profile_reports_every_effect(tmp_path):
    out = tmp_path / "o"
    scene = tmp_path / "s.yaml"
    scene.write_text(scene_text(LISTED))
    # the per-effect breakdown is a numpy-engine feature (the compiled engine fuses the effects)
    args = ["--json", "--no-plots", "--profile", "--engine", "numpy"]
    res = runner.invoke(app, ["run", str(scene), "--out", str(out), *args])
    assert res.exit_code == 0, res.output
    prof = json.loads(res.stdout)["profile"]
    names = [(e["name"], e["kind"], e["calls"]) for e in prof["effects"]]
    assert names == [("forces[0]", "gravity", 200), ("colliders[0]", "plane", 50)]
    assert prof["evaluations_per_step"] == 4.0 and prof["steps"] == 50
    shares = sum(e["share"] for e in prof["effects"]) + prof["other_share"]
    assert shares == pytest.approx(1.0, rel=1e-9)
    assert all(e["time_s"] > 0 for e in prof["effects"])
    with h5py.File(out / "trajectory.h5", "r") as f:
        stored = json.loads(f["parameters/particlesim"].attrs["profile"])
    assert stored["effects"][0]["calls"] == 200
    human = runner.invoke(
        app,
        ["run", str(scene), "--out", str(out), "--force", "--no-plots", "--profile"]
        + ["--engine", "numpy"],
    )
    assert "profile:" in human.stdout and "colliders[0]" in human.stdout
    assert "derivative evaluations per step" in human.stdout


def test_without_profile_nothing_is_wrapped():
    setup = particlesim.load(scene_text(LISTED), text=True)
    assert setup.profiler is None
    assert type(setup.system.forces[0]).__name__ == "UniformGravity"
    assert type(setup.system.post_step[0]).__name__ == "Plane"
    json_out = runner.invoke(app, ["explain", str(CONFIGS / "kepler.yaml"), "--json"])
    assert json.loads(json_out.stdout)["effects"][0]["cost"] == "O(n²) = 2²"


def test_explain_lists_effects_cost_output_and_stability(tmp_path):
    scene = tmp_path / "s.yaml"
    scene.write_text(
        scene_text(
            """
            duration: 1.0
            h: 0.01
            groups: {stars: [0, 1]}
            particles:
              - {position: [-0.5, 0], mass: 1}
              - {position: [0.5, 0], mass: 1}
              - generate: {count: 40, position: {distribution: ball, center: [0, 0], radius: 5}, mass: 1.0e-6}
            forces:
              - {type: nbody, sources: stars}
              - {type: anchor, point: [0, 0], k: 400.0, particles: [0]}
            colliders:
              - {type: sphere, center: [0, 0], radius: 9, inside: true, restitution: 0.5}
            output: {every: 10}
            """
        )
    )
    res = runner.invoke(app, ["explain", str(scene)])
    assert res.exit_code == 0, res.output
    text = res.stdout
    assert "42 particles in 2-D" in text and "stars (2)" in text
    assert "O(n·sources) = 42×2" in text and "sources group 'stars' (2)" in text
    assert "[0] (1)" in text and "e = 0.5" in text
    assert "rk4" in text and "100 steps" in text and "11 frames" in text
    # omega = sqrt(400 / 1) = 20, h omega = 0.2 <= 2.83 (the verdict of particlesim.stability)
    assert "stable — h*omega = 0.2 (omega = 20 rad/s) is within rk4's stability limit 2.828" in text
    unstable = runner.invoke(app, ["explain", str(scene), "--h", "0.2", "--json"])
    st = json.loads(unstable.stdout)["stability"]
    assert st["verdict"] == "unstable" and st["h_omega"] == pytest.approx(4.0)
    assert "h <= 0.127" in st["text"]  # 0.9 x the largest stable h, 2 sqrt(2) / 20 = 0.141
    assert st["suggested_h"] == pytest.approx(0.9 * 8**0.5 / 20)
    bad = runner.invoke(app, ["explain", str(tmp_path / "missing.yaml")])
    assert bad.exit_code == 3


def test_explain_output_estimate_matches_the_written_file(tmp_path):
    from particlesim.explain import explain
    from particlesim.runner import run

    setup = particlesim.load(str(CONFIGS / "chain.yaml"), overrides={"duration": 1.0})
    estimate = explain(setup)["output"]
    summary = run(setup, tmp_path / "o", plots=False)
    assert estimate["frames"] == summary.frames
    size = (tmp_path / "o" / "trajectory.h5").stat().st_size
    assert 0.7 * size <= estimate["bytes"] <= 1.5 * size


def test_profile_times_the_phases_of_a_compiled_implicit_step(tmp_path):
    """The compiled implicit solvers fuse the effects in one kernel: --profile reports the
    kernel's phases instead (forces, assembly, the preconditioner's set-up, CG, the energy
    books, the rest of the kernel, and the Python outside it), which add up to the
    integration time, and profiling changes no result."""
    from particlesim.fast.cycles import PHASES

    scene = tmp_path / "s.yaml"
    scene.write_text((CONFIGS / "stiff_chain.yaml").read_text())
    runs = {}
    for label, extra in (("plain", []), ("profiled", ["--profile"])):
        out = tmp_path / label
        args = ["run", str(scene), "--out", str(out), "--json", "--no-plots", *extra]
        res = runner.invoke(app, [*args, "--engine", "compiled"])
        assert res.exit_code == 0, res.output
        runs[label] = json.loads(res.stdout)
        with h5py.File(out / "trajectory.h5", "r") as f:
            runs[label]["final"] = [
                f[f"particles/all/{key}/value"][-1].tobytes() for key in ("position", "velocity")
            ]
    assert runs["plain"]["final"] == runs["profiled"]["final"]  # bit-identical
    assert runs["plain"].get("profile") is None
    prof = runs["profiled"]["profile"]
    assert all(e["calls"] == 0 for e in prof["effects"])  # fused: not broken down by effect
    phases = {p["name"]: p for p in prof["phases"]}
    names = [name for name, _ in PHASES]
    assert list(phases) == [*names, "other", "outside the kernels"]
    # implicit midpoint with Newton: each iteration assembles and solves
    for name in ("forces", "assembly", "preconditioner set-up", "conjugate gradients"):
        assert phases[name]["time_s"] > 0.0, name
    inside = sum(p["time_s"] for p in prof["phases"][:-1])
    assert 0.0 < inside <= prof["wall_time_s"]
    total = sum(p["time_s"] for p in prof["phases"])
    assert total == pytest.approx(prof["wall_time_s"], rel=1e-9)
    # the numpy engine has no kernel phases
    out = tmp_path / "numpy"
    args = ["run", str(scene), "--out", str(out), "--json", "--no-plots", "--profile"]
    res = runner.invoke(app, [*args, "--engine", "numpy", "--duration", "0.2"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["profile"]["phases"] is None
