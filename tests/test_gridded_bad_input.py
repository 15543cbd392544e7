"""Bad input to the GriddedCurrent loader (flowcov_env/gridded.py): refused with a message naming the file, the
variable or coordinate and what is wrong, or read correctly, never silently wrong.

Every dataset is synthetic: a smooth current of about 0.3 m/s on an 11 × 11 grid of 1/50° off Marseille with
four hourly samples, changed by one row of the tables below, written to ``tmp_path`` (the file is read by
:meth:`GriddedCurrent.from_path`) or, for what xarray would decode away, read in memory.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

xr = pytest.importorskip("xarray")
pytest.importorskip("netCDF4")

from flowcov_env.gridded import (  # noqa: E402
    EARTH_RADIUS,
    MAX_CURRENT_SPEED,
    GriddedCurrent,
    GriddedDataError,
    GriddedSource,
    project_lonlat,
)

N = 11
LON = np.round(5.20 + 0.02 * np.arange(N), 10)
LAT = np.round(43.10 + 0.02 * np.arange(N), 10)
TIMES = np.datetime64("2024-03-01T00:00", "ns") + np.arange(4) * np.timedelta64(1, "h")
DIMS = ("time", "latitude", "longitude")
EAST = {"units": "m s-1", "standard_name": "eastward_sea_water_velocity"}
NORTH = {"units": "m s-1", "standard_name": "northward_sea_water_velocity"}
STATE = np.zeros((0,))

# several rows write what xarray warns about (several fill values, packing without a _FillValue): on purpose
pytestmark = pytest.mark.filterwarnings("ignore::xarray.SerializationWarning")


def velocity(nt: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) (nt, N, N) m/s: about (0.3, −0.2), varying in space and time."""
    t = np.arange(nt)[:, None, None]
    j = np.arange(N)[None, :, None]
    i = np.arange(N)[None, None, :]
    u = 0.3 + 0.05 * np.sin(i + 0.3 * t) + 0.01 * j
    v = -0.2 + 0.05 * np.cos(j - 0.2 * t) + 0.01 * i
    return u.astype(np.float64), v.astype(np.float64)


def base(u: np.ndarray | None = None, v: np.ndarray | None = None, east=EAST, north=NORTH) -> xr.Dataset:
    """The current as a CMEMS-style dataset (``uo``/``vo`` on time × latitude × longitude)."""
    if u is None or v is None:
        u, v = velocity()
    return xr.Dataset(
        {"uo": (DIMS, u, dict(east)), "vo": (DIMS, v, dict(north))},
        coords={
            "time": ("time", TIMES),
            "latitude": ("latitude", LAT, {"units": "degrees_north"}),
            "longitude": ("longitude", LON, {"units": "degrees_east"}),
        },
    )


def at_nodes(value: float, nodes: Any, times: Any = slice(None), both: bool = True, **attrs: Any) -> xr.Dataset:
    """:func:`base` with ``value`` at ``nodes`` (an index into (lat, lon)) at ``times``, ``attrs`` on u and v."""
    u, v = velocity()
    u[(times,) + tuple(nodes)] = value
    if both:
        v[(times,) + tuple(nodes)] = value
    return base(u, v, EAST | attrs, NORTH | attrs)


@dataclass(frozen=True)
class Memory:
    """A dataset read in memory (:meth:`GriddedCurrent.from_dataset`), not written first."""

    dataset: xr.Dataset


@dataclass(frozen=True)
class Written:
    """A dataset written with an encoding (packing, fill values) before it is read."""

    dataset: xr.Dataset
    encoding: dict[str, Any] = field(default_factory=dict)


def load(make: Callable[[Path], Any], tmp_path: Path, options: dict[str, Any]) -> GriddedCurrent:
    made = make(tmp_path)
    if isinstance(made, Memory):
        return GriddedCurrent.from_dataset(made.dataset, **options)
    if isinstance(made, (xr.Dataset, Written)):
        dataset, encoding = (made, {}) if isinstance(made, xr.Dataset) else (made.dataset, made.encoding)
        path = tmp_path / "data.nc"
        dataset.to_netcdf(path, engine="netcdf4", encoding=encoding)
        made = path
    return GriddedCurrent.from_path(made, **options)


# ----------------------------------------------------------------------------------------------------------------
# Makers of odd input
# ----------------------------------------------------------------------------------------------------------------


def numeric_times(values: Any, units: str | None = None, calendar: str | None = None, memory: bool = False):
    def make(tmp_path: Path) -> Any:
        attrs = {} if units is None else {"units": units}
        if calendar is not None:
            attrs["calendar"] = calendar
        dataset = base().assign_coords(time=("time", np.asarray(values), attrs))
        return Memory(dataset) if memory else dataset

    return make


