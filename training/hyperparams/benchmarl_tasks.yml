# The BenchMARL tasks of flowcov_env (training/benchmarl_task.py, docs/benchmarl.md): one entry per preset, each
# deep-merged over `defaults`; the keys are the fields of training.benchmarl_task.TaskConfig.
#
# scenario:       the flowcov_env preset (default: the task's name).
# grid_cells:     the training reward's grid (32, as in ppo.yml: H within 0.1 % of 64², ~2.4x faster steps; every
#                 evaluation uses the preset's own grid).
# max_cycles:     control periods per episode (null: the preset's; a multiple of the waypoint's hold periods).
# action_mode:    thrust | velocity | waypoint (the SB3 recipes' waypoint interface: 10 s steps, 40 per episode).
# boundary_penalty_shape: linear | saturating (ppo.yml's saturating).
# return_state:   give the env's global state() to BenchMARL (MAPPO's centralised critic reads it; IPPO does not).
# env_kwargs:     any other ScenarioConfig override, e.g. {n_vessels: 4}.
#
# The number of copies is not a task key: BenchMARL sets it (ExperimentConfig.on_policy_n_envs_per_worker,
# `--copies` of the CLI; evaluation_episodes for its own evaluation env).

defaults:
  grid_cells: 32
  max_cycles: null
  action_mode: waypoint
  boundary_penalty_shape: saturating
  return_state: true
  env_kwargs: {}

default: {}
still_water: {}
zuo2016: {}
gauss_markov: {}
strong_current: {}
double_gyre: {}
vortex: {}
coastal: {}
