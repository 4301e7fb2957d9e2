# Monolithic baseline (comocavs train-monolithic): one PPO policy from both observations
# (low-level towards lane 0 and lane 1, high-level traffic) to continuous (speed, steering).
# PPO and the low-level reward weights are the shipped experts' (`tuned_starts` in expert.yaml),
# the lane-choice weights and the traffic the gate's (gate.yaml), so the comparison is with
# CDGMP on the same traffic and the same reward table.
#   frames_per_batch = n_steps x sub-environments (n_workers x env.scenario.n_cavs = 2 x 8 = 16).
seed: 0
ppo:
  # 1,100 iterations x 4,096 = 4,505,600 transitions: the budget of CDGMP, i.e. both experts
  # (2 x 2,048,000) plus one gate (`fast` preset, 409,600).
  n_iters: 1100
  frames_per_batch: 4096
  num_epochs: 10
  minibatch_size: 512
  lr: 3.0e-4
  lr_min: 3.0e-5
  max_grad_norm: 1.0
  clip_epsilon: 0.2
  gamma: 0.99
  gae_lambda: 0.95
  entropy_epsilon: 0.0
  net_arch: [128, 128]
  log_std_init: -0.5
  n_workers: 2
  checkpoint_every: 10
env:
  max_steps: 512
  resample_every: 2048
  safety_threshold: 1.0
  scenario:
    n_cavs: 8
    n_slow: 3
    spawn:
      max_offset_error: 0.012
      max_heading_error: 0.08
  expert_observation:
    reference_points: 6
    reference_spacing: 0.1
    neighbours: 3
    neighbour_reference_points: 3
    sensing_range: 2.0
  gate_observation:
    neighbours: 4
    sensing_range: 3.0
  rewards:
    road_boundary_collision: 50.0
    agent_collision: 50.0
    too_close: 1.0
    lane_centre_deviation: 1.0
    reference_deviation: 4.0
    steering_rate: 0.2
    forward_progress: 1.0
    velocity: 0.2
  lane_rewards:
    lane_change: 0.5
    risky_lane: 1.0
    safe_lane: 0.1
