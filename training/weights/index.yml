# Shipped trained policies, written by `python -m training.zoo publish RUN_DIR --name NAME`; loaded by
# training.zoo.load(NAME). Each entry's folder holds config.yml, model.zip and vecnormalize.pkl (if any).
policies: {}
