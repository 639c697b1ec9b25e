#!/usr/bin/env bash
# Are the declared dependency floors true? Installs every runtime dependency at the lowest
# version pyproject.toml allows (">=X" -> "==X"), on the oldest supported Python, in a fresh
# virtualenv, plus the test extra at whatever versions fit those floors; then runs the suite.
# Run it before each release (and after raising or adding a dependency):
#     bash tools/check_floors.sh            # PYTHON=python3.10 by default
# Exit status: the suite's. The versions installed are printed first.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.10}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 - >"$work/floors.txt" <<'PY'
import re, tomllib
deps = tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]
for dep in deps:
    m = re.fullmatch(r"([A-Za-z0-9_.\[\]-]+)\s*>=\s*([0-9][^,;\s]*)", dep.strip())
    if not m:
        raise SystemExit(f"cannot read a floor from {dep!r}: write it as NAME>=VERSION")
    name = re.sub(r"\[.*\]", "", m.group(1))
    print(f"{name}=={m.group(2)}")
PY
echo "floors:"; sed 's/^/  /' "$work/floors.txt"
# a snapshot of the working tree (tracked and new files), so that edits made while the suite
# runs do not leak into it
mkdir "$work/src"
git ls-files -z --cached --others --exclude-standard | xargs -0 cp --parents -t "$work/src" 2>/dev/null || true
cd "$work/src"
"$PYTHON" -m venv "$work/venv"
pip=("$work/venv/bin/python" -m pip install -q --disable-pip-version-check)
# the floors exactly; then the package and its test extra, constrained to them
"${pip[@]}" -r "$work/floors.txt"
"${pip[@]}" -c "$work/floors.txt" -e ".[test]"
"$work/venv/bin/python" -m pip list --disable-pip-version-check 2>/dev/null \
    | grep -iE "^($(sed 's/==.*//' "$work/floors.txt" | paste -sd'|'))\s"
export MPLBACKEND=Agg
"$work/venv/bin/python" -m pytest -q -p no:cacheprovider "$@"
