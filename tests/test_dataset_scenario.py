"""The ``dataset`` preset: a gridded current read from a NetCDF file by an override, with the data's land.

The data are synthetic, written to a temporary folder: a double gyre over a 1/100° box (about 16 km × 20 km) with
an island (NaN inside a disc of 2.5 km) and an hourly time axis, in CMEMS names (``uo``/``vo`` in m s-1 on
time × latitude × longitude).
"""

from __future__ import annotations

import functools
import math
import types
from pathlib import Path

import numpy as np
import pettingzoo
import pytest

xr = pytest.importorskip("xarray")
pytest.importorskip("netCDF4")

from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test  # noqa: E402

import flowcov_env  # noqa: E402
from flowcov_env import BatchedFlowCoverageEnv, make_scenario, parallel_env  # noqa: E402
from flowcov_env.core import StepModel  # noqa: E402
from flowcov_env.gridded import GriddedCurrent, GriddedDataError, project_lonlat  # noqa: E402
from flowcov_env.scenarios import DATA_SCENARIOS, SCENARIOS  # noqa: E402
from flowcov_env.vessel import ASV_10M  # noqa: E402

LON = np.round(np.arange(-4.90, -4.70 + 1e-9, 0.01), 10)  # 21 nodes
LAT = np.round(np.arange(48.00, 48.18 + 1e-9, 0.01), 10)  # 19 nodes
ORIGIN = (-4.80, 48.09)  # the data's centre, the default projection origin
HOURS = 3
TIMES = np.datetime64("2024-06-01T00:00", "ns") + np.arange(HOURS + 1) * np.timedelta64(1, "h")
ISLAND_LONLAT = (-4.83, 48.11)
ISLAND_RADIUS = 2_500.0  # m
FAST = {"grid_cells": 16, "max_cycles": 40}


