"""Only what pyproject.toml cannot say: the repository's configs/ ship inside the package.

The bundled scenes stay in configs/ where users of the repository see them; in a wheel (or a
plain ``pip install .``) they become the package data ``particlesim/configs/``, found at run
time by :mod:`particlesim.bundled` (which falls back to ``configs/`` beside an editable checkout).
"""

from setuptools import find_namespace_packages, setup

# namespace discovery: a subpackage without __init__.py (config/) is still a package
PACKAGES = find_namespace_packages(include=["particlesim*"], exclude=["*__pycache__*"])

setup(
    packages=[*PACKAGES, "particlesim.configs", "particlesim.configs.sweeps"],
    package_dir={"particlesim.configs": "configs", "particlesim.configs.sweeps": "configs/sweeps"},
    package_data={
        "particlesim": ["py.typed"],
        "particlesim.configs": ["*.yaml"],
        "particlesim.configs.sweeps": ["*.yaml"],
    },
)