def packed(value: float, scale: float = 0.001, **extra: Any) -> Callable[[Path], Any]:
    """int16 packing with ``scale_factor`` and no ``_FillValue``, ``value`` (m/s) at the node (5, 5)."""

    def make(tmp_path: Path) -> Any:
        dataset = at_nodes(value, (5, 5), **extra)
        encoding = {name: {"dtype": "int16", "scale_factor": scale, "_FillValue": None} for name in ("uo", "vo")}
        return Written(dataset, encoding)

    return make


def packed_in_memory(stored: int, **attrs: Any) -> Callable[[Path], Any]:
    """int16 numbers with ``scale_factor`` 0.001 as attributes (not decoded), ``stored`` at the node (5, 5)."""

    def make(tmp_path: Path) -> Any:
        u, v = (np.round(component / 0.001).astype(np.int16) for component in velocity())
        u[:, 5, 5] = v[:, 5, 5] = stored
        extra = {"scale_factor": 0.001} | attrs
        return Memory(base(u, v, EAST | extra, NORTH | extra))

    return make


def renamed(**variables: tuple[str, dict[str, Any], str]) -> Callable[[Path], Any]:
    """A dataset of the variables ``name=(attrs, which)`` (units m s-1): ``which`` is ``"u"``/``"v"`` (the
    current's components) or ``"wind_u"``/``"wind_v"`` (20 times them, another field).
    """

    def make(tmp_path: Path) -> Any:
        u, v = velocity()
        values = {"u": u, "v": v, "wind_u": 20 * u, "wind_v": 20 * v}
        return xr.Dataset(
            {name: (DIMS, values[which], {"units": "m s-1"} | attrs) for name, (attrs, which) in variables.items()},
            coords=base().coords,
        )

    return make


def xy(x: np.ndarray, y: np.ndarray, x_attrs: dict[str, Any], y_attrs: dict[str, Any], **extra: Any):
    """The current on dims ``x``/``y`` with those values (None: no coordinate) and ``extra`` variables."""

    def make(tmp_path: Path) -> Any:
        u, v = velocity()
        coords: dict[str, Any] = {"time": ("time", TIMES)}
        if x is not None:
            coords["x"] = ("x", x, x_attrs)
        if y is not None:
            coords["y"] = ("y", y, y_attrs)
        dataset = xr.Dataset(
            {"uo": (("time", "y", "x"), u, {"units": "m s-1"}), "vo": (("time", "y", "x"), v, {"units": "m s-1"})},
            coords=coords,
        )
        for name, (dims, values, attrs, as_coord) in extra.items():
            if as_coord:
                dataset = dataset.assign_coords({name: (dims, values, attrs)})
            else:
                dataset[name] = (dims, values, attrs)
        return dataset

    return make


def latitudes(values: np.ndarray) -> Callable[[Path], Any]:
    return lambda tmp_path: base().assign_coords(latitude=("latitude", values, {"units": "degrees_north"}))


def nan_nodes(*nodes: tuple[Any, Any], times: Any = slice(None), mask: np.ndarray | None = None):
    """NaN in u and v at each (lat, lon) index of ``nodes`` at ``times``; a ``mask`` (1 = sea) if given."""

    def make(tmp_path: Path) -> Any:
        u, v = velocity()
        for node in nodes:
            u[(times,) + tuple(node)] = np.nan
            v[(times,) + tuple(node)] = np.nan
        dataset = base(u, v)
        if mask is not None:
            dataset["mask"] = (("latitude", "longitude"), mask.astype(np.int8))
        return dataset

    return make


def file_holding(content: bytes | None) -> Callable[[Path], Any]:
    def make(tmp_path: Path) -> Path:
        if content is None:
            path = tmp_path / "folder.nc"
            path.mkdir()
            return path
        path = tmp_path / "data.nc"
        path.write_bytes(content)
        return path

    return make


def complex_velocity(tmp_path: Path) -> Any:
    u, v = velocity()
    return Memory(base(u + 0.1j * v, v + 0.0j))


def boolean_velocity(tmp_path: Path) -> Any:
    u, v = velocity()
    return Memory(base(u > 0.3, v > 0))


def mask_all_sea() -> np.ndarray:
    return np.ones((N, N), dtype=np.int8)


def mask_land_row(row: int) -> np.ndarray:
    """A mask (1 = sea) whose row ``row`` is land."""
    mask = mask_all_sea()
    mask[row] = 0
    return mask


# ----------------------------------------------------------------------------------------------------------------
# Refused input: (description, maker, options, exception, message fragments)
# ----------------------------------------------------------------------------------------------------------------

