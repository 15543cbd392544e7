# PPO hyperparameters for `python -m training.train --algo ppo`, keyed by scenario (rl-baselines3-zoo layout).
# Read with yaml.safe_load; `defaults` is deep-merged under every scenario entry (a scenario's own keys win).
# Every preset trained needs an entry here (`<scenario>: {}` takes the defaults): a scenario without one is refused.
#
# Counting: SB3 counts one timestep per VecEnv row, i.e. one *agent-step* (one vessel, one env step), so
# n_timesteps, eval_freq and save_freq are in agent-steps; n_steps is per row, so one rollout holds
# n_steps × n_vessels (8) × n_envs agent-steps.
#
# Keys consumed by the train script (everything else goes to the PPO constructor):
#   policy, n_envs (env copies, simulated together in flowcov_env.sb3_vec_env), n_timesteps, env_kwargs,
#   normalize, eval_freq, n_eval_envs, save_freq.
#
# env_kwargs (ScenarioConfig overrides, used for training and for the periodic evaluation; a trained policy records
# them and is always run with the same action interface):
#   action_mode: waypoint — one env step sets each vessel's waypoint (a displacement of up to ±10 m per axis in Q's
#     frame), which the env's line-of-sight guidance tracks for waypoint.hold = 10 s while taking out the current the
#     vessel measures. One decision then moves a vessel by metres instead of centimetres, an episode is 40 decisions,
#     and a = 0 means "hold station here". Per-second thrust or velocity set-points did not learn (docs/experiments.md).
#   grid_cells: 32 — the reward's quadrature on 32 × 32 instead of 64 × 64: close to the 64 × 64 value at a fraction
#     of the cost. Every evaluation uses the scenario's 64 × 64 grid.
#   boundary_penalty_shape: saturating — at most boundary_penalty per vessel and step outside Q, so a vessel the
#     current carries away early does not dominate the return.
# normalize: VecNormalize arguments (or false). Observations are already scaled by the env; only the return is
#   normalised, which keeps the value loss O(1).
# n_timesteps 8 M, learning rate decaying linearly to 0, 256-unit layers: the best of the sweep on `default` and
#   `still_water` (docs/experiments.md has the runs and their numbers, and what was worse).
# policy_kwargs: plain data only. activation_fn by name (tanh, relu, elu, leaky_relu, gelu, silu),
#   optimizer_class by name (adam, adamw); learning_rate may be a float or "lin_<float>" (linear decay to 0).

defaults:
  policy: MlpPolicy
  n_envs: 32
  n_timesteps: 8000000
  env_kwargs:
    action_mode: waypoint
    grid_cells: 32
    boundary_penalty_shape: saturating
  normalize:
    norm_obs: false
    norm_reward: true
  eval_freq: 100000
  n_eval_envs: 2
  save_freq: 200000
  n_steps: 40
  batch_size: 2560
  n_epochs: 5
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
      pi: [256, 256]
      vf: [256, 256]
    activation_fn: tanh
    log_std_init: -0.5

still_water: {}

default: {}

strong_current: {}

gauss_markov: {}

zuo2016: {}

# The travel-time presets (metric "reach"): the defaults' waypoint recipe with 32 copies and 5 M agent-steps, spelt
# out. This is the recipe a user trained on `vortex` successfully (docs/experiments.md, "The travel-time presets");
# `double_gyre`, `coastal` and `dataset` take the same one, not tuned for them. `dataset` keeps its own waypoint
# scale (±300 m held 30 s) and needs its file: --env-kwargs "current={path: coast.nc}".
vortex:
  n_envs: 32
  n_timesteps: 5000000
  env_kwargs:
    action_mode: waypoint

double_gyre:
  n_envs: 32
  n_timesteps: 5000000
  env_kwargs:
    action_mode: waypoint

coastal:
  n_envs: 32
  n_timesteps: 5000000
  env_kwargs:
    action_mode: waypoint

dataset:
  n_envs: 32
  n_timesteps: 5000000
  env_kwargs:
    action_mode: waypoint
