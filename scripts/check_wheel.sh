#!/usr/bin/env bash
# The release path: build pytest-marl's wheel, install it into a fresh virtual environment (no editable install,
# no checkout on sys.path), and run a case (random at the default ci budget) from there, in a folder outside the clone.
#
#   bash scripts/check_wheel.sh          # uses .venv's python to build; WHEEL_VENV (default /tmp/pytest-marl-wheel)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$(pwd)"
WHEEL_VENV="${WHEEL_VENV:-/tmp/pytest-marl-wheel}"
TORCH_SPEC="${TORCH_SPEC:-torch==2.13.0}"
TORCH_INDEX="${TORCH_INDEX:-https://download.pytorch.org/whl/cpu}"
rm -rf dist "$WHEEL_VENV"
.venv/bin/python -m pip wheel --quiet --no-deps -w dist .
python3 -m venv "$WHEEL_VENV"
"$WHEEL_VENV/bin/python" -m pip install --quiet --no-index --no-deps "$TORCH_SPEC" 2>/dev/null \
    || "$WHEEL_VENV/bin/python" -m pip install --quiet --no-deps "$TORCH_SPEC" --index-url "$TORCH_INDEX"
"$WHEEL_VENV/bin/python" -m pip install --quiet "$TORCH_SPEC" dist/pytest_marl-*.whl
WORK="$(mktemp -d)"
cd "$WORK"
"$WHEEL_VENV/bin/pytest" --marl-list -p no:cacheprovider | grep -q "sar-v0"
"$WHEEL_VENV/bin/pytest" --marl-suite --marl-algorithms=random -p no:cacheprovider -q \
    | tail -3
echo "wheel $(ls "$ROOT"/dist/*.whl | xargs -n1 basename) installs and runs in a fresh venv"