REFUSED: list[tuple[str, Callable[[Path], Any], dict[str, Any], type[Exception], tuple[str, ...]]] = [
    # 1. numeric time without CF units
    (
        "hours without units",
        numeric_times(np.arange(4.0)),
        {},
        GriddedDataError,
        ("'time'", "without units", "time_units="),
    ),
    ("integer times without units", numeric_times(np.arange(4)), {}, GriddedDataError, ("'time'", "without units")),
    (
        "times without units, in memory",
        numeric_times(np.arange(4.0) * 3600, memory=True),
        {},
        GriddedDataError,
        ("'time'", "units"),
    ),
    (
        "an unknown unit since a date",
        numeric_times(np.arange(4.0), "fortnights since 2000-01-01"),
        {},
        GriddedDataError,
        ("'time'", "fortnights since 2000-01-01"),
    ),
    (  # (from_path reads the file's numbers when time_units is given)
        "time_units for an axis of dates, in memory",
        lambda tmp_path: Memory(base()),
        {"time_units": "hours"},
        GriddedDataError,
        ("time_units='hours'", "'time'", "dates"),
    ),
    (
        "time_units of an unknown unit",
        numeric_times(np.arange(4.0)),
        {"time_units": "fortnights"},
        GriddedDataError,
        ("'time'", "fortnights", "time_units="),
    ),
    (
        "time_units without a time axis",
        lambda tmp_path: base().isel(time=0),
        {"time_units": "hours"},
        GriddedDataError,
        ("time_units", "no time axis"),
    ),
    # 2. fill values and impossible speeds
    (
        "valid_min only",
        lambda tmp_path: at_nodes(-9.99, (5, 5), valid_min=-5.0),
        {},
        GriddedDataError,
        ("'uo'", "isolated", "below its valid_min -5"),
    ),
    (
        "valid_max only",
        lambda tmp_path: at_nodes(9.99, (5, 5), valid_max=5.0),
        {},
        GriddedDataError,
        ("'uo'", "isolated", "above its valid_max 5"),
    ),
    (
        "valid_range",
        lambda tmp_path: at_nodes(-9.99, (5, 5), valid_range=np.array([-5.0, 5.0])),
        {},
        GriddedDataError,
        ("'uo'", "isolated", "below its valid_range -5"),
    ),
    (
        "valid_min and valid_max, ±5",
        lambda tmp_path: at_nodes(-9.99, (4, 6), valid_min=-5.0, valid_max=5.0),
        {},
        GriddedDataError,
        ("'uo'", "longitude=5.32°", "latitude=43.18°", "valid_min"),
    ),
    (
        "missing_value, a scalar",
        lambda tmp_path: at_nodes(-999.0, (5, 5), missing_value=-999.0),
        {},
        GriddedDataError,
        ("'uo'", "isolated"),
    ),
    (
        "missing_value, a list",
        lambda tmp_path: at_nodes(-998.0, (5, 5), missing_value=np.array([-999.0, -998.0])),
        {},
        GriddedDataError,
        ("'uo'", "isolated"),
    ),
    (
        "missing_value, in memory (not decoded)",
        lambda tmp_path: Memory(at_nodes(-999.0, (5, 5), missing_value=-999.0)),
        {},
        GriddedDataError,
        ("'uo'", "isolated", "missing_value -999"),
    ),
    (
        "_FillValue, in memory (not decoded)",
        lambda tmp_path: Memory(at_nodes(1e20, (5, 5), _FillValue=1e20)),
        {},
        GriddedDataError,
        ("'uo'", "isolated", "_FillValue 1e+20"),
    ),
    (
        "int16 packed, −32767 (the netCDF default fill) without _FillValue",
        packed(-32.767),
        {},
        GriddedDataError,
        ("'uo'", "isolated", "netCDF default fill value"),
    ),
    (
        "int16 packed, a fill the speed bound catches",
        packed(-30.0),
        {},
        GriddedDataError,
        ("'uo'", "MAX_CURRENT_SPEED", "longitude=5.3°", "time=2024-03-01T00:00:00"),
    ),
    (
        "packed in memory (not decoded), valid_max in the stored numbers",
        packed_in_memory(9000, valid_max=np.int16(5000)),
        {},
        GriddedDataError,
        ("'uo'", "isolated", "above its valid_max 5000"),
    ),
    (
        "float32 1e20 without attributes",
        lambda tmp_path: at_nodes(1e20, (5, 5)).astype(np.float32),
        {},
        GriddedDataError,
        ("'uo'", "1e+20 m/s", "MAX_CURRENT_SPEED", "_FillValue"),
    ),
    (
        "1e30 in one component",
        lambda tmp_path: at_nodes(1e30, (2, 3), both=False),
        {},
        GriddedDataError,
        ("'uo'", "1e+30 m/s", "longitude=5.26°", "latitude=43.14°"),
    ),
    (
        "−9.99 without valid range: a 14.1 m/s current",
        lambda tmp_path: at_nodes(-9.99, (5, 5)),
        {},
        GriddedDataError,
        ("14.13 m/s", "MAX_CURRENT_SPEED"),
    ),
    (
        "a fill at one time only",
        lambda tmp_path: at_nodes(-99.0, (5, 5), times=2),
        {},
        GriddedDataError,
        ("'uo'", "time=2024-03-01T02:00:00", "MAX_CURRENT_SPEED"),
    ),
    (
        "cm/s labelled m/s",
        lambda tmp_path: base(*(100.0 * c for c in velocity())),
        {},
        GriddedDataError,
        ("MAX_CURRENT_SPEED", "velocity_units="),
    ),
    ("infinite velocity", lambda tmp_path: at_nodes(np.inf, (5, 5)), {}, GriddedDataError, ("'uo'", "inf m/s")),
    (
        "the fill masked in u only",
        lambda tmp_path: base(
            *(lambda u, v: (np.where(np.arange(N) == 5, -9.99, u), np.where(np.arange(N) == 5, 0.1, v)))(*velocity()),
            EAST | {"valid_min": -5.0},
            NORTH,
        ),
        {},
        GriddedDataError,
        ("'uo' is NaN where 'vo' is not", "below its valid_min -5"),
    ),
    (
        "valid_range of three numbers",
        lambda tmp_path: at_nodes(0.1, (5, 5), valid_range=np.array([-5.0, 0.0, 5.0])),
        {},
        GriddedDataError,
        ("'uo'", "valid_range", "two numbers"),
    ),
    (
        "valid_min that is not a number",
        lambda tmp_path: Memory(at_nodes(0.1, (5, 5), valid_min="-5")),
        {},
        GriddedDataError,
        ("'uo'", "valid_min", "not a finite number"),
    ),
    # 3. which variables are the velocity
    (
        "two standard-name pairs, neither of known names",
        renamed(
            e1=(EAST, "u"), n1=(NORTH, "v"), e2=(EAST, "wind_u"), n2=(NORTH, "wind_v")
        ),  # two products of one standard name
        {},
        GriddedDataError,
        ("('e1', 'n1')", "('e2', 'n2')", "variables="),
    ),
    (
        "two bare-name conventions, no standard names",
        renamed(uo=({}, "u"), vo=({}, "v"), u=({}, "wind_u"), v=({}, "wind_v")),
        {},
        GriddedDataError,
        ("('uo', 'vo')", "('u', 'v')", "variables="),
    ),
    (
        "only wind under u/v (standard_name eastward_wind)",
        renamed(u=({"standard_name": "eastward_wind"}, "wind_u"), v=({"standard_name": "northward_wind"}, "wind_v")),
        {},
        GriddedDataError,
        ("no eastward velocity", "'u' has the standard_name 'eastward_wind'", "not a sea-water velocity"),
    ),
    (
        "two eastward standard names, one northward",
        renamed(e1=(EAST, "u"), e2=(EAST, "wind_u"), n1=(NORTH, "v")),
        {},
        GriddedDataError,
        ("('e1', 'n1')", "('e2', 'n1')"),
    ),
    (
        "variables naming one variable twice",
        lambda tmp_path: base(),
        {"variables": ("uo", "uo")},
        GriddedDataError,
        (
            "variables=('uo', 'uo')",
            "twice",
        ),
    ),
    (
        "variables in the wrong order",
        lambda tmp_path: base(),
        {"variables": ("vo", "uo")},
        GriddedDataError,
        ("'vo'", "northward_sea_water_velocity", "(eastward, northward)"),
    ),
    (
        "variables of one name",
        lambda tmp_path: Memory(base()),
        {"variables": ("uo",)},
        GriddedDataError,
        ("variables=", "two names"),
    ),
    # 4. the frame: origin, latitudes, x/y axes
    (
        "origin (0, 0) for data at 43° N",
        lambda tmp_path: base(),
        {"origin": (0.0, 0.0)},
        GriddedDataError,
        ("origin", "ORIGIN_MARGIN", "'longitude'"),
    ),
    (
        "origin at the data's longitude, 3° south",
        lambda tmp_path: base(),
        {"origin": (5.3, 40.0)},
        GriddedDataError,
        ("origin", "latitude φ₀ = 40°", "'latitude'"),
    ),
    ("origin (nan, 43.2)", lambda tmp_path: base(), {"origin": (math.nan, 43.2)}, GriddedDataError, ("origin", "nan")),
    ("origin with inf", lambda tmp_path: base(), {"origin": (5.3, math.inf)}, GriddedDataError, ("origin", "finite")),
    (
        "origin at the pole",
        lambda tmp_path: base(),
        {"origin": (5.3, 90.0)},
        GriddedDataError,
        ("origin", "POLE_MARGIN"),
    ),
    (
        "origin near the south pole",
        lambda tmp_path: base(),
        {"origin": (5.3, -88.0)},
        GriddedDataError,
        ("POLE_MARGIN",),
    ),
    ("origin of text", lambda tmp_path: Memory(base()), {"origin": ("5.3x", 1)}, GriddedDataError, ("origin",)),
    (
        "latitudes 89.9 … 90.04",
        latitudes(np.round(89.9 + 0.014 * np.arange(N), 10)),
        {},
        GriddedDataError,
        ("'latitude'", "90.04°", "±90°"),
    ),
    ("latitudes 95 … 96", latitudes(95.0 + 0.1 * np.arange(N)), {}, GriddedDataError, ("'latitude'", "95°", "±90°")),
    (
        "data within 5° of the pole (the default origin)",
        latitudes(86.0 + 0.2 * np.arange(N)),
        {},
        GriddedDataError,
        ("origin", "the data's centre", "87°", "POLE_MARGIN"),
    ),
    (
        "a NaN latitude",
        latitudes(np.where(np.arange(N) == 3, np.nan, LAT)),
        {},
        GriddedDataError,
        ("'latitude'", "not finite"),
    ),
    (
        "x/y holding degrees without units",
        xy(np.linspace(-5.0, -4.7, N), np.linspace(48.0, 48.2, N), {}, {}),
        {},
        GriddedDataError,
        ("'x'", "MIN_XY_EXTENT", "no units", "degrees_east"),
    ),
    (
        "x/y grid indices without units, no longitudes",
        xy(np.arange(N), np.arange(N), {}, {}),
        {},
        GriddedDataError,
        ("'x'", "spans 10 m", "units"),
    ),
    (
        "x/y in km spanning 50 m",
        xy(np.linspace(0.0, 0.05, N), np.linspace(0.0, 0.05, N), {"units": "km"}, {"units": "km"}),
        {},
        GriddedDataError,
        ("'x'", "MIN_XY_EXTENT"),
    ),
    (
        "x/y indices with a longitude along x but no latitude",
        xy(np.arange(N), np.arange(N), {}, {}, lon=(("x",), LON, {"units": "degrees_east"}, True)),
        {},
        GriddedDataError,
        ("'x'", "longitude variables of 'x' ['lon']", "latitude variables of 'y' []"),
    ),
    (
        "x/y indices with 2-D longitudes and latitudes (curvilinear)",
        xy(
            np.arange(N),
            np.arange(N),
            {},
            {},
            lon=(("y", "x"), np.tile(LON, (N, 1)), {"units": "degrees_east"}, False),
            lat=(("y", "x"), np.tile(LAT[:, None], (1, N)), {"units": "degrees_north"}, False),
        ),
        {},
        GriddedDataError,
        ("curvilinear", "'lon'"),
    ),
    # 5. NaN that is missing data, not land
    (
        "a NaN row across open water",
        nan_nodes(*[(4, i) for i in range(N)]),
        {},
        GriddedDataError,
        (
            "'uo' is NaN inside the sea",
            "11 NaN nodes",
            "one node wide",
        ),
    ),
    (
        "a NaN column across open water",
        nan_nodes(*[(j, 6) for j in range(N)]),
        {},
        GriddedDataError,
        (
            "one node wide",
            "longitude=5.32°",
        ),
    ),
    (
        "a diagonal NaN stripe",
        nan_nodes(*[(k, k) for k in range(2, 9)]),
        {},
        GriddedDataError,
        (
            "7 NaN nodes",
            "one node wide",
        ),
    ),
    ("an L of three NaN nodes", nan_nodes((5, 5), (5, 6), (6, 5)), {}, GriddedDataError, ("3 NaN nodes",)),
    (
        "an isolated NaN node",
        nan_nodes((3, 7)),
        {},
        GriddedDataError,
        ("isolated", "longitude=5.34°", "latitude=43.16°"),
    ),
    (
        "NaN at five nodes from the third time",
        nan_nodes(*[(5, i) for i in range(3, 8)], times=slice(2, None)),
        {},
        GriddedDataError,
        ("'uo' is NaN inside the sea", "5 nodes", "time=2024-03-01T02:00:00", "first time step"),
    ),
    (
        "a NaN patch at one time only",
        nan_nodes(*[(j, i) for j in range(3, 6) for i in range(3, 6)], times=1),
        {},
        GriddedDataError,
        ("9 nodes", "time=2024-03-01T01:00:00"),
    ),
    (
        "a NaN patch where the mask says sea",
        nan_nodes(*[(j, i) for j in range(3, 6) for i in range(3, 6)], mask=mask_all_sea()),
        {},
        GriddedDataError,
        ("'mask' says sea", "9 nodes"),
    ),
    # 6. the rest
    ("complex velocities", complex_velocity, {}, GriddedDataError, ("'uo'", "complex")),
    ("boolean velocities", boolean_velocity, {}, GriddedDataError, ("'uo'", "booleans")),
    (
        "NaT in the time axis",
        lambda tmp_path: base().assign_coords(time=("time", np.where(np.arange(4) == 2, np.datetime64("NaT"), TIMES))),
        {},
        GriddedDataError,
        ("'time'", "NaN or NaT", "index 2"),
    ),
    (
        "NaN in hours since a date",
        numeric_times(np.array([0.0, 1.0, np.nan, 3.0]), "hours since 2024-03-01"),
        {},
        GriddedDataError,
        ("'time'", "index 2"),
    ),
    (
        "NaN in seconds, in memory",
        numeric_times(np.array([0.0, np.nan, 7200.0, 10800.0]), "s", memory=True),
        {},
        GriddedDataError,
        ("'time'", "index 1"),
    ),
    (
        "a start that the noleap calendar has not",
        numeric_times(np.arange(4.0) * 6, "hours since 2023-02-28", "noleap"),
        {"start": "2023-02-29T06:00"},
        GriddedDataError,
        ("start", "'noleap'", "'time'"),
    ),
    (
        "a start that is no date, noleap calendar",
        numeric_times(np.arange(4.0) * 6, "hours since 2024-06-01", "noleap"),
        {"start": "tomorrow"},
        TypeError,
        ("start", "tomorrow"),
    ),
    (
        "months since a date",
        numeric_times(np.arange(4.0), "months since 2024-01-01"),
        {},
        GriddedDataError,
        ("'time'", "months since 2024-01-01", "not a fixed duration"),
    ),
    (
        "years since a date",
        numeric_times(np.arange(4.0), "years since 2000-01-01"),
        {},
        GriddedDataError,
        ("'time'", "years since", "not a fixed duration"),
    ),
    (
        "months since a date, in memory",
        numeric_times(np.arange(4.0), "months since 2024-01-01", memory=True),
        {},
        GriddedDataError,
        ("not a fixed duration",),
    ),
    ("an empty file", file_holding(b""), {}, GriddedDataError, ("data.nc", "empty file")),
    (
        "a CSV named .nc",
        file_holding(b"time,u,v\n0,0.1,0.2\n"),
        {},
        GriddedDataError,
        (
            "data.nc",
            "not a NetCDF file",
            "time,u,v",
        ),
    ),
    ("a directory", file_holding(None), {}, GriddedDataError, ("folder.nc", "a directory")),
    ("a truncated NetCDF-3 header", file_holding(b"CDF\x01\x00\x00"), {}, GriddedDataError, ("data.nc", "cannot read")),
    ("no file", lambda tmp_path: tmp_path / "nowhere.nc", {}, FileNotFoundError, ("nowhere.nc",)),
]


