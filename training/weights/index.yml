# Shipped trained policies, written by `python -m training.zoo publish RUN_DIR --name NAME`; loaded by
# training.zoo.load(NAME). Each entry's folder holds config.yml, model.zip and vecnormalize.pkl (if any).
policies:
  ppo-vortex:
    path: ppo-vortex
    scenario: vortex
    algorithm: ppo
    seed: 0
    agent_steps: 5007360
    model: final
    git_commit: 222939fd56bb524ae187d6fe7aacf1f3dda1cf53
    git_commit_of: the tree when published
    command: python -m training.train --algo ppo --scenario vortex --seed 0
    run: logs/ppo/vortex_2
    published: '2026-12-22'
    sha256: a57fe2a2b3a86936f7d609bf54638d8f5d82235615b7a087dc4fd914c4da5c67
    bytes: 680544
    vecnormalize: true
  ppo-coastal:
    path: ppo-coastal
    scenario: coastal
    algorithm: ppo
    seed: 0
    agent_steps: 5007360
    model: final
    git_commit: bc4b0c12d227ea80ca7f33f9b72253b386a1a888
    git_commit_of: the tree when published
    command: python -m training.train --algo ppo --scenario coastal --seed 0
    run: logs/ppo/coastal_1
    published: '2026-12-22'
    sha256: b9d3b3e39cc4a8c581bfa2e8082b78676754eacb89a75410c96fae066814637a
    bytes: 680545
    vecnormalize: true
