# PPO hyperparameters for `python -m training.train --algo ppo`, keyed by scenario (rl-baselines3-zoo layout).
# Read with yaml.safe_load; `defaults` is deep-merged under every scenario entry (a scenario's own keys win).
#
# Counting: SB3 counts one timestep per VecEnv row, i.e. one *agent-step* (one vessel, one decision), so
# n_timesteps, eval_freq and save_freq are in agent-steps; n_steps is per row, so one rollout holds
# n_steps × n_vessels (8) × n_envs agent-steps.
#
# Keys consumed by the train script (everything else goes to the PPO constructor):
#   policy, n_envs (env copies), n_timesteps, env_kwargs, normalize, eval_freq, n_eval_envs, save_freq,
#   action_transform (a fixed map network output -> env action, training.envs.ACTION_TRANSFORMS; part of the policy).
#   waypoint (a mapping of training.envs.WaypointConfig fields, {} for its defaults; part of the policy): the network
#     outputs a displacement in Q's frame (±reach m per axis), held as a waypoint for `hold` env decisions while a
#     line-of-sight law steers to it; one SB3 step (agent-step) is then one *policy* decision = `hold` env decisions.
#   reward_transform (training env only, training.envs.REWARD_TRANSFORMS: "centroid_distance" replaces each vessel's
#     reward by -|p_i - C_i|/sqrt(|Q|/n) from the env's infos; the evaluation env keeps the env's reward).
#
# env_kwargs (ScenarioConfig overrides, used for training and for the periodic evaluation):
#   action_mode: velocity — the policy outputs surge-speed and yaw-rate set-points (u*, r*) and the env's
#     inner loop turns them into thrust and torque at every physics substep. In "thrust" mode the policy must
#     also learn the vessel's inertia and drag from a memoryless observation; velocity mode gives it the same
#     kind of low-level loop the paper's controller has (its backstepping), which matters on a budget of a few
#     hundred thousand agent-steps. A trained policy records this, and the compare command builds its env with the same
#     action_mode (the physics, the current, the density and the cost are the scenario's).
#   grid_cells: 32 — the reward's quadrature on a 32 × 32 instead of 64 × 64 grid: H/H_ref within 0.1 % of
#     the 64 × 64 value (measured on random configurations), ~2.4× faster env steps. The policy never sees the grid; it is evaluated on the scenario's 64 × 64 grid.
# normalize: VecNormalize arguments (or false). Observations are already scaled by the env (positions in
#   [-1, 1], speeds by their maxima); only the return is normalised, which keeps the value loss O(1).
# policy_kwargs: plain data only. activation_fn by name (tanh, relu, elu, leaky_relu, gelu, silu),
#   optimizer_class by name (adam, adamw); learning_rate may be a float or "lin_<float>" (linear decay to 0).

defaults:
  policy: MlpPolicy
  n_envs: 2
  n_timesteps: 300000
  env_kwargs:
    action_mode: velocity
    grid_cells: 32
  normalize:
    norm_obs: false
    norm_reward: true
  eval_freq: 25000
  n_eval_envs: 1
  save_freq: 50000
  n_steps: 128
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      vf: [64, 64]
    activation_fn: tanh
    log_std_init: -0.5

# Still water: nothing pushes the vessels, so holding still (drift) is already a fair policy (2.32 H_CVT), and one 1 s
# decision of the sluggish CyberShip II (m_u/d_u = 36 s) changes H by almost nothing next to the exploration noise of
# the ~100 decisions after it: with per-second set-points (velocity mode, linear_surge, world_velocity, gSDE, per-vessel
# or privileged variants) PPO did not beat drift. Waypoint actions do: each policy decision is a displacement
# (±10 m per axis in Q's frame) held as a waypoint for 10 s while a line-of-sight law steers to it, so an episode is 40
# policy decisions, gamma 0.95 spans ~20 of them (200 s), and output 0 holds the vessel still. A gentle guidance law
# (0.3 m/s, yaw gain 0.5/s, 1 m arrival radius) spends ~30 % less thrust than WaypointConfig's defaults at a lower H.
# Team reward, the default (non-privileged) observation. README.md, "Training (recipe)" has the numbers.
still_water:
  n_timesteps: 400000
  n_envs: 4
  waypoint:
    hold: 10
    reach: 10.0
    speed_max: 0.3
    yaw_gain: 0.5
    arrival_radius: 1.0
  gamma: 0.95

default: {}

gauss_markov: {}

zuo2016: {}
