#!/usr/bin/env bash
# Re-train every policy that ships in training/checkpoints/, with the commands that made them.
# Each run writes to $RUNS/<name>/ (default runs/); copy model.zip/.json, TRAINING.md,
# training_curve.* and tb/ into training/checkpoints/<name>/ to ship a new one.
# The default, this project's family, measured alone on the 2-core development machine (2026-12-24; RUNS=DIR bash
# scripts/train_policies.sh [part]): taught 1,271 s (418 / 429 / 419 s a training seed), taught_gates 1,010 s (LSTM
# 218 / 208 / 229 s, MLP 116 / 111 / 117 s), monolithic 1,004 s: 3,285 s (55 min) in all. With one set of episode
# processes per imitation round (the code before 81ca9af, the same policies tensor for tensor) it took 3,672 s
# (taught 1,442 s, taught_gates 1,226 s).
# The v1 parts, each run alone: experts ~5 min each, the Transformer gates ~3.5 min each (LSTM and MLP less).
# Runs in parallel share the cores.
# `paper` trains the paper's own setting (top level of gate.yaml, shield off): the Transformer, LSTM and MLP gates
# at 2.0 m, the threshold at which the paper compared its backbones, with training seeds 0-2 each (~34, ~35 and
# ~7-24 min per seed), and the Transformer gate at 1.5, 1.0 and 0.5 m (one seed each).
# `traffic` fine-tunes the shipped experts with CAVs on the other lane (training/checkpoints/traffic/,
# ~6 min each; needs the shipped experts first), for `cdgmp --experts training/checkpoints/traffic`.
# `taught` is the taught stack, what `cdgmp` runs by default: experts and Transformer gate taught by the preview
# teacher (DAgger), training seeds 0-2, into $RUNS/imitation; `taught_gates` the taught LSTM and MLP
# gates beside each seed's experts (imitate --experts; the tables' family; needs `taught` first). Each gate records
# its experts' folder, so a stack ships from where it was trained: the shipped one was made with
# `--out training/checkpoints/imitation` (add --overwrite). `no_shield` is the taught stack made to drive without
# the shield, the paper's setting (the tables' shield-off family; ~13-16 min per training seed, then its LSTM and
# MLP gates beside each seed's experts), into
# $RUNS/imitation_no_shield (shipped from `--out training/checkpoints/imitation_no_shield`). `experts`, `gates` and
# `traffic` are the v1 stack's.
#   bash scripts/train_policies.sh [taught] [taught_gates] [monolithic] [no_shield] [experts] [gates] [traffic] [paper]
#   (default: the first three: this project's family)
# The PPO-trained parts (experts, monolithic, gates, paper) as one Ray Tune sweep (here, or on a cluster with
# --address; retries, --resume; the taught stacks are `imitate`'s, not a sweep kind):
#   .venv/bin/comocavs sweep --grid training/configs/sweeps/paper.yaml [--out runs/sweep]
set -euo pipefail
cd "$(dirname "$0")/.."
C=${COMOCAVS:-.venv/bin/comocavs}
RUNS=${RUNS:-runs}
parts=("$@")
[ ${#parts[@]} -eq 0 ] && parts=(taught taught_gates monolithic)
for part in "${parts[@]}"; do
  case $part in
    experts)
      for lane in 0 1; do
        $C train-expert --lane $lane --preset tuned_starts --out "$RUNS/expert_lane$lane"
      done ;;
    gates)
      # The gates drive the shipped experts (training/checkpoints/expert_lane*), as they did when trained.
      for spec in "transformer 1" "lstm 1" "mlp 1" "transformer 2" "transformer 1.5" "transformer 0.5"; do
        set -- $spec
        $C train-gate --backbone "$1" --safety-threshold "$2" --preset fast --out "$RUNS/gate_$1_t$2"
      done ;;
    monolithic)
      $C train-monolithic --out "$RUNS/monolithic" ;;
    traffic)
      for lane in 0 1; do
        $C train-expert --lane $lane --preset traffic_beside_finetune --init "training/checkpoints/expert_lane$lane/model.zip" \
          --seed 0 --out "$RUNS/traffic/expert_lane$lane"
      done ;;
    taught)
      $C imitate --preset preview_teacher --seeds 0-2 --out "$RUNS/imitation" ;;
    taught_gates)
      for backbone in lstm mlp; do
        $C imitate --preset preview_teacher --backbone $backbone --experts "$RUNS/imitation" --seeds 0-2 \
          --out "$RUNS/imitation"
      done ;;
    no_shield)
      $C imitate --preset no_shield --seeds 0-2 --out "$RUNS/imitation_no_shield"
      for backbone in lstm mlp; do
        $C imitate --preset no_shield --backbone $backbone --experts "$RUNS/imitation_no_shield" --seeds 0-2 \
          --out "$RUNS/imitation_no_shield"
      done ;;
    paper)
      for backbone in transformer lstm mlp; do  # the backbone table at 2.0 m: three training seeds each
        $C train-gate --backbone $backbone --safety-threshold 2 --preset paper --seeds 0-2 --out "$RUNS/paper_${backbone}_t2"
      done
      for threshold in 1.5 1 0.5; do
        $C train-gate --backbone transformer --safety-threshold $threshold --preset paper \
          --out "$RUNS/paper_transformer_t$threshold"
      done ;;
    *)
      echo "unknown part '$part'; allowed: taught, taught_gates, monolithic, no_shield, experts, gates, traffic, paper" >&2
      exit 2 ;;
  esac
done
