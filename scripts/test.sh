#!/usr/bin/env bash
# Set up from scratch (scripts/setup.sh) and run the whole test suite on all cores.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python -m pytest tests -q -n "${PYTEST_WORKERS:-auto}" "$@"
