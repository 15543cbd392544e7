"""Baseline policies for flowcov_env: the paper's adaptive coverage controller, Lloyd-type and trivial ones.

* :mod:`baselines.policy`: the shared interface (``reset(seed)``, ``act(observations)``), drift and random.
* :mod:`baselines.adaptive_coverage`: the paper's controller (Zuo et al. 2016 §4) and its presets.
* :mod:`baselines.lloyd`: clairvoyant and estimated Lloyd policies, ``best_cvt`` (the static H_CVT).
* :mod:`baselines.evaluate`: the evaluation, ``python -m baselines.evaluate``; :mod:`baselines.stress`.
* :mod:`baselines.arguments`, :mod:`baselines.workers`, :mod:`baselines.outputs`: the CLIs' argparse types, their
  process pools and their output folders.
"""

from baselines.policy import Actions, Observations, Policy, RandomPolicy, ZeroThrustPolicy

__all__ = ["Policy", "ZeroThrustPolicy", "RandomPolicy", "Observations", "Actions"]
