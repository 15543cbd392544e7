"""The env-level action interfaces (thrust, velocity, waypoint), the reward options, infos and state()."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowcov_env import BatchedFlowCoverageEnv, make_scenario, parallel_env
from flowcov_env.core import StepModel, waypoint_setpoints

SMALL = dict(grid_cells=16, max_cycles=40)


def test_a_waypoint_step_spans_the_hold_in_seconds():
    env = parallel_env(scenario="still_water", action_mode="waypoint", waypoint={"hold": 5.0}, **SMALL)
    assert env.max_cycles == 8  # 40 control periods of 1 s, 5 s a step
    env.reset(seed=0)
    steps = 0
    while env.agents:
        env.step({a: np.array([0.5, -0.5]) for a in env.agents})
        steps += 1
        assert math.isclose(env.time, 5.0 * steps)
    assert steps == 8
    with pytest.raises(ValueError, match="whole number"):
        parallel_env(action_mode="waypoint", waypoint={"hold": 2.5}, **SMALL)
    with pytest.raises(ValueError, match="max_cycles"):
        parallel_env(action_mode="waypoint", waypoint={"hold": 3.0}, **SMALL)
    with pytest.raises(ValueError, match="WaypointConfig.reach"):
        parallel_env(action_mode="waypoint", waypoint={"reach": float("nan")}, **SMALL)


def test_waypoints_are_displacements_clipped_to_q_and_reached_in_still_water():
    env = parallel_env(scenario="still_water", action_mode="waypoint", waypoint={"hold": 40.0}, **SMALL)
    env.reset(seed=3)
    start = env.vessel_states[0][:, :2]
    action = np.array([[0.3, -0.2]] * 8)
    _, _, _, _, infos = env.step(dict(zip(env.agents, action, strict=True)))
    expected = np.clip(start + 10.0 * action, 0.0, 60.0)
    np.testing.assert_allclose(env.waypoints, expected)
    np.testing.assert_allclose(infos["asv_0"]["waypoint"], expected[0])
    # 40 s later every vessel has come to its waypoint's arrival radius (1 m) and stopped turning towards it
    distance = np.linalg.norm(env.vessel_states[0][:, :2] - expected, axis=-1)
    assert np.all(distance < 2.0), distance


def test_waypoint_guidance_holds_station_against_a_current():
    """At its waypoint in a constant current the vessel points into it and makes its speed through the water."""
    config = make_scenario(
        "still_water", action_mode="waypoint", current={"kind": "constant", "velocity_xy": (0.2, 0.0)}
    )
    model = StepModel(config)
    eta = np.array([[[30.0, 30.0, math.pi]]])  # bow into the current (which flows along +x)
    targets = np.array([[[30.0, 30.0]]])
    current = np.array([[[0.2, 0.0]]])
    action = waypoint_setpoints(model, eta, targets, current)
    np.testing.assert_allclose(action[0, 0], [0.2 / config.speed_setpoint_max, 0.0], atol=1e-12)
    # in still water at the waypoint nothing is asked
    np.testing.assert_allclose(waypoint_setpoints(model, eta, targets, 0 * current)[0, 0], [0.0, 0.0])
    # far away it turns first: a waypoint behind the vessel asks for no surge and full yaw towards it
    behind = waypoint_setpoints(model, np.array([[[30.0, 30.0, 0.0]]]), np.array([[[20.0, 30.0]]]), 0 * current)
    assert behind[0, 0, 0] == 0.0 and abs(behind[0, 0, 1]) > 0


def test_a_vessel_holds_its_waypoint_in_the_default_tide():
    env = parallel_env(scenario="default", action_mode="waypoint", **{**SMALL, "max_cycles": 200})
    env.reset(seed=1)
    held = env.vessel_states[0][:, :2].copy()
    drift = []
    while env.agents:
        env.step({a: np.zeros(2) for a in env.agents})  # a = 0: stay where you are
        drift.append(np.linalg.norm(env.vessel_states[0][:, :2] - env.waypoints, axis=-1).max())
    # after turning into the tide every vessel stays within a few metres of its waypoint, and a = 0 ("stay
    # where you are") lets the fleet creep by well under the arrival radius a step: drifting, the tide would
    # have carried it about 50 m in these 200 s
    assert max(drift[2:]) < 3.0, drift
    assert np.all(np.linalg.norm(env.vessel_states[0][:, :2] - held, axis=-1) < 10.0)


def test_single_and_batched_waypoint_envs_agree_bit_for_bit():
    kwargs = dict(scenario="default", action_mode="waypoint", **SMALL)
    batched = BatchedFlowCoverageEnv(2, **kwargs)
    obs, _ = batched.reset(seed=5)
    singles = [parallel_env(**kwargs) for _ in range(2)]
    for k, single in enumerate(singles):
        first, _ = single.reset(seed=5 + k)
        np.testing.assert_array_equal(np.stack(list(first.values())), obs[k])
    rng = np.random.default_rng(0)
    for _ in range(4):
        actions = rng.uniform(-1, 1, (2, 8, 2))
        obs, rewards, _, _, infos = batched.step(actions)
        for k, single in enumerate(singles):
            o, r, _, _, i = single.step(dict(zip(single.agents, actions[k], strict=True)))
            np.testing.assert_array_equal(np.stack(list(o.values())), infos["final_observation"][k])
            np.testing.assert_array_equal(np.array(list(r.values())), rewards[k])
            assert i["asv_0"]["coverage_cost"] == infos["coverage_cost"][k]
            if not infos["done"][k]:
                np.testing.assert_array_equal(single.state(), batched.state()[k])
    assert infos["done"].all() and not singles[0].agents  # 40 s of 10 s steps
    np.testing.assert_array_equal(infos["final_state"][0], singles[0].state())


def test_the_reward_of_a_waypoint_step_is_its_end_value():
    env = parallel_env(scenario="still_water", action_mode="waypoint", **SMALL)
    env.reset(seed=2)
    _, rewards, _, _, infos = env.step({a: np.full(2, 0.4) for a in env.agents})
    expected = -infos["asv_0"]["coverage_cost"] / env.cost_reference
    assert all(math.isclose(r, expected, rel_tol=1e-12) for r in rewards.values()) or env.config.boundary_penalty > 0
    assert math.isclose(infos["asv_0"]["normalized_cost"], infos["asv_0"]["coverage_cost"] / env.cost_reference)


@pytest.mark.parametrize("shape", ["linear", "saturating"])
def test_boundary_penalty_shapes(shape):
    env = parallel_env(scenario="still_water", boundary_penalty=2.0, boundary_penalty_shape=shape, **SMALL)
    env.reset(seed=0)
    positions = np.array([[60.0 + d, 30.0] for d in (0.0, 5.0, 50.0, 500.0, 1.0, 2.0, 3.0, 4.0)])
    from flowcov_env import core

    model = env.simulation.model
    outside = core.distance_outside(model, positions[None])[0] / math.sqrt(model.area / 8)
    zero = np.zeros((1, 8))
    values = core.rewards(model, np.zeros(1), np.zeros(1), zero, positions[None], np.ones(1))[0]
    expected = -2.0 * (np.tanh(outside) if shape == "saturating" else outside)
    np.testing.assert_allclose(values, expected, rtol=1e-12)
    if shape == "saturating":
        assert values.min() >= -2.0
    with pytest.raises(ValueError, match="boundary_penalty_shape"):
        parallel_env(boundary_penalty_shape="quadratic")


def test_state_carries_the_density_and_the_current():
    env = parallel_env(scenario="default", density={"random_weights": True, "centre_jitter": 0.2}, **SMALL)
    env.reset(seed=4)
    decoded = env.state_layout.unpack(env.state(), env.observation_scales)
    centres, _, weights = env.kernel_parameters
    np.testing.assert_allclose(decoded["kernel_centres"], centres, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(decoded["kernel_weights"], weights / weights.max(), rtol=1e-6)
    np.testing.assert_allclose(decoded["current"], env.current(np.zeros((1, 2)))[0], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(decoded["position"], env.vessel_states[0][:, :2], rtol=1e-5)
    assert env.state_space.contains(env.state())


def test_non_real_actions_are_refused_naming_the_agent():
    env = parallel_env(**SMALL)
    env.reset(seed=0)
    actions = {a: np.zeros(2) for a in env.agents}
    actions["asv_2"] = np.array([1 + 1j, 0])
    with pytest.raises(ValueError, match="asv_2"):
        env.step(actions)
    batched = BatchedFlowCoverageEnv(2, **SMALL)
    batched.reset(seed=0)
    with pytest.raises(ValueError, match="real"):
        batched.step(np.zeros((2, 8, 2), dtype=complex))
    with pytest.raises(ValueError, match="num_envs"):
        BatchedFlowCoverageEnv(True)


@pytest.mark.parametrize("scenario", ["still_water", "default"])
def test_the_difference_reward_is_each_vessels_marginal_cost(scenario):
    """r_i = (H_{−i} − H)/H_ref, H_{−i} the cost of the fleet without vessel i, against the numpy reference."""
    from flowcov_env.partition import partition_statistics

    env = parallel_env(scenario=scenario, reward="difference", boundary_penalty=0.0, **SMALL)
    env.reset(seed=6)
    _, rewards, _, _, infos = env.step({a: np.full(2, 0.3) for a in env.agents})
    simulation = env.simulation
    positions = simulation.eta[0, :, :2]
    for i, agent in enumerate(env.agents):
        others = np.delete(positions, i, axis=0)[None]
        without = partition_statistics(
            env.grid,
            others,
            simulation.density,
            env.config.metric,
            env.config.current,
            simulation.current_state,
            simulation.time,
            use_kernel=False,
        ).total_cost[0]
        expected = (without - infos[agent]["coverage_cost"]) / env.cost_reference
        # the kernel's exact travel times are certified to metric.tolerance (relative); costs are squared times
        warped = env.config.metric.kind == "warped" and not env.config.current.mean_is_present
        slack = 2.5 * env.config.metric.tolerance * 2 * without / env.cost_reference if warped else 1e-12
        assert rewards[agent] == pytest.approx(expected, rel=1e-9, abs=slack)
        assert rewards[agent] > 0.0  # a vessel always helps
