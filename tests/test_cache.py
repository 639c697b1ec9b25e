"""The compiled path without a writable cache (issue #14, point 5): particlesim.fast.cache
finds a usable folder (or a temporary one) and makes numba's cache work where the package
folder cannot be written; results are bit-identical with or without a writable cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from particlesim.fast import cache
from tests.conftest import CONFIGS


def test_cache_dir_falls_back_to_a_temporary_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("PARTICLESIM_CACHE_DIR", str(tmp_path / "mine"))
    assert cache.cache_dir() == tmp_path / "mine" and (tmp_path / "mine").is_dir()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("PARTICLESIM_CACHE_DIR", str(blocker / "sub"))  # cannot be created
    monkeypatch.setenv("HOME", str(blocker))
    got = cache.cache_dir()
    assert got.is_dir() and cache.usable(got) and "particlesim-cache-" in got.name


def test_numba_cache_dir_is_set_only_when_needed(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    cache.prepare_numba_cache()  # the package folder is writable here: nothing to do
    assert "NUMBA_CACHE_DIR" not in os.environ
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "f" / "x"))
    (tmp_path / "f").write_text("a file, so the folder cannot exist")
    monkeypatch.setenv("PARTICLESIM_CACHE_DIR", str(tmp_path / "c"))
    cache.prepare_numba_cache()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "c" / "numba")


RUN = """
import sys, json
sys.argv = ["particlesim", "run", {scene!r}, "--out", {out!r}, "--no-plots", "--json",
            "--engine", "compiled", "--duration", "0.5"]
from particlesim.cli.app import main
main()
"""


def _run(out, env):
    code = RUN.format(scene=str(CONFIGS / "kepler.yaml"), out=str(out))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    with h5py.File(out / "trajectory.h5", "r") as f:
        return summary, f["particles/all/position/value"][()], f["particles/all/velocity/value"][()]


def test_compiled_results_are_bit_identical_without_a_writable_cache(tmp_path):
    base = {k: v for k, v in os.environ.items() if not k.startswith(("PARTICLESIM_", "NUMBA_"))}
    normal = _run(tmp_path / "a", base)
    blocker = tmp_path / "nowhere"
    blocker.write_text("not a folder")
    no_cache = {**base, "HOME": str(blocker), "PARTICLESIM_CACHE_DIR": str(blocker / "c"),
                "NUMBA_CACHE_DIR": str(blocker / "n")}  # fmt: skip
    other = _run(tmp_path / "b", no_cache)
    assert "compiled" in json.dumps(normal[0]) and "compiled" in json.dumps(other[0])
    np.testing.assert_array_equal(normal[1], other[1])
    np.testing.assert_array_equal(normal[2], other[2])


def test_stale_machine_code_is_dropped_when_a_source_changes(tmp_path):
    """numba keys a cached function on its own file only: a stamp of fast/'s sources beside
    the machine code drops all of it when any of those files changed."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "a.py").write_text("x = 1\n")
    (src / "b.py").write_text("y = 2\n")
    folder = tmp_path / "pycache"
    folder.mkdir()
    code = [folder / "a.f-1.py311.nbi", folder / "a.f-1.py311.1.nbc"]
    for f in code:
        f.write_bytes(b"old")
    digest = cache.sources_digest(src)
    assert cache.drop_stale_machine_code(folder, digest)  # no stamp yet: not trusted
    assert not any(f.exists() for f in code)
    for f in code:
        f.write_bytes(b"new")
    assert not cache.drop_stale_machine_code(folder, digest)  # same sources: kept
    assert all(f.exists() for f in code)
    (src / "b.py").write_text("y = 3\n")  # a callee's file edited
    changed = cache.sources_digest(src)
    assert changed != digest
    assert cache.drop_stale_machine_code(folder, changed)
    assert not any(f.exists() for f in code)
    law = tmp_path / "law.py"  # a module outside the folder whose functions it compiles in
    law.write_text("z = 1\n")
    with_law = cache.sources_digest(src, (law,))
    law.write_text("z = 2\n")
    assert cache.sources_digest(src, (law,)) != with_law


def test_the_stamp_covers_the_laws_fast_compiles_in():
    """fast/implicit_forces.py compiles the spring force's law in: forces/spring.py is part of
    fast/'s stamp (cache.LAW_SOURCES), every listed file exists, and every module outside fast/
    that fast/'s static kernels import a law from is listed."""
    package = Path(cache.__file__).resolve().parent.parent
    assert all((package / rel).is_file() for rel in cache.LAW_SOURCES)
    imported = set()
    for f in (package / "fast").glob("*.py"):
        lines = f.read_text("utf-8").splitlines()
        if "import numba" not in lines:  # not a module of cached kernels
            continue
        for line in lines:
            if line.startswith("from particlesim.forces."):
                imported.add("forces/" + line.split()[1].split(".")[2] + ".py")
    assert imported and imported <= set(cache.LAW_SOURCES)


def test_the_numba_cache_folder_is_where_numba_writes(tmp_path):
    from numba.core.caching import _CacheLocator

    here = Path(cache.__file__).resolve().parent
    assert cache.numba_cache_folder(here, None) == here / "__pycache__"
    sub = _CacheLocator.get_suitable_cache_subpath(str(here / "cache.py"))
    assert cache.numba_cache_folder(here, str(tmp_path)) == tmp_path / sub
