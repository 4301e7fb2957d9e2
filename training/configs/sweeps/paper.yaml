# `comocavs sweep` (the default grid): the PPO-trained part of scripts/train_policies.sh (experts, monolithic, gates,
# paper; the taught stacks are `comocavs imitate`'s, not a sweep kind) as one Ray Tune sweep.
# Stage 1: both experts and the monolithic policy; stage 2: the gates of the paper's two tables (this project's
# `fast` preset, shield on) and the paper setting's gates (`paper` preset, shield off; its backbones at 2.0 m with
# training seeds 0-2), all on the experts this sweep trains. Each trial lands in <out>/<folder> as the training
# commands name it.
#   keys of a group: kind, config (default training/configs/<kind>.yaml), preset, seeds (several: <folder>/seed<S>/,
#   as --seeds writes them), total_steps, workers (ppo.n_workers), overrides (training config keys, merged),
#   and lanes (experts) or backbones + safety_thresholds (gates).
name: paper
out: runs/sweep
max_failures: 2
trials:
  - kind: expert
    lanes: [0, 1]
    preset: tuned_starts
  - kind: monolithic
  - kind: gate
    backbones: [transformer, lstm, mlp]
    safety_thresholds: [1.0]
    preset: fast
  - kind: gate
    backbones: [transformer]
    safety_thresholds: [0.5, 1.5, 2.0]
    preset: fast
  - kind: gate
    backbones: [transformer, lstm, mlp]
    safety_thresholds: [2.0]
    preset: paper
    seeds: [0, 1, 2]  # the paper's backbone table over training seeds, as training/checkpoints/paper_<b>_t2/
  - kind: gate
    backbones: [transformer]
    safety_thresholds: [0.5, 1.0, 1.5]
    preset: paper
