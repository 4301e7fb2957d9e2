# RL Baselines3 Zoo hyper-parameters for the single-agent ids (CAV 0 learns; the rule driver drives the others):
#   python -m rl_zoo3.train --algo ppo --env comocavs/Expert-v0 --gym-packages comocavs_sumo \
#       --conf-file training/configs/zoo/ppo.yml
# Each of the n_envs envs is one SUMO simulation: the first runs in rl-zoo3's process, the others in worker
# processes of their own (libsumo allows one simulation per process). The values follow the project's own
# presets (training/configs/*.yaml, `fast` for the gate) scaled to one learning CAV per simulation; `env_kwargs`
# override env config keys as `gym.make` keyword arguments do. The project's multi-agent training
# (`comocavs train-*`, every CAV an agent) learns from 8 CAVs per simulation and is the faster route.
comocavs/Expert-v0:
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  learning_rate: lin_3e-4
  gamma: 0.99
  gae_lambda: 0.9
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 1.0
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-0.5)"

comocavs/Gate-v0:
  n_envs: 2
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: lin_3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  max_grad_norm: 1.0
  policy_kwargs: "dict(net_arch=dict(pi=[64], vf=[64]))"

comocavs/Monolithic-v0:
  n_envs: 2
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  learning_rate: lin_3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 1.0
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-0.5)"
