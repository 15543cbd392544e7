"""Bad input is refused with a message naming what and where; blow-ups are reported, never NaN."""

from __future__ import annotations

import numpy as np
import pytest

from flowcov_env import SimulationError, make_scenario, parallel_env


@pytest.fixture
def env():
    e = parallel_env(grid_cells=16)
    e.reset(seed=0)
    return e


def zeros(env):
    return {a: np.zeros(2) for a in env.agents}


def test_wrong_action_shape_names_the_agent(env):
    actions = zeros(env)
    actions["asv_2"] = np.zeros(3)
    with pytest.raises(ValueError, match=r"asv_2.*shape \(2,\)"):
        env.step(actions)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_refused_and_nothing_changes(env, bad):
    before = env.vessel_states
    actions = zeros(env)
    actions["asv_5"] = np.array([0.1, bad])
    with pytest.raises(ValueError, match=r"asv_5.*NaN or inf"):
        env.step(actions)
    after = env.vessel_states
    np.testing.assert_array_equal(before[0], after[0])
    assert env.time == 0.0 and env.cycle == 0


def test_missing_and_extra_agent_keys(env):
    actions = zeros(env)
    del actions["asv_1"]
    with pytest.raises(ValueError, match=r"missing \['asv_1'\]"):
        env.step(actions)
    actions = zeros(env)
    actions["asv_99"] = np.zeros(2)
    with pytest.raises(ValueError, match=r"unexpected \['asv_99'\]"):
        env.step(actions)
    with pytest.raises(ValueError, match="dict"):
        env.step(np.zeros((8, 2)))


def test_out_of_range_actions_are_clipped(env):
    other = parallel_env(grid_cells=16)
    other.reset(seed=0)
    env.step({a: np.array([5.0, -7.0]) for a in env.agents})
    other.step({a: np.array([1.0, -1.0]) for a in other.agents})
    np.testing.assert_array_equal(env.vessel_states[1], other.vessel_states[1])


def test_step_before_reset_and_after_the_end():
    e = parallel_env(grid_cells=16, max_cycles=1)
    with pytest.raises(RuntimeError, match="reset"):
        e.step({})
    e.reset(seed=0)
    e.step(zeros(e))
    with pytest.raises(RuntimeError, match="ended"):
        e.step({})


def test_unknown_scenario_and_keys():
    with pytest.raises(ValueError, match="unknown scenario 'stil_water'.*did you mean 'still_water'"):
        parallel_env(scenario="stil_water")
    with pytest.raises(ValueError, match="unknown scenario key 'n_vessel'.*did you mean 'n_vessels'"):
        parallel_env(n_vessel=3)
    with pytest.raises(ValueError, match=r"unknown key vessel\.mass"):
        parallel_env(vessel={"mass": 3.0})
    with pytest.raises(ValueError, match="unknown current kind 'whirlpool'"):
        parallel_env(current={"kind": "whirlpool"})
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="ascii")


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"vessel": {"m_u": -1.0}}, r"VesselParams\.m_u must be a positive"),
        ({"vessel": {"d_r": 0.0}}, r"VesselParams\.d_r"),
        ({"grid_cells": 0}, "grid_cells"),
        ({"grid_cells": 2.5}, "grid_cells"),
        ({"n_vessels": 0}, "n_vessels"),
        ({"region": (0.0, -1.0, 0.0, 1.0)}, "region"),
        ({"control_period": 0.0}, "control_period"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"physics_substeps": 1, "control_period": 10.0}, "physics_substeps.*too long"),
        ({"metric": {"speed": 0.2}}, r"metric\.speed = 0\.2 m/s does not beat the current"),
        ({"current": {"kind": "constant", "velocity_xy": (1.5, 0.0)}}, "does not beat the current"),
        ({"metric": {"kind": "manhattan"}}, "MetricConfig.kind"),
        ({"density": {"weights": (1.0,) * 4}}, "DensityConfig.weights"),
        ({"parameter_spread": 1.5}, "parameter_spread"),
        ({"observation_extras": ("god_mode",)}, "observation_extras"),
    ],
)
def test_impossible_values_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        parallel_env(**overrides)


def test_scenarios_validate_on_their_own():
    # a current no vessel can beat is fine for the Euclidean metric (nothing divides by U − ‖w‖)
    config = make_scenario("still_water", current={"kind": "constant", "velocity_xy": (3.0, 0.0)})
    assert config.metric.kind == "euclidean"


def _blow_up(env):
    env.simulation.coefficients[0, :, 2] = 1e-9  # a yaw inertia no physics step can integrate
    return {a: np.array([1.0, 1.0]) for a in env.agents}


def test_numerical_blow_up_raises_and_keeps_the_last_good_state():
    e = parallel_env(grid_cells=16)
    e.reset(seed=1)
    before = e.vessel_states
    with pytest.raises(SimulationError, match="diverged"):
        for _ in range(5):
            e.step(_blow_up(e))
    assert np.all(np.isfinite(e.vessel_states[0])) and np.all(np.isfinite(e.vessel_states[1]))
    np.testing.assert_array_equal(before[0], e.vessel_states[0])


def test_numerical_blow_up_can_truncate_with_a_flag():
    e = parallel_env(grid_cells=16, on_numerical_failure="truncate")
    e.reset(seed=1)
    observations, rewards, terminations, truncations, infos = e.step(_blow_up(e))
    assert all(truncations.values()) and not any(terminations.values())
    assert all(info["numerical_failure"] for info in infos.values())
    assert all(np.all(np.isfinite(o)) for o in observations.values())
    assert all(np.isfinite(r) for r in rewards.values())
    assert e.agents == []


def test_a_long_episode_does_not_prefetch_its_whole_clock():
    """The time cache ahead of an episode is bounded, whatever ``max_cycles`` is (it once grew ~0.74 KB per
    decision and a 10⁷-decision episode failed to allocate in ``reset``).
    """
    from flowcov_env.core import PREFETCH_DECISIONS

    long_env = parallel_env(scenario="default", max_cycles=500_000, grid_cells=16)
    long_env.reset(seed=0)
    cache = long_env.simulation.model.cache
    assert len(cache) <= 4 * (PREFETCH_DECISIONS + 1)
    long_env.step({a: np.zeros(2) for a in long_env.agents})
