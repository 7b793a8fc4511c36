#!/usr/bin/env bash
# The main job: set up, then run the pipeline end to end on the built-in procedural world at
# the tiny preset — generate, synthesise counterfactual failures, score the non-learned world
# models on the Risk Foreseeing Benchmark, pre-train a planner, score the planners with the PDM
# score — and draw pictures. Outputs go to ${OUT:-runs/main}; every stage resumes on a rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT=${OUT:-runs/main}
SEED=${SEED:-0}
LOGS=${LOGS:-40}
ADR1=.venv/bin/adr1
[ -t 2 ] || export TQDM_MININTERVAL=10  # progress bars in a log file: one line every 10 s

$ADR1 generate --preset tiny --logs "$LOGS" --seed "$SEED" --out "$OUT/data"
$ADR1 synthesize --data "$OUT/data" --out "$OUT/counterfactual" --train-clips "${TRAIN_CLIPS:-200}" \
  --rfb-clips "${RFB_CLIPS:-60}" --seed "$SEED" --gallery "$OUT/pictures/counterfactual"
for model in copy-last constant-velocity oracle; do
  $ADR1 rfb --model "$model" --data "$OUT/counterfactual/rfb" --out "$OUT/rfb/$model"
done
$ADR1 pretrain-policy --planner ego-mlp --data "$OUT/data" --out "$OUT/policies/ego-mlp" --steps "${MLP_STEPS:-2000}" --seed "$SEED"
for planner in constant-velocity rule-based "$OUT/policies/ego-mlp" expert; do
  $ADR1 evaluate --planner "$planner" --scenarios "$OUT/data" --out "$OUT/pdm/$(basename "$planner")"
done
FIRST=$(head -n 1 "$OUT/data/manifest.jsonl" | .venv/bin/python -c 'import json, sys; print(json.load(sys.stdin)["id"])')
$ADR1 show "$OUT/data" --id "$FIRST" --out "$OUT/pictures/first_window.png"
$ADR1 show "$OUT/data" --id "$FIRST" --out "$OUT/pictures/first_window.gif"
echo "main job finished:"
echo "  dataset        $OUT/data"
echo "  counterfactual $OUT/counterfactual/{train,rfb}"
echo "  RFB results    $OUT/rfb/*/rfb.json"
echo "  PDM results    $OUT/pdm/*/pdm.json"
echo "  pictures       $OUT/pictures"
