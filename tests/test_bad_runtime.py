"""Bad input at run time gets a clear error naming the argument, the agent or the field; never a wrong answer.

Conventions: a wrong type raises ``TypeError`` (:class:`~flowcov_env.env.InputTypeError`, also a ``ValueError``),
a wrong value, shape, NaN or inf ``ValueError``, and a call that needs an episode before ``reset()``
``RuntimeError``. A numerical failure in a step is a :class:`~flowcov_env.SimulationError`, or with
``on_numerical_failure="truncate"`` a flagged end with the finite rewards of the last good state.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from flowcov_env import BatchedFlowCoverageEnv, SimulationError, parallel_env
from flowcov_env import core as core_module
from flowcov_env.env import FlowCoverageEnv, InputTypeError

N_SMALL = 3
SMALL: dict[str, Any] = {"scenario": "still_water", "grid_cells": 16, "n_vessels": N_SMALL}
POINTS = np.zeros((3, 2))
TOP_SPEED = 1.3888888888888888  # CyberShip II's thrust_max / d_u, m/s, in full
NAN_POINTS = np.full((3, 2), np.nan)


@pytest.fixture(scope="module")
def envs() -> dict[str, Any]:
    """One env of each kind: ``fresh`` (never reset, rendering to arrays), ``ready`` (reset), and the batched
    ``bfresh`` / ``bready`` with two copies; the rows only make calls that are refused, so they can share them.
    """
    ready = parallel_env(**SMALL)
    ready.reset(seed=0)
    bready = BatchedFlowCoverageEnv(2, **SMALL)
    bready.reset(seed=0)
    bready3 = BatchedFlowCoverageEnv(3, **SMALL)
    bready3.reset(seed=0)
    drawn = parallel_env(render_mode="rgb_array", **SMALL)
    drawn.reset(seed=0)
    return {
        "fresh": parallel_env(render_mode="rgb_array", **SMALL),
        "ready": ready,
        "drawn": drawn,
        "bfresh": BatchedFlowCoverageEnv(2, **SMALL),
        "bready": bready,
        "bready3": bready3,
        "none": None,
    }


def actions(**changes: Any) -> dict[str, Any]:
    """Zero actions of the three agents, with ``changes`` (agent → action; None deletes the agent)."""
    out: dict[str, Any] = {f"asv_{i}": np.zeros(2) for i in range(3)}
    for agent, value in changes.items():
        if value is None:
            out.pop(agent, None)
        else:
            out[agent] = value
    return out


def batched(value: float | None = None, dtype: Any = np.float64, shape: tuple[int, ...] = (2, 3, 2)) -> np.ndarray:
    """A batched action array, ``value`` at copy 1, agent asv_2."""
    array = np.zeros(shape, dtype=dtype)
    if value is not None:
        array[1, 2, 0] = value
    return array


Row = tuple[str, str, Callable[[Any], Any], type[BaseException], str]

BEFORE_RESET_SINGLE = [
    "time",
    "cycle",
    "observation_scales",
    "vessel_states",
    "density_grid",
    "kernel_parameters",
    "cost_reference",
    "tracks",
    "control_effort",
    "last_inputs",
    "waypoints",
]
BEFORE_RESET_BATCHED = [
    "time",
    "cycle",
    "vessel_states",
    "cost_reference",
    "density_grid",
    "control_effort",
    "last_inputs",
]

ROWS: list[Row] = [
    # ---------------------------------------------------------------- calls before reset()
    ("state before reset", "fresh", lambda e: e.state(), RuntimeError, r"call reset\(\) before state\(\)"),
    ("render before reset", "fresh", lambda e: e.render(), RuntimeError, r"reset\(\) before render\(\)"),
    ("statistics before reset", "fresh", lambda e: e.partition_statistics(), RuntimeError, "partition_statistics"),
    ("cost before reset", "fresh", lambda e: e.coverage_cost(POINTS), RuntimeError, r"before coverage_cost\(\)"),
    ("density before reset", "fresh", lambda e: e.density(POINTS), RuntimeError, r"before density\(\)"),
    ("current before reset", "fresh", lambda e: e.current(POINTS), RuntimeError, r"before current\(\)"),
    ("step before reset", "fresh", lambda e: e.step(actions()), RuntimeError, r"before step\(\)"),
    *[
        (f"{name} before reset", "fresh", lambda e, name=name: getattr(e, name), RuntimeError, f"before {name}$")
        for name in BEFORE_RESET_SINGLE
    ],
    ("batched state before reset", "bfresh", lambda e: e.state(), RuntimeError, r"before state\(\)"),
    ("batched statistics before reset", "bfresh", lambda e: e.partition_statistics(), RuntimeError, "partition_stat"),
    ("batched step before reset", "bfresh", lambda e: e.step(batched()), RuntimeError, r"before step\(\)"),
    ("batched step_dict before reset", "bfresh", lambda e: e.step_dict({}), RuntimeError, r"before step_dict\(\)"),
    *[
        (
            f"batched {name} before reset",
            "bfresh",
            lambda e, name=name: getattr(e, name),
            RuntimeError,
            f"before {name}$",
        )
        for name in BEFORE_RESET_BATCHED
    ],
    # ---------------------------------------------------------------- single-env actions
    ("string action", "ready", lambda e: e.step(actions(asv_1="ab")), TypeError, r"'asv_1'.*real numbers"),
    ("string array action", "ready", lambda e: e.step(actions(asv_1=np.array(["a", "b"]))), TypeError, "'asv_1'"),
    ("object action", "ready", lambda e: e.step(actions(asv_1=object())), TypeError, "'asv_1'"),
    ("None action", "ready", lambda e: e.step(actions(asv_2=[None, None])), TypeError, "'asv_2'"),
    ("complex action", "ready", lambda e: e.step(actions(asv_1=np.array([1 + 1j, 0]))), TypeError, "asv_1.*complex"),
    ("real-valued complex action", "ready", lambda e: e.step(actions(asv_0=np.zeros(2, complex))), TypeError, "asv_0"),
    ("bool action", "ready", lambda e: e.step(actions(asv_1=np.array([True, False]))), TypeError, "asv_1.*booleans"),
    ("NaN action", "ready", lambda e: e.step(actions(asv_2=np.array([0.1, np.nan]))), ValueError, r"asv_2.*NaN or inf"),
    ("inf action", "ready", lambda e: e.step(actions(asv_0=np.array([-np.inf, 0]))), ValueError, r"asv_0.*NaN or inf"),
    ("inf float32 action", "ready", lambda e: e.step(actions(asv_1=np.float32([np.inf, 0]))), ValueError, "asv_1"),
    ("action of 3 values", "ready", lambda e: e.step(actions(asv_1=np.zeros(3))), ValueError, r"asv_1.*shape \(2,\)"),
    ("scalar action", "ready", lambda e: e.step(actions(asv_1=0.5)), ValueError, r"asv_1.*shape \(2,\)"),
    ("(1, 2) action", "ready", lambda e: e.step(actions(asv_1=np.zeros((1, 2)))), ValueError, r"asv_1.*shape"),
    ("ragged action", "ready", lambda e: e.step(actions(asv_1=[[1.0], [2.0, 3.0]])), ValueError, "asv_1"),
    ("missing agent", "ready", lambda e: e.step(actions(asv_2=None)), ValueError, r"missing \['asv_2'\]"),
    ("unknown agent", "ready", lambda e: e.step(actions(vessel_3=np.zeros(2))), ValueError, r"unexpected \['vessel_3'"),
    ("array instead of dict", "ready", lambda e: e.step(np.zeros((3, 2))), TypeError, "dict keyed by agent"),
    # ---------------------------------------------------------------- batched actions
    ("dict to batched step", "bready", lambda e: e.step(actions()), TypeError, r"got a dict; use step_dict\(\)"),
    ("batched wrong shape", "bready", lambda e: e.step(batched(shape=(2, 3, 3))), ValueError, r"shape.*\(2, 3, 2\)"),
    ("batched copies missing", "bready", lambda e: e.step(batched(shape=(3, 2))), ValueError, r"got \(3, 2\)"),
    ("batched complex", "bready", lambda e: e.step(batched(dtype=complex)), TypeError, "actions must be real"),
    ("batched bool", "bready", lambda e: e.step(batched(dtype=bool)), TypeError, "actions.*booleans"),
    ("batched strings", "bready", lambda e: e.step(batched(dtype=str)), TypeError, "actions must be real"),
    ("batched objects", "bready", lambda e: e.step(batched(dtype=object)), TypeError, "actions must be real"),
    ("batched NaN", "bready", lambda e: e.step(batched(np.nan)), ValueError, "copy 1 agent 'asv_2'.*NaN"),
    ("batched -inf", "bready", lambda e: e.step(batched(-np.inf)), ValueError, "copy 1 agent 'asv_2'"),
    (
        "step_dict wrong shape",
        "bready",
        lambda e: e.step_dict({a: np.zeros((3, 2)) for a in e.possible_agents}),
        ValueError,
        r"'asv_0'.*\(num_envs, 2\)",
    ),
    (
        "step_dict complex",
        "bready",
        lambda e: e.step_dict({a: np.zeros((2, 2), complex if a == "asv_1" else float) for a in e.possible_agents}),
        TypeError,
        "'asv_1'.*complex",
    ),
    ("step_dict array", "bready", lambda e: e.step_dict(batched()), TypeError, "dict keyed by agent"),
    ("step_dict missing", "bready", lambda e: e.step_dict({"asv_0": np.zeros((2, 2))}), ValueError, "missing"),
    # ---------------------------------------------------------------- seeds
    ("negative seed", "ready", lambda e: e.reset(seed=-1), ValueError, "seed must be an int ≥ 0"),
    ("float seed", "ready", lambda e: e.reset(seed=1.5), TypeError, "seed.*float 1.5"),
    ("string seed", "ready", lambda e: e.reset(seed="a"), TypeError, "seed.*str"),
    ("bool seed", "ready", lambda e: e.reset(seed=True), TypeError, "seed.*bool"),
    ("list seed, single env", "ready", lambda e: e.reset(seed=[1, 2]), TypeError, "seed.*list"),
    ("batched float seed", "bready", lambda e: e.reset(seed=1.5), TypeError, "seed.*float 1.5"),
    ("batched negative seed", "bready", lambda e: e.reset(seed=-1), ValueError, "seed must be"),
    ("batched string seed", "bready", lambda e: e.reset(seed="ab"), TypeError, "seed.*str"),
    ("batched short seed list", "bready", lambda e: e.reset(seed=[1]), ValueError, "list of 2 seeds.*got a list of 1"),
    ("batched float in seed list", "bready", lambda e: e.reset(seed=[0, 1.5]), TypeError, r"seed\[1\]"),
    ("batched negative in seed list", "bready", lambda e: e.reset(seed=[0, -2]), ValueError, r"seed\[1\]"),
    # ---------------------------------------------------------------- construction
    ("bool copies", "none", lambda _: BatchedFlowCoverageEnv(True, **SMALL), TypeError, "num_envs.*bool"),
    ("float copies", "none", lambda _: BatchedFlowCoverageEnv(2.0, **SMALL), TypeError, "num_envs.*float"),
    (
        "zero copies",
        "none",
        lambda _: BatchedFlowCoverageEnv(0, **SMALL),
        ValueError,
        "num_envs must be an integer ≥ 1",
    ),
    ("unknown render mode", "none", lambda _: parallel_env(render_mode="ascii", **SMALL), ValueError, "render_mode"),
    ("render mode type", "none", lambda _: parallel_env(render_mode=1, **SMALL), TypeError, "render_mode"),
    ("unknown keyword", "none", lambda _: parallel_env(n_vessel=3), ValueError, "n_vessel"),
    ("unknown batched keyword", "none", lambda _: BatchedFlowCoverageEnv(2, colour=1), ValueError, "colour"),
    ("scenario type", "none", lambda _: parallel_env(scenario=3), TypeError, "scenario"),
    # ---------------------------------------------------------------- points and positions
    ("density of (3, 3) points", "ready", lambda e: e.density(np.zeros((3, 3))), ValueError, r"points.*\(\.\.\., 2\)"),
    ("density of a scalar", "ready", lambda e: e.density(1.0), ValueError, "points must have shape"),
    ("density of NaN points", "ready", lambda e: e.density(NAN_POINTS), ValueError, "points.*NaN"),
    ("density of strings", "ready", lambda e: e.density([["a", "b"]]), TypeError, "points must be real"),
    ("current of (3,) points", "ready", lambda e: e.current(np.zeros(3)), ValueError, "points must have shape"),
    ("current of inf points", "ready", lambda e: e.current(np.full((1, 2), np.inf)), ValueError, "points.*NaN or inf"),
    ("current at NaN time", "ready", lambda e: e.current(POINTS, t=np.nan), ValueError, "t must be one finite time"),
    ("current at a string time", "ready", lambda e: e.current(POINTS, t="now"), TypeError, "t must be real"),
    ("cost of NaN positions", "ready", lambda e: e.coverage_cost(NAN_POINTS), ValueError, r"positions\[0\].*NaN"),
    ("cost of inf positions", "ready", lambda e: e.coverage_cost(np.full((3, 2), np.inf)), ValueError, "positions"),
    ("cost of 4 positions", "ready", lambda e: e.coverage_cost(np.zeros((4, 2))), ValueError, r"positions.*\(3, 2\)"),
    ("cost of (3, 3) positions", "ready", lambda e: e.coverage_cost(np.zeros((3, 3))), ValueError, "positions"),
    (
        "statistics of NaN positions",
        "ready",
        lambda e: e.partition_statistics(np.array([[0, 0], [1, np.nan], [2, 2]])),
        ValueError,
        r"positions\[1\] contains NaN",
    ),
    ("statistics of complex", "ready", lambda e: e.partition_statistics(POINTS + 0j), TypeError, "positions.*complex"),
    # ---------------------------------------------------------------- regions Q (a degenerate Q exhausted memory)
    *[
        (f"region {name}", "none", lambda _, s=scenario, r=region: region_env(s, r), ValueError, message)
        for name, scenario, region, message in [
            ("1e-9 m high (coastal)", "coastal", (0, 60, 0, 1e-9), r"region must be .*each side in \[1, 1e\+06\] m"),
            ("1e-12 m wide (double_gyre)", "double_gyre", (0, 1e-12, 0, 60), r"region .*sides 1e-12 m × 60 m"),
            ("of zero width", "vortex", (0, 0, 0, 60), r"region must be .*max > min"),
            ("of zero height", "default", (0, 60, 5, 5), r"region must be .*max > min"),
            ("upside down", "coastal", (0, 60, 60, 0), r"region must be .*max > min"),
            ("with x_max negative", "default", (0, -60, 0, 60), r"region .*max > min"),
            ("with an infinite side", "vortex", (0, np.inf, 0, 60), r"region\[1\]"),
            ("from -inf", "default", (-np.inf, 0, 0, 60), r"region\[0\]"),
            ("with NaN", "double_gyre", (0, 60, np.nan, 60), r"region\[2\]"),
            ("1000.5 times wider than high", "vortex", (0, 2001, 0, 2), r"region must be at most 1000 times longer"),
            ("1000.5 times higher than wide", "default", (0, 2, 0, 2001), r"region .*aspect ratio of 1000\.5"),
            ("of 1e4 m × 1 m (zuo2016)", "zuo2016", (0, 1e4, 0, 1), r"region .*REGION_MAX_ASPECT"),
            ("of 0.5 m × 0.5 m", "default", (0, 0.5, 0, 0.5), r"region .*REGION_MIN_SIDE"),
            ("of 1 mm × 1 mm (vortex)", "vortex", (0, 1e-3, 0, 1e-3), r"region .*sides 0\.001 m × 0\.001 m"),
            ("of 60 m × 0.9 m", "coastal", (0, 60, 0, 0.9), r"region .*each side in"),
            ("of 2000 km × 2000 km", "default", (0, 2e6, 0, 2e6), r"region .*REGION_MAX_SIDE"),
            ("of 1e9 m × 1e7 m", "double_gyre", (0, 1e9, 0, 1e7), r"region .*each side in"),
            ("10¹⁰ m from the origin", "default", (1e10, 1e10 + 60, 0, 60), r"region must be within ±1e\+09 m"),
            ("at y = -1e12", "coastal", (0, 60, -1e12, -1e12 + 60), r"region .*REGION_MAX_COORDINATE"),
        ]
    ],
    (
        "batched region 1e-9 m high",
        "none",
        lambda _: BatchedFlowCoverageEnv(2, scenario="coastal", grid_cells=16, region=(0, 60, 0, 1e-9)),
        ValueError,
        r"scenario 'coastal': region must be",
    ),
    # ---------------------------------------------------------------- metric.speed above the hull's: the exact bound
    (
        "travel-time speed 1.39",
        "none",
        lambda _: parallel_env(scenario="vortex", grid_cells=16, metric={"speed": 1.39}),
        ValueError,
        r"metric\.speed must be ≤ .*1\.3888888888888888 m/s .*got 1\.39$",
    ),
    (
        "warped speed 1.39",
        "none",
        lambda _: parallel_env(scenario="default", grid_cells=16, metric={"speed": 1.39}),
        ValueError,
        r"1\.3888888888888888 m/s .*got 1\.39$",
    ),
    (
        "speed one ulp above the hull's",
        "none",
        lambda _: parallel_env(
            scenario="coastal", grid_cells=16, metric={"speed": np.nextafter(1.3888888888888888, 2)}
        ),
        ValueError,
        r"1\.3888888888888888 m/s .*got 1\.388888888888889$",
    ),
    # ---------------------------------------------------------------- reset_at: a 0/1 int mask is ambiguous
    ("reset_at int mask [1, 0]", "bready", lambda e: e.reset_at(np.array([1, 0])), ValueError, "ambiguous.*bool mask"),
    ("reset_at int list [0, 1]", "bready", lambda e: e.reset_at([0, 1]), ValueError, r"ambiguous for B = 2.*\[1\]"),
    ("reset_at int mask [1, 1]", "bready", lambda e: e.reset_at(np.array([1, 1])), ValueError, r"mask \(copies \[0, 1"),
    ("reset_at int mask [0, 0]", "bready", lambda e: e.reset_at([0, 0]), ValueError, r"np\.array\(\[False, False\]"),
    ("reset_at uint8 mask", "bready", lambda e: e.reset_at(np.uint8([1, 0])), ValueError, "ambiguous"),
    ("reset_at (True, 0)", "bready", lambda e: e.reset_at((True, 0)), ValueError, "ambiguous"),
    (
        "reset_at int mask of 3",
        "bready3",
        lambda e: e.reset_at([1, 0, 1]),
        ValueError,
        r"ambiguous for B = 3.*\[0, 2\]",
    ),
    ("reset_at short bool mask", "bready", lambda e: e.reset_at(np.array([True])), ValueError, r"shape \(2,\)"),
    ("reset_at long bool mask", "bready", lambda e: e.reset_at([True, False, True]), ValueError, r"shape \(2,\), got"),
    ("reset_at 2-D bool mask", "bready", lambda e: e.reset_at(np.ones((2, 1), bool)), ValueError, "shape"),
    ("reset_at index 2 of 2", "bready", lambda e: e.reset_at([2]), ValueError, r"in \[0, 2\), got \[2\]"),
    ("reset_at int 5", "bready", lambda e: e.reset_at(5), ValueError, r"in \[0, 2\), got \[5\]"),
    ("reset_at index -1", "bready", lambda e: e.reset_at([-1]), ValueError, r"in \[0, 2\)"),
    ("reset_at duplicates", "bready3", lambda e: e.reset_at([2, 2]), ValueError, r"distinct, got \[2, 2\]"),
    ("reset_at floats", "bready", lambda e: e.reset_at([0.0, 1.0]), TypeError, "dtype float64"),
    ("reset_at a float", "bready", lambda e: e.reset_at(1.0), TypeError, "indices must be"),
    ("reset_at a string", "bready", lambda e: e.reset_at("0"), TypeError, "indices must be"),
    ("reset_at None", "bready", lambda e: e.reset_at(None), TypeError, "indices must be"),
    ("reset_at a bool", "bready", lambda e: e.reset_at(True), TypeError, "got a bool"),
    # ---------------------------------------------------------------- render modes
    ("render mode 'Human'", "none", lambda _: parallel_env(render_mode="Human", **SMALL), ValueError, "'Human'"),
    ("render mode 'rgb'", "none", lambda _: parallel_env(render_mode="rgb", **SMALL), ValueError, r"one of \['human'"),
    ("render mode 'ansi'", "none", lambda _: parallel_env(render_mode="ansi", **SMALL), ValueError, "render_mode"),
    ("render mode bytes", "none", lambda _: parallel_env(render_mode=b"human", **SMALL), TypeError, "bytes"),
    ("render mode list", "none", lambda _: parallel_env(render_mode=["human"], **SMALL), TypeError, "list"),
    ("render(mode=human) of arrays", "drawn", lambda e: e.render("human"), ValueError, "fixed at construction"),
    ("render(mode=...) of no mode", "ready", lambda e: e.render("rgb_array"), ValueError, "render_mode=None"),
]


def region_env(scenario: str, region: tuple[float, float, float, float]) -> FlowCoverageEnv:
    """The env of ``scenario`` over ``region``, on a small grid and a short episode."""
    return parallel_env(scenario=scenario, grid_cells=16, max_cycles=5, region=region)


@pytest.mark.parametrize(("target", "call", "error", "message"), [row[1:] for row in ROWS], ids=[r[0] for r in ROWS])
def test_bad_input_is_refused_naming_it(
    envs: dict[str, Any], target: str, call: Callable[[Any], Any], error: type[BaseException], message: str
) -> None:
    with pytest.raises(error, match=message):
        call(envs[target])


def test_the_table_is_long_and_refusals_leave_the_state_alone(envs: dict[str, Any]) -> None:
    assert len(ROWS) >= 25
    for name in ("ready", "bready", "bready3"):
        env = envs[name]
        assert np.all(env.cycle == 0) and np.all(env.time == 0.0)
    assert envs["ready"].tracks.shape == (1, 3, 2)


def test_type_errors_are_value_errors_too() -> None:
    """Code written for the first release caught every refused action as ``ValueError``."""
    assert issubclass(InputTypeError, TypeError) and issubclass(InputTypeError, ValueError)
    env = parallel_env(**SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="asv_1"):
        env.step(actions(asv_1=np.array([1j, 0])))


def test_numpy_integer_seeds_and_lists_are_accepted() -> None:
    env = parallel_env(**SMALL)
    obs_int, _ = env.reset(seed=7)
    for seed in (np.int64(7), np.uint8(7), np.int32(7)):
        obs, _ = env.reset(seed=seed)
        for agent in env.agents:
            np.testing.assert_array_equal(obs[agent], obs_int[agent])
    many = BatchedFlowCoverageEnv(2, **SMALL)
    first, _ = many.reset(seed=np.int64(7))
    again, _ = many.reset(seed=np.array([7, 8]))
    np.testing.assert_array_equal(first, again)
    mixed, _ = many.reset(seed=(7, None))  # None continues copy 1's generator
    np.testing.assert_array_equal(mixed[0], first[0])


def test_render_without_a_mode_warns_and_returns_none() -> None:
    env = parallel_env(**SMALL)
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert env.render() is None
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None


def test_valid_calls_after_reset_still_work(envs: dict[str, Any]) -> None:
    env: FlowCoverageEnv = envs["ready"]
    assert np.isfinite(env.coverage_cost([[10.0, 10.0], [30.0, 30.0], [50.0, 50.0]]))
    assert env.density(np.zeros((4, 5, 2))).shape == (4, 5)
    assert env.current(np.zeros(2), t=np.float32(3.0)).shape == (2,)
    assert np.isfinite(env.coverage_cost(np.array([[1e300, 0.0], [30.0, 30.0], [50.0, 50.0]])))


# ------------------------------------------------------------------ numerical failures
def _blow_up(simulation: Any, copy: int = 0) -> None:
    simulation.coefficients[copy, :, 2] = 1e-9  # a yaw inertia no physics step can integrate


def test_a_failed_copy_is_not_rewarded_for_failing() -> None:
    """Truncated on a blow-up, a copy gets the (finite, negative) team reward of the last good state it keeps,
    not the 0 that is the best any state can earn.
    """
    env = BatchedFlowCoverageEnv(3, on_numerical_failure="truncate", **SMALL)
    env.reset(seed=1)
    _blow_up(env.simulation, copy=1)
    _, rewards, _, truncated, infos = env.step(np.ones((3, N_SMALL, 2)))
    assert infos["numerical_failure"].tolist() == [False, True, False] and truncated[1].all()
    assert np.all(np.isfinite(rewards)) and np.all(rewards[1] < 0.0)
    np.testing.assert_allclose(rewards[1], -infos["normalized_cost"][1])  # started inside Q: no penalty
    assert np.all(np.isfinite(infos["final_state"]))


def test_a_blow_up_in_the_single_env_raises_and_changes_nothing() -> None:
    env = parallel_env(**SMALL)
    env.reset(seed=1)
    before = env.vessel_states
    _blow_up(env.simulation)
    with pytest.raises(SimulationError, match=r"diverged.*asv_"):
        env.step({a: np.ones(2) for a in env.agents})
    np.testing.assert_array_equal(env.vessel_states[0], before[0])
    assert env.cycle == 0


@pytest.mark.parametrize("mode", ["raise", "truncate"])
def test_a_non_finite_cost_raises_whatever_the_mode_and_changes_nothing(mode: str) -> None:
    env = parallel_env(on_numerical_failure=mode, **SMALL)
    env.reset(seed=0)
    env.simulation.density[0, :] = np.nan  # a broken density: H is NaN from a sound vessel state
    before, time = env.vessel_states, env.time
    with pytest.raises(SimulationError, match=r"non-finite reward.*'asv_0'.*H = nan"):
        env.step(actions())
    np.testing.assert_array_equal(env.vessel_states[0], before[0])
    assert env.time == time and env.cycle == 0


def test_an_episode_that_cannot_start_finite_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    draw = core_module.draw_episodes

    def massless(model: Any, rngs: list[np.random.Generator]) -> list[Any]:
        return [
            dataclasses.replace(s, density_grid=0.0 * s.density_grid, cost_reference=0.0, density_peak=0.0)
            for s in draw(model, rngs)
        ]

    env = parallel_env(**SMALL)
    monkeypatch.setattr(core_module, "draw_episodes", massless)
    with pytest.raises(SimulationError, match="H_ref = 0.0.*no mass"):
        env.reset(seed=0)
    with pytest.raises(RuntimeError, match=r"reset\(\) before state\(\)"):
        env.state()
    assert env.agents == []


def test_the_torch_wrapper_refuses_an_int_mask_and_takes_a_bool_one() -> None:
    torch = pytest.importorskip("torch")
    from flowcov_env.torch_env import TorchBatchedEnv

    env = TorchBatchedEnv(2, **SMALL)
    env.reset(seed=0)
    env.step(torch.zeros(2, N_SMALL, 2))
    for ambiguous in (torch.tensor([1, 0]), torch.tensor([0, 1], dtype=torch.int32), [1, 0]):
        with pytest.raises(ValueError, match="ambiguous for B = 2.*bool mask"):
            env.reset_at(ambiguous)
    assert env.env.cycle.tolist() == [1, 1]  # refused: nothing was reset
    assert env.reset_at(torch.tensor([True, False])).shape == (1, N_SMALL, env.observation_dim)
    assert env.env.cycle.tolist() == [0, 1]
    assert env.reset_at(range(2)).shape[0] == 2 and env.reset_at(torch.tensor([1])).shape[0] == 1
