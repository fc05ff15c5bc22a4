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
WHEEL="$(ls dist/pytest_marl-*.whl)"
"$WHEEL_VENV/bin/python" -m pip install --quiet "$TORCH_SPEC" "$WHEEL[postgres]"
WORK="$(mktemp -d)"
cd "$WORK"
# through a file, not a pipe: `grep -q` stops reading at its first match, and a pytest still writing then dies of
# SIGPIPE, which pipefail turns into a failed check (it failed a fresh-clone CI run so)
"$WHEEL_VENV/bin/pytest" --marl-list -p no:cacheprovider > "$WORK/list.txt"
grep -q "sar-v0" "$WORK/list.txt" || { echo "check_wheel: the wheel's --marl-list names no sar-v0:"; cat "$WORK/list.txt"; exit 1; }
"$WHEEL_VENV/bin/pytest" --marl-suite --marl-algorithms=random -p no:cacheprovider -q \
    | tail -3
# The postgres extra with the URL form the docs give (postgresql://, no driver named): the suite connects through
# the driver the extra installed, and its header says which (where PostgreSQL's server binaries are installed).
if command -v initdb >/dev/null || ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
    "$WHEEL_VENV/bin/python" - <<'PY'
import subprocess
import sys

from pytest_marl.testing.postgres import local_server

with local_server() as url:
    assert url.startswith("postgresql://"), url
    args = ["--marl-suite", "--marl-algorithms=random", "--marl-storage", url, "-p", "no:cacheprovider"]
    done = subprocess.run([sys.executable, "-m", "pytest", *args], capture_output=True, text=True, check=False)
    header = [line for line in done.stdout.splitlines() if line.startswith("pytest-marl storage: ")]
    assert done.returncode == 0 and header and "postgresql+psycopg://" in header[0], done.stdout[-3000:] + done.stderr
    print(header[0])
PY
else
    echo "no PostgreSQL server binaries here: the postgres extra's connection is not checked"
fi
echo "wheel $(ls "$ROOT"/dist/*.whl | xargs -n1 basename) installs and runs in a fresh venv"
