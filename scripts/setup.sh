#!/usr/bin/env bash
# Create .venv and install adr1 with its test tools. PyTorch is pinned to the CPU build that
# this project's machines carry (torch==2.13.0); GPU users install their own torch first and
# the range in pyproject.toml keeps it.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet torch==2.13.0
.venv/bin/python -m pip install --quiet -e '.[test]'
echo "adr1 installed in $(pwd)/.venv"
