"""GriddedCurrent: gridded current data through xarray, with land (flowcov_env/gridded.py).

Every dataset is synthetic, written to ``tmp_path``: a double gyre sampled on a 1/100° grid off Marseille,
with an island (a NaN disc) and an hourly time axis, in each naming convention the loader recognises.
"""

from __future__ import annotations

import math
import pickle
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

xr = pytest.importorskip("xarray")
pytest.importorskip("netCDF4")

from flowcov_env.currents import CurrentField, SpatialCurrentField  # noqa: E402
from flowcov_env.gridded import EARTH_RADIUS, GriddedCurrent, GriddedDataError, project_lonlat  # noqa: E402

R = 6_371_000.0
LON = np.round(np.arange(5.20, 5.40 + 1e-9, 0.01), 10)  # 21 nodes
LAT = np.round(np.arange(43.10, 43.30 + 1e-9, 0.01), 10)  # 21 nodes
LON0, LAT0 = 5.30, 43.20  # the data's centre: the default projection origin
HOURS = 6
TIMES = np.datetime64("2024-03-01T00:00", "ns") + np.arange(HOURS + 1) * np.timedelta64(1, "h")
ISLAND_LONLAT = (5.33, 43.22)
ISLAND_RADIUS = 2_500.0  # m
STATE = np.zeros((0,))


