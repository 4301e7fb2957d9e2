# High-level gate training (comocavs train-gate --backbone {mlp,lstm,transformer} [--safety-threshold X]).
# Top level = the paper's hyper-parameters, mapped to SB3 PPO as in expert.yaml:
#   frames_per_batch = n_steps x sub-environments (n_workers x env.scenario.n_cavs = 2 x 8 = 16 -> n_steps 256).
seed: 0
backbone: transformer
features_dim: 64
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
  net_arch: [64]               # policy and value heads on top of the backbone's 64 features
  n_workers: 2
  checkpoint_every: 10
env:
  max_steps: 512
  resample_every: 2048
  safety_threshold: 1.0        # m; overridden by --safety-threshold
  experts_dir: training/checkpoints
  scenario:
    n_cavs: 8                  # every CAV is an agent of the shared gate
    n_slow: 3
  observation:
    neighbours: 4
    sensing_range: 3.0
  rewards:
    agent_collision: 10.0
    lane_change: 0.5
    risky_lane: 1.0
    safe_lane: 0.1
    speed: 0.0                 # not in the paper's table; see the `fast` preset
# Presets (`--preset NAME`) are merged over the settings above.
presets:
  fast:
    # Made when the paper's 70 epochs took ~25 s of PPO update per iteration on 2 CPU cores
    # (about 90 min per gate; about 9 s since issue 16); 10 epochs at a higher rate, a small entropy bonus (the paper's 0.1 is as
    # large as the whole safe-lane reward for a two-way choice), 100 iterations (409,600
    # transitions) and a reward for speed along the road. See training/checkpoints/README.md.
    ppo:
      n_iters: 100
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.01
    env:
      rewards:
        speed: 0.2
  fast_safe_speed_check:
    # `fast` with the shield's lane-change check derived from the situation (Krauss' safe speed and gaps open
    # for a lane change's time) instead of flat gaps; see the shield in the README.
    ppo:
      n_iters: 100
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.01
    env:
      rewards:
        speed: 0.2
      shield:
        lane_change_check: safe_speed
  fast_announced:
    # `fast_safe_speed_check` with the CAVs' announced target lanes in the shield (`shield.announced_lanes`):
    # a CAV counts in the lane it is changing to from the step it decides, so a follower there brakes before
    # the merging CAV is half across. With the shipped Transformer gate run this way (no re-training), the
    # safe_speed check's collisions in crawling_blockers and dense (0.17 each, seeds 0-5) were gone.
    ppo:
      n_iters: 100
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.01
    env:
      rewards:
        speed: 0.2
      shield:
        lane_change_check: safe_speed
        announced_lanes: true
  fast_announced_finetune:
    # `fast_announced` as a fine-tuning run (`--init` a shipped gate): 50 iterations at a third of the rate and
    # without the entropy bonus, to adapt a gate that already overtakes to new experts and the new shield.
    ppo:
      n_iters: 50
      num_epochs: 10
      lr: 1.0e-4
      lr_min: 1.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.0
    env:
      rewards:
        speed: 0.2
      shield:
        lane_change_check: safe_speed
        announced_lanes: true
  fast_wide_view:
    # `fast` with a gate that sees farther: the 6 nearest vehicles within 5 m, instead of the paper's 4 within 3 m
    # (the gate of imitation.yaml's `preview_teacher_wide_view`, issue 47).
    ppo:
      n_iters: 100
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.01
    env:
      observation:
        neighbours: 6
        sensing_range: 5.0
      rewards:
        speed: 0.2
  fast_paper_reward:
    # `fast` with the paper's reward table only (no speed term), for comparison.
    ppo:
      n_iters: 100
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.01
  traffic:
    # `fast` across traffic (issue 14): every scenario re-draw (2,048 steps) draws 0-8 slow vehicles and their
    # speeds from 0.1-0.6 m/s, the suite's ranges, instead of always 3 at 0.2-0.4.
    ppo:
      n_iters: 100
      num_epochs: 10
      lr: 3.0e-4
      lr_min: 3.0e-5
      clip_epsilon: 0.2
      gae_lambda: 0.95
      entropy_epsilon: 0.01
    env:
      rewards:
        speed: 0.2
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
  paper:
    # The paper's setting as the paper ran it: the top level above (its hyper-parameters, 200
    # iterations x 70 epochs, and its reward table) with the safety shield off.
    env:
      shield:
        enabled: false
  taught_fine_tune:
    # PPO on top of a taught gate (issue 47): `train-gate --init <taught gate> --experts <its seed's taught experts>`.
    # The taught stack's shield (imitation.yaml's preview_teacher), traffic drawn over the suite's ranges, a small
    # step; the first 10 iterations train only the critic (the taught gate's was never trained), and a KL term keeps
    # the gate near what it was taught, falling to 0 over the run.
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 60
    env:
      rewards:
        speed: 0.2
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_speed:
    # `taught_fine_tune` with a reward that pays for what the suite measures (issue 47): speed along the road at no
    # collision. The paper's lane terms off (the shield keeps a CAV from running into a slow leader, so a risky lane
    # costs only time, which the speed term already counts), a small price on a change of the target lane.
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 60
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.05
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_anchored:
    # `taught_fine_tune_speed` with the KL term towards the taught gate kept for the whole run (anchor_decay_iters 0)
    # and the paper's price on a change of the target lane (0.5): both fine-tunes with a decaying anchor drifted into
    # lane changes the shield vetoes (hundreds to thousands per run, against 1-172 taught) and reverted decisions
    # (issue 47).
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked:
    # `taught_fine_tune_anchored` with the lane choices the shield would veto masked out of the policy
    # (ppo.mask_vetoed): such a choice changes nothing, so its advantage is pure noise, which the unmasked fine-tunes
    # followed into hundreds to thousands of vetoed choices per run (issue 47).
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_mc:
    # `taught_fine_tune_masked` with the lane-change price of `taught_fine_tune_speed` (0.05) and GAE lambda 1.0 (the
    # discounted return itself, no critic in the sum): the masked fine-tune with the price 0.5 and lambda 0.95 learnt
    # to stop changing lanes (seed 1: 3 lane changes in 1,000 steps of `default` against the taught gate's 63, behind
    # slow leaders 94 % of the time): the price is paid at once and for sure, while lambda 0.95 over a critic that had
    # not learnt these returns counted little of the speed a change wins over the following seconds (issue 47).
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 1.0
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.05
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_kl:
    # `taught_fine_tune_masked` with SB3's early stop of an update at an approximate KL of 1.5 x 0.01 to the
    # rollout's policy: in the masked and anchored fine-tunes one traffic draw's updates ran away (approximate KL
    # 0.03-0.07 per update and a third of the samples clipped at iterations 14-16, the gate's entropy from 0.02 to
    # 0.37 nats), after which its argmax stopped changing lanes and its samples dithered (issue 47).
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
      target_kl: 0.01
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_kl_decisive:
    # `taught_fine_tune_masked_kl` with a price on the gate's entropy (0.05 per nat): with the early stop the
    # entropy still crept from 0.01 to 0.48 nats, and a gate near 0.5 per step dithers when sampled while its argmax
    # flips to staying (issue 47). Kept decisive, the argmax that drives stays the choice the rollouts learn from.
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      entropy_price: 0.05
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
      target_kl: 0.01
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_kl_free_changes:
    # `taught_fine_tune_masked_kl` with no price on a lane change: with one, a sampled "stay" where the taught gate
    # changes lanes saves the price at once while the speed it gives up comes later and noisily, a steady push
    # towards changing later or not at all (what the fallen gates do, issue 47). Reward: speed at no collision.
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
      target_kl: 0.01
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.0
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_kl_gamma95:
    # `taught_fine_tune_masked_kl` with a discount of 0.95 (a horizon of about 2 s) instead of 0.99 (10 s): a lane
    # choice pays off within the seconds of an overtaking, while the returns over 10 s carry every later draw of the
    # traffic (the fine-tunes' value loss stayed near 150), noise that the advantages of one step's choice drown in.
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gamma: 0.95
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
      target_kl: 0.01
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_kl_busy:
    # `taught_fine_tune_masked_kl` on traffic where a lane choice matters: 3-8 slow vehicles instead of 0-8. Every
    # seed-1 fine-tune's entropy rose in the same iterations (to 0.48-0.49 nats at iteration 25), when most steps
    # left both lanes open: on a ring with few slow vehicles, which lane a CAV takes changes almost nothing, so the
    # advantages there are noise, and the logits' random walk from a near-certain gate raises its entropy (issue 47).
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
      target_kl: 0.01
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [3, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_kl_anchor10:
    # `taught_fine_tune_masked_kl` with ten times the KL anchor: with the early stop, no update ran away, yet the
    # gate's entropy still crept from 0.01 to 0.48 nats over 15 iterations at a KL of 0.35 to the taught gate (seed 1,
    # issue 47).
    ppo:
      n_iters: 60
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 10
      anchor_kl: 10.0
      anchor_decay_iters: 0
      mask_vetoed: true
      target_kl: 0.01
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
  taught_fine_tune_masked_kl_big_batch:
    # `taught_fine_tune_masked_kl` with four times the rollout per update and a quarter of the updates (the same
    # 245,760 transitions and gradient steps): every seed-1 fine-tune fell after the same iterations whatever its
    # traffic or reward, as if a few rollouts' draws steered whole updates; four times the draws per update tests that.
    ppo:
      n_iters: 15
      frames_per_batch: 16384
      num_epochs: 10
      lr: 3.0e-5
      lr_min: 1.0e-5
      clip_epsilon: 0.1
      gae_lambda: 0.95
      entropy_epsilon: 0.0
      value_warmup_iters: 3
      anchor_kl: 1.0
      anchor_decay_iters: 0
      mask_vetoed: true
      target_kl: 0.01
    env:
      rewards:
        agent_collision: 20.0
        lane_change: 0.5
        risky_lane: 0.0
        safe_lane: 0.0
        speed: 1.0
      traffic:
        n_slow: [0, 8]
        slow_speed: [0.1, 0.6]
      shield:
        lane_change_speed: null
        max_change_curvature: null
        steering_preview_steps: 6
