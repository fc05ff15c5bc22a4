#!/usr/bin/env bash
# Set up pytest-marl from this checkout in a virtual environment (default .venv), on a fresh machine.
#
#   bash scripts/setup.sh            # create .venv and install pytest-marl (editable) with everything it needs
#   VENV=/path/to/env bash scripts/setup.sh
#
# torch is installed first and pinned, so that resolving the other packages never pulls a multi-GB CUDA build: from a
# local wheel where pip's find-links hold one (PIP_FIND_LINKS), else from PyTorch's CPU wheel index (TORCH_INDEX).
# EXTRAS (default dev,examples,postgres,loggers) names the optional dependencies: EXTRAS=dev skips the example
# scenarios' packages, the PostgreSQL driver and the --marl-logger packages (TensorBoard, MLflow's client, W&B).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
PYTHON="${PYTHON:-python3}"
TORCH_SPEC="${TORCH_SPEC:-torch==2.13.0}"
TORCH_INDEX="${TORCH_INDEX:-https://download.pytorch.org/whl/cpu}"
EXTRAS="${EXTRAS:-dev,examples,postgres,loggers}"

"$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "pytest-marl needs Python >= 3.11, found " + sys.version.split()[0])'
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --upgrade pip
if ! "$VENV/bin/python" -m pip install --quiet --no-index --no-deps "$TORCH_SPEC" 2>/dev/null; then
    echo "no local torch wheel: installing $TORCH_SPEC from $TORCH_INDEX (the CPU build)"
    "$VENV/bin/python" -m pip install --quiet --no-deps "$TORCH_SPEC" --index-url "$TORCH_INDEX"
fi
"$VENV/bin/python" -m pip install --quiet "$TORCH_SPEC"  # torch's own dependencies, torch itself already there
"$VENV/bin/python" -m pip install --quiet -e ".[$EXTRAS]"
"$VENV/bin/python" -c 'import torch, torchrl, pettingzoo, optuna, mcap, pytest_marl; print(f"pytest-marl {pytest_marl.__version__} ready: torch {torch.__version__}, torchrl {torchrl.__version__}")'
