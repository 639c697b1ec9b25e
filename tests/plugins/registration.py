"""The registration lines of the test plug-ins, as they would be added to the registries:

    forces/__init__.py:     "push": PushParams,            (in FORCE_PARAMS)
    colliders/__init__.py:  "ceiling": CeilingParams,      (in COLLIDER_PARAMS)
    solvers/__init__.py:    _register_tableau(HEUN, "Heun's method", "explicit trapezoidal rule")

Importing this module (``python -m pytest -p tests.plugins.registration``, or before anything
else imports :mod:`particlesim.config.scene`) performs them.
"""

from __future__ import annotations

from particlesim.colliders import COLLIDER_PARAMS
from particlesim.forces import FORCE_PARAMS
from particlesim.solvers import _register_tableau
from tests.plugins.ceiling import CeilingParams
from tests.plugins.heun import HEUN
from tests.plugins.push import PushParams

FORCE_PARAMS["push"] = PushParams
COLLIDER_PARAMS["ceiling"] = CeilingParams
_register_tableau(HEUN, "Heun's method", "explicit trapezoidal rule; two stages")
