"""The registration lines of the test plug-ins, as they would be added to the registries:

    forces/__init__.py:     register("tests.plugins.push")
    colliders/__init__.py:  register("tests.plugins.ceiling")
    solvers/__init__.py:    register("tests.plugins.heun")

Importing this module (``python -m pytest -p tests.plugins.registration``, or before anything
else imports :mod:`particlesim.config.scene`) performs them.
"""

from __future__ import annotations

from particlesim import colliders, forces, solvers

forces.register("tests.plugins.push")
colliders.register("tests.plugins.ceiling")
solvers.register("tests.plugins.heun")
