"""Without numba importable, the default (compiled) engine falls back to numpy with a one-line
note "numba is not installed" (the chooser's Unsupported path), never an internal error."""

from __future__ import annotations

import json
import subprocess
import sys

# numba hidden: `import numba` raises ModuleNotFoundError in the child process
HIDE_NUMBA = (
    "import sys; sys.modules['numba'] = None; sys.argv[0] = 'particlesim'; "
    "from particlesim.cli.app import main; main()"
)


def _run(*args: str, tmp_path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", HIDE_NUMBA, *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
    )


def test_run_falls_back_to_numpy_with_a_note(tmp_path):
    res = _run("run", "kepler", "--duration", "0.2", "--no-plots", "--json", "--engine",
               "compiled", tmp_path=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["status"] == "completed"
    assert summary["engine"] == "numpy" and summary["engine_note"] == "numba is not installed"
    assert "Traceback" not in res.stderr and "internal error" not in res.stderr
    text = _run("run", "kepler", "--duration", "0.2", "--no-plots", "--force", tmp_path=tmp_path)
    assert text.returncode == 0, text.stderr
    notes = [line for line in (text.stdout + text.stderr).splitlines() if "numba" in line]
    assert notes == ["  numpy engine: numba is not installed"]


def test_convergence_runs_too(tmp_path):
    res = _run("convergence", "--solver", "rk4", "--levels", "2", "--repeats", "1", "--json",
               "--no-plots", tmp_path=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    rows = data["solvers"][0]["rows"]
    assert rows and all(r["engine"] == "numpy" for r in rows)
