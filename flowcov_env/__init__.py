"""flowcov_env: multi-vessel coverage control in time-varying currents, a PettingZoo ParallelEnv.

Importing the package registers the environment in PettingZoo's registry:
``pettingzoo.make("parallel", "flowcov/FlowCoverage-v0", scenario="still_water")``, and one id per preset
(``flowcov/Default-v0``, ``flowcov/StillWater-v0``, ``flowcov/Zuo2016-v0``, ``flowcov/GaussMarkov-v0``,
``flowcov/StrongCurrent-v0``, ``flowcov/DoubleGyre-v0``, ``flowcov/Vortex-v0``, ``flowcov/Coastal-v0``, and
``flowcov/Dataset-v0``, which needs its data: ``current={"kind": "gridded", "path": "coast.nc"}``), in both the
``"parallel"`` and the ``"aec"`` registries.
"""

from __future__ import annotations

import pettingzoo

from flowcov_env.batched import BatchedFlowCoverageEnv
from flowcov_env.env import FlowCoverageEnv, SimulationError, env, parallel_env, raw_env
from flowcov_env.scenarios import SCENARIOS, ScenarioConfig, make_scenario

__all__ = [
    "FlowCoverageEnv",
    "BatchedFlowCoverageEnv",
    "SimulationError",
    "ScenarioConfig",
    "SCENARIOS",
    "make_scenario",
    "parallel_env",
    "env",
    "raw_env",
    "ENV_IDS",
]
__version__ = "0.1.0"

#: Registry ids, each with the scenario it makes.
ENV_IDS = {
    "flowcov/FlowCoverage-v0": "default",
    "flowcov/Default-v0": "default",
    "flowcov/StillWater-v0": "still_water",
    "flowcov/Zuo2016-v0": "zuo2016",
    "flowcov/GaussMarkov-v0": "gauss_markov",
    "flowcov/StrongCurrent-v0": "strong_current",
    "flowcov/DoubleGyre-v0": "double_gyre",
    "flowcov/Vortex-v0": "vortex",
    "flowcov/Coastal-v0": "coastal",
    "flowcov/Dataset-v0": "dataset",
}


def _register() -> None:
    for env_id, scenario in ENV_IDS.items():
        if env_id not in pettingzoo.parallel_registry:
            pettingzoo.register(
                "parallel", env_id, entry_point="flowcov_env.env:parallel_env", kwargs={"scenario": scenario}
            )
        if env_id not in pettingzoo.aec_registry:
            pettingzoo.register("aec", env_id, entry_point="flowcov_env.env:env", kwargs={"scenario": scenario})


_register()
