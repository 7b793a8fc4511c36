#!/usr/bin/env bash
# Set up from scratch (scripts/setup.sh), lint and type-check (scripts/lint.sh), then run the whole
# test suite on all cores: what CI (.ci/run) runs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/lint.sh
.venv/bin/python -m pytest tests -q -n "${PYTEST_WORKERS:-auto}" "$@"
