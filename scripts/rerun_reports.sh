#!/usr/bin/env bash
# Re-run the committed reports that moved CAVs and SUMO's vehicles decide, into OUT (the committed ones stay as they
# are), with the commands that made them; then compare cell by cell:
#
#     scripts/rerun_reports.sh /tmp/reports [NAME ...]        # every report, or only those named (e.g. suite tables)
#     .venv/bin/python scripts/before_after.py training/reports /tmp/reports --markdown /tmp/reports/before_after.md
#
# Not re-run here: bench.json (timings), lc2013_search.json (SUMO drives every CAV: `comocavs tune-lc2013`), and the
# historical records in archive/retrained/ (made before SUMO registered moved CAVs in both lanes, and kept as they were).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:?usage: scripts/rerun_reports.sh OUT [NAME ...]}
shift
mkdir -p "$OUT/paper_setting" "$OUT/seeds" "$OUT/archive/seeds"
C=.venv/bin/comocavs
W="--workers 2 --no-progress"
V1="--stack v1"  # the PPO-trained gates and experts of earlier releases (the default is the taught stack)
TRAFFIC="--experts training/checkpoints/traffic --lane-check safe_speed --announced-lanes on"
SIX_TO_ELEVEN="--seeds 6 7 8 9 10 11"

run() {  # NAME COMMAND...: run it when NAME was asked for (or nothing was)
    local name=$1
    shift
    if [ ${#SELECTED[@]} -eq 0 ] || [[ " ${SELECTED[*]} " == *" $name "* ]]; then
        echo "== $name: $*" >&2
        local start=$SECONDS
        "$@"
        echo "== $name: $((SECONDS - start)) s" >&2
    fi
}
SELECTED=("$@")

run baselines $C compare --controllers rule rule-shield rule-teacher rule-lc2013 sumo-lc2013 sumo-lc2013-tuned sumo-sl2015 \
    --seeds 0-5 --steps 2000 $W --json "$OUT/baselines.json" --markdown "$OUT/baselines.md" --plot "$OUT/baselines.png"
run tables $C tables $W --out-dir "$OUT"
run suite $C suite $W --json "$OUT/suite.json" --markdown "$OUT/suite.md" --plot "$OUT/suite.png" \
    --profile "$OUT/suite_profile.png"  # the default: the taught stack
run suite_seeds6-11 $C suite $SIX_TO_ELEVEN $W --json "$OUT/suite_seeds6-11.json" \
    --markdown "$OUT/suite_seeds6-11.md" --plot "$OUT/suite_seeds6-11.png"
run suite_v1 $C suite --stack v1 --backbones transformer lstm mlp $W --json "$OUT/archive/suite_v1.json" \
    --markdown "$OUT/archive/suite_v1.md" --plot "$OUT/archive/suite_v1.png" --profile "$OUT/archive/suite_v1_profile.png"
run suite_traffic $C suite $V1 --backbones transformer lstm mlp $TRAFFIC $W --json "$OUT/archive/suite_traffic.json" \
    --markdown "$OUT/archive/suite_traffic.md" --plot "$OUT/archive/suite_traffic.png"
run suite_traffic_seeds6-11 $C suite $V1 --backbones transformer $SIX_TO_ELEVEN $TRAFFIC $W \
    --json "$OUT/archive/suite_traffic_seeds6-11.json" --markdown "$OUT/archive/suite_traffic_seeds6-11.md"
run suite_edge_guard $C suite --controllers cdgmp $V1 --backbones transformer lstm mlp $TRAFFIC --edge-guard 0.2 $W \
    --json "$OUT/archive/suite_edge_guard.json" --markdown "$OUT/archive/suite_edge_guard.md" --plot "$OUT/archive/suite_edge_guard.png"
run suite_edge_guard_seeds6-11 $C suite --controllers cdgmp $V1 --backbones transformer $SIX_TO_ELEVEN $TRAFFIC \
    --edge-guard 0.2 $W --json "$OUT/archive/suite_edge_guard_seeds6-11.json" --markdown "$OUT/archive/suite_edge_guard_seeds6-11.md"
for gate in paper_transformer_t2 paper_lstm_t2 paper_mlp_t2 paper_transformer_t1.5 paper_transformer_t1 \
    paper_transformer_t0.5; do
    run paper_setting $C evaluate --controller cdgmp --checkpoint "training/checkpoints/$gate" \
        --seeds 0-11 --steps 2000 $W --json "$OUT/paper_setting/$gate.json"  # at 2 m: three training seeds each
done
run paper_setting .venv/bin/python scripts/paper_ranking.py "$OUT/paper_setting" \
    --markdown "$OUT/paper_setting/paper_ranking.md"
run seeds $C evaluate --controller cdgmp --seeds 0-29 $W --json "$OUT/seeds/cdgmp_taught_seeds0-29.json"  # default
run seeds $C evaluate --controller cdgmp $V1 --seeds 0-29 $W --json "$OUT/archive/seeds/cdgmp_v1_seeds0-29.json"
run seeds $C evaluate --controller cdgmp --checkpoint training/checkpoints/seeds/gate_transformer_t1 --seeds 0-11 $W \
    --json "$OUT/archive/seeds/cdgmp_gate_transformer_t1_seeds0-2.json"
run seeds $C evaluate --controller cdgmp $V1 --experts training/checkpoints/seeds/experts --seeds 0-11 $W \
    --json "$OUT/archive/seeds/cdgmp_expert_seeds0-2.json"
run seeds $C evaluate --controller cdgmp --checkpoint training/checkpoints/seeds/gate_transformer_t1_on_expert_seeds \
    --seeds 0-11 $W --json "$OUT/archive/seeds/cdgmp_retrained_stack_seeds0-2.json"
for backbone in transformer lstm mlp; do  # the taught stack without its shield, each gate beside its seed's experts
    name=$([ $backbone = transformer ] && echo cdgmp_no_shield || echo cdgmp_no_shield_$backbone)
    run no_shield $C evaluate --controller cdgmp \
        --checkpoint training/checkpoints/imitation_no_shield/seed*/gate_${backbone}_t1/model.zip --seeds 0-11 \
        --steps 2000 $W --json "$OUT/seeds/${name}_seeds0-11.json"
done
