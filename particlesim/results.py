"""The notebook API: run a scene and get arrays back, or read a run's file into the same object.

    import particlesim
    r = particlesim.simulate("kepler", solver="verlet", duration=6.3)
    r.t, r.x, r.v            # (frames,), (frames, n, d), (frames, n, d)
    r.total_energy           # (frames,) J
    r.summary["max_relative_energy_error"]

    r = particlesim.read("results/kepler/trajectory.h5")   # a finished run, or a .partial

A scene is a file path, a bundled scene's name, YAML text or a dict; keyword overrides are
scene keys (``h=1e-3``, ``solver="rk45"``) or dotted paths (``**{"forces.0.G": 2.0}``), applied
like ``particlesim run --set``. Errors raised here speak Python: ``force=True`` and ``out=``,
never the command-line options.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from particlesim.config.errors import Problem, SceneError
from particlesim.size_limits import DEFAULT_MAX_STEPS

# command-line wording in library messages -> what a Python caller passes instead
_PYTHON_WORDS = (
    ("use --force to overwrite or --out DIR", "pass force=True to overwrite, or another out="),
    ("pass --max-steps ", "pass max_steps="),
    ("with --out DIR", "with another out="),
    ("--out DIR", "another out="),
    ("--force", "force=True"),
)


@dataclass
class Result:
    """A run's recorded frames as numpy arrays, and its summary.

    ``t`` (frames,) s; ``step`` (frames,); ``x`` positions and ``v`` velocities (frames, n, d)
    in m and m/s; ``m`` masses (n,) kg; ``kinetic_energy``, ``potential_energy``,
    ``total_energy`` (frames,) J; ``observables``: every recorded series by name (the energies,
    and ``dissipated_energy`` / ``collisions`` when the scene has them); ``springs`` (P, 2) the
    particle index pairs of the scene's springs, or None. ``summary``: what ``particlesim run
    --json`` prints (from :func:`simulate`), or the parameters stored in the file (from
    :func:`read`: the same keys, plus the scene). ``path``: the file, None when
    :func:`simulate` ran without ``out``.
    """

    t: np.ndarray
    step: np.ndarray
    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    kinetic_energy: np.ndarray
    potential_energy: np.ndarray
    total_energy: np.ndarray
    observables: dict[str, np.ndarray] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    springs: np.ndarray | None = None
    path: Path | None = None

    @property
    def status(self) -> str:
        """``completed``, ``diverged``, ``interrupted``, ``error``, or ``running`` (a .partial)."""
        return str(self.summary.get("status", "unknown"))

    @property
    def frames(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        frames, n, d = self.x.shape
        where = f", path={str(self.path)!r}" if self.path is not None else ""
        return (
            f"Result({self.summary.get('name', '?')!r}, status={self.status!r}, frames={frames}, "
            f"n={n}, d={d}, t=[{self.t[0] if frames else 0:g}, {self.t[-1] if frames else 0:g}] s"
            f"{where})"
        )


def _decoded(parameters: dict[str, Any]) -> dict[str, Any]:
    """The file's parameters with their JSON texts (scene, options, stats, ...) decoded."""
    out: dict[str, Any] = {}
    for key, value in parameters.items():
        if key != "scene_text" and isinstance(value, str) and value[:1] in ("{", "[", "n"):
            try:
                value = json.loads(value)
            except ValueError:
                pass
        out[key] = value
    return out


def read(path: str | Path) -> Result:
    """The run stored in ``path`` (a ``trajectory.h5``; a killed run's ``.partial`` is read
    when the finished file is not there, its committed frames only). Raises
    :class:`particlesim.output.h5md.TrajectoryFileError` (an OSError) for a file that is missing
    or not a particlesim trajectory."""
    import h5py

    from particlesim.output.h5md import ENERGY_NAMES, open_h5, read_trajectory

    p = Path(path)
    partial = p.with_name(p.name + ".partial")
    if not p.exists() and partial.exists():
        p = partial
    data = read_trajectory(p)
    springs = None
    with open_h5(p) as f:
        links = f.get("connectivity/springs")
        if isinstance(links, h5py.Dataset):
            springs = links[()]
    observables = {
        k: v
        for k, v in data.items()
        if k not in ("position", "velocity", "step", "time", "mass", "parameters")
    }
    energy = {name: observables[name] for name in ENERGY_NAMES}
    return Result(
        t=data["time"],
        step=data["step"],
        x=data["position"],
        v=data["velocity"],
        m=data["mass"],
        observables=observables,
        summary=_decoded(data["parameters"]),
        springs=springs,
        path=p,
        **energy,
    )


def _pythonic(text: str) -> str:
    for cli, python in _PYTHON_WORDS:
        text = text.replace(cli, python)
    return text


def _load(scene: str | Path | Mapping[str, Any], overrides: Mapping[str, Any]) -> Any:
    from particlesim import bundled
    from particlesim.build import load

    if isinstance(scene, Mapping):
        import yaml

        return load(yaml.safe_dump(dict(scene), sort_keys=False), text=True, overrides=overrides)
    if isinstance(scene, str) and ("\n" in scene or ": " in scene) and not Path(scene).exists():
        return load(scene, text=True, overrides=overrides)
    return load(str(bundled.resolve(scene)), overrides=overrides)


def simulate(
    scene: str | Path | Mapping[str, Any],
    out: str | Path | None = None,
    *,
    force: bool = False,
    plots: bool | None = None,
    max_steps: float | None = DEFAULT_MAX_STEPS,
    max_energy_growth: float | None = None,
    author: str | None = None,
    **overrides: Any,
) -> Result:
    """Run ``scene`` and return its frames as arrays (:class:`Result`).

    ``scene``: a scene file, a bundled scene's name (``"kepler"``), YAML text, or a dict of the
    scene's keys. ``overrides``: scene keys or dotted paths, e.g. ``h=1e-3``,
    ``solver="verlet"``, ``**{"forces.0.G": 2.0}``. Without ``out`` nothing is kept on disk (the
    run is written to a temporary folder, read back and removed); with ``out`` the usual files
    are written there (``trajectory.h5`` and, unless ``plots=False``, the plots), an existing non-empty
    folder only with ``force=True``. ``max_steps``, ``max_energy_growth`` and ``author`` are
    those of :func:`particlesim.run`.

    A run that diverges or is interrupted still returns its frames; see ``result.status`` and
    ``result.summary["message"]``. Raises :class:`SceneError` (a bad scene or override, one
    located line per problem), :class:`FileExistsError` (``out`` holds results and not
    ``force=True``) or OSError.
    """
    from particlesim.runner import OutputExistsError, run

    try:
        setup = _load(scene, overrides)
        if out is None:
            with tempfile.TemporaryDirectory(prefix="particlesim-") as tmp:
                summary = run(
                    setup,
                    Path(tmp) / setup.name,
                    plots=False,
                    max_steps=max_steps,
                    max_energy_growth=max_energy_growth,
                    author=author,
                )
                result = replace(read(summary.output), path=None)
            summary.output = ""
        else:
            summary = run(
                setup,
                out,
                plots=plots is not False,
                force=force,
                max_steps=max_steps,
                max_energy_growth=max_energy_growth,
                author=author,
            )
            result = read(summary.output)
    except SceneError as exc:
        raise SceneError(
            [Problem(p.file, p.line, p.column, p.path, _pythonic(p.message)) for p in exc.problems]
        ) from None
    except OutputExistsError as exc:
        raise FileExistsError(_pythonic(str(exc))) from None
    result.summary = summary.to_dict()
    return result
