#!/usr/bin/env bash
# Lint, format check and type check with the tools pinned in pyproject.toml's test extra
# (scripts/setup.sh installs them into .venv); configured in pyproject.toml, see docs/development.md.
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m ruff check src tests benchmarks
.venv/bin/python -m ruff format --check src tests benchmarks
.venv/bin/python -m mypy
