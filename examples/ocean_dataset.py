"""A small, realistic ocean-current dataset and the :class:`~flowcov_env.gridded.GriddedCurrent` it loads as.

Writes a CMEMS-style NetCDF file (``uo``/``vo`` in m s-1 on ``time × depth × latitude × longitude``, land as
NaN, and a ``mask`` variable, 1 = sea) of a 30 × 30 km coastal box off a headland in Brittany, on a 1/100°
grid, every hour for 24 h. The stream is a rectilinear semidiurnal (M2, 12.42 h) tide plus a weak residual
drift, running along a straight north–south coast and round a semicircular headland: the potential flow past
a cylinder of radius a centred on the coastline, u − iv = −iU(t)(1 + a²/z²) with z = (x − x_c) + iy the
complex position from the headland's centre, which doubles the stream at the headland's tip (a tidal race).
Then it loads the file and prints the region, the land fraction and the peak speed.

With ``--episode`` it also runs an episode on the file: the ``dataset`` preset (8 × 10 m ASVs, the travel-time
partition at U = 3 m/s, land from the data) built by ``parallel_env(scenario="dataset", current={"kind":
"gridded", "path": ...})`` on a coarser grid and a shorter episode than the preset's (``--grid-cells``,
``--max-cycles``), driven by a baseline (``--policy``: the paper's controller ``adaptive`` by default, or
``drift``, ...), and prints H/H_CVT at the end (H_CVT: the best centroidal configuration of the true density
at the final time, by Lloyd's iteration from a few random starts and the fleet's final positions).

Run from the repository root (needs the ``ocean`` extra, ``pip install -e ".[ocean]"``)::

    python -m examples.ocean_dataset coast.nc
    python -m examples.ocean_dataset coast.nc --episode    # about half a minute
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from flowcov_env.gridded import EARTH_RADIUS, GriddedCurrent, project_lonlat

#: The box's centre (λ, φ), degrees: offshore of a headland near the Raz de Sein.
CENTRE = (-4.80, 48.05)
#: Grid spacing, degrees (1/100°), and the half-widths of the box, degrees (a little more than 15 km).
RESOLUTION = 0.01
HALF_SPAN = (0.21, 0.14)
#: The region the current is loaded for, m about ``CENTRE``: 30 × 30 km.
REGION = (-15_000.0, 15_000.0, -15_000.0, 15_000.0)
#: Hourly samples over 24 h.
HOURS = 24
START = np.datetime64("2024-06-01T00:00", "ns")
#: The coast: land east of x = COAST_X m, and a semicircular headland of radius HEADLAND_RADIUS m on it at y = 0.
COAST_X = 9_000.0
HEADLAND_RADIUS = 4_000.0
#: The tidal stream far from the headland: residual + amplitude·cos(2πt/period + phase), m/s along +y.
RESIDUAL = 0.05
TIDAL_AMPLITUDE = 0.9
M2_PERIOD = 12.42 * 3600.0
TIDAL_PHASE = 0.3


def stream(x: np.ndarray, y: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) m/s of the tide past the headland at (x, y) m and t s (the sea only: land is not masked here)."""
    speed = RESIDUAL + TIDAL_AMPLITUDE * np.cos(2.0 * math.pi * t / M2_PERIOD + TIDAL_PHASE)
    z = (x - COAST_X) + 1j * y
    with np.errstate(divide="ignore", invalid="ignore"):
        derivative = -1j * speed * (1.0 + HEADLAND_RADIUS**2 / z**2)  # dW/dz = u − iv
    return derivative.real, -derivative.imag


def write_dataset(path: str | Path) -> Path:
    """Write the dataset to ``path`` (NetCDF) and return the path."""
    import xarray as xr

    lon = CENTRE[0] + RESOLUTION * np.arange(-round(HALF_SPAN[0] / RESOLUTION), round(HALF_SPAN[0] / RESOLUTION) + 1)
    lat = CENTRE[1] + RESOLUTION * np.arange(-round(HALF_SPAN[1] / RESOLUTION), round(HALF_SPAN[1] / RESOLUTION) + 1)
    x, _ = project_lonlat(lon, CENTRE[1], CENTRE)
    _, y = project_lonlat(CENTRE[0], lat, CENTRE)
    xx, yy = np.meshgrid(x, y)
    land = (xx >= COAST_X) | (np.hypot(xx - COAST_X, yy) < HEADLAND_RADIUS)
    times = START + np.arange(HOURS + 1) * np.timedelta64(3600, "s")
    t = ((times - START) / np.timedelta64(1, "s"))[:, None, None]
    u, v = stream(xx[None], yy[None], t)
    u = np.where(land, np.nan, u)[:, None].astype(np.float32)  # one depth level, the surface
    v = np.where(land, np.nan, v)[:, None].astype(np.float32)
    dims = ("time", "depth", "latitude", "longitude")
    velocity = {"units": "m s-1", "valid_min": -5.0, "valid_max": 5.0}
    dataset = xr.Dataset(
        {
            "uo": (
                dims,
                u,
                velocity | {"standard_name": "eastward_sea_water_velocity", "long_name": "Eastward velocity"},
            ),
            "vo": (
                dims,
                v,
                velocity | {"standard_name": "northward_sea_water_velocity", "long_name": "Northward velocity"},
            ),
            "mask": (
                ("latitude", "longitude"),
                (~land).astype(np.int8),
                {"long_name": "Land-sea mask", "flag_values": np.array([0, 1], np.int8), "flag_meanings": "land sea"},
            ),
        },
        coords={
            "time": ("time", times, {"standard_name": "time"}),
            "depth": ("depth", [0.494], {"units": "m", "positive": "down", "standard_name": "depth"}),
            "latitude": ("latitude", lat, {"units": "degrees_north", "standard_name": "latitude"}),
            "longitude": ("longitude", lon, {"units": "degrees_east", "standard_name": "longitude"}),
        },
        attrs={
            "title": "Synthetic M2 tidal stream round a headland (flowcov_env example)",
            "Conventions": "CF-1.8",
        },
    )
    encoding = {name: {"_FillValue": np.float32(np.nan), "zlib": True} for name in ("uo", "vo")}
    encoding["time"] = {"units": "hours since 1950-01-01 00:00:00"}
    path = Path(path)
    dataset.to_netcdf(path, encoding=encoding)
    return path


