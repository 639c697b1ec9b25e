"""particlesim's environment variables (issue #14, point 9): a value a variable does not take,
or a PARTICLESIM_ name that is not one, is one line per problem and exit 2, before any command
runs; the registry is the one list (particlesim.env)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from particlesim.env import VARIABLES, problems


@pytest.mark.parametrize(
    ("env", "words"),
    [
        ({"PARTICLESIM_ENGINE": "fast"}, "PARTICLESIM_ENGINE: unknown engine 'fast'"),
        ({"PARTICLESIM_THREADS": "0"}, "PARTICLESIM_THREADS: expected a positive whole number"),
        ({"PARTICLESIM_THREADS": "two"}, "PARTICLESIM_THREADS: expected a positive whole number"),
        ({"PARTICLESIM_DEBUG": "maybe"}, "PARTICLESIM_DEBUG: expected 1 or 0"),
        ({"PARTICLESIM_AUTHOR": "a\x1b[2Jb"}, "PARTICLESIM_AUTHOR: holds a control"),
        ({"PARTICLESIM_CACHE_DIR": " "}, "PARTICLESIM_CACHE_DIR: expected a folder"),
        ({"PARTICLESIM_FAST": "1"}, "PARTICLESIM_FAST is no longer read; use PARTICLESIM_ENGINE"),
        ({"PARTICLESIM_ENGIN": "numpy"}, "did you mean PARTICLESIM_ENGINE?"),
    ],
)
def test_a_bad_value_or_name_is_one_message(env, words):
    (message,) = problems(env)
    assert words in message and "\x1b" not in message


def test_good_values_pass():
    assert problems({"PARTICLESIM_ENGINE": "numpy", "PARTICLESIM_THREADS": "2",
                     "PARTICLESIM_DEBUG": "1", "PARTICLESIM_AUTHOR": "Ada",
                     "PARTICLESIM_CACHE_DIR": "/tmp/x", "HOME": "/"}) == []  # fmt: skip
    assert set(VARIABLES) >= {"PARTICLESIM_ENGINE", "PARTICLESIM_THREADS", "PARTICLESIM_DEBUG"}


def test_the_cli_refuses_before_any_command_runs(tmp_path):
    env = {"PATH": "/usr/bin:/bin", "PARTICLESIM_ENGINE": "fast", "PARTICLESIM_THREADS": "-1"}
    res = subprocess.run(
        [sys.executable, "-m", "particlesim", "run", "nothing.yaml", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("error: PARTICLESIM_") for line in lines)
    assert "Traceback" not in res.stderr and not (tmp_path / "o").exists()
