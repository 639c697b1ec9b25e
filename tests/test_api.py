"""The Python API works as the README shows, whatever was imported before."""

import particlesim
import particlesim.runner  # noqa: F401  (importing the module must not shadow the function)
from tests.conftest import CONFIGS


def test_readme_api_example(tmp_path):
    setup = particlesim.load(str(CONFIGS / "harmonic.yaml"), overrides={"solver": "verlet"})
    summary = particlesim.run(setup, tmp_path / "out", plots=False)
    assert summary.status == "completed"
    assert summary.steps == 315
    # verlet conserves a harmonic oscillator's energy to O(h^2) without drift
    assert summary.max_relative_energy_error < 1e-3


def test_lazy_names_resolve():
    for name in particlesim.__all__:
        assert getattr(particlesim, name) is not None


def test_json_summary_is_strict_json_when_diverged(tmp_path):
    """A diverged run's energy can be inf: the summary still parses as strict JSON."""
    import json

    from typer.testing import CliRunner

    from particlesim.cli.app import app

    scene = tmp_path / "stiff.yaml"
    scene.write_text(
        "duration: 100\nh: 0.1\nsolver: euler\nparticles: [{position: [1.0]}]\n"
        "forces: [{type: anchor, point: [0.0], k: 10000.0}]\n"
    )
    res = CliRunner().invoke(
        app, ["run", str(scene), "--out", str(tmp_path / "o"), "--json", "--no-plots"]
    )
    assert res.exit_code == 4
    summary = json.loads(res.stdout, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
    assert summary["status"] == "diverged"
