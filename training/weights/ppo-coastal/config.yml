algo: ppo
scenario: coastal
seed: 0
n_timesteps: 5000000
n_vessels: 8
hyperparams:
  policy: MlpPolicy
  n_envs: 32
  n_timesteps: 5000000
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
      pi:
      - 256
      - 256
      vf:
      - 256
      - 256
    activation_fn: tanh
    log_std_init: -0.5
env_config:
  name: coastal
  n_vessels: 8
  region:
  - 0.0
  - 60.0
  - 0.0
  - 60.0
  grid_cells: 32
  vessel:
    m_u: 25.8
    m_v: 33.8
    m_r: 2.76
    d_u: 0.72
    d_v: 0.86
    d_r: 1.9
    thrust_max: 1.0
    torque_max: 1.5
    length: 1.255
    source: CyberShip II linear model (docs/model.md §3), actuator bounds set by flowcov_env
  parameter_spread: 0.0
  current:
    flow:
      kind: tidal_stream
      mean: 0.05
      amplitude: 0.25
      period: 600.0
      wavelength: 120.0
      direction: 0.0
      wave_direction: null
      phase: 0.0
    centre:
    - 38.0
    - 26.0
    radius: 8.0
  density:
    rows: 3
    cols: 3
    sigma_fractions:
    - 0.2
    - 0.22999999999999998
    - 0.24
    - 0.26
    - 0.36
    - 0.29
    - 0.26
    - 0.15
    - 0.3
    weights:
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    random_weights: false
    weight_range:
    - 0.2
    - 1.0
    centre_jitter: 0.0
  metric:
    kind: reach
    speed: 1.0
    travel_time: exact
    tolerance: 1.0e-06
    stencil_radius: null
    time_step: 20.0
  control_period: 1.0
  physics_substeps: 4
  max_cycles: 400
  action_mode: waypoint
  waypoint:
    hold: 10.0
    reach: 10.0
    speed_gain: 0.1
    speed_max: 0.3
    yaw_gain: 0.5
    arrival_radius: 1.0
  speed_setpoint_max: 1.2
  yaw_rate_setpoint_max: 0.6
  tracking_gain: 1.0
  reward: team
  boundary_penalty: 1.0
  boundary_penalty_shape: saturating
  observation_extras: []
  on_numerical_failure: raise
versions:
  python: 3.11.7
  flowcov_env: 0.1.0
  torch: 2.13.0+cpu
  stable_baselines3: 2.9.2
  gymnasium: 1.4.0
  pettingzoo: 1.28.0
  numpy: 2.4.6
training_sessions:
- agent_steps: 5007360
  seconds_this_session: 2556.2
  agent_steps_per_s_this_session: 1956.0
