# Low-level expert training (comocavs train-expert --lane {0,1}). Lab metres, seconds, radians.
# Top level = the paper's hyper-parameters (Table "Key hyper-parameters"), mapped to SB3 PPO:
#   frames_per_batch = n_steps x sub-environments (n_workers x env.scenario.n_cavs = 2 x 8 = 16 -> n_steps 256)
#   num_epochs -> n_epochs, minibatch_size -> batch_size, lr -> linear decay to lr_min,
#   clip_epsilon -> clip_range, lambda -> gae_lambda, entropy_epsilon -> ent_coef, max_steps -> env.max_steps.
seed: 0
ppo:
  n_iters: 200
  frames_per_batch: 4096
  num_epochs: 70
  minibatch_size: 512
  lr: 1.0e-4
  lr_min: 1.0e-5
  max_grad_norm: 1.0
  clip_epsilon: 0.1
  gamma: 0.99
  gae_lambda: 0.9
  entropy_epsilon: 0.1
  net_arch: [128, 128]
  log_std_init: -0.5
  n_workers: 2
  checkpoint_every: 10
env:
  lane: 0                    # overridden by --lane
  max_steps: 512
  resample_every: 2048       # simulation steps between re-drawn scenarios
  scenario:
    n_cavs: 8                # every CAV is an agent of the shared policy
    n_slow: 2                # slow vehicles teach car following in the lane
    spawn:
      max_offset_error: 0.012  # start errors; small enough that a box at a lane centre stays on the road
      max_heading_error: 0.08
  observation:
    reference_points: 6
    reference_spacing: 0.1
    neighbours: 3
    neighbour_reference_points: 3
    sensing_range: 2.0
  rewards:
    road_boundary_collision: 20.0
    agent_collision: 20.0
    too_close: 1.0
    lane_centre_deviation: 0.5
    reference_deviation: 1.0
    steering_rate: 0.2
    forward_progress: 1.0
    velocity: 0.2
# Presets (`--preset NAME`) are merged over the settings above.
presets:
  tuned:
    # See training/checkpoints/README.md for the evidence. Against the paper preset:
    # no entropy bonus, 10 epochs at a higher rate, tracking and collision terms weighted up,
    # and 500 iterations (2.05 M transitions) instead of 200.
    ppo:
      n_iters: 500
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.0
    env:
      rewards:
        road_boundary_collision: 50.0
        agent_collision: 50.0
        reference_deviation: 4.0
        lane_centre_deviation: 1.0
  tuned_restarts:
    # `tuned` plus four times as many scenario re-draws (every 512 steps): more starts from rest
    # in crowded places, where `tuned` still left the road or touched a neighbour while merging.
    ppo:
      n_iters: 500
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.0
    env:
      resample_every: 512
      rewards:
        road_boundary_collision: 50.0
        agent_collision: 50.0
        reference_deviation: 4.0
        lane_centre_deviation: 1.0
  tuned_starts:
    # `tuned_restarts` with episodes of 128 steps and re-draws every 256 steps: about four times
    # more starts from rest, where the lane-0 expert still left the road while merging outwards.
    ppo:
      n_iters: 500
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.0
    env:
      max_steps: 128
      resample_every: 256
      rewards:
        road_boundary_collision: 50.0
        agent_collision: 50.0
        reference_deviation: 4.0
        lane_centre_deviation: 1.0
  traffic:
    # `tuned_starts` with leaders of every speed (issue 14): slow vehicles at 0.2-0.9 m/s instead of 0.2-0.4.
    # In CDGMP the tuned_starts experts drove 0.81 m/s with a leader 1-2 m ahead (SUMO's LC2013: 1.00) and
    # 0.90 on free road: in their training every CAV of the lane queued behind a slow vehicle, so a vehicle
    # ahead nearly always meant a slow one.
    ppo:
      n_iters: 500
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.0
    env:
      max_steps: 128
      resample_every: 256
      scenario:
        n_slow: 3
        slow: {speed_min: 0.2, speed_max: 0.9}
      rewards:
        road_boundary_collision: 50.0
        agent_collision: 50.0
        reference_deviation: 4.0
        lane_centre_deviation: 1.0
  traffic_beside:
    # `tuned_starts` with 4 more CAVs that keep to the other lane (the `rule` driver; issue 14). In the
    # tuned_starts experts' training every CAV near an agent was heading for the agent's lane, so in CDGMP
    # they slowed for any vehicle beside them: 0.90 m/s with one 1-2 m away, 0.74 under 0.5 m (1.00 alone).
    ppo:
      n_iters: 500
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.0
    env:
      max_steps: 128
      resample_every: 256
      other_lane_cavs: 4
      rewards:
        road_boundary_collision: 50.0
        agent_collision: 50.0
        reference_deviation: 4.0
        lane_centre_deviation: 1.0
  traffic_beside_finetune:
    # `traffic_beside` as a fine-tuning run (`--init training/checkpoints/expert_lane<L>/model.zip`): trained from
    # scratch with the other-lane CAVs, 500 iterations reached only 0.61 of forward progress per step (the shipped
    # experts: 0.85) and drove 0.78 m/s alone. 250 iterations from the shipped weights at a lower rate instead.
    ppo:
      n_iters: 250
      num_epochs: 10
      lr: 1.0e-4
      lr_min: 1.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.0
    env:
      max_steps: 128
      resample_every: 256
      other_lane_cavs: 4
      rewards:
        road_boundary_collision: 50.0
        agent_collision: 50.0
        reference_deviation: 4.0
        lane_centre_deviation: 1.0
