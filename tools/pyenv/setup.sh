#!/usr/bin/env bash
# Create (once) the Python virtual environment the tests use, from PyPI, at target/pyenv.
# Idempotent and safe to run concurrently (flock); prints the interpreter's path.
# Tests find it through tests/common/pyenv.rs, which runs this script when needed.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
venv="$root/target/pyenv"
req="$root/tools/pyenv/requirements.txt"
mkdir -p "$root/target"
exec 9>"$root/target/pyenv.lock"
flock 9
stamp="$venv/.requirements"
if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && cmp -s "$req" "$stamp"; then
  echo "$venv/bin/python"
  exit 0
fi
rm -rf "$venv"  # a half-made or outdated environment is made again from scratch
python3 -m venv "$venv" >&2
# No download cache (it would hold every wheel a second time) and no dependency resolution:
# the requirements file lists every package, pinned (see its header).
pip=("$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-cache-dir)
"${pip[@]}" --upgrade pip >&2
"${pip[@]}" --no-deps -r "$req" >&2
cp "$req" "$stamp"
echo "$venv/bin/python"