def _gyre(x: np.ndarray, y: np.ndarray, t: np.ndarray, box: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The time-periodic double gyre on ``box`` (m), peak about 0.5 m/s, period 10 h: (u, v) m/s."""
    x0, x1, y0, y1 = box
    lx, ly = x1 - x0, y1 - y0
    amplitude, epsilon, omega = 0.12 * ly / math.pi, 0.25, 2.0 * math.pi / (10 * 3600.0)
    xi, eta = 2.0 * (x - x0) / lx, (y - y0) / ly
    a = epsilon * np.sin(omega * t)
    f = a * xi**2 + (1.0 - 2.0 * a) * xi
    u = -math.pi * amplitude / ly * np.sin(math.pi * f) * np.cos(math.pi * eta)
    v = 2.0 * math.pi * amplitude / lx * np.cos(math.pi * f) * np.sin(math.pi * eta) * (2.0 * a * xi + 1.0 - 2.0 * a)
    return u, v


def write_gyre(path: Path, times: np.ndarray | None = TIMES) -> Path:
    """The double gyre with its island as a CMEMS-style NetCDF file at ``path`` (``times=None``: steady, no
    time axis).
    """
    x, _ = project_lonlat(LON, ORIGIN[1], ORIGIN)
    _, y = project_lonlat(ORIGIN[0], LAT, ORIGIN)
    xx, yy = np.meshgrid(x, y)
    island_x, island_y = project_lonlat(ISLAND_LONLAT[0], ISLAND_LONLAT[1], ORIGIN)
    land = np.hypot(xx - island_x, yy - island_y) < ISLAND_RADIUS
    seconds = np.zeros(1) if times is None else (times - times[0]) / np.timedelta64(1, "s")
    u, v = _gyre(xx[None], yy[None], seconds[:, None, None], (x[0], x[-1], y[0], y[-1]))
    u, v = np.where(land, np.nan, u), np.where(land, np.nan, v)
    dims: tuple[str, ...] = ("time", "latitude", "longitude")
    coords = {
        "latitude": ("latitude", LAT, {"units": "degrees_north", "standard_name": "latitude"}),
        "longitude": ("longitude", LON, {"units": "degrees_east", "standard_name": "longitude"}),
    }
    if times is None:
        dims, u, v = dims[1:], u[0], v[0]
    else:
        coords["time"] = ("time", times, {"standard_name": "time"})
    attrs = {"units": "m s-1"}
    dataset = xr.Dataset(
        {
            "uo": (dims, u, attrs | {"standard_name": "eastward_sea_water_velocity"}),
            "vo": (dims, v, attrs | {"standard_name": "northward_sea_water_velocity"}),
        },
        coords=coords,
    )
    dataset.to_netcdf(path)
    return path


@pytest.fixture(scope="module")
def data_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_gyre(tmp_path_factory.mktemp("dataset") / "gyre.nc")


@pytest.fixture(scope="module")
def data(data_path: Path) -> dict[str, str]:
    """The override that reads the file."""
    return {"kind": "gridded", "path": str(data_path)}


def _positions_of_an_episode(env, seed: int):
    """Every vessel position (n, 2) m of a random-action episode of ``env``, the start included."""
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    yield np.stack([infos[a]["position"] for a in env.possible_agents])
    while env.agents:
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        yield np.stack([infos[a]["position"] for a in env.possible_agents])


# ---------------------------------------------------------------------------------------------------- the preset


def test_the_preset_and_its_registration(data: dict[str, str], data_path: Path) -> None:
    config = make_scenario("dataset", current=data)
    current = config.current
    assert isinstance(current, GriddedCurrent) and current.source.startswith(str(data_path))
    assert config.name == "dataset" and config.vessel == ASV_10M and config.n_vessels == 8
    assert config.metric.kind == "reach" and config.metric.speed == 3.0 <= config.vessel.max_surge_speed
    assert config.control_period == 1.0 and config.max_cycles == 3600 and config.grid_cells == 64
    assert config.region == current.region == current.extent  # Q: the data's whole extent
    width, height = config.region[1] - config.region[0], config.region[3] - config.region[2]
    assert 14_000 < width < 16_000 and 19_000 < height < 21_000  # km scale
    assert current.max_speed(config.episode_duration) < config.metric.speed
    assert "dataset" in DATA_SCENARIOS and "dataset" not in SCENARIOS  # SCENARIOS need no data
    env = pettingzoo.make("parallel", "flowcov/Dataset-v0", current=data, grid_cells=16)
    assert env.config.name == "dataset" and isinstance(env.config.current, GriddedCurrent)


def test_a_mapping_without_kind_an_instance_and_a_path_object(data_path: Path) -> None:
    by_kind = make_scenario("dataset", current={"kind": "gridded", "path": str(data_path)})
    by_path = make_scenario("dataset", current={"path": data_path})  # the preset's current is gridded data
    current = GriddedCurrent.from_path(data_path)
    by_instance = make_scenario("dataset", current=current)
    assert by_kind.region == by_path.region == by_instance.region == current.region
    assert np.array_equal(by_kind.current.u, by_instance.current.u)


def test_region_given_cropped_and_the_options(data_path: Path) -> None:
    path = str(data_path)
    inner = (-4000.0, 4000.0, -5000.0, 5000.0)
    assert make_scenario("dataset", current={"path": path}, region=inner).region == inner  # Q within the data
    cropped = make_scenario("dataset", current={"path": path, "region": inner})
    assert cropped.region == inner == cropped.current.region  # the data read for a region: Q defaults to it
    assert cropped.current.x.size < LON.size
    lonlat = make_scenario("dataset", current={"path": path, "region_lonlat": (-4.85, -4.75, 48.05, 48.13)})
    assert lonlat.current.origin == pytest.approx((-4.80, 48.09))
    late = make_scenario("dataset", current={"path": path, "start": 3600.0}, max_cycles=600)
    assert late.current.start_label.startswith("2024-06-01T01:00")
    dated = make_scenario("dataset", current={"path": path, "start": "2024-06-01T02:00"}, max_cycles=600)
    assert dated.current.start_label == late.current.start_label.replace("01:00", "02:00")
    steady = make_scenario("dataset", current={"path": path, "variables": ("uo", "vo"), "mask": False})
    assert isinstance(steady.current, GriddedCurrent)


def test_other_presets_take_gridded_data_too(data: dict[str, str]) -> None:
    config = make_scenario("vortex", current=data)  # CyberShip II in km of sea: valid, if slow to cover
    assert isinstance(config.current, GriddedCurrent) and config.region == config.current.region
    assert config.metric.kind == "reach"
    patched = config.replace(current={"path": data["path"], "start": 600.0})  # a gridded current is read again
    assert patched.current.start_label.startswith("2024-06-01T00:10")


# ---------------------------------------------------------------------------------------------------- PettingZoo


def test_parallel_api(data: dict[str, str]) -> None:
    parallel_api_test(parallel_env(scenario="dataset", current=data, **FAST), num_cycles=50)


def test_parallel_seed(data: dict[str, str]) -> None:
    parallel_seed_test(functools.partial(parallel_env, scenario="dataset", current=data, **FAST), num_cycles=30)


def test_max_cycles(data: dict[str, str]) -> None:
    module = types.SimpleNamespace(
        parallel_env=functools.partial(flowcov_env.parallel_env, scenario="dataset", current=data, grid_cells=16),
        env=functools.partial(flowcov_env.env, scenario="dataset", current=data, grid_cells=16),
    )
    max_cycles_test(module)


def test_same_seed_same_observations(data: dict[str, str]) -> None:
    runs = []
    for _ in range(2):
        env = parallel_env(scenario="dataset", current=data, grid_cells=16, max_cycles=12)
        observations, _ = env.reset(seed=5)
        rows = [np.stack([observations[a] for a in env.possible_agents])]
        rng = np.random.default_rng(0)
        while env.agents:
            observations, rewards, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
            rows.append(np.stack([observations[a] for a in env.possible_agents]))
            assert all(np.isfinite(r) for r in rewards.values())
        runs.append(np.stack(rows))
    assert np.all(np.isfinite(runs[0])) and np.array_equal(runs[0], runs[1])
    other = parallel_env(scenario="dataset", current=data, grid_cells=16, max_cycles=12)
    assert not np.array_equal(other.reset(seed=6)[0]["asv_0"], runs[0][0, 0])


def test_batched_steps(data: dict[str, str]) -> None:
    envs = BatchedFlowCoverageEnv(num_envs=2, scenario="dataset", current=data, grid_cells=16, max_cycles=5)
    envs.reset(seed=0)
    actions = np.random.default_rng(1).uniform(-1, 1, (2, envs.n_agents, 2))
    for _ in range(3):
        out = envs.step(actions)
        assert np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))


def test_steady_data(tmp_path: Path) -> None:
    path = write_gyre(tmp_path / "steady.nc", times=None)
    env = parallel_env(scenario="dataset", current={"path": str(path)}, grid_cells=16, max_cycles=5)
    assert env.config.current.is_steady and env.config.current.end_time == math.inf
    env.reset(seed=0)
    _, rewards, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert all(np.isfinite(r) for r in rewards.values())


# ---------------------------------------------------------------------------------------------------- land


def test_the_land_of_the_data_reaches_the_env(data: dict[str, str]) -> None:
    model = StepModel(make_scenario("dataset", current=data, grid_cells=32))
    current = model.config.current
    assert model.land is not None and np.array_equal(model.land, current.land(model.grid_points))
    area = model.land.sum() * model.grid.cell_area
    spacing = (model.config.region[1] - model.config.region[0]) / 32
    assert abs(area - math.pi * ISLAND_RADIUS**2) <= 2 * math.pi * ISLAND_RADIUS * spacing  # the island's disc


def test_zero_density_on_land_starts_at_sea_and_unreached(data: dict[str, str]) -> None:
    env = parallel_env(scenario="dataset", current=data, **FAST)
    land, current = env.simulation.model.land, env.config.current
    for seed in range(6):
        env.reset(seed=seed)
        assert land.any() and np.all(env.simulation.density[:, land] == 0.0)
        assert env.simulation.density[:, ~land].sum() > 0
        assert not current.land(env.simulation.eta[..., :2]).any()
        stats = env.simulation.stats
        assert np.all(stats.labels[:, land] == -1) and np.all(stats.labels[:, ~land] >= 0)


def test_no_vessel_on_land(data: dict[str, str]) -> None:
    env = parallel_env(scenario="dataset", current=data, grid_cells=16, max_cycles=20)
    current = env.config.current
    for positions in _positions_of_an_episode(env, seed=3):
        assert not current.land(positions).any()


# ---------------------------------------------------------------------------------------------------- refusals


def test_no_path_is_refused_naming_current_path(data_path: Path) -> None:
    for overrides in ({}, {"current": {"kind": "gridded"}}, {"current": {"region": (0.0, 1.0, 0.0, 1.0)}}):
        with pytest.raises(ValueError, match=r"scenario 'dataset': current\.path is required"):
            make_scenario("dataset", **overrides)
    with pytest.raises(ValueError, match=r"current\.path is required"):
        make_scenario("default", current={"kind": "gridded"}, metric={"kind": "reach"})
    with pytest.raises(ValueError, match=r"current\.path is required"):
        pettingzoo.make("parallel", "flowcov/Dataset-v0")


def test_a_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"scenario 'dataset': current\.path: no file .*nowhere\.nc"):
        make_scenario("dataset", current={"path": str(tmp_path / "nowhere.nc")})


def test_a_region_outside_the_data_is_refused(data_path: Path) -> None:
    path = str(data_path)
    with pytest.raises(ValueError, match=r"scenario 'dataset': region must be within the current's data"):
        make_scenario("dataset", current={"path": path}, region=(0.0, 50_000.0, 0.0, 5_000.0))
    with pytest.raises(GriddedDataError, match=r"scenario 'dataset': current: .*region's x \(longitude\)") as info:
        make_scenario("dataset", current={"path": path, "region": (0.0, 50_000.0, 0.0, 5_000.0)})
    assert info.value.coordinate == "longitude"
    with pytest.raises(GriddedDataError, match=r"region's latitude"):
        make_scenario("dataset", current={"path": path, "region_lonlat": (-4.85, -4.75, 47.0, 48.1)})


def test_unknown_keys_and_wrong_types_are_refused(data_path: Path) -> None:
    path = str(data_path)
    with pytest.raises(ValueError, match=r"unknown key current\.regoin \(did you mean 'region'\?\)"):
        make_scenario("dataset", current={"path": path, "regoin": (0.0, 1.0, 0.0, 1.0)})
    with pytest.raises(ValueError, match=r"unknown key current\.duration"):  # the scenario's episode is checked
        make_scenario("dataset", current={"path": path, "duration": 60.0})
    with pytest.raises(TypeError, match=r"scenario 'dataset': current\.path: .*must be a string"):
        make_scenario("dataset", current={"path": 3})
    with pytest.raises(TypeError, match=r"scenario 'dataset': current\.depth"):
        make_scenario("dataset", current={"path": path, "depth": "surface"})
    with pytest.raises(ValueError, match=r"scenario 'dataset': current\.region\[1\]"):
        make_scenario("dataset", current={"path": path, "region": (0.0, math.nan, 0.0, 1.0)})
    with pytest.raises(TypeError, match=r"scenario 'dataset': current\.start"):
        make_scenario("dataset", current={"path": path, "start": True})
    with pytest.raises(TypeError, match=r"scenario 'dataset': current\.mask"):
        make_scenario("dataset", current={"path": path, "mask": True})
    with pytest.raises(ValueError, match=r"current\.region_lonlat: .*not both"):
        make_scenario("dataset", current={"path": path, "region": (0.0, 1.0, 0.0, 1.0), "region_lonlat": (0, 1, 0, 1)})
    with pytest.raises(ValueError, match=r"scenario 'dataset': current\.kind must be 'gridded'"):
        make_scenario("dataset", current={"kind": "vortex"})
    with pytest.raises(TypeError, match=r"scenario 'dataset': current must be a GriddedCurrent"):
        make_scenario("dataset", current=make_scenario("vortex").current)
    with pytest.raises(ValueError, match=r"unknown current kind 'grided' \(did you mean 'gridded'\?\)"):
        make_scenario("default", current={"kind": "grided"})
    with pytest.raises(GriddedDataError, match=r"scenario 'dataset': current: .*no variable 'u'"):
        make_scenario("dataset", current={"path": path, "variables": ("u", "v")})


def test_an_episode_past_the_data_is_refused(data_path: Path) -> None:
    with pytest.raises(GriddedDataError, match=r"scenario 'dataset': current: time: an episode of 14400 s") as info:
        make_scenario("dataset", current={"path": str(data_path)}, max_cycles=4 * 3600)
    assert info.value.coordinate == "time"
    with pytest.raises(GriddedDataError, match=r"ends at t = 7200 s"):  # started an hour late
        make_scenario("dataset", current={"path": str(data_path), "start": 3600.0}, max_cycles=3 * 3600)


def test_the_example_runs_an_episode(tmp_path: Path) -> None:
    from examples.ocean_dataset import run_episode, write_dataset

    result = run_episode(write_dataset(tmp_path / "coast.nc"), policy="drift", grid_cells=16, max_cycles=5)
    assert result["time"] == 5.0 and 0.05 < result["land_fraction"] < 0.6
    assert np.isfinite(result["ratio"]) and result["ratio"] > 1.0  # 5 s of drift from random starts: not centroidal
