#!/usr/bin/env bash
# One command from a fresh clone to results: set up .venv, then run the evaluation suite on sar-v0 (the ci budget:
# every learner over 5 training seeds beside random), on every core; extra arguments go to pytest, e.g. -n 1 or
# --marl-budget smoke.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/pytest -n auto --marl-suite -m marl --marl-scenarios sar-v0 "$@"   # every core: a case per worker