@pytest.mark.parametrize(
    ("description", "make", "options", "error", "fragments"), REFUSED, ids=[row[0] for row in REFUSED]
)
def test_refused(
    description: str,
    make: Callable[[Path], Any],
    options: dict[str, Any],
    error: type[Exception],
    fragments: tuple[str, ...],
    tmp_path: Path,
) -> None:
    with pytest.raises(error) as caught:
        load(make, tmp_path, options)
    message = str(caught.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    if isinstance(caught.value, GriddedDataError):
        assert str(tmp_path) in message or "dataset:" in message  # the file (or the in-memory dataset) is named


def test_refusals_name_the_variable_and_the_coordinate(tmp_path: Path) -> None:
    cases = [
        (lambda p: at_nodes(-9.99, (5, 5)), {}, "uo", "longitude"),
        (nan_nodes(*[(4, i) for i in range(N)]), {}, "uo", "longitude"),
        (numeric_times(np.arange(4.0)), {}, "uo", "time"),
        (lambda p: base(), {"origin": (0.0, 0.0)}, None, "origin"),
        (latitudes(95.0 + 0.1 * np.arange(N)), {}, "uo", "latitude"),
        (xy(np.arange(N), np.arange(N), {}, {}), {}, "uo", "x"),
        (lambda p: base(), {"variables": ("uo", "uo")}, "uo", None),
    ]
    for make, options, variable, coordinate in cases:
        with pytest.raises(GriddedDataError) as caught:
            load(make, tmp_path, options)
        assert caught.value.variable == variable and caught.value.coordinate == coordinate, str(caught.value)


def test_a_directory_through_a_source(tmp_path: Path) -> None:
    with pytest.raises(GriddedDataError, match="is a directory"):
        GriddedSource(path=str(tmp_path)).load()
    with pytest.raises(FileNotFoundError, match="nowhere"):
        GriddedSource(path=str(tmp_path / "nowhere.nc")).load()


# ----------------------------------------------------------------------------------------------------------------
# Odd input read correctly: (description, maker, options, check of the current)
# ----------------------------------------------------------------------------------------------------------------


def same_current(current: GriddedCurrent) -> None:
    """The current is the one of :func:`velocity` (not the wind, not rescaled)."""
    u, v = velocity()
    np.testing.assert_allclose(current.u, u, rtol=1e-12)
    np.testing.assert_allclose(current.v, v, rtol=1e-12)


def hourly(current: GriddedCurrent) -> None:
    np.testing.assert_allclose(current.times, np.arange(4) * 3600.0)
    same_current(current)


def land_block(rows: slice, columns: slice) -> Callable[[GriddedCurrent], None]:
    def check(current: GriddedCurrent) -> None:
        expected = np.zeros((N, N), dtype=bool)
        expected[rows, columns] = True
        np.testing.assert_array_equal(current.land_nodes, expected)
        assert np.all(current.u[:, expected] == 0.0) and np.isfinite(current.u).all()

    return check


def on_index_axes(current: GriddedCurrent) -> None:
    metres_per_degree = EARTH_RADIUS * math.pi / 180.0
    assert current.origin == pytest.approx((5.3, 43.2))
    np.testing.assert_allclose(np.diff(current.x), 0.02 * metres_per_degree * math.cos(math.radians(43.2)))
    np.testing.assert_allclose(np.diff(current.y), 0.02 * metres_per_degree)
    same_current(current)


def starts_six_hours_in(current: GriddedCurrent) -> None:
    assert current.times[0] == 0.0 and current.end_time == 12 * 3600.0
    assert current.start_label.startswith("2024-06-01 06:00")


ACCEPTED: list[tuple[str, Callable[[Path], Any], dict[str, Any], Callable[[GriddedCurrent], None]]] = [
    ("time_units='hours' for numbers without units", numeric_times(np.arange(4.0)), {"time_units": "hours"}, hourly),
    (
        "time_units read on the file's numbers",
        lambda tmp_path: Written(base(), {"time": {"units": "hours since 2024-03-01"}}),
        {"time_units": "hours"},
        hourly,
    ),
    (
        "packed in memory, decoded by its scale_factor",
        packed_in_memory(300),
        {},
        lambda current: np.testing.assert_allclose(current.u[:, 5, 5], 0.3),
    ),
    ("time_units='s'", numeric_times(np.arange(4.0) * 3600.0), {"time_units": "s"}, hourly),
    ("time_units='min', in memory", numeric_times(np.arange(4.0) * 60, memory=True), {"time_units": "min"}, hourly),
    (
        "time_units overriding the file's wrong units",
        numeric_times(np.arange(4.0), "days since 2024-03-01"),
        {"time_units": "hours since 2024-03-01"},
        hourly,
    ),
    (
        "time_units with a date: a start date",
        numeric_times(np.arange(4.0) / 24.0),
        {"time_units": "days since 2024-03-01", "start": "2024-03-01T01:30"},
        lambda current: np.testing.assert_allclose(current.times, (np.arange(3) - 0.5) * 3600.0, atol=1e-6),
    ),
    ("hours without 'since' (CF units)", numeric_times(np.arange(4.0), "hours"), {}, hourly),
    (
        "a noleap calendar, start a string",
        numeric_times(np.arange(4.0) * 6, "hours since 2024-06-01", "noleap"),
        {"start": "2024-06-01T06:00"},
        starts_six_hours_in,
    ),
    (
        "a noleap calendar, start a numpy.datetime64",
        numeric_times(np.arange(4.0) * 6, "hours since 2024-06-01", "noleap"),
        {"start": np.datetime64("2024-06-01T06:00")},
        starts_six_hours_in,
    ),
    (
        "a 360-day calendar in months",
        numeric_times(np.arange(4.0), "months since 2024-01-01", "360_day"),
        {},
        lambda current: np.testing.assert_allclose(current.times, np.arange(4) * 30 * 86400.0),
    ),
    (
        "standard names win over the bare names of the wind",
        renamed(
            eastward=(EAST, "u"),
            northward=(NORTH, "v"),
            u=({"standard_name": "eastward_wind"}, "wind_u"),
            v=({"standard_name": "northward_wind"}, "wind_v"),
        ),
        {},
        same_current,
    ),
    (
        "standard names win over bare names without any",
        renamed(eastward=(EAST, "u"), northward=(NORTH, "v"), u=({}, "wind_u"), v=({}, "wind_v")),
        {},
        same_current,
    ),
    (
        "known names with standard names win over other standard-name pairs",
        renamed(uo=(EAST, "u"), vo=(NORTH, "v"), utotal=(EAST, "wind_u"), vtotal=(NORTH, "wind_v")),
        {},
        same_current,
    ),
    (
        "one family of standard names wins a mixed-family pairing",
        renamed(east=(EAST, "u"), north=(NORTH, "v"), y_other=({"standard_name": "sea_water_y_velocity"}, "wind_v")),
        {},
        same_current,
    ),
    (
        "sea_water_x_velocity / sea_water_y_velocity",
        renamed(
            ux=({"standard_name": "sea_water_x_velocity"}, "u"), vy=({"standard_name": "sea_water_y_velocity"}, "v")
        ),
        {},
        same_current,
    ),
    (
        "a standard-named east and a bare-named north",
        renamed(east=(EAST, "u"), v=({}, "v")),
        {},
        same_current,
    ),
    (
        "x/y indices with 1-D lon(x) and lat(y) coordinates",
        xy(
            np.arange(N),
            np.arange(N),
            {},
            {},
            lon=(("x",), LON, {"units": "degrees_east"}, True),
            lat=(("y",), LAT, {"units": "degrees_north"}, True),
        ),
        {},
        on_index_axes,
    ),
    (
        "x/y dims without values and lon(x)/lat(y) variables",
        xy(
            None,
            None,
            {},
            {},
            longitude=(("x",), LON, {"standard_name": "longitude"}, False),
            latitude=(("y",), LAT, {"standard_name": "latitude"}, False),
        ),
        {},
        on_index_axes,
    ),
    (
        "x/y holding degrees with units 'degrees'",
        xy(LON, LAT, {"units": "degrees"}, {"units": "degrees"}),
        {},
        on_index_axes,
    ),
    (
        "−9.99 over a 3 × 3 block, valid_range ±5: land",
        lambda tmp_path: at_nodes(-9.99, (slice(0, 3), slice(8, 11)), valid_range=np.array([-5.0, 5.0])),
        {},
        land_block(slice(0, 3), slice(8, 11)),
    ),
    (
        "int16 packed fill over a 2 × 4 block: land",
        lambda tmp_path: Written(
            at_nodes(-32.767, (slice(4, 6), slice(3, 7))),
            {name: {"dtype": "int16", "scale_factor": 0.001, "_FillValue": None} for name in ("uo", "vo")},
        ),
        {},
        land_block(slice(4, 6), slice(3, 7)),
    ),
    (
        "a 2 × 2 NaN island at every time",
        nan_nodes((4, 4), (4, 5), (5, 4), (5, 5)),
        {},
        land_block(slice(4, 6), slice(4, 6)),
    ),
    (
        "a NaN coast one node wide along the data's edge",
        nan_nodes(*[(j, N - 1) for j in range(N)]),
        {},
        land_block(slice(None), slice(N - 1, N)),
    ),
    (
        "a NaN row where the mask says land",
        nan_nodes(*[(4, i) for i in range(N)], mask=mask_land_row(4)),
        {},
        land_block(slice(4, 5), slice(None)),
    ),
    (
        "a current direction in degrees beside the velocity (not a curvilinear grid)",
        lambda tmp_path: base().assign(
            direction=(DIMS, np.degrees(np.arctan2(*velocity()[::-1])), {"units": "degree", "long_name": "direction"})
        ),
        {},
        same_current,
    ),
    (
        "a current just under MAX_CURRENT_SPEED",
        lambda tmp_path: at_nodes(0.99 * MAX_CURRENT_SPEED / math.sqrt(2), (5, 5)),
        {},
        lambda current: None,
    ),
]


@pytest.mark.parametrize(("description", "make", "options", "check"), ACCEPTED, ids=[row[0] for row in ACCEPTED])
def test_accepted(
    description: str,
    make: Callable[[Path], Any],
    options: dict[str, Any],
    check: Callable[[GriddedCurrent], None],
    tmp_path: Path,
) -> None:
    check(load(make, tmp_path, options))


def test_time_units_through_a_source(tmp_path: Path) -> None:
    path = tmp_path / "hours.nc"
    numeric_times(np.arange(4.0))(tmp_path).to_netcdf(path)
    hourly(GriddedSource(path=str(path), time_units="hours").load())
    with pytest.raises(TypeError, match="time_units"):
        GriddedSource(path=str(path), time_units=3)  # type: ignore[arg-type]


def test_project_lonlat_wraps_at_180() -> None:
    x, y = project_lonlat(np.array([179.9, -179.9]), np.array([0.0, 0.0]), (179.9, 0.0))
    assert x[1] - x[0] == pytest.approx(0.2 * EARTH_RADIUS * math.pi / 180.0, rel=1e-9) and y.tolist() == [0.0, 0.0]
    x, _ = project_lonlat(np.array([-179.9, 179.9]), 0.0, (-179.9, 0.0))
    assert x[1] == pytest.approx(-0.2 * EARTH_RADIUS * math.pi / 180.0, rel=1e-9)
    # either convention of the longitudes gives the same metres
    a, _ = project_lonlat(np.array([355.0, 5.0]), 10.0, (0.0, 10.0))
    b, _ = project_lonlat(np.array([-5.0, 5.0]), 10.0, (360.0, 10.0))
    np.testing.assert_allclose(a, b, rtol=1e-12)
    assert a[0] == pytest.approx(-a[1])


def test_data_across_the_date_line(tmp_path: Path) -> None:
    lon = np.round(179.9 + 0.02 * np.arange(N), 10)
    lon = np.where(lon > 180.0, lon - 360.0, lon)  # 179.9 … 180.0, −179.98 … −179.7
    dataset = base().assign_coords(longitude=("longitude", lon, {"units": "degrees_east"}))
    current = GriddedCurrent.from_dataset(dataset, origin=(-179.9, 43.2))
    spacing = 0.02 * EARTH_RADIUS * math.pi / 180.0 * math.cos(math.radians(43.2))
    np.testing.assert_allclose(np.diff(current.x), spacing, rtol=1e-9)
    assert current.x[-1] - current.x[0] == pytest.approx(10 * spacing)
    x, _ = project_lonlat(np.array([179.9, -179.9]), 43.2, current.origin)
    np.testing.assert_allclose(x, [current.x[0], current.x[-1]], atol=1e-6)
