"""Land in the env (a current that knows it, :class:`~flowcov_env.currents.Island`) and the ``coastal`` preset."""

from __future__ import annotations

import functools
import math

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from flowcov_env import BatchedFlowCoverageEnv, core, make_scenario, parallel_env
from flowcov_env.core import StepModel
from flowcov_env.currents import Island, TidalStream

FAST = {"grid_cells": 16, "max_cycles": 30}


def _random_episode_positions(env, seed: int):
    """Every vessel position (n, 2) m of a random-action episode of ``env``, the start included."""
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    yield np.stack([infos[a]["position"] for a in env.possible_agents])
    while env.agents:
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        yield np.stack([infos[a]["position"] for a in env.possible_agents])


def test_coastal_preset_and_registration():
    config = make_scenario("coastal")
    island = config.current
    assert isinstance(island, Island) and island.radius == 8.0 and island.centre != (30.0, 30.0)
    tide = island.flow
    assert isinstance(tide, TidalStream) and (tide.mean, tide.amplitude, tide.period) == (0.05, 0.25, 600.0)
    assert tide.wavelength <= 2 * 60.0  # the phase varies across Q
    assert config.metric.kind == "reach" and config.metric.speed == 1.0
    assert config.region == (0.0, 60.0, 0.0, 60.0) and config.max_cycles == 400 and config.episode_duration == 400.0
    assert pettingzoo.make("parallel", "flowcov/Coastal-v0", grid_cells=16).config.name == "coastal"


def test_island_flow_is_zero_on_land():
    island = make_scenario("coastal").current
    points = np.array([[38.0, 26.0], [38.0 + 7.9, 26.0], [38.0 + 8.1, 26.0], [5.0, 5.0]])
    w = island.velocity(np.zeros(0), points, 123.0)
    assert np.all(w[:2] == 0.0) and np.all(np.hypot(w[2:, 0], w[2:, 1]) > 0)
    assert island.land(points).tolist() == [True, True, False, False]


@pytest.mark.parametrize("cells", [32, 64])
def test_land_mask_area(cells):
    model = StepModel(make_scenario("coastal", grid_cells=cells))
    island, h = model.config.current, 60.0 / cells
    area = model.land.sum() * model.grid.cell_area
    # within a band one grid cell wide along the coast of the disk's area πR²
    assert abs(area - math.pi * island.radius**2) <= 2 * math.pi * island.radius * h
    assert np.array_equal(model.land, island.land(model.grid_points))


def test_no_land_without_a_land_current():
    assert StepModel(make_scenario("vortex", grid_cells=16)).land is None


def test_zero_density_on_land_and_starts_at_sea():
    env = parallel_env(scenario="coastal", **FAST)
    land, island = env.simulation.model.land, env.config.current
    for seed in range(20):
        env.reset(seed=seed)
        assert land.any() and np.all(env.simulation.density[:, land] == 0.0)
        assert env.simulation.density[:, ~land].sum() > 0
        assert not island.land(env.simulation.eta[..., :2]).any()


def test_no_vessel_on_land_single():
    env = parallel_env(scenario="coastal", **FAST)
    island = env.config.current
    for positions in _random_episode_positions(env, seed=4):
        assert not island.land(positions).any()


def test_no_vessel_on_land_batched():
    envs = BatchedFlowCoverageEnv(num_envs=3, scenario="coastal", grid_cells=16, max_cycles=30)
    island = envs.config.current
    _, infos = envs.reset(seed=2)
    rng = np.random.default_rng(5)
    assert not island.land(infos["position"]).any()
    for _ in range(40):  # past max_cycles: through an automatic reset
        out = envs.step(rng.uniform(-1, 1, (3, envs.n_agents, 2)))
        infos = out[-1]
        assert not island.land(infos["position"]).any()
        assert not island.land(envs.simulation.eta[..., :2]).any()
        assert infos["on_land"].shape == (3, envs.n_agents)


def _drive_into_coast(simulation, copy: int = 0):
    """Put vessel 0 of ``copy`` 1.5 m west of the island's coast, heading east, at rest."""
    island = simulation.config.current
    simulation.eta[copy, 0] = [island.centre[0] - island.radius - 1.5, island.centre[1], 0.0]
    simulation.nu[copy, 0] = 0.0


