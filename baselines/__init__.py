"""Baseline policies for flowcov_env: the paper's adaptive coverage controller, Lloyd-type and trivial ones."""

from baselines.policy import Actions, Observations, Policy, RandomPolicy, ZeroThrustPolicy

__all__ = ["Policy", "ZeroThrustPolicy", "RandomPolicy", "Observations", "Actions"]
