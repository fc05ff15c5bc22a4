#!/usr/bin/env bash
# One command from a fresh clone to results: set up .venv, then run the evaluation suite on sar-v0.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/pytest --marl-suite -m marl --marl-scenarios sar-v0 "$@"
