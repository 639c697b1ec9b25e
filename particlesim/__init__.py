"""particlesim: run, check and compare particle-system simulations.

Python API (the CLI is a thin layer over it)::

    import particlesim
    setup = particlesim.load("configs/kepler.yaml")          # validate + build
    summary = particlesim.run(setup, "results/kepler")       # integrate, write HDF5 and plots

    r = particlesim.simulate("kepler", h=1e-3)      # in a notebook: arrays r.t, r.x, r.v, ...
    r = particlesim.read("results/kepler/trajectory.h5")     # the same object from a file

Names are imported lazily so that ``particlesim --help`` starts fast.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "Setup": "particlesim.build",
    "load": "particlesim.build",
    "RunSummary": "particlesim.runner",
    "run": "particlesim.runner",
    "State": "particlesim.state",
    "System": "particlesim.system",
    "SOLVERS": "particlesim.solvers",
    "FORCE_PARAMS": "particlesim.forces",
    "SceneError": "particlesim.config.errors",
    "integrate": "particlesim.engine",
    "simulate": "particlesim.results",
    "read": "particlesim.results",
    "Result": "particlesim.results",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'particlesim' has no attribute {name!r}")
