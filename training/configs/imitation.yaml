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
  smoke:
    # A few minutes: to see the whole chain run.
    rounds: 2
    episodes_per_round: 2
    episode_steps: 200