def build_current(path: str | Path) -> GriddedCurrent:
    """The current of the dataset at ``path`` over the 30 × 30 km region about its centre, t = 0 at its first time."""
    return GriddedCurrent.from_path(path, region=REGION)


def run_episode(
    path: str | Path, policy: str = "adaptive", seed: int = 0, grid_cells: int = 32, max_cycles: int = 600
) -> dict[str, Any]:
    """One seeded episode of the ``dataset`` preset on the file at ``path`` with the baseline ``policy``.

    Returns the final time (s), H at the start and the end, H_CVT at the end, their ratio, the land
    fraction of the grid, the number of coast contacts and the wall time (s).
    """
    from baselines.episodes import POLICY_FACTORIES
    from baselines.lloyd import best_cvt
    from flowcov_env import parallel_env

    started = time.perf_counter()
    env = parallel_env(
        scenario="dataset",
        current={"kind": "gridded", "path": str(path), "region": REGION},
        grid_cells=grid_cells,
        max_cycles=max_cycles,
    )
    controller = POLICY_FACTORIES[policy](env)
    observations, infos = env.reset(seed=seed)
    controller.reset(seed)
    first_cost = infos[env.possible_agents[0]]["coverage_cost"]
    contacts = 0
    while env.agents:
        observations, _, _, _, infos = env.step(controller.act(observations))
        contacts += sum(bool(info["on_land"]) for info in infos.values())
    final = infos[env.possible_agents[0]]
    config = env.config
    positions = env.vessel_states[0][:, :2]
    reference = best_cvt(  # the static optimum at the final time, the fleet's end among the starts
        env.density_grid,
        env.grid,
        config.n_vessels,
        config.metric,
        config.current,
        np.zeros((0,)),
        env.time,
        restarts=4,
        iterations=40,
        seed=seed,
        initial=positions[None],
        speed_bound=config.current.max_speed(2.0 * config.episode_duration),
    )
    return {
        "time": env.time,
        "first_cost": first_cost,
        "cost": final["coverage_cost"],
        "cvt_cost": reference.cost,
        "ratio": final["coverage_cost"] / reference.cost,
        "land_fraction": float(env.simulation.model.land.mean()),
        "contacts": contacts,
        "wall_time": time.perf_counter() - started,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", type=Path, help="where to write the NetCDF file")
    parser.add_argument("--episode", action="store_true", help="also run an episode of the dataset preset on it")
    parser.add_argument("--policy", default="adaptive", help="the baseline to run (baselines.episodes)")
    parser.add_argument("--seed", type=int, default=0, help="the episode's seed")
    parser.add_argument("--grid-cells", type=int, default=32, help="grid points per side (the preset's: 64)")
    parser.add_argument("--max-cycles", type=int, default=600, help="decisions of 1 s (the preset's: 3600)")
    arguments = parser.parse_args(argv)
    if arguments.episode:
        from baselines.episodes import POLICY_FACTORIES

        if arguments.policy not in POLICY_FACTORIES:
            parser.error(f"unknown --policy {arguments.policy!r}; known: {sorted(POLICY_FACTORIES)}")
    path = write_dataset(arguments.path)
    current = build_current(path)
    x_min, x_max, y_min, y_max = current.region
    lon0, lat0 = current.origin or (math.nan, math.nan)
    metres_per_degree = EARTH_RADIUS * math.pi / 180.0
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB); loaded {current!r}")
    print(
        f"region: x [{x_min:.0f}, {x_max:.0f}] m, y [{y_min:.0f}, {y_max:.0f}] m about ({lon0:.3f}°, {lat0:.3f}°): "
        f"longitude [{lon0 + x_min / (metres_per_degree * math.cos(math.radians(lat0))):.3f}, "
        f"{lon0 + x_max / (metres_per_degree * math.cos(math.radians(lat0))):.3f}]°, latitude "
        f"[{lat0 + y_min / metres_per_degree:.3f}, {lat0 + y_max / metres_per_degree:.3f}]°"
    )
    print(
        f"nodes: {current.x.size} × {current.y.size}, {current.times.size} times over {current.end_time / 3600:.0f} h"
    )
    print(f"land fraction: {current.land_fraction():.3f}")
    print(f"max speed over 24 h: {current.max_speed(HOURS * 3600.0):.3f} m/s")
    if arguments.episode:
        result = run_episode(path, arguments.policy, arguments.seed, arguments.grid_cells, arguments.max_cycles)
        print(
            f"episode ({arguments.policy}, seed {arguments.seed}, {arguments.grid_cells}² grid, land "
            f"{result['land_fraction']:.3f} of it): {result['time']:.0f} s, H {result['first_cost']:.4g} → "
            f"{result['cost']:.4g}, {result['contacts']} coast contacts, {result['wall_time']:.1f} s of wall time"
        )
        print(f"final H/H_CVT = {result['ratio']:.3f} (H_CVT = {result['cvt_cost']:.4g})")


if __name__ == "__main__":
    main()
