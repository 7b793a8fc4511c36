#!/usr/bin/env bash
# The main job: set up, then run the pipeline end to end on the built-in procedural world at
# the tiny preset. Outputs go to ${OUT:-runs/main}.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT=${OUT:-runs/main}
SEED=${SEED:-0}
ADR1=.venv/bin/adr1
$ADR1 generate --preset tiny --logs "${LOGS:-40}" --seed "$SEED" --out "$OUT/data"
FIRST=$(head -n 1 "$OUT/data/manifest.jsonl" | .venv/bin/python -c 'import json,sys; print(json.loads(sys.stdin.read())["id"])')
$ADR1 show "$OUT/data" --id "$FIRST" --out "$OUT/pictures/first_window.png"
$ADR1 show "$OUT/data" --id "$FIRST" --out "$OUT/pictures/first_window.gif"
echo "main job finished: dataset $OUT/data, pictures $OUT/pictures"
