"""trajectory.h5 follows H5MD 1.1 to the letter and opens in other H5MD readers: fixed-length
string attributes, units (H5MD units module) on every dimensionful dataset, the author,
springs under /connectivity; pyh5md and MDAnalysis read the same numbers."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

import particlesim
from particlesim.output import h5md
from tests.conftest import scene_text

KEPLER_3D = scene_text(
    """
    name: k3
    duration: 0.5
    h: 0.01
    solver: rk4
    particles:
      - {position: [0.5, 0, 0], velocity: [0, 0.5, 0.1], mass: 0.5, charge: 1.0e-6}
      - {position: [-0.5, 0, 0], velocity: [0, -0.5, -0.1], mass: 0.5}
    forces:
      - {type: nbody, G: 1.0}
    output: {every: 10}
    """
)


@pytest.fixture
def k3(tmp_path):
    return particlesim.simulate(
        KEPLER_3D, out=tmp_path / "k3", plots=False, author="Ada Lovelace"
    ).path


def _fixed_string(obj, name, encoding=None):
    tid = obj.attrs.get_id(name).get_type()
    assert isinstance(tid, h5py.h5t.TypeStringID) and not tid.is_variable_str(), name
    if encoding is not None:
        assert tid.get_cset() == encoding
    value = obj.attrs[name]
    return value.astype(str).tolist() if isinstance(value, np.ndarray) else value.decode()


def test_h5md_strings_are_fixed_length(k3):
    with h5py.File(k3) as f:
        assert f["h5md"].attrs["version"].tolist() == [1, 1]
        assert _fixed_string(f["h5md/author"], "name") == "Ada Lovelace"
        assert _fixed_string(f["h5md/creator"], "name") == "particlesim"
        assert _fixed_string(f["h5md/creator"], "version") == particlesim.__version__
        assert _fixed_string(f["particles/all/box"], "boundary") == ["none"] * 3
        units = f["h5md/modules/units"]
        assert units.attrs["version"].tolist() == [1, 0]
        assert _fixed_string(units, "system", h5py.h5t.CSET_ASCII) == "SI"


def test_every_dimensionful_dataset_has_its_unit(k3):
    expected = {
        "particles/all/position/value": "m",
        "particles/all/position/time": "s",
        "particles/all/velocity/value": "m s-1",
        "particles/all/velocity/time": "s",
        "particles/all/mass": "kg",
        "particles/all/charge": "C",
        "observables/kinetic_energy/value": "J",
        "observables/potential_energy/value": "J",
        "observables/total_energy/value": "J",
        "observables/total_energy/time": "s",
    }
    with h5py.File(k3) as f:
        for path, unit in expected.items():
            assert _fixed_string(f[path], "unit", h5py.h5t.CSET_ASCII) == unit, path
        assert "unit" not in f["particles/all/position/step"].attrs  # steps are counts


def test_springs_are_stored_under_connectivity(tmp_path):
    r = particlesim.simulate("chain", out=tmp_path / "c", duration=0.05, plots=False)
    with h5py.File(r.path) as f:
        links = f["connectivity/springs"]
        assert links.shape == (11, 2) and links.dtype == np.int64
        assert links[()].tolist() == [[i, i + 1] for i in range(11)]
        assert f[links.attrs["particles_group"]].name == "/particles/all"
    assert r.springs.tolist() == [[i, i + 1] for i in range(11)]
    free = particlesim.simulate("kepler", out=tmp_path / "k", duration=0.01, plots=False)
    with h5py.File(free.path) as f:
        assert "connectivity" not in f


def test_the_author_comes_from_the_option_the_environment_git_or_user(monkeypatch, tmp_path):
    monkeypatch.setenv(h5md.AUTHOR_ENV, "Emmy Noether")
    assert h5md.default_author() == "Emmy Noether"
    monkeypatch.delenv(h5md.AUTHOR_ENV)
    monkeypatch.setattr(h5md, "_git_user_name", lambda: "Git Name")
    assert h5md.default_author() == "Git Name"
    monkeypatch.setattr(h5md, "_git_user_name", lambda: None)
    monkeypatch.setenv("USER", "someone")
    assert h5md.default_author() == "someone"
    monkeypatch.delenv("USER")
    assert h5md.default_author() == "unknown"


def test_run_author_option(tmp_path):
    from typer.testing import CliRunner

    from particlesim.cli.app import app

    out = tmp_path / "o"
    res = CliRunner().invoke(
        app, ["run", "harmonic", "--out", str(out), "--no-plots", "--author", "Sophie Germain"]
    )
    assert res.exit_code == 0, res.output
    with h5py.File(out / "trajectory.h5") as f:
        assert f["h5md/author"].attrs["name"].decode() == "Sophie Germain"


def test_pyh5md_reads_the_run(k3):
    import pyh5md

    r = particlesim.read(k3)
    with pyh5md.File(str(k3), "r") as f:
        pos = pyh5md.element(f["particles/all"], "position")
        vel = pyh5md.element(f["particles/all"], "velocity")
        np.testing.assert_array_equal(pos.value[()], r.x)
        np.testing.assert_array_equal(vel.value[()], r.v)
        np.testing.assert_array_equal(pos.time[()], r.t)
        energy = pyh5md.element(f["observables"], "total_energy")
        np.testing.assert_array_equal(energy.value[()], r.total_energy)


def test_mdanalysis_reads_the_run_in_its_units(k3):
    from particlesim.output.mdanalysis import open_universe

    r = particlesim.read(k3)
    u = open_universe(k3)
    assert len(u.trajectory) == r.frames and len(u.atoms) == 2
    assert u.trajectory.units == {"time": "s", "length": "m", "velocity": "m/s", "force": None}
    for i, ts in enumerate(u.trajectory):
        # MDAnalysis converts to its own units: Å, ps, Å/ps (single precision)
        np.testing.assert_allclose(ts.positions, r.x[i] * 1e10, rtol=1e-6)
        np.testing.assert_allclose(ts.velocities, r.v[i] * 1e-2, rtol=1e-6)
        assert ts.time == pytest.approx(r.t[i] * 1e12)


def test_mdanalysis_refuses_a_2d_run_clearly(tmp_path):
    from particlesim.output.mdanalysis import open_universe

    r = particlesim.simulate("kepler", out=tmp_path / "k", duration=0.01, plots=False)
    with pytest.raises(ValueError, match="MDAnalysis reads only 3-D runs"):
        open_universe(r.path)
