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