def local_metres(lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The test's own equirectangular projection about (LON0, LAT0): x = R cos φ₀ Δλ, y = R Δφ."""
    x = R * math.cos(math.radians(LAT0)) * np.radians(np.asarray(lon) - LON0)
    y = R * np.radians(np.asarray(lat) - LAT0)
    return x, y


X_NODES, Y_NODES = local_metres(LON, LAT)
BOX = (X_NODES[0], X_NODES[-1], Y_NODES[0], Y_NODES[-1])
ISLAND = local_metres(np.array(ISLAND_LONLAT[0]), np.array(ISLAND_LONLAT[1]))


def gyre(x: np.ndarray, y: np.ndarray, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The time-periodic double gyre (Shadden et al. 2005) on the box, m/s.

    ψ = A sin(π f(ξ, t)) sin(π η), f = ε sin(ωt) ξ² + (1 − 2ε sin(ωt)) ξ, with ξ = 2(x − x₀)/Lx ∈ [0, 2] and
    η = (y − y₀)/Ly ∈ [0, 1]; u = −∂ψ/∂y = −(πA/Ly) sin(πf) cos(πη), v = ∂ψ/∂x = (2πA/Lx) cos(πf) sin(πη) ∂f/∂ξ.
    """
    x0, x1, y0, y1 = BOX
    lx, ly = x1 - x0, y1 - y0
    amplitude, epsilon, omega = 0.4 * ly / math.pi, 0.25, 2.0 * math.pi / (10 * 3600.0)
    xi, eta = 2.0 * (x - x0) / lx, (y - y0) / ly
    a = epsilon * np.sin(omega * np.asarray(t))
    f = a * xi**2 + (1.0 - 2.0 * a) * xi
    dfdxi = 2.0 * a * xi + 1.0 - 2.0 * a
    u = -math.pi * amplitude / ly * np.sin(math.pi * f) * np.cos(math.pi * eta)
    v = 2.0 * math.pi * amplitude / lx * np.cos(math.pi * f) * np.sin(math.pi * eta) * dfdxi
    return u, v


def island(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.hypot(x - ISLAND[0], y - ISLAND[1]) < ISLAND_RADIUS


def seconds(times: np.ndarray = TIMES) -> np.ndarray:
    return (times - TIMES[0]) / np.timedelta64(1, "s")


def sampled_fields(depths: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """u, v (time, [depth,] lat, lon) of the gyre at the nodes, NaN on the island; level k scaled by 1/(1 + k)."""
    xx, yy = np.meshgrid(X_NODES, Y_NODES)
    u, v = gyre(xx[None], yy[None], seconds()[:, None, None])
    land = island(xx, yy)
    u, v = np.where(land, np.nan, u), np.where(land, np.nan, v)
    if depths == 1:
        return u, v
    scale = 1.0 / (1.0 + np.arange(depths))[None, :, None, None]
    return u[:, None] * scale, v[:, None] * scale


def dataset(convention: str) -> xr.Dataset:
    """The gyre in one naming convention (values of the surface level are those of :func:`gyre`)."""
    lon_attrs = {"units": "degrees_east", "standard_name": "longitude"}
    lat_attrs = {"units": "degrees_north", "standard_name": "latitude"}
    if convention == "cmems":
        u, v = sampled_fields(depths=2)
        dims = ("time", "depth", "latitude", "longitude")
        attrs = {"units": "m s-1"}
        return xr.Dataset(
            {
                "uo": (dims, u, attrs | {"standard_name": "eastward_sea_water_velocity"}),
                "vo": (dims, v, attrs | {"standard_name": "northward_sea_water_velocity"}),
            },
            coords={
                "time": TIMES,
                "depth": ("depth", [0.494, 10.0], {"units": "m", "positive": "down"}),
                "latitude": ("latitude", LAT, lat_attrs),
                "longitude": ("longitude", LON, lon_attrs),
            },
        )
    if convention == "hycom":  # latitude from north to south, times in hours since 2000
        u, v = sampled_fields(depths=2)
        dims = ("time", "depth", "lat", "lon")
        ds = xr.Dataset(
            {
                "water_u": (dims, u[:, :, ::-1], {"units": "m/s"}),
                "water_v": (dims, v[:, :, ::-1], {"units": "m/s"}),
            },
            coords={"time": TIMES, "depth": [0.0, 10.0], "lat": LAT[::-1], "lon": LON},
        )
        ds.time.encoding["units"] = "hours since 2000-01-01 00:00:00"
        return ds
    if convention == "roms":  # u/v, an "ocean_time" axis of plain seconds
        u, v = sampled_fields()
        dims = ("ocean_time", "lat", "lon")
        return xr.Dataset(
            {"u": (dims, u, {"units": "meter second-1"}), "v": (dims, v, {"units": "meter second-1"})},
            coords={
                "ocean_time": ("ocean_time", 1.0e6 + seconds(), {"units": "s"}),
                "lat": ("lat", LAT, lat_attrs),
                "lon": ("lon", LON, lon_attrs),
            },
        )
    if convention == "standard_name":  # names the loader does not know: standard names and units only
        u, v = sampled_fields()
        dims = ("t", "gridY", "gridX")
        return xr.Dataset(
            {
                "east": (dims, u, {"units": "m.s-1", "standard_name": "eastward_sea_water_velocity"}),
                "north": (dims, v, {"units": "m.s-1", "standard_name": "northward_sea_water_velocity"}),
            },
            coords={
                "t": TIMES,
                "gridY": ("gridY", LAT, {"units": "degrees_north"}),
                "gridX": ("gridX", LON, {"units": "degrees_east"}),
            },
        )
    if convention == "metres":  # x/y in metres (shifted so that the box starts at 0), velocities in cm/s
        u, v = sampled_fields()
        dims = ("time", "y", "x")
        return xr.Dataset(
            {"u": (dims, 100.0 * u, {"units": "cm/s"}), "v": (dims, 100.0 * v, {"units": "cm s-1"})},
            coords={
                "time": TIMES,
                "y": ("y", Y_NODES - Y_NODES[0], {"units": "m"}),
                "x": ("x", (X_NODES - X_NODES[0]) / 1000.0, {"units": "km"}),
            },
        )
    raise AssertionError(convention)


CONVENTIONS = ["cmems", "hycom", "roms", "standard_name", "metres"]


def write(ds: xr.Dataset, tmp_path: Path, name: str = "data.nc") -> Path:
    path = tmp_path / name
    ds.to_netcdf(path, engine="netcdf4")
    return path


def frame_shift(current: GriddedCurrent) -> np.ndarray:
    """The test frame's (x, y) minus the current's: (0, 0) for lon/lat data, the box's corner for metres."""
    return np.zeros(2) if current.origin is not None else np.array([X_NODES[0], Y_NODES[0]])


@pytest.fixture(scope="module", params=CONVENTIONS)
def loaded(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> GriddedCurrent:
    path = write(dataset(request.param), tmp_path_factory.mktemp(request.param))
    return GriddedCurrent.from_path(path)


def test_a_spatial_current() -> None:
    current = GriddedCurrent.from_dataset(dataset("cmems"))
    assert isinstance(current, CurrentField)
    assert current.is_uniform is False and GriddedCurrent.is_uniform is False
    assert current.state_size == 0 and current.initial_state(np.random.default_rng(0), (3,)).shape == (3, 0)
    assert isinstance(current, SpatialCurrentField)
    with pytest.raises(NotImplementedError, match="velocity"):
        current.uniform_velocity(STATE, 0.0)
    with pytest.raises(NotImplementedError, match="displacement"):
        current.displacement(STATE, 0.0, np.ones(3))
    assert "uo, vo" in repr(current) and "21 × 21 nodes × 7 times" in repr(current)


def test_nodes_are_exact(loaded: GriddedCurrent) -> None:
    shift = frame_shift(loaded)
    np.testing.assert_allclose(loaded.x + shift[0], X_NODES, rtol=0, atol=1e-6)
    np.testing.assert_allclose(loaded.y + shift[1], Y_NODES, rtol=0, atol=1e-6)
    xx, yy = np.meshgrid(X_NODES, Y_NODES)
    points = np.stack([xx, yy], axis=-1).reshape(-1, 2)
    sea = ~island(points[:, 0], points[:, 1])
    for t in seconds():
        w = loaded.velocity(STATE, points - shift, t)
        u, v = gyre(points[:, 0], points[:, 1], t)
        np.testing.assert_allclose(w[sea], np.stack([u, v], axis=-1)[sea], rtol=1e-12, atol=1e-13)
        assert np.all(w[~sea] == 0.0)


def bilinear_bound(t: float, hx: float, hy: float) -> float:
    """(hx²/8)·max|∂²w/∂x²| + (hy²/8)·max|∂²w/∂y²| over the box (second differences on a fine grid, + 5 %)."""
    xs = np.linspace(BOX[0], BOX[1], 801)
    ys = np.linspace(BOX[2], BOX[3], 801)
    xx, yy = np.meshgrid(xs, ys)
    bound = 0.0
    for component in gyre(xx, yy, t):
        d2x = np.abs(np.diff(component, 2, axis=1)).max() / (xs[1] - xs[0]) ** 2
        d2y = np.abs(np.diff(component, 2, axis=0)).max() / (ys[1] - ys[0]) ** 2
        bound = max(bound, hx**2 / 8 * d2x + hy**2 / 8 * d2y)
    return 1.05 * bound


def sea_cell_points(count: int, seed: int) -> np.ndarray:
    """Random points in cells whose four corners are all sea (the test frame)."""
    rng = np.random.default_rng(seed)
    points = rng.uniform([BOX[0], BOX[2]], [BOX[1], BOX[3]], (4 * count, 2))
    far = np.hypot(points[:, 0] - ISLAND[0], points[:, 1] - ISLAND[1]) > ISLAND_RADIUS + 2_000.0
    return points[far][:count]


def test_bilinear_between_nodes(loaded: GriddedCurrent) -> None:
    shift = frame_shift(loaded)
    points = sea_cell_points(500, seed=1)
    hx, hy = X_NODES[1] - X_NODES[0], Y_NODES[1] - Y_NODES[0]
    for t in seconds()[[0, 3]]:
        w = loaded.velocity(STATE, points - shift, t)
        u, v = gyre(points[:, 0], points[:, 1], t)
        error = np.abs(w - np.stack([u, v], axis=-1)).max()
        assert 0.0 < error <= bilinear_bound(t, hx, hy)


def test_linear_in_time(loaded: GriddedCurrent) -> None:
    points = sea_cell_points(50, seed=2) - frame_shift(loaded)
    t = seconds()
    for k in range(HOURS):
        before, after = loaded.velocity(STATE, points, t[k]), loaded.velocity(STATE, points, t[k + 1])
        for fraction in (0.25, 0.5):
            between = loaded.velocity(STATE, points, t[k] + fraction * (t[k + 1] - t[k]))
            np.testing.assert_allclose(between, (1 - fraction) * before + fraction * after, rtol=1e-12, atol=1e-14)
    # before the start and after the last sample the current holds
    np.testing.assert_array_equal(loaded.velocity(STATE, points, t[-1] + 1e5), loaded.velocity(STATE, points, t[-1]))
    assert loaded.end_time == pytest.approx(HOURS * 3600.0)


def test_island_is_land(loaded: GriddedCurrent) -> None:
    shift = frame_shift(loaded)
    centre = np.array([ISLAND]) - shift
    assert loaded.land(centre).tolist() == [True]
    assert np.all(loaded.velocity(STATE, centre, 1800.0) == 0.0)
    ring = np.array(ISLAND) + 0.7 * ISLAND_RADIUS * np.stack([np.cos(np.arange(8)), np.sin(np.arange(8))], axis=-1)
    assert loaded.land(ring - shift).all()
    assert np.all(loaded.velocity(STATE, ring - shift, 1800.0) == 0.0)
    sea = sea_cell_points(200, seed=3)
    assert not loaded.land(sea - shift).any()
    assert np.all(np.abs(loaded.velocity(STATE, sea - shift, 1800.0)).sum(axis=-1) > 0)
    # land at the nodes is exactly the disc; the region's land fraction is about the disc's area
    xx, yy = np.meshgrid(X_NODES, Y_NODES)
    np.testing.assert_array_equal(loaded.land_nodes, island(xx, yy))
    area = math.pi * ISLAND_RADIUS**2 / ((BOX[1] - BOX[0]) * (BOX[3] - BOX[2]))
    assert loaded.land_fraction() == pytest.approx(area, rel=0.25)


def test_max_speed_is_the_sampled_peak(loaded: GriddedCurrent) -> None:
    u, v = sampled_fields()
    speeds = np.nanmax(np.hypot(u, v).reshape(HOURS + 1, -1), axis=1)
    assert loaded.max_speed(0.0) == pytest.approx(speeds[0], rel=1e-12)
    assert loaded.max_speed(2 * 3600.0) == pytest.approx(speeds[:3].max(), rel=1e-12)
    assert loaded.max_speed(2.5 * 3600.0) == pytest.approx(speeds[:4].max(), rel=1e-12)
    assert loaded.max_speed(1e9) == pytest.approx(speeds.max(), rel=1e-12)
    points = sea_cell_points(2000, seed=4) - frame_shift(loaded)
    for t in np.linspace(0, 1e4, 7):
        assert np.linalg.norm(loaded.velocity(STATE, points, t), axis=-1).max() <= loaded.max_speed(t) + 1e-12


def test_projection_distances() -> None:
    current = GriddedCurrent.from_dataset(dataset("cmems"))
    assert current.origin == pytest.approx((LON0, LAT0))
    metres_per_degree = EARTH_RADIUS * math.pi / 180.0
    np.testing.assert_allclose(np.diff(current.y), 0.01 * metres_per_degree, rtol=1e-9)
    assert abs(np.diff(current.y)[0] - 1112.0) < 1.0  # 0.01° of latitude ≈ 1112 m
    np.testing.assert_allclose(np.diff(current.x), 0.01 * metres_per_degree * math.cos(math.radians(LAT0)), rtol=1e-9)
    x, y = project_lonlat(np.array([LON0, LON0 + 0.1]), np.array([LAT0, LAT0 + 0.1]), (LON0, LAT0))
    assert x[0] == y[0] == 0.0
    assert y[1] == pytest.approx(11_119.5, abs=0.1) and x[1] == pytest.approx(11_119.5 * math.cos(0.75398), rel=1e-4)


def test_region_crops_about_its_centre() -> None:
    ds = dataset("cmems")
    current = GriddedCurrent.from_dataset(ds, region_lonlat=(5.215, 5.285, 43.125, 43.175))
    assert current.origin == pytest.approx((5.25, 43.15))
    x, y = project_lonlat(np.array([5.215, 5.285]), np.array([43.125, 43.175]), (5.25, 43.15))
    assert current.region == pytest.approx((x[0], x[1], y[0], y[1]))
    assert current.region[0] == pytest.approx(-current.region[1])
    assert current.u.shape == (HOURS + 1, 7, 9)  # the nodes 5.21 … 5.29, 43.12 … 43.18
    assert current.extent[0] <= current.region[0] and current.region[1] <= current.extent[1]
    # the same field as the whole grid, in the other frame
    whole = GriddedCurrent.from_dataset(ds)
    lon, lat = np.array([5.25, 5.2234, 5.281]), np.array([43.15, 43.1377, 43.17])  # the same places in each frame
    np.testing.assert_allclose(
        current.velocity(STATE, np.stack(project_lonlat(lon, lat, (5.25, 43.15)), axis=-1), 900.0),
        whole.velocity(STATE, np.stack(project_lonlat(lon, lat, (LON0, LAT0)), axis=-1), 900.0),
        rtol=1e-12,
    )
    # a region in metres is in the data-centred frame
    metres = GriddedCurrent.from_dataset(ds, region=(-3000.0, 3000.0, -2000.0, 4000.0))
    assert metres.origin == pytest.approx((LON0, LAT0)) and metres.region == (-3000.0, 3000.0, -2000.0, 4000.0)
    # -180…180 against 0…360 longitudes
    ds360 = ds.assign_coords(longitude=ds.longitude + 360.0)
    shifted = GriddedCurrent.from_dataset(ds360, region_lonlat=(5.215, 5.285, 43.125, 43.175))
    assert shifted.region == pytest.approx(current.region)
    about = GriddedCurrent.from_dataset(ds360, origin=(LON0, LAT0))
    assert about.origin == pytest.approx((LON0 + 360.0, LAT0)) and about.region == pytest.approx(whole.region)
    exact = GriddedCurrent.from_dataset(ds, region_lonlat=(5.2, 5.4, 43.1, 43.3))
    assert exact.region == pytest.approx(whole.region) and exact.u.shape == whole.u.shape


def test_surface_or_given_depth_start_and_batches(tmp_path: Path) -> None:
    path = write(dataset("cmems"), tmp_path)
    surface = GriddedCurrent.from_path(path)
    deep = GriddedCurrent.from_path(path, depth=9.0, engine="netcdf4")
    points = sea_cell_points(16, seed=5)
    np.testing.assert_allclose(deep.velocity(STATE, points, 100.0), 0.5 * surface.velocity(STATE, points, 100.0))
    # t = 0 at a start between two samples
    late = GriddedCurrent.from_path(path, start="2024-03-01T01:30")
    assert late.times[0] == -1800.0 and late.end_time == (HOURS - 1.5) * 3600.0
    np.testing.assert_allclose(late.velocity(STATE, points, 0.0), surface.velocity(STATE, points, 5400.0), rtol=1e-12)
    same = GriddedCurrent.from_path(path, start=5400.0)
    np.testing.assert_array_equal(same.velocity(STATE, points, 60.0), late.velocity(STATE, points, 60.0))
    # a batch of copies, each at its own time
    batch = np.stack([points, points[::-1], points + 100.0])
    times = np.array([0.0, 4000.0, 9000.5])
    w = surface.velocity(np.zeros((3, 0)), batch, times)
    assert w.shape == (3, 16, 2)
    for copy in range(3):
        np.testing.assert_allclose(w[copy], surface.velocity(STATE, batch[copy], times[copy]), rtol=1e-12)
    grid = np.zeros((3, 4, 5, 2))  # any leading axes
    assert surface.velocity(STATE, grid, 0.0).shape == (3, 4, 5, 2) and surface.land(grid).shape == (3, 4, 5)


def test_points_outside_and_nan_points() -> None:
    current = GriddedCurrent.from_dataset(dataset("cmems"))
    edge = np.array([[BOX[1], 0.0], [0.0, BOX[2]]])
    beyond = np.array([[BOX[1] + 5e4, 0.0], [0.0, BOX[2] - 5e4]])
    np.testing.assert_allclose(current.velocity(STATE, beyond, 0.0), current.velocity(STATE, edge, 0.0), atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = current.velocity(STATE, np.array([[np.nan, 0.0], [0.0, 0.0]]), 0.0)
        land = current.land(np.array([[np.nan, 0.0]]))
    assert np.isnan(w[0]).all() and np.isfinite(w[1]).all() and land.tolist() == [False]


def test_land_mask_of_a_partition_grid() -> None:
    from flowcov_env.partition.cells import Grid

    current = GriddedCurrent.from_dataset(dataset("cmems"))
    grid = Grid(current.region, 64, 64)
    mask = current.land_mask(grid)
    assert mask.shape == (64 * 64,) and mask.dtype == np.bool_
    np.testing.assert_array_equal(mask, current.land(grid.points))
    assert mask.mean() == pytest.approx(current.land_fraction(64))
    distance = np.hypot(*(grid.points - np.array(ISLAND)).T)
    cell = math.hypot(X_NODES[1] - X_NODES[0], Y_NODES[1] - Y_NODES[0])
    assert mask[distance < ISLAND_RADIUS - cell].all() and not mask[distance > ISLAND_RADIUS + cell].any()
    assert np.all(current.velocity(STATE, grid.points, 0.0)[mask] == 0.0)


def test_a_mask_variable(tmp_path: Path) -> None:
    ds = dataset("cmems")
    coast = np.zeros((LAT.size, LON.size), dtype=np.int8)
    coast[:, -3:] = 1  # the eastern three columns are land …
    coast |= island(*np.meshgrid(X_NODES, Y_NODES)).astype(np.int8)
    filled = ds.fillna(0.0)  # … with finite values there, as some models write
    filled["mask"] = (("latitude", "longitude"), (1 - coast).astype(np.int8), {"long_name": "1 = sea, 0 = land"})
    current = GriddedCurrent.from_path(write(filled, tmp_path))
    np.testing.assert_array_equal(current.land_nodes, coast.astype(bool))
    assert current.land(np.array([[BOX[1], 0.0]])).tolist() == [True]
    # flags say which value is land; land_binary_mask is 1 on land
    flagged = filled.drop_vars("mask")
    flagged["lsm_flags"] = (
        ("latitude", "longitude"),
        coast,
        {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "water land"},
    )
    assert GriddedCurrent.from_dataset(flagged, mask="lsm_flags").land_nodes.sum() == coast.sum()
    binary = filled.drop_vars("mask")
    binary["land"] = (("latitude", "longitude"), coast, {"standard_name": "land_binary_mask"})
    np.testing.assert_array_equal(GriddedCurrent.from_dataset(binary).land_nodes, coast.astype(bool))
    # ignoring the mask leaves no land (the data are finite everywhere)
    assert not GriddedCurrent.from_dataset(filled, mask=False).land_nodes.any()
    # NaN where the mask says sea is refused
    wet = ds.copy()
    wet["mask"] = (("latitude", "longitude"), np.ones((LAT.size, LON.size), np.int8))
    with pytest.raises(GriddedDataError, match=r"'uo' is NaN inside the sea at longitude=5\.3\d*°.*'mask' says sea"):
        GriddedCurrent.from_dataset(wet)


def test_uneven_axes_are_searched_without_a_search() -> None:
    lon = LON[0] + 0.2 * (np.geomspace(1.0, 2.0, 15) - 1.0)  # widening spacing
    lat = np.concatenate([LAT[:10], LAT[10:20:3], LAT[-1:]])
    x, y = project_lonlat(lon, lat, (0.5 * (lon[0] + lon[-1]), 0.5 * (lat[0] + lat[-1])))
    xx, yy = np.meshgrid(x, y)

    def field(x: np.ndarray, y: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A bilinear field, reproduced exactly by bilinear interpolation anywhere."""
        return 0.3 + 2e-5 * x - 1e-5 * y + 1e-9 * x * y + 1e-5 * t, -0.1 + 3e-9 * x * y - 2e-6 * t

    t = np.arange(3) * 3600.0
    u, v = field(xx[None], yy[None], t[:, None, None])
    ds = xr.Dataset(
        {"uo": (("time", "lat", "lon"), u, {"units": "m/s"}), "vo": (("time", "lat", "lon"), v, {"units": "m/s"})},
        coords={"time": ("time", t, {"units": "seconds"}), "lat": lat, "lon": lon},
    )
    current = GriddedCurrent.from_dataset(ds)
    assert not current._x_axis.even and not current._y_axis.even
    rng = np.random.default_rng(6)
    points = np.concatenate(
        [rng.uniform([x[0], y[0]], [x[-1], y[-1]], (500, 2)), np.stack([xx, yy], axis=-1).reshape(-1, 2)]
    )
    times = rng.uniform(0, 7200, points.shape[0])
    w = np.stack([current.velocity(STATE, points[i : i + 1], times[i])[0] for i in range(points.shape[0])])
    np.testing.assert_allclose(w, np.stack(field(points[:, 0], points[:, 1], times), axis=-1), rtol=1e-11, atol=1e-13)


def test_pickles() -> None:
    current = GriddedCurrent.from_dataset(dataset("hycom"))
    copy = pickle.loads(pickle.dumps(current))
    points = sea_cell_points(8, seed=7)
    np.testing.assert_array_equal(copy.velocity(STATE, points, 1234.0), current.velocity(STATE, points, 1234.0))
    assert not current.u.flags.writeable


# ----------------------------------------------------------------------------------------------------------------
# Refusals
# ----------------------------------------------------------------------------------------------------------------


def refused(build: Callable[[], object], *fragments: str, variable: str | None = None, coordinate: str | None = None):
    with pytest.raises(GriddedDataError) as caught:
        build()
    message = str(caught.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    if variable is not None:
        assert caught.value.variable == variable
    if coordinate is not None:
        assert caught.value.coordinate == coordinate
    assert isinstance(caught.value, ValueError)
    return message


def test_refuses_missing_variables() -> None:
    ds = dataset("cmems")
    refused(lambda: GriddedCurrent.from_dataset(ds.drop_vars("vo")), "northward", "vo", variable="vo")
    refused(lambda: GriddedCurrent.from_dataset(ds.drop_vars(["uo", "vo"])), "eastward", "uo", "water_u", variable="uo")
    refused(lambda: GriddedCurrent.from_dataset(ds, variables=("uo", "v_nope")), "v_nope", variable="v_nope")
    refused(lambda: GriddedCurrent.from_dataset(ds, mask="nope"), "nope", variable="nope")


def test_refuses_unknown_units(tmp_path: Path) -> None:
    ds = dataset("cmems")
    ds.vo.attrs["units"] = "furlong/fortnight"
    path = write(ds, tmp_path)
    refused(lambda: GriddedCurrent.from_path(path), "'vo'", "furlong/fortnight", variable="vo")
    assert GriddedCurrent.from_path(path, velocity_units="m/s").max_speed(0.0) > 0
    del ds.uo.attrs["units"]
    refused(lambda: GriddedCurrent.from_dataset(ds), "'uo'", "no units", variable="uo")
    bad_axis = dataset("metres")
    bad_axis.x.attrs["units"] = "furlong"
    refused(lambda: GriddedCurrent.from_dataset(bad_axis), "'x'", "furlong", coordinate="x")
    bad_time = dataset("roms").assign_coords(ocean_time=("ocean_time", np.arange(7.0), {"units": "fortnights"}))
    refused(lambda: GriddedCurrent.from_dataset(bad_time), "'ocean_time'", "fortnights", coordinate="ocean_time")


def test_refuses_non_monotone_axes() -> None:
    ds = dataset("cmems")
    lat = LAT.copy()
    lat[[4, 5]] = lat[[5, 4]]
    message = refused(
        lambda: GriddedCurrent.from_dataset(ds.assign_coords(latitude=lat)),
        "'latitude'",
        "not strictly monotone",
        variable="uo",
        coordinate="latitude",
    )
    assert "index 5" in message
    times = TIMES.copy()
    times[[2, 3]] = times[[3, 2]]
    refused(
        lambda: GriddedCurrent.from_dataset(ds.assign_coords(time=times)), "'time'", "increasing", coordinate="time"
    )
    refused(
        lambda: GriddedCurrent.from_dataset(ds.assign_coords(time=TIMES[::-1])),
        "'time'",
        "increasing",
        coordinate="time",
    )
    lon = LON.copy()
    lon[3] = lon[2]
    refused(lambda: GriddedCurrent.from_dataset(ds.assign_coords(longitude=lon)), "'longitude'", coordinate="longitude")


def test_refuses_nan_inside_the_sea() -> None:
    ds = dataset("cmems")
    u = ds.uo.values.copy()
    v = ds.vo.values.copy()
    u[3, 0, 2, 7] = v[3, 0, 2, 7] = np.nan  # a node that is sea at the other times
    message = refused(
        lambda: GriddedCurrent.from_dataset(
            ds.assign(uo=(ds.uo.dims, u, ds.uo.attrs), vo=(ds.vo.dims, v, ds.vo.attrs))
        ),
        "'uo' is NaN inside the sea",
        "longitude=5.27°",
        "latitude=43.12°",
        "time=2024-03-01T03:00:00",
        variable="uo",
        coordinate="time",
    )
    assert "first time step" in message
    # the island drying up at one time (finite where it was NaN)
    u = ds.uo.values.copy()
    v = ds.vo.values.copy()
    island_index = np.argwhere(np.isnan(u[0, 0]))[0]
    u[4, 0, island_index[0], island_index[1]] = v[4, 0, island_index[0], island_index[1]] = 0.0
    refused(
        lambda: GriddedCurrent.from_dataset(
            ds.assign(uo=(ds.uo.dims, u, ds.uo.attrs), vo=(ds.vo.dims, v, ds.vo.attrs))
        ),
        "NaN inside the sea",
        "time=2024-03-01T04:00:00",
        variable="uo",
    )
    # an isolated NaN node (at every time): refused unless a mask says it is land
    u = ds.uo.values.copy()
    v = ds.vo.values.copy()
    u[:, 0, 15, 3] = v[:, 0, 15, 3] = np.nan
    isolated = ds.assign(uo=(ds.uo.dims, u, ds.uo.attrs), vo=(ds.vo.dims, v, ds.vo.attrs))
    refused(
        lambda: GriddedCurrent.from_dataset(isolated),
        "isolated",
        "longitude=5.23°",
        "latitude=43.25°",
        variable="uo",
        coordinate="longitude",
    )
    land = np.isnan(u[0, 0])
    masked = isolated.assign(land_binary_mask=(("latitude", "longitude"), land.astype(np.int8)))
    assert GriddedCurrent.from_dataset(masked).land_nodes[15, 3]
    # NaN in one component only
    v = ds.vo.values.copy()
    v[1, 0, 10, 2] = np.nan
    refused(
        lambda: GriddedCurrent.from_dataset(ds.assign(vo=(ds.vo.dims, v, ds.vo.attrs))),
        "'vo' is NaN where 'uo' is not",
        "longitude=5.22°",
        variable="vo",
    )


def test_refuses_a_region_outside_the_data() -> None:
    ds = dataset("cmems")
    message = refused(
        lambda: GriddedCurrent.from_dataset(ds, region_lonlat=(5.30, 5.45, 43.15, 43.25)),
        "longitude [5.3, 5.45]°",
        "the data's longitude [5.2, 5.4]°",
        variable="uo",
        coordinate="longitude",
    )
    assert "outside" in message
    refused(
        lambda: GriddedCurrent.from_dataset(ds, region_lonlat=(5.25, 5.35, 43.00, 43.25)),
        "latitude [43, 43.25]°",
        "[43.1, 43.3]°",
        coordinate="latitude",
    )
    refused(
        lambda: GriddedCurrent.from_dataset(ds, region=(-1000.0, 1000.0, 0.0, 20_000.0)),
        "y (latitude) [0, 20000] m",
        "[-11119.5, 11119.5] m",
        coordinate="latitude",
    )
    refused(
        lambda: GriddedCurrent.from_dataset(dataset("metres"), region=(-10.0, 1000.0, 0.0, 1000.0)),
        "x [-10, 1000] m",
        coordinate="x",
    )
    refused(lambda: GriddedCurrent.from_dataset(ds, region=(10.0, -10.0, 0.0, 1.0)), "max > min")
    with pytest.raises(TypeError, match="not both"):
        GriddedCurrent.from_dataset(ds, region=(0.0, 1.0, 0.0, 1.0), region_lonlat=(5.25, 5.3, 43.2, 43.25))


def test_refuses_an_episode_past_the_time_axis() -> None:
    ds = dataset("cmems")
    current = GriddedCurrent.from_dataset(ds, duration=HOURS * 3600.0)  # exactly the data: accepted
    current.check_episode(HOURS * 3600.0)
    message = refused(
        lambda: GriddedCurrent.from_dataset(ds, duration=HOURS * 3600.0 + 60.0),
        "time",
        "21660 s",
        "2024-03-01T00:00:00 to 2024-03-01T06:00:00",
        coordinate="time",
    )
    assert "ends at t = 21600 s" in message
    refused(
        lambda: GriddedCurrent.from_dataset(ds, start="2024-03-01T05:00", duration=7200.0), "time", coordinate="time"
    )
    refused(lambda: GriddedCurrent.from_dataset(ds, start="2024-02-28T00:00"), "start", "time", coordinate="time")
    refused(lambda: GriddedCurrent.from_dataset(ds, start=-1.0), "start", coordinate="time")
    with pytest.raises(TypeError, match="start"):
        GriddedCurrent.from_dataset(dataset("roms"), start="2024-03-01T05:00")
    # a steady current (no time axis) covers any episode
    steady = GriddedCurrent.from_dataset(ds.isel(time=0), duration=1e9)
    assert steady.end_time == math.inf and steady.times.shape == (1,)


def test_refuses_grids_it_does_not_support() -> None:
    ds = dataset("cmems")
    xx, yy = np.meshgrid(np.arange(LON.size), np.arange(LAT.size))
    curvilinear = xr.Dataset(
        {
            "u": (("eta", "xi"), np.zeros(xx.shape), {"units": "m/s"}),
            "v": (("eta", "xi"), np.zeros(xx.shape), {"units": "m/s"}),
        },
        coords={"lon_rho": (("eta", "xi"), 5.2 + 0.01 * xx), "lat_rho": (("eta", "xi"), 43.1 + 0.01 * yy)},
    )
    refused(lambda: GriddedCurrent.from_dataset(curvilinear), "curvilinear", "'lon_rho'", coordinate="lon_rho")
    bare = curvilinear.drop_vars(["lon_rho", "lat_rho"])
    refused(lambda: GriddedCurrent.from_dataset(bare), "'eta'", "not a recognised axis", variable="u", coordinate="eta")
    with_2d = ds.isel(time=0, depth=0).rename(latitude="j", longitude="i").drop_vars(["i", "j"])
    with_2d = with_2d.assign_coords(longitude=(("j", "i"), 5.2 + 0.01 * xx), latitude=(("j", "i"), 43.1 + 0.01 * yy))
    refused(lambda: GriddedCurrent.from_dataset(with_2d), "curvilinear", variable="uo", coordinate="longitude")
    staggered = ds.assign(vo=ds.vo.isel(latitude=slice(1, None)).rename(latitude="latitude_v"))
    refused(lambda: GriddedCurrent.from_dataset(staggered), "share one grid", variable="vo")
    refused(lambda: GriddedCurrent.from_dataset(ds.isel(longitude=[0])), "at least 2", coordinate="longitude")
    all_land = ds.assign(uo=ds.uo * np.nan, vo=ds.vo * np.nan)
    refused(lambda: GriddedCurrent.from_dataset(all_land), "whole region", variable="uo")
    with pytest.raises(TypeError, match="xarray.Dataset"):
        GriddedCurrent.from_dataset({"uo": 1})  # type: ignore[arg-type]


def test_refuses_bad_arrays() -> None:
    x = np.arange(4.0)
    ok = dict(x=x, y=x, times=np.zeros(1), u=np.zeros((1, 4, 4)), v=np.zeros((1, 4, 4)), region=(0.0, 3.0, 0.0, 3.0))
    GriddedCurrent(**ok, land_nodes=np.zeros((4, 4), bool))
    refused(lambda: GriddedCurrent(**(ok | {"x": x[::-1]}), land_nodes=np.zeros((4, 4), bool)), "x", coordinate="x")
    refused(lambda: GriddedCurrent(**(ok | {"u": np.zeros((1, 3, 4))}), land_nodes=np.zeros((4, 4), bool)), "u")
    refused(
        lambda: GriddedCurrent(**(ok | {"region": (0.0, 5.0, 0.0, 3.0)}), land_nodes=np.zeros((4, 4), bool)), "region"
    )
    nan = np.zeros((1, 4, 4))
    nan[0, 1, 1] = np.nan
    refused(lambda: GriddedCurrent(**(ok | {"v": nan}), land_nodes=np.zeros((4, 4), bool)), "v", "x = 1.0 m")
    land = np.zeros((4, 4), bool)
    land[1, 1] = True
    assert GriddedCurrent(**(ok | {"v": nan}), land_nodes=land).land(np.array([[1.0, 1.0]])).tolist() == [True]


def test_the_example_dataset(tmp_path: Path) -> None:
    from examples.ocean_dataset import build_current, write_dataset

    path = write_dataset(tmp_path / "coast.nc")
    current = build_current(path)
    x_min, x_max, y_min, y_max = current.region
    assert 29_000 < x_max - x_min < 31_000 and 29_000 < y_max - y_min < 31_000
    assert 0.05 < current.land_fraction() < 0.6
    assert 0.5 < current.max_speed(24 * 3600.0) < 3.0
    current.check_episode(24 * 3600.0)