def test_on_land_flag_when_driven_into_the_coast():
    env = parallel_env(scenario="coastal", **FAST)
    env.reset(seed=0)
    simulation, island = env.simulation, env.config.current
    _drive_into_coast(simulation)
    push = {a: np.zeros(2, dtype=np.float32) for a in env.agents}
    push[env.possible_agents[0]] = np.array([1.0, 0.0], dtype=np.float32)
    hit = None
    for step in range(25):
        before = simulation.eta[0, 0].copy()
        _, _, _, _, infos = env.step(push)
        assert not island.land(simulation.eta[..., :2]).any()
        assert infos[env.possible_agents[0]]["on_land"] == bool(simulation.on_land[0, 0])
        if simulation.on_land[0, 0]:
            hit = step
            assert np.array_equal(simulation.eta[0, 0, :2], before[:2])  # it kept its last position at sea
            assert np.all(simulation.nu[0, 0, :2] == 0.0)  # and lost its surge and sway
            break
    assert hit is not None, "full thrust at the coast never touched land"
    assert not simulation.on_land[0, 1:].any()


def test_on_land_flag_batched():
    envs = BatchedFlowCoverageEnv(num_envs=2, scenario="coastal", grid_cells=16, max_cycles=30)
    envs.reset(seed=1)
    _drive_into_coast(envs.simulation, copy=1)
    action = np.zeros((2, envs.n_agents, 2))
    action[1, 0] = [1.0, 0.0]
    flagged = False
    for _ in range(25):
        infos = envs.step(action)[-1]
        flagged |= bool(infos["on_land"][1, 0])
    assert flagged


def test_reach_labels_never_on_land():
    env = parallel_env(scenario="coastal", **FAST)
    land = env.simulation.model.land
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    while env.agents:
        stats = env.simulation.stats
        assert np.all(stats.labels[:, land] == -1)
        assert np.all(env.simulation.density[:, land] == 0.0)
        assert np.all(stats.labels[:, ~land] >= 0)  # the sea is all reached: the tide never beats U
        assert np.allclose(stats.unreachable_mass, 0.0)
        env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})


def test_parallel_api():
    parallel_api_test(parallel_env(scenario="coastal", grid_cells=16, max_cycles=40), num_cycles=50)


def test_parallel_seed():
    parallel_seed_test(functools.partial(parallel_env, scenario="coastal", grid_cells=16, max_cycles=40), num_cycles=30)


def test_deterministic_under_seed():
    runs = []
    for _ in range(2):
        env = parallel_env(scenario="coastal", **FAST)
        runs.append(np.stack(list(_random_episode_positions(env, seed=11))))
    assert np.array_equal(runs[0], runs[1])
    env = parallel_env(scenario="coastal", **FAST)
    assert not np.array_equal(runs[0], np.stack(list(_random_episode_positions(env, seed=12))))


def test_a_stopped_vessel_keeps_its_turn():
    """At the coast a vessel keeps its last position, takes its new heading and yaw rate and loses u and v, so
    that it can come about and leave (restoring the whole pose pinned it against an onshore current).
    """
    model = StepModel(make_scenario("coastal", grid_cells=16))
    island = model.config.current
    sea, ashore = [island.centre[0] - island.radius - 1.0, island.centre[1]], list(island.centre)
    eta = np.array([[[*sea, 0.1], [5.0, 5.0, 0.2]]])
    eta_next = np.array([[[*ashore, 0.7], [5.5, 5.0, 0.3]]])
    nu_next = np.array([[[1.0, 0.2, 0.05], [0.5, 0.0, 0.01]]])
    eta_out, nu_out, contact = core.stop_on_land(model, eta, eta_next, nu_next)
    assert contact.tolist() == [[True, False]]
    np.testing.assert_array_equal(eta_out[0, 0], [*sea, 0.7])
    np.testing.assert_array_equal(nu_out[0, 0], [0.0, 0.0, 0.05])
    np.testing.assert_array_equal(eta_out[0, 1], eta_next[0, 1])
    np.testing.assert_array_equal(nu_out[0, 1], nu_next[0, 1])
