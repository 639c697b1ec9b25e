"""Shared helpers for the tests."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

os.environ.setdefault("MPLBACKEND", "Agg")

# Hypothesis's timing checks (a 200 ms deadline per example, "input generation is slow") time
# the machine, not the code: on 2 shared cores with numba compiling in the other test worker,
# a trivial draw once took 1.2 s and failed CI. No test here asserts a time (speed goals live in
# benchmarks/), so these checks are off for every property test.
settings.register_profile(
    "particlesim", deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("particlesim")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def scene_text(body: str) -> str:
    return textwrap.dedent(body).strip() + "\n"


@pytest.fixture
def write_scene(tmp_path: Path):
    """Write YAML text to a scene file in tmp_path and return its path."""

    def _write(body: str, name: str = "scene.yaml") -> Path:
        p = tmp_path / name
        p.write_text(scene_text(body))
        return p

    return _write


def kepler_setup_text(
    e: float = 0.5, orbits: float = 1.0, h: float = 1e-3, solver: str = "rk4"
) -> str:
    """Two equal masses (G = M = 1, a = 1) at pericentre; period 2 pi."""
    r = 1.0 - e
    v = float(np.sqrt((1 + e) / (1 - e)))
    return scene_text(
        f"""
        duration: {2 * np.pi * orbits!r}
        h: {h!r}
        solver: {solver}
        particles:
          - {{position: [{-r / 2!r}, 0.0], velocity: [0.0, {-v / 2!r}], mass: 0.5}}
          - {{position: [{r / 2!r}, 0.0], velocity: [0.0, {v / 2!r}], mass: 0.5}}
        forces:
          - {{type: nbody, G: 1.0}}
        output: {{every: 1000000}}
        """
    )


def without_notices(stderr: str) -> str:
    """stderr without the compiled engine's one-time notice (printed when a scene's kernels are
    compiled for the first time on this machine: present or not depending on the cache)."""
    from particlesim.fast import COMPILING_MESSAGE

    return "".join(line for line in stderr.splitlines(True) if line.strip() != COMPILING_MESSAGE)
