"""Open a trajectory in MDAnalysis (``pip install MDAnalysis``), its SI units converted.

MDAnalysis's H5MD reader knows only molecular units (Å, nm, ps, ...) and looks a ``unit``
attribute up as text, while H5MD 1.1 stores units as fixed-length strings (bytes in h5py).
:func:`register_si_units` teaches it the metre, the second and metres per second, once per
process; after that MDAnalysis converts particlesim's SI data to its own units (positions in Å,
times in ps, velocities in Å/ps). MDAnalysis reads only 3-D runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

_REGISTERED = False


def register_si_units() -> None:
    """Make MDAnalysis's H5MD reader accept the SI units particlesim writes (idempotent)."""
    global _REGISTERED
    if _REGISTERED:
        return
    import MDAnalysis.units as units
    from MDAnalysis.coordinates.H5MD import H5MDReader

    units.lengthUnit_factor.setdefault("m", 1e-10)  # metres per ångström
    units.unit_types.setdefault("m", "length")
    table = H5MDReader._unit_translation
    for kind, unit, name in (
        ("length", "m", "m"),
        ("time", "s", "s"),
        ("velocity", "m s-1", "m/s"),
    ):
        table[kind].setdefault(unit, name)
        table[kind].setdefault(unit.encode(), name)  # fixed-length strings read as bytes
    _REGISTERED = True


def open_universe(path: str | Path) -> Any:
    """An ``MDAnalysis.Universe`` of the run in ``path`` (a 3-D ``trajectory.h5``), without a
    topology: particles only, positions and velocities converted to MDAnalysis units."""
    import h5py
    import MDAnalysis as mda

    with h5py.File(path, "r") as f:
        n, d = f["particles/all/position/value"].shape[1:]
    if d != 3:
        raise ValueError(f"{path}: MDAnalysis reads only 3-D runs (this one is {d}-D)")
    register_si_units()
    universe = mda.Universe.empty(n, trajectory=False)
    universe.load_new(str(path), format="H5MD")
    return universe
