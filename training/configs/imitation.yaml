# CDGMP taught by the `rule` driver in its own loop (comocavs imitate; comocavs_sumo/learning/imitation.py):
# DAgger rounds of episodes on traffic drawn from the scenario suite's ranges, on scenario seeds no evaluation uses;
# after each round both lane experts and the gate are fitted to all data so far.
seed: 0
rounds: 4
episodes_per_round: 8
episode_steps: 1000
teacher_share_decay: 0.5       # round r: the teacher drives each CAV with probability 0.5^r (round 0: all)
scenario_seed_base: 1000000
n_workers: 2
traffic:
  n_cavs: [4, 16]
  n_slow: [0, 8]
  slow_speed: [0.1, 0.6]
fit:
  epochs: 8
  batch_size: 512
  lr: 1.0e-3
shield:                        # the shield's defaults (comocavs_sumo/control/shield.py), but:
  lane_change_speed: null      # no speed cap while changing lanes: the taught experts change lanes as the rule
                               # driver does, at speed (the cap was for the PPO experts, which overshoot)
expert_config: training/configs/expert.yaml
expert_preset: tuned_starts    # the shipped experts' observation and network
gate_config: training/configs/gate.yaml
gate_preset: fast              # the shipped gates' observation and network
backbone: transformer
safety_threshold: 1.0
presets:
  preview_teacher:
    # The teacher of issue 28's stop 38 (comocavs_sumo/control/rule.py): lane changes at speed (approach angle up to
    # 0.4 rad, a turn-back bound in road length, a heading gain that grows below 0.8 m/s), every steering command
    # previewed 6 steps with the bicycle model against the road's edges, lanes chosen by the speed they promise over
    # 4 s, and IDM following close behind the shield's safe speed. Teacher alone behind this shield, every suite
    # scenario: no road departure on seeds 0-11, 1.00x LC2013 on free_road and 1.06-1.51x elsewhere.
    shield:
      lane_change_speed: null
      max_change_curvature: null   # lane changes in bends too: the edge preview keeps the box on the road
      steering_preview_steps: 6    # the teacher's edge preview, for the taught experts' steering too
    teacher:
      idm_headway: 0.1
      idm_accel: 2.5
      idm_min_gap: 0.05
      max_approach_angle: 0.4
      turn_back_curvature: 2.0
      heading_gain_speed: 0.8
      edge_preview_steps: 6
      lane_speed_horizon: 4.0
      change_threshold: 4.0
      min_front_gap: 0.4
      min_rear_gap: 0.2
      min_rear_time_gap: 0.5
  preview_teacher_quick:
    # `preview_teacher` with an eighth of its data (2 rounds of 4 episodes of 500 steps instead of 4 of 8 of 1,000):
    # a stack taught in a couple of minutes, to see the method work (docs/teach-stack.md), not to ship.
    rounds: 2
    episodes_per_round: 4
    episode_steps: 500
    shield:
      lane_change_speed: null
      max_change_curvature: null
      steering_preview_steps: 6
    teacher:
      idm_headway: 0.1
      idm_accel: 2.5
      idm_min_gap: 0.05
      max_approach_angle: 0.4
      turn_back_curvature: 2.0
      heading_gain_speed: 0.8
      edge_preview_steps: 6
      lane_speed_horizon: 4.0
      change_threshold: 4.0
      min_front_gap: 0.4
      min_rear_gap: 0.2
      min_rear_time_gap: 0.5
  no_shield:
    # CDGMP without its shield, the paper's setting (issue 28's stop 41): nothing caps the experts' speed or checks
    # the gate's lane changes, so the experts must drive safely on their own. The teacher keeps margins that the
    # students' small errors can use: 1.2 cm between its previewed corners and the edges (0.3 cm above; the box at
    # a lane's centre has 2 cm), IDM with 0.3 s headway and 0.1 m gap, and gentler lane changes (approach angle up
    # to 0.3 rad, half the turn-back curvature). Taught with the preview teacher's settings, the experts left the
    # road 87 times per run without the shield (tables protocol); with 1.2 cm margins but 0.4 rad lane changes, 11.
    # Teacher alone, no shield, the drawn traffic: no collision, 0.913 m/s.
    shield:
      enabled: false
    teacher:
      idm_headway: 0.3
      idm_accel: 2.5
      idm_min_gap: 0.1
      max_approach_angle: 0.3
      turn_back_curvature: 1.0
      heading_gain_speed: 0.8
      edge_preview_steps: 6
      edge_margin: 0.012
      lane_speed_horizon: 4.0
      change_threshold: 4.0
      min_front_gap: 0.4
      min_rear_gap: 0.2
      min_rear_time_gap: 0.5
  preview_teacher_wide_view:
    # `preview_teacher` with a gate that sees as far as its teacher decides (issue 47): the 6 nearest vehicles within
    # 5 m (gate.yaml's `fast_wide_view`) instead of the paper's 4 within 3 m. The teacher considers a lane change for
    # a slower leader up to 4 m ahead (change_threshold) and weighs each lane by the gap to its leader at any
    # distance; the taught gate recalled 83 % of its lane changes.
    gate_preset: fast_wide_view
    shield:
      lane_change_speed: null
      max_change_curvature: null
      steering_preview_steps: 6
    teacher:
      idm_headway: 0.1
      idm_accel: 2.5
      idm_min_gap: 0.05
      max_approach_angle: 0.4
      turn_back_curvature: 2.0
      heading_gain_speed: 0.8
      edge_preview_steps: 6
      lane_speed_horizon: 4.0
      change_threshold: 4.0
      min_front_gap: 0.4
      min_rear_gap: 0.2
      min_rear_time_gap: 0.5
  smoke:
    # A few minutes: to see the whole chain run.
    rounds: 2
    episodes_per_round: 2
    episode_steps: 200
