#!/usr/bin/env bash
# Create .venv and install adr1 with its test tools. A torch already importable in .venv is kept (a GPU
# user installs their own CUDA build there first: python3 -m venv .venv, then .venv/bin/pip install torch
# as pytorch.org says); without one, torch==2.13.0 is installed, the build this project's CPU machines
# carry. pyproject.toml's range then keeps whichever torch is there.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
if kept=$(.venv/bin/python -c 'import torch; print(torch.__version__, "CUDA " + torch.version.cuda if torch.version.cuda else "CPU")' 2>/dev/null); then
  echo "keeping the torch installed in .venv: $kept"
else
  .venv/bin/python -m pip install --quiet torch==2.13.0
  echo "installed torch==2.13.0 (no torch was importable in .venv)"
fi
.venv/bin/python -m pip install --quiet -e '.[test]'
echo "adr1 installed in $(pwd)/.venv"
