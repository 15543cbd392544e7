# SAC hyperparameters for `python -m training.train --algo sac`, keyed by scenario (rl-baselines3-zoo layout).
# Read with yaml.safe_load; `defaults` is deep-merged under every scenario entry. Units and the keys the train
# script consumes are as in ppo.yml (n_timesteps, eval_freq, save_freq in agent-steps); as there, every preset
# trained needs an entry (`<scenario>: {}` takes the defaults) and a scenario without one is refused.
#
# One VecEnv step adds n_vessels × n_envs transitions, so train_freq: 1 with gradient_steps: 2 is a replay
# ratio of 2 / 8 gradient steps per transition (SAC's usual 1 would be 4× slower per agent-step on 2 cores).
# env_kwargs: see ppo.yml.

defaults:
  policy: MlpPolicy
  n_envs: 1
  n_timesteps: 200000
  env_kwargs:
    action_mode: waypoint
    grid_cells: 32
    boundary_penalty_shape: saturating
  normalize: false
  eval_freq: 25000
  n_eval_envs: 1
  save_freq: 50000
  learning_rate: 3.0e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 4000
  train_freq: 1
  gradient_steps: 2
  gamma: 0.98
  tau: 0.005
  ent_coef: auto
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: relu

still_water: {}

default: {}

strong_current: {}

gauss_markov: {}

zuo2016: {}

# The travel-time presets: the defaults, not tuned for them (the recipe that was trained on `vortex` is PPO's, ppo.yml).
# `dataset` needs its file: --env-kwargs "current={path: coast.nc}".
vortex: {}

double_gyre: {}

coastal: {}

dataset: {}
