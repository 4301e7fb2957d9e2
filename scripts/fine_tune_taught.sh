#!/usr/bin/env bash
# Issue 47's experiment: PPO on top of the taught stack. Fine-tunes each training seed's taught Transformer gate
# (training/checkpoints/imitation/seed<S>/gate_transformer_t1) beside that seed's taught experts with a preset of
# gate.yaml, then runs the suite with the fine-tuned gates as one variant beside the taught stack and its teacher:
#
#     bash scripts/fine_tune_taught.sh OUT [PRESET] [SEEDS...]     # default: taught_fine_tune, seeds 0 1 2
#
# Writes OUT/seed<S>/gate_transformer_t1/ (each with its TRAINING.md and curve) and OUT/suite.{json,md,png}; the
# suite's seeds are 0-5 (choose there) and SUITE_SEEDS="6-11" judges on others.
set -euo pipefail
cd "$(dirname "$0")/.."
C=${COMOCAVS:-.venv/bin/comocavs}
OUT=${1:?usage: scripts/fine_tune_taught.sh OUT [PRESET] [SEEDS...]}
PRESET=${2:-taught_fine_tune}
shift $(($# > 1 ? 2 : 1))
SEEDS=("$@")
[ ${#SEEDS[@]} -eq 0 ] && SEEDS=(0 1 2)
TAUGHT=training/checkpoints/imitation
for seed in "${SEEDS[@]}"; do
  $C train-gate --backbone transformer --config training/configs/gate.yaml --preset "$PRESET" --seed "$seed" \
    --init "$TAUGHT/seed$seed/gate_transformer_t1/model.zip" --experts "$TAUGHT/seed$seed" \
    --out "$OUT/seed$seed/gate_transformer_t1" --no-progress
done
$C suite --controllers cdgmp sumo-lc2013 sumo-lc2013-tuned rule-teacher --checkpoints "$OUT" \
  --seeds "${SUITE_SEEDS:-0-5}" --workers 2 --no-progress --json "$OUT/suite.json" --markdown "$OUT/suite.md" \
  --plot "$OUT/suite.png"
