#!/usr/bin/env bash
# The main job: set up, then `adr1 demo` — the whole AD-R1 pipeline on the built-in procedural
# world at the tiny presets (generate, synthesise counterfactuals, train the tokenizer and both
# world models, RFB, pre-train and refine the planners with GRPO, PDM-evaluate), ending in an
# HTML report. Outputs go to ${OUT:-runs/demo}; a rerun resumes stage by stage.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
[ -t 2 ] || export TQDM_MININTERVAL=10  # progress bars in a log file: one line every 10 s
.venv/bin/adr1 demo --out "${OUT:-runs/demo}" --seed "${SEED:-0}"
