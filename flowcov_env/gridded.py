"""Gridded ocean currents from NetCDF data (xarray), with land: :class:`GriddedCurrent`.

A :class:`GriddedCurrent` is a spatially varying current (a :class:`~flowcov_env.currents.SpatialCurrentField`,
``is_uniform = False``: for the travel-time partition, not the flow-warped one) sampled on a
rectilinear grid of nodes (x, y), possibly of uneven spacing, at a sequence of times. Between the nodes
it is **bilinear** in space and **linear** in time; before the first sample and after the last it holds
the nearest sample, and outside the grid it holds the value at the nearest edge. Only rectilinear grids
are supported: a curvilinear grid (2-D longitude/latitude, ROMS' ``lon_rho``) must be regridded first,
and so must a staggered one (u and v on different nodes).

**Loading.** :meth:`GriddedCurrent.from_path` opens a NetCDF file with xarray (engine netCDF4 or h5netcdf,
the ``ocean`` extra: ``pip install "flowcov_env[ocean]"``) and :meth:`GriddedCurrent.from_dataset` reads
an ``xarray.Dataset``; a directory, an empty file or a file of another format is refused naming the path and
what it is. Recognised, in this order:

* velocity: by ``standard_name`` first, ``eastward_sea_water_velocity``/``northward_sea_water_velocity``
  (also ``surface_…``, ``sea_water_x_velocity``/``sea_water_y_velocity``): the pair that also has known
  names, then a pair of one family, then any pair; then by name, ``uo``/``vo`` (CMEMS/Copernicus),
  ``water_u``/``water_v`` (HYCOM), ``u``/``v`` (ROMS-like), unless their ``standard_name`` says they are
  something else (``eastward_wind``). Two pairs that match at the same rank are refused naming both.
  ``variables=`` names them explicitly (two different variables, eastward first: refused against their
  standard names). Real numbers only (complex or boolean data are refused). Units ``m/s`` (``m s-1``,
  ``m.s-1``, ``meter second-1``, …), ``cm/s`` (× 0.01) or knots; anything else, or no ``units`` attribute,
  is refused unless ``velocity_units=`` says what they are.
* missing values: packed data (``scale_factor``/``add_offset``) are unpacked; a value equal to the
  ``_FillValue`` or a ``missing_value`` (a number or a list; neither declared: the netCDF default fill of the
  stored type, −32767 for int16), or outside ``valid_range`` (else ``valid_min``/``valid_max``; in the
  stored numbers when they are integers of packed data) is NaN, then land or missing data (**Land**). A
  speed above :data:`MAX_CURRENT_SPEED` (10 m/s) at a sea node is refused naming the variable, the node and
  the time: an undeclared fill value or wrong units.
* horizontal axes: longitude/latitude in degrees (``longitude``/``lon``/``latitude``/``lat``, or any name
  with ``units`` ``degrees_east``/``degrees_north`` or that ``standard_name``, or ``x``/``y`` with ``units``
  ``degrees``), latitudes within ±90°; or x/y in metres (``x``/``y`` or
  ``projection_x_coordinate``/``projection_y_coordinate``; ``units`` m or km, none read as m), each
  spanning at least :data:`MIN_XY_EXTENT` (100 m: less is degrees or grid indices without units). x/y
  without units that have 1-D longitudes ``lon(x)`` and latitudes ``lat(y)`` (coordinates or variables) are
  grid indices: the longitudes and latitudes are read instead.
* ``time``: dates (CF-decoded datetimes, cftime dates), or numbers whose units say what they are: a
  duration (s, min, h, days) or ``<unit> since <date>`` (decoded in the axis' ``calendar``); numbers without
  units are refused unless ``time_units=`` gives them (it also overrides wrong ones), and ``months``/
  ``years`` (not a fixed duration) are refused but in a 360-day calendar. NaN or NaT is refused naming the
  axis. Episode t = 0 is the dataset's first time, or ``start`` (a date, read in the axis' calendar, or a
  number of seconds after the first time).
* ``depth``: the surface level (the level of least ``|depth|``), or the level nearest ``depth=``.
* a land mask: ``land_binary_mask``/``lsm``/``landmask`` (1 = land), ``sea_binary_mask``/``tmask``/
  ``mask_rho``/``mask`` (1 = sea, the CMEMS/NEMO/ROMS convention), by name or ``standard_name``; a mask
  with ``flag_values``/``flag_meanings`` naming ``land`` is read by those. ``mask=`` names it, or
  ``mask=False`` ignores any.

**Projection.** Longitude λ and latitude φ become local metres by the equirectangular projection about
an origin (λ₀, φ₀): x = R·cos φ₀·(λ − λ₀), y = R·(φ − φ₀), angles in radians, R = 6 371 km (the mean Earth
radius). The origin is ``origin=`` if given, else the centre of ``region_lonlat`` if given, else the centre
of the data's extent; a ``region`` in metres is in that frame. ``origin=`` must be finite and lie within
:data:`ORIGIN_MARGIN` (0.5°) of the data's longitude/latitude box, and any origin within ±(90° −
:data:`POLE_MARGIN`) = ±85° of latitude; both are refused naming ``origin``. Over the few tens of km of a
coverage region the projection's error in distance is below 0.1 %; x/y data in metres are used as they are.
:func:`project_lonlat` takes λ − λ₀ the short way round (179.9° and −179.9° are 0.2° apart).

**Axes.** Every axis must be strictly monotone. A strictly *decreasing* spatial axis (latitude from north
to south is common) is reversed; a decreasing or repeating time axis, and a spatial axis that goes up and
down, are refused naming the axis. Longitudes that wrap (…, 359.9, 0.1, …) are unwrapped, and a
``region_lonlat`` in the other convention (−180…180 against 0…360) is shifted by 360°.

**Land.** A node is land where u and v are NaN in the first time step of the episode's window and at
every time after it, and, with a mask, where the mask says so (the velocity there is ignored); without a
mask, the NaN must be land-shaped: a patch at least two nodes wide somewhere (it holds a 2 × 2 block of NaN
nodes; the edge of the nodes read counts as continuing beyond it, so a coast along it is land). Anything
else is missing data, refused naming the variable, where it happens and how many nodes: NaN at some times
but not others (with the first time it differs), in u but not v, at a node the mask calls sea, and, without
a mask, an isolated NaN node or a NaN patch one node wide everywhere (a stripe across open water, a speck).
Land nodes carry w = 0 (a no-slip coast: the stream slows towards the shore, and the sample maxima still
bound the speed). A point is land when the bilinear weights of its four surrounding nodes put more than half
on land nodes (:meth:`GriddedCurrent.land`; on a coast between a land and a sea node, the nearer one
decides), and ``velocity`` is exactly 0 there.

**Region.** ``region`` (x_min, x_max, y_min, y_max) m, or ``region_lonlat`` (lon_min, lon_max, lat_min,
lat_max) degrees, must lie within the data's nodes; the data are cropped to the nodes that cover it. A
region outside the data, or an episode (``duration=`` or :meth:`GriddedCurrent.check_episode`) that ends
after the last time, is refused naming the coordinate and both extents.

**Speed.** Everything an evaluation needs is tabulated once: for every cell and time interval one row of
its four corners' (u, v, land flag) at both ends of the interval, so that :meth:`GriddedCurrent.velocity` gathers
one row per point after locating it in O(1) without a search (arithmetic on an evenly spaced axis, a
table of buckets no wider than the narrowest interval on an uneven one). In numpy, 8 points take about
25 µs and a 64 × 64 grid about 0.3 ms (one core); the table takes 192 bytes per cell and time interval.

**In a scenario.** ``make_scenario("dataset", current={"kind": "gridded", "path": "coast.nc", ...})`` reads
the file through a :class:`GriddedSource` (the keyword arguments of :meth:`GriddedCurrent.from_path`, checked
like every override); the scenario's region defaults to the current's (:mod:`flowcov_env.scenarios`).

Every refusal of the data is a :class:`GriddedDataError` (a ``ValueError``) whose ``variable`` and
``coordinate`` attributes name what the message names.
"""

from __future__ import annotations

import datetime
import math
import numbers
import os
import re
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from flowcov_env.currents import SpatialCurrentField
from flowcov_env.validation import FieldTypeError, FieldValueError, check_values, require

if TYPE_CHECKING:  # xarray is the optional ``ocean`` extra
    import xarray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

__all__ = [
    "EARTH_RADIUS",
    "MAX_CURRENT_SPEED",
    "MIN_XY_EXTENT",
    "ORIGIN_MARGIN",
    "POLE_MARGIN",
    "GriddedCurrent",
    "GriddedDataError",
    "GriddedSource",
    "project_lonlat",
]

#: Mean Earth radius of the equirectangular projection, m.
EARTH_RADIUS = 6_371_000.0
#: The fastest current read from data, m/s: the fastest tidal races run at about 5 m/s, so a speed above this
#: at a sea node is an undeclared fill value or wrong units, and is refused naming the variable, node and time.
MAX_CURRENT_SPEED = 10.0
#: How far (degrees of longitude or latitude) ``origin=`` may lie outside the data's longitude/latitude box:
#: beyond, the frame's scale of x (cos φ₀) is another latitude's (0.5° off at 48° N stretches x by 1 %).
ORIGIN_MARGIN = 0.5
#: How near a pole (degrees) the projection's origin may be: |φ₀| ≤ 90° − this (cos φ₀, the scale of x, tends to 0).
POLE_MARGIN = 5.0
#: The least extent of an x/y axis in metres, m: a smaller one is degrees (or grid indices) without units.
MIN_XY_EXTENT = 100.0

_EAST_NAMES = ("uo", "water_u", "u")
_NORTH_NAMES = ("vo", "water_v", "v")
_EAST_STANDARD_NAMES = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity", "sea_water_x_velocity")
_NORTH_STANDARD_NAMES = (
    "northward_sea_water_velocity",
    "surface_northward_sea_water_velocity",
    "sea_water_y_velocity",
)
#: Mask names (or standard names) and the value that marks land.
_MASK_LAND_VALUE = {
    "land_binary_mask": 1.0,
    "lsm": 1.0,
    "landmask": 1.0,
    "land_mask": 1.0,
    "sea_binary_mask": 0.0,
    "tmask": 0.0,
    "mask_rho": 0.0,
    "mask": 0.0,
}
_TIME_UNITS = {"s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "min": 60.0, "minute": 60.0, "minutes": 60.0}
_TIME_UNITS |= {"h": 3600.0, "hr": 3600.0, "hour": 3600.0, "hours": 3600.0, "d": 86400.0, "day": 86400.0}
_TIME_UNITS |= {"days": 86400.0, "secs": 1.0, "mins": 60.0, "hrs": 3600.0}
#: Units of calendar time, not a fixed duration (refused on a time axis, but in a 360-day calendar).
_CALENDAR_UNITS = ("month", "months", "mon", "year", "years", "yr", "common_year", "common_years")
#: The netCDF library's default fill values, by type (used when a variable declares neither ``_FillValue``
#: nor ``missing_value``; not for bytes, which are often flags).
_NETCDF_DEFAULT_FILL = {
    "i2": -32767.0,
    "u2": 65535.0,
    "i4": -2147483647.0,
    "u4": 4294967295.0,
    "i8": -9223372036854775806.0,
    "u8": 18446744073709551614.0,
    "f4": 9.969209968386869e36,
    "f8": 9.969209968386869e36,
}
_LENGTH_UNITS = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0, "km": 1000.0}

AxisKind = Literal["time", "depth", "lon", "lat", "x", "y"]


class GriddedDataError(FieldValueError):
    """Data a :class:`GriddedCurrent` cannot use: a ``ValueError`` whose message names the variable and the
    coordinate concerned, also given as the attributes ``variable`` and ``coordinate`` (``None`` when the
    refusal concerns no one of them).
    """

    def __init__(self, message: str, variable: str | None = None, coordinate: str | None = None) -> None:
        super().__init__(message, coordinate or variable or "")
        self.variable = variable
        self.coordinate = coordinate

    def __reduce__(self) -> tuple[type[GriddedDataError], tuple[str, str | None, str | None]]:  # type: ignore[override]
        return type(self), (str(self), self.variable, self.coordinate)


def project_lonlat(
    lon: FloatArray | float, lat: FloatArray | float, origin: tuple[float, float]
) -> tuple[FloatArray, FloatArray]:
    """Local metres (x east, y north) of longitudes and latitudes (degrees) about ``origin`` (λ₀, φ₀):
    x = R·cos φ₀·(λ − λ₀), y = R·(φ − φ₀) (radians, R = :data:`EARTH_RADIUS`), with λ − λ₀ taken the short way
    round, in [−180°, 180°) (179.9° and −179.9° are 0.2° apart, and either convention, −180…180 or 0…360, works).
    """
    return _project(lon, lat, origin, wrap=True)


def _project(
    lon: FloatArray | float, lat: FloatArray | float, origin: tuple[float, float], wrap: bool
) -> tuple[FloatArray, FloatArray]:
    """:func:`project_lonlat`, with λ − λ₀ as it is when not ``wrap`` (the loader's unwrapped axes)."""
    lon0, lat0 = origin
    scale = math.pi / 180.0 * EARTH_RADIUS
    difference = np.asarray(lon, dtype=np.float64) - lon0
    if wrap:
        difference = difference - 360.0 * np.floor((difference + 180.0) / 360.0)  # exact within ±180°
    x = difference * scale * math.cos(math.radians(lat0))
    y = (np.asarray(lat, dtype=np.float64) - lat0) * scale
    return x, y


# ----------------------------------------------------------------------------------------------------------------
# Locating points on an axis without a search
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Axis:
    """Nodes of one rectilinear axis and the precomputed tables that find a value's interval in O(1).

    An even axis maps a value to its interval arithmetically; an uneven one through a table of buckets no
    wider than its narrowest interval (each bucket meets at most two intervals: one comparison decides).

    Attributes:
        nodes: strictly increasing node coordinates (≥ 2), in the axis' unit.
    """

    nodes: FloatArray
    first: float = field(init=False)
    even: bool = field(init=False)
    inverse_step: float = field(init=False)  # 1 / interval (even) or 1 / bucket width (uneven)
    table: IntArray = field(init=False)  # bucket → interval (uneven axes)
    inverse_widths: FloatArray = field(init=False)

    #: Largest bucket table of an uneven axis (its narrowest interval against its length).
    MAX_BUCKETS = 4_000_000

    def __post_init__(self) -> None:
        nodes = self.nodes
        widths = np.diff(nodes)
        length = float(nodes[-1] - nodes[0])
        even = bool(np.all(np.abs(widths - length / widths.size) <= 1e-9 * length))
        object.__setattr__(self, "even", even)
        object.__setattr__(self, "first", float(nodes[0]))
        object.__setattr__(self, "inverse_widths", 1.0 / widths)
        if even:
            object.__setattr__(self, "inverse_step", widths.size / length)
            object.__setattr__(self, "table", np.zeros(0, dtype=np.intp))
            return
        bucket = float(widths.min())
        buckets = math.ceil(length / bucket) + 1
        if buckets > self.MAX_BUCKETS:
            raise ValueError(
                f"an axis of {nodes.size} nodes whose narrowest interval is {bucket:.3g} of {length:.3g} is too "
                f"uneven (more than {self.MAX_BUCKETS} buckets); regrid it"
            )
        starts = nodes[0] + np.arange(buckets) * bucket
        table = np.clip(np.searchsorted(nodes, starts, side="right") - 1, 0, nodes.size - 2)
        object.__setattr__(self, "inverse_step", 1.0 / bucket)
        object.__setattr__(self, "table", table.astype(np.intp))

    def locate(self, values: FloatArray) -> tuple[IntArray, FloatArray]:
        """Interval index i (0 … n − 2) and fraction (0 … 1) of each value, clamped into the axis; NaN
        values get index 0 and a NaN fraction (no warning, and NaN propagates to what they weigh).
        """
        nodes = self.nodes
        last = float(nodes.size - 2)
        # np.minimum/maximum keep NaN (np.clip does too, slower); fmin turns it into the last interval, so
        # that the cast to an index never sees NaN (no warning)
        if self.even:
            scaled = np.minimum(np.maximum((values - self.first) * self.inverse_step, 0.0), last + 1.0)
            index = np.fmin(scaled, last).astype(np.intp)
            return index, scaled - index
        clamped = np.minimum(np.maximum(values, self.first), float(nodes[-1]))
        bucket = np.fmin((clamped - self.first) * self.inverse_step, float(self.table.size - 1)).astype(np.intp)
        index = self.table[bucket]
        index = np.minimum(index + (clamped >= nodes[index + 1]), int(last))
        return index, (clamped - nodes[index]) * self.inverse_widths[index]

    def locate_scalar(self, value: float) -> tuple[int, float]:
        """:meth:`locate` of one finite value, in plain Python (a scalar time, every step)."""
        nodes = self.nodes
        value = min(max(value, float(nodes[0])), float(nodes[-1]))
        if self.even:
            scaled = (value - float(nodes[0])) * self.inverse_step
            index = min(int(scaled), nodes.size - 2)
            return index, scaled - index
        index, fraction = self.locate(np.asarray([value]))
        return int(index[0]), float(fraction[0])


# ----------------------------------------------------------------------------------------------------------------
# The current
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class GriddedCurrent(SpatialCurrentField):
    """A current sampled on a rectilinear grid: bilinear in space, linear in time, 0 on land (module docs).

    Build one from data with :meth:`from_path` or :meth:`from_dataset`, or from arrays directly.

    Attributes:
        x: (nx,) node x, m, strictly increasing (≥ 2 nodes).
        y: (ny,) node y, m, strictly increasing (≥ 2 nodes).
        times: (nt,) sample times, s after the episode's start (t = 0), strictly increasing; one sample is a
            steady current. The first may be < 0 (the sample before a ``start`` between two samples).
        u: (nt, ny, nx) eastward (x) velocity, m/s, finite (land nodes: any value, read as 0).
        v: (nt, ny, nx) northward (y) velocity, m/s, finite.
        land_nodes: (ny, nx) True at land nodes.
        region: (x_min, x_max, y_min, y_max) m, the region the data were chosen for, within the nodes.
        origin: (λ₀, φ₀) degrees, the projection's origin (x = y = 0), or None for data in metres.
        start_label: the dataset time at t = 0 (ISO date, or seconds on the file's axis), for messages.
        time_extent_label: the dataset's time axis, first to last, for messages.
        source: where the data came from (path and variable names), for messages.
    """

    x: FloatArray
    y: FloatArray
    times: FloatArray
    u: FloatArray
    v: FloatArray
    land_nodes: BoolArray
    region: tuple[float, float, float, float]
    origin: tuple[float, float] | None = None
    start_label: str = "t = 0 s"
    time_extent_label: str = ""
    source: str = "arrays"

    _x_axis: _Axis = field(init=False, repr=False)
    _y_axis: _Axis = field(init=False, repr=False)
    _t_axis: _Axis | None = field(init=False, repr=False)
    _pack: FloatArray = field(init=False, repr=False)  # (intervals·cells, 24 or 12): corner values per cell
    _land_pack: FloatArray = field(init=False, repr=False)  # (cells, 4) land flags of each cell's corners
    _speeds: FloatArray = field(init=False, repr=False)  # (nt,) peak sea speed of each sample, m/s

    #: A spatially varying current: read it with :meth:`velocity` (``uniform_velocity`` and ``displacement``
    #: raise ``NotImplementedError``, as for every :class:`~flowcov_env.currents.SpatialCurrentField`).
    is_uniform = False
    state_size = 0

    #: Largest interpolation table (192 bytes per cell and time interval) built, bytes.
    MAX_TABLE_BYTES = 2 * 2**30

    def __post_init__(self) -> None:
        name = type(self).__name__
        x = _increasing(self.x, f"{name}.x", "x", 2)
        y = _increasing(self.y, f"{name}.y", "y", 2)
        times = _increasing(self.times, f"{name}.times", "time", 1)
        shape = (times.size, y.size, x.size)
        land = np.asarray(self.land_nodes)
        if land.dtype != np.bool_ or land.shape != shape[1:]:
            raise GriddedDataError(
                f"{name}.land_nodes must be a boolean array of shape (ny, nx) = {shape[1:]}, got {land.dtype} "
                f"{land.shape}",
                "land_nodes",
            )
        sea = ~land
        if not sea.any():
            raise GriddedDataError(f"{name}.land_nodes: every node is land; choose a region with sea", "land_nodes")
        fields = []
        for label in ("u", "v"):
            values = np.asarray(getattr(self, label), dtype=np.float64)
            if values.shape != shape:
                raise GriddedDataError(
                    f"{name}.{label} must have shape (nt, ny, nx) = {shape}, got {values.shape}", label
                )
            values = np.where(land, 0.0, values)
            if not np.isfinite(values).all():
                k, j, i = np.argwhere(~np.isfinite(values))[0]
                raise GriddedDataError(
                    f"{name}.{label} is not finite at the sea node x = {x[i]:.1f} m, y = {y[j]:.1f} m, "
                    f"t = {times[k]:.6g} s",
                    label,
                    "x",
                )
            fields.append(values)
        u, v = fields
        x_min, x_max, y_min, y_max = (float(value) for value in self.region)
        if not (
            x_min < x_max and y_min < y_max and x[0] <= x_min and x_max <= x[-1] and y[0] <= y_min and y_max <= y[-1]
        ):
            raise GriddedDataError(
                f"{name}.region must be (x_min, x_max, y_min, y_max) with max > min within the nodes "
                f"x [{x[0]:.1f}, {x[-1]:.1f}] m, y [{y[0]:.1f}, {y[-1]:.1f}] m, got {self.region}",
                "region",
            )
        for label, value in (("x", x), ("y", y), ("times", times), ("u", u), ("v", v), ("land_nodes", land)):
            value = np.ascontiguousarray(value)
            value.setflags(write=False)
            object.__setattr__(self, label, value)
        object.__setattr__(self, "region", (x_min, x_max, y_min, y_max))
        if self.origin is not None:
            object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))

        nt, ny, nx = shape
        channels = 24 if nt > 1 else 12
        size = max(nt - 1, 1) * (ny - 1) * (nx - 1) * channels * 8
        if size > self.MAX_TABLE_BYTES:
            raise GriddedDataError(
                f"{name}: {nx} × {ny} nodes × {nt} times need a {size / 2**30:.1f} GiB interpolation table (more "
                f"than {self.MAX_TABLE_BYTES / 2**30:.0f} GiB): choose a smaller region or a shorter time window",
                "u",
            )
        # The corner values of every cell, (u, v, land flag) × (y0 x0, y0 x1, y1 x0, y1 x1), and for a time
        # interval those of its two ends: one row gathered per point holds everything it needs.
        flags = np.broadcast_to(land.astype(np.float64), shape)
        per_time = np.stack([u, v, flags])  # (3, nt, ny, nx)
        corners = np.stack(
            [per_time[..., :-1, :-1], per_time[..., :-1, 1:], per_time[..., 1:, :-1], per_time[..., 1:, 1:]], axis=-1
        ).reshape(3, nt, (ny - 1) * (nx - 1), 4)
        if nt > 1:
            corners_pair = np.concatenate([corners[:, :-1], corners[:, 1:]], axis=-1)  # (3, nt − 1, cells, 8)
        else:
            corners_pair = corners
        pack = np.moveaxis(corners_pair, 0, -2)  # (intervals, cells, 3, corners)
        object.__setattr__(self, "_pack", np.ascontiguousarray(pack.reshape(-1, channels)))
        object.__setattr__(self, "_land_pack", np.ascontiguousarray(corners[2, 0]))
        x_axis, y_axis = _Axis(x), _Axis(y)
        object.__setattr__(self, "_x_axis", x_axis)
        object.__setattr__(self, "_y_axis", y_axis)
        object.__setattr__(self, "_t_axis", None if nt == 1 else _Axis(times))
        object.__setattr__(self, "_speeds", np.hypot(u, v).reshape(times.size, -1).max(axis=1))

    def __repr__(self) -> str:
        nt, ny, nx = self.u.shape
        return (
            f"{type(self).__name__}({self.source}: {nx} × {ny} nodes × {nt} times, region={self.region} m, "
            f"origin={self.origin}, start={self.start_label!r})"
        )

    # ------------------------------------------------------------------------------------------------------------
    # Reading
    # ------------------------------------------------------------------------------------------------------------

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) m of the nodes (the data kept: the region and the nodes about it)."""
        return float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1])

    @property
    def is_steady(self) -> bool:
        """Whether the current has one sample in time (it never changes): the travel-time partition samples
        it once.
        """
        return self.times.size == 1

    @property
    def end_time(self) -> float:
        """The last sample's time, s after the start (inf for a steady current: it holds forever)."""
        return math.inf if self.times.size == 1 else float(self.times[-1])

    def _cells(self, points: FloatArray) -> tuple[IntArray, FloatArray]:
        """The cell (…) of each point (…, 2) m, clamped into the grid, and its bilinear weights (…, 4) of the
        corners (y0 x0, y0 x1, y1 x0, y1 x1); a NaN point gets a valid cell and NaN weights.
        """
        ix, fx = self._x_axis.locate(points[..., 0])
        iy, fy = self._y_axis.locate(points[..., 1])
        gx, gy = 1.0 - fx, 1.0 - fy
        products = (gx * gy, fx * gy, gx * fy, fx * fy)
        weights = np.concatenate([product[..., None] for product in products], axis=-1)  # np.stack, faster
        return iy * (self.x.size - 1) + ix, weights

    def _sample(self, points: FloatArray, t: FloatArray | float) -> FloatArray:
        """(u, v, land weight) interpolated at ``points`` (…, P, 2) and ``t``: (…, P, 3)."""
        rows, weights = self._cells(points)
        if self._t_axis is not None:
            cells = (self.x.size - 1) * (self.y.size - 1)
            t_arr = np.asarray(t, dtype=np.float64)
            if t_arr.ndim == 0:
                k, ft = self._t_axis.locate_scalar(float(t_arr))
                rows = rows + k * cells
                weights = np.concatenate([weights * (1.0 - ft), weights * ft], axis=-1)
            else:
                k, ft = self._t_axis.locate(t_arr)
                rows = rows + (k * cells)[..., None]
                ft = ft[..., None, None]
                weights = np.concatenate([weights * (1.0 - ft), weights * ft], axis=-1)
                rows = np.broadcast_to(rows, weights.shape[:-1])
        values = np.take(self._pack, rows, axis=0)  # (…, 3 × corners): u of each corner, then v, then land
        return np.einsum("...ck,...k->...c", values.reshape(weights.shape[:-1] + (3, -1)), weights)

    def velocity(self, state: FloatArray, points: FloatArray, t: FloatArray | float) -> FloatArray:
        """The current w at ``points`` (``(*batch, P, 2)``, m) and time ``t`` (a scalar, or an array of the batch
        shape, s): m/s, shape ``(*batch, P, 2)``; exactly 0 at land points (:meth:`land`).
        """
        sample = self._sample(np.asarray(points, dtype=np.float64), t)
        return sample[..., :2] * (sample[..., 2:] <= 0.5)  # NaN points stay NaN

    def land(self, points: FloatArray) -> BoolArray:
        """True where ``points`` (…, 2) m are land: more than half their bilinear weight on land nodes."""
        cell, weights = self._cells(np.asarray(points, dtype=np.float64))
        flags = np.take(self._land_pack, cell, axis=0)
        return np.einsum("...k,...k->...", weights, flags) > 0.5

    @property
    def has_land(self) -> bool:
        """Whether any node of the data is land."""
        return bool(self._land_pack.any())

    def land_fraction(self, cells: int = 256) -> float:
        """The fraction of :attr:`region` that is land, on a ``cells × cells`` grid of midpoints."""
        x_min, x_max, y_min, y_max = self.region
        xs = x_min + (np.arange(cells) + 0.5) * (x_max - x_min) / cells
        ys = y_min + (np.arange(cells) + 0.5) * (y_max - y_min) / cells
        return float(self.land(np.stack(np.meshgrid(xs, ys), axis=-1)).mean())

    def max_speed(self, horizon: float) -> float:
        """The peak sea speed over the samples that 0 ≤ t ≤ ``horizon`` s interpolates (and the last sample,
        held after it), m/s: a bound, since bilinear and linear interpolation are convex combinations.
        """
        times = self.times
        first = max(int(np.searchsorted(times, 0.0, side="right")) - 1, 0)
        last = int(np.searchsorted(times, max(float(horizon), 0.0), side="left"))
        return float(self._speeds[first : min(last, times.size - 1) + 1].max())

    def check_episode(self, duration: float) -> None:
        """Refuse (:class:`GriddedDataError` naming ``time``) an episode of ``duration`` s that ends after the
        last sample (a steady current covers any).
        """
        if not duration <= self.end_time * (1.0 + 1e-12) + 1e-9:
            raise GriddedDataError(
                f"time: an episode of {duration:.6g} s from {self.start_label} needs data until t = {duration:.6g} "
                f"s, but the data's time axis ({self.time_extent_label}) ends at t = {self.end_time:.6g} s; "
                f"shorten the episode or start earlier",
                "time",
                "time",
            )

    # ------------------------------------------------------------------------------------------------------------
    # Loading
    # ------------------------------------------------------------------------------------------------------------

    @classmethod
    def from_path(
        cls,
        path: str | os.PathLike[str],
        region: tuple[float, float, float, float] | None = None,
        *,
        engine: str | None = None,
        **options: Any,
    ) -> GriddedCurrent:
        """Load a NetCDF file with xarray (``engine``: ``"netcdf4"``, ``"h5netcdf"`` or None, xarray's
        choice); only the region's and the episode's part of the file is read. ``options`` are those of
        :meth:`from_dataset`.

        The times are decoded by xarray, or by the loader when xarray cannot (units it refuses are then
        refused naming the time axis) and when ``time_units`` is given (the file's numbers in those units).

        Raises:
            FileNotFoundError: nothing at ``path``.
            GriddedDataError: ``path`` is a directory, an empty file or not a NetCDF file (naming the path),
                or data that cannot be used (:meth:`from_dataset`).
        """
        xr = _xarray()
        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path}: no such file (the NetCDF file of the current)")
        if os.path.isdir(path):
            raise GriddedDataError(f"{path}: is a directory, not a NetCDF file")
        if os.path.getsize(path) == 0:
            raise GriddedDataError(f"{path}: is an empty file (0 bytes), not a NetCDF file")
        own_times = {"decode_times": False, "decode_timedelta": False}
        try:
            dataset = xr.open_dataset(path, engine=engine, **(own_times if options.get("time_units") else {}))
        except (OSError, ValueError, RuntimeError, TypeError) as error:
            try:  # times xarray cannot decode ("months since …"): the loader decodes the time axis, or says why not
                dataset = xr.open_dataset(path, engine=engine, **own_times)
            except (OSError, ValueError, RuntimeError, TypeError):
                raise GriddedDataError(f"{path}: {_not_netcdf(path, engine, error)}") from error
        with dataset:
            return cls.from_dataset(dataset, region, source=path, **options)

    @classmethod
    def from_dataset(
        cls,
        dataset: xarray.Dataset,
        region: tuple[float, float, float, float] | None = None,
        *,
        region_lonlat: tuple[float, float, float, float] | None = None,
        origin: tuple[float, float] | None = None,
        start: Any = None,
        duration: float | None = None,
        depth: float | None = None,
        variables: tuple[str, str] | None = None,
        mask: str | Literal[False] | None = None,
        velocity_units: str | None = None,
        time_units: str | None = None,
        source: str = "dataset",
    ) -> GriddedCurrent:
        """A current from an ``xarray.Dataset`` (the conventions of the module docstring).

        Args:
            dataset: the data (lazy or loaded; only the part needed is read).
            region: (x_min, x_max, y_min, y_max) m in the projected frame, or None: the data's whole extent.
            region_lonlat: (lon_min, lon_max, lat_min, lat_max) degrees instead of ``region``.
            origin: (λ₀, φ₀) degrees of x = y = 0 (lon/lat data); default the region's centre, else the data's.
            start: the dataset time at t = 0: a date (``"2024-03-01T06:00"``, ``numpy.datetime64``,
                ``datetime``) or seconds after the first time; default the first time.
            duration: the episode's length, s: refused if it ends after the last time.
            depth: the depth level (nearest) to read; default the surface (least ``|depth|``).
            variables: (eastward, northward) variable names, instead of recognising them.
            mask: the land-mask variable's name, ``False`` to ignore any, None to recognise one.
            velocity_units: the velocity units, for variables whose ``units`` attribute is missing or wrong.
            time_units: the units of a numeric time axis (``"hours"``, ``"s"``, ``"days since 2024-01-01"``),
                for one whose ``units`` attribute is missing or wrong; refused for an axis of dates (decoded).
            source: a label for messages and ``repr`` (``from_path`` passes the path).

        Raises:
            GriddedDataError: data that cannot be used (the module docstring lists them); the message names
                the variable and the coordinate.
            TypeError: ``dataset`` is not an ``xarray.Dataset``, or ``start`` a date for a numeric time axis.
        """
        xr = _xarray()
        if not isinstance(dataset, xr.Dataset):
            raise TypeError(f"dataset must be an xarray.Dataset, got {type(dataset).__name__}")
        if region is not None and region_lonlat is not None:
            raise TypeError("give region (m) or region_lonlat (degrees), not both")
        loader = _Loader(dataset, source)
        east, north = loader.velocity_variables(variables)
        axes = loader.axes(east, north)
        current = loader.build(
            cls,
            east,
            north,
            axes,
            region=region,
            region_lonlat=region_lonlat,
            origin=origin,
            start=start,
            depth=depth,
            mask=mask,
            velocity_units=velocity_units,
            time_units=time_units,
        )
        if duration is not None:
            current.check_episode(float(duration))
        return current


#: What ``start`` may be: a date (ISO string, ``numpy.datetime64``, ``datetime``) or seconds after the first time.
StartTime = str | float | np.datetime64 | datetime.datetime | None


@dataclass(frozen=True)
class GriddedSource:
    """What a :class:`GriddedCurrent` is read from: a file and the options of :meth:`GriddedCurrent.from_path`.

    A scenario override ``current={"kind": "gridded", "path": ..., **options}`` is one of these (its keys are
    the fields below, checked by type, unknown ones refused), read by :meth:`load`. The episode's length is
    not a field: the scenario checks its own (``max_cycles × control_period``) against the time axis.

    Attributes:
        path: the NetCDF file (a ``str`` or ``os.PathLike``, kept as a ``str``).
        region: (x_min, x_max, y_min, y_max) m in the projected frame to read, or None: the data's whole extent.
        region_lonlat: (lon_min, lon_max, lat_min, lat_max) degrees instead of ``region``.
        origin: (λ₀, φ₀) degrees of x = y = 0 (lon/lat data); None: the region's centre, else the data's.
        start: the dataset time at t = 0: a date (``"2024-06-01T06:00"``) or seconds after the first time;
            None: the first time.
        depth: the depth level to read (nearest), m; None: the surface (least ``|depth|``).
        variables: (eastward, northward) velocity variable names; None: recognised (module docstring).
        mask: the land-mask variable's name, ``False`` to ignore any, None to recognise one.
        velocity_units: the velocity units, for variables whose ``units`` attribute is missing or wrong.
        time_units: the units of a numeric time axis (``"hours"``, ``"s"``, ``"days since 2024-01-01"``), for
            one whose ``units`` attribute is missing or wrong; None: the file's.
        engine: xarray's NetCDF engine (``"netcdf4"``, ``"h5netcdf"``), None: xarray's choice.
    """

    path: str
    region: tuple[float, float, float, float] | None = None
    region_lonlat: tuple[float, float, float, float] | None = None
    origin: tuple[float, float] | None = None
    start: StartTime = None
    depth: float | None = None
    variables: tuple[str, str] | None = None
    mask: str | Literal[False] | None = None
    velocity_units: str | None = None
    time_units: str | None = None
    engine: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.path, os.PathLike):
            object.__setattr__(self, "path", os.fspath(self.path))
        # every field by its annotation, but start and mask: unions of several types, checked below
        simple = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("start", "mask")}
        for name, value in check_values(type(self), simple).items():
            object.__setattr__(self, name, value)
        require(self, bool(self.path), "path", "a file name (not empty)")
        start = self.start
        if isinstance(start, (bool, np.bool_)) or not (
            start is None or isinstance(start, (str, numbers.Real, np.datetime64, datetime.datetime))
        ):
            raise FieldTypeError(
                f"GriddedSource.start must be None, a date (an ISO string, numpy.datetime64, datetime) or seconds "
                f"after the first time, got {start!r}",
                "start",
            )
        if isinstance(start, numbers.Real):
            require(self, math.isfinite(float(start)) and float(start) >= 0, "start", "≥ 0 s (a finite number)")
            object.__setattr__(self, "start", float(start))
        if not (self.mask is None or self.mask is False or isinstance(self.mask, str)):
            raise FieldTypeError(
                f"GriddedSource.mask must be None, False or a variable name, got {self.mask!r}", "mask"
            )
        if self.region is not None and self.region_lonlat is not None:
            raise FieldValueError(
                "GriddedSource.region_lonlat: give region (m) or region_lonlat (degrees), not both", "region_lonlat"
            )

    def load(self) -> GriddedCurrent:
        """The current read from :attr:`path` (:meth:`GriddedCurrent.from_path`).

        Raises:
            FileNotFoundError: nothing at :attr:`path`.
            GriddedDataError: not a NetCDF file (a directory, an empty file, another format), or data that cannot
                be used (the module docstring).
        """
        if not os.path.exists(self.path):
            raise FileNotFoundError(f"GriddedSource.path: no file {self.path!r} (a NetCDF file of the current)")
        return GriddedCurrent.from_path(
            self.path,
            self.region,
            engine=self.engine,
            region_lonlat=self.region_lonlat,
            origin=self.origin,
            start=self.start,
            depth=self.depth,
            variables=self.variables,
            mask=self.mask,
            velocity_units=self.velocity_units,
            time_units=self.time_units,
        )


def _xarray() -> Any:
    try:
        import xarray
    except ImportError as error:  # pragma: no cover - the extra is installed wherever the tests run
        raise ImportError(
            'GriddedCurrent reads data with xarray: pip install "flowcov_env[ocean]" (xarray and netCDF4)'
        ) from error
    return xarray


#: The signatures NetCDF files begin with: NetCDF-3 (classic, 64-bit offset, 64-bit data) and NetCDF-4 (HDF5).
_NETCDF_SIGNATURES = (b"CDF\x01", b"CDF\x02", b"CDF\x05", b"\x89HDF\r\n\x1a\n")


def _not_netcdf(path: str, engine: str | None, error: Exception) -> str:
    """Why xarray could not open the file at ``path``: not a NetCDF file (what it begins with), or its error."""
    with open(path, "rb") as stream:
        head = stream.read(2048 + 8)
    hdf5 = any(head[offset : offset + 8] == _NETCDF_SIGNATURES[-1] for offset in (0, 512, 1024, 2048))
    if not (hdf5 or head[:4] in _NETCDF_SIGNATURES):
        return (
            f"is not a NetCDF file (it begins {head[:24]!r}; a NetCDF-3 file begins with b'CDF', a NetCDF-4 one "
            f"with b'\\x89HDF')"
        )
    return f"xarray cannot read this NetCDF file (engine {engine or 'of its choice'}): {error}"


def _increasing(values: Any, label: str, coordinate: str, minimum: int) -> FloatArray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.size < minimum or not np.isfinite(array).all():
        raise GriddedDataError(
            f"{label} must be a 1-D array of at least {minimum} finite values, got shape {array.shape}",
            coordinate=coordinate,
        )
    if array.size > 1 and not np.all(np.diff(array) > 0):
        raise GriddedDataError(f"{label} must be strictly increasing", coordinate=coordinate)
    return array


# ----------------------------------------------------------------------------------------------------------------
# Reading a dataset
# ----------------------------------------------------------------------------------------------------------------


def _units_key(units: str) -> str:
    """``units`` reduced to a comparable spelling: ``"meter second-1"`` → ``"ms-1"``, ``"cm/s"`` → ``"cms-1"``."""
    text = units.strip().lower()
    for long, short in (
        ("centimeters", "cm"),
        ("centimetres", "cm"),
        ("centimeter", "cm"),
        ("centimetre", "cm"),
        ("meters", "m"),
        ("metres", "m"),
        ("meter", "m"),
        ("metre", "m"),
        ("seconds", "s"),
        ("second", "s"),
        ("sec", "s"),
    ):
        text = text.replace(long, short)
    for char in " .*^·_":
        text = text.replace(char, "")
    return text.replace("/s", "s-1").replace("s**-1", "s-1")


def _velocity_scale(units: str) -> float | None:
    """m/s per unit of ``units``, None if unknown."""
    key = _units_key(units)
    if key in ("ms-1", "ms1"):
        return 1.0
    if key in ("cms-1", "cms1"):
        return 0.01
    if key in ("kn", "kt", "knot", "knots", "kts"):
        return 1852.0 / 3600.0
    return None


@dataclass(frozen=True)
class _Axes:
    """The dimensions of the velocity variables, by kind (the file's names), and the other size-1 dims."""

    horizontal: tuple[str, str]  # (x-like, y-like) dim names
    metres: bool  # x/y in metres (else longitude/latitude in degrees)
    time: str | None
    depth: str | None
    squeezed: tuple[str, ...]
    coordinates: tuple[str, str]  # the variables of the horizontal values: the dims, or lon(x), lat(y)


class _Loader:
    """The steps of :meth:`GriddedCurrent.from_dataset`, sharing the dataset and its label."""

    def __init__(self, dataset: Any, source: str) -> None:
        self.dataset = dataset
        self.source = source

    # -- variables -------------------------------------------------------------------------------------------------

    def velocity_variables(self, variables: tuple[str, str] | None) -> tuple[str, str]:
        """The (eastward, northward) velocity variables: ``variables``, else recognised (by standard name first)."""
        data = self.dataset.data_vars
        present = sorted(str(name) for name in data)
        if variables is not None:
            if isinstance(variables, str) or len(variables) != 2:
                raise GriddedDataError(
                    f"{self.source}: variables= must be two names (eastward, northward), got {variables!r}",
                    str(variables),
                )
            for name in variables:
                if name not in data:
                    raise GriddedDataError(
                        f"{self.source}: no variable {name!r} (variables=); the dataset has {present}", str(name)
                    )
            east, north = (str(name) for name in variables)
            if east == north:
                raise GriddedDataError(
                    f"{self.source}: variables=({east!r}, {north!r}) names one variable twice; give the eastward and "
                    f"the northward velocity",
                    north,
                )
            for name, wrong, which in ((east, _NORTH_STANDARD_NAMES, "eastward"), (north, _EAST_STANDARD_NAMES, "")):
                standard = str(data[name].attrs.get("standard_name", ""))
                if standard in wrong:
                    raise GriddedDataError(
                        f"{self.source}: variables= gives {name!r} as the {which or 'northward'} velocity, but its "
                        f"standard_name is {standard!r}; give them in the order (eastward, northward)",
                        name,
                    )
            return east, north

        # candidates: by standard name (with its family: plain, surface_, x/y), and by bare name (its convention)
        east_standard: dict[str, int] = {}
        north_standard: dict[str, int] = {}
        east_bare: dict[str, int] = {}
        north_bare: dict[str, int] = {}
        other_meaning = []  # bare names whose standard_name says they are something else
        for key, variable in data.items():
            name, standard = str(key), str(variable.attrs.get("standard_name", "")).strip()
            if standard in _EAST_STANDARD_NAMES:
                east_standard[name] = _EAST_STANDARD_NAMES.index(standard)
            elif standard in _NORTH_STANDARD_NAMES:
                north_standard[name] = _NORTH_STANDARD_NAMES.index(standard)
            for bare, names, own in (
                (east_bare, _EAST_NAMES, east_standard),
                (north_bare, _NORTH_NAMES, north_standard),
            ):
                if name in names:
                    if not standard or name in own:
                        bare[name] = names.index(name)
                    else:
                        other_meaning.append(f"{name!r} has the standard_name {standard!r}")
        known = {(east, north) for east, north in zip(_EAST_NAMES, _NORTH_NAMES, strict=True)}
        standard_pairs = [(e, n) for e in east_standard for n in north_standard]
        levels = (
            ("by standard_name and name", [pair for pair in standard_pairs if pair in known]),
            ("by standard_name", [(e, n) for e, n in standard_pairs if east_standard[e] == north_standard[n]]),
            ("by standard_name", standard_pairs),
            ("by name", [(e, n) for e in east_bare for n in north_bare if east_bare[e] == north_bare[n]]),
            (
                "by standard_name and name",
                [(e, n) for e in east_standard for n in north_bare]
                + [(e, n) for e in east_bare for n in north_standard],
            ),
        )
        for how, pairs in levels:
            if len(pairs) == 1:
                return pairs[0]
            if pairs:
                shown = ", ".join(f"({e!r}, {n!r})" for e, n in pairs[:6]) + (", …" if len(pairs) > 6 else "")
                raise GriddedDataError(
                    f"{self.source}: {len(pairs)} pairs of velocity variables match {how}: {shown}; pass variables= "
                    f"to choose",
                    pairs[0][0],
                )
        others = f" ({'; '.join(other_meaning)}: not a sea-water velocity)" if other_meaning else ""
        for which, names, standard, found in (
            ("eastward", _EAST_NAMES, _EAST_STANDARD_NAMES, {**east_standard, **east_bare}),
            ("northward", _NORTH_NAMES, _NORTH_STANDARD_NAMES, {**north_standard, **north_bare}),
        ):
            if not found:
                raise GriddedDataError(
                    f"{self.source}: no {which} velocity variable: expected one of {', '.join(names)} or a "
                    f"standard_name {' / '.join(standard)} (or pass variables=){others}; the dataset has {present}",
                    names[0],
                )
        east, north = min(east_bare, key=east_bare.get), min(north_bare, key=north_bare.get)  # type: ignore[arg-type]
        raise GriddedDataError(
            f"{self.source}: the velocity variables {east!r} and {north!r} are of different conventions; pass "
            f"variables=",
            north,
        )

    # -- axes ----------------------------------------------------------------------------------------------------

    def _kind(self, dim: Hashable) -> AxisKind | None:
        name = str(dim)
        lower = name.lower()
        coordinate = self.dataset.coords.get(dim)
        attrs = {} if coordinate is None else coordinate.attrs
        units = str(attrs.get("units", "")).strip().lower()
        standard = str(attrs.get("standard_name", "")).lower()
        axis = str(attrs.get("axis", "")).upper()
        if units in ("degrees_east", "degree_east", "degrees_e", "degree_e", "degreese") or standard == "longitude":
            return "lon"
        if units in ("degrees_north", "degree_north", "degrees_n", "degree_n", "degreesn") or standard == "latitude":
            return "lat"
        if standard == "time" or axis == "T" or lower in ("time", "t", "ocean_time"):
            return "time"
        if coordinate is not None and np.issubdtype(coordinate.dtype, np.datetime64):
            return "time"
        if standard in ("depth", "height") or axis == "Z" or lower in ("depth", "deptht", "depthu", "depthv", "z"):
            return "depth"
        if lower in ("longitude", "lon"):
            return "lon"
        if lower in ("latitude", "lat"):
            return "lat"
        degrees = units in ("degree", "degrees", "deg")  # degrees of an axis named or marked x/y
        if standard == "projection_x_coordinate" or lower == "x" or axis == "X":
            return "lon" if degrees else "x"
        if standard == "projection_y_coordinate" or lower == "y" or axis == "Y":
            return "lat" if degrees else "y"
        return None

    @staticmethod
    def _geographic(name: str, variable: Any) -> str | None:
        """``"lon"`` or ``"lat"`` if the variable holds longitudes or latitudes (by units, standard_name or name)."""
        units = str(variable.attrs.get("units", "")).strip().lower()
        standard = str(variable.attrs.get("standard_name", "")).lower()
        lower = name.lower()
        if units in ("degrees_east", "degree_east", "degrees_e", "degree_e") or standard == "longitude":
            return "lon"
        if units in ("degrees_north", "degree_north", "degrees_n", "degree_n") or standard == "latitude":
            return "lat"
        if lower in ("lon", "longitude", "nav_lon"):
            return "lon"
        if lower in ("lat", "latitude", "nav_lat"):
            return "lat"
        return None

    def _lonlat_of(self, horizontal: tuple[str, str], east: str) -> tuple[str, str] | None:
        """The 1-D longitude(x) and latitude(y) variables of x/y axes that are not in metres (no units: grid
        indices), None if there are none; refuses one without the other.
        """
        explicit = []
        for dim in horizontal:
            coordinate = self.dataset.coords.get(dim)
            units = "" if coordinate is None else str(coordinate.attrs.get("units", "")).strip().lower()
            explicit.append(units in _LENGTH_UNITS)
        if all(explicit):
            return None
        found: dict[str, list[str]] = {"lon": [], "lat": []}
        for key, variable in self.dataset.variables.items():
            name = str(key)
            kind = self._geographic(name, variable) if name not in horizontal else None
            if kind == "lon" and tuple(map(str, variable.dims)) == (horizontal[0],):
                found["lon"].append(name)
            if kind == "lat" and tuple(map(str, variable.dims)) == (horizontal[1],):
                found["lat"].append(name)
        if not found["lon"] and not found["lat"]:
            return None
        if len(found["lon"]) != 1 or len(found["lat"]) != 1:
            raise GriddedDataError(
                f"{self.source}: the x/y axes {horizontal} of {east!r} have no units, and the longitudes/latitudes "
                f"along them are ambiguous: longitude variables of {horizontal[0]!r} {found['lon']}, latitude "
                f"variables of {horizontal[1]!r} {found['lat']} (one of each is needed); give the axes units, or "
                f"regrid",
                east,
                horizontal[0] if len(found["lon"]) != 1 else horizontal[1],
            )
        return found["lon"][0], found["lat"][0]

    def axes(self, east: str, north: str) -> _Axes:
        u, v = self.dataset[east], self.dataset[north]
        if set(u.dims) != set(v.dims) or any(u.sizes[d] != v.sizes[d] for d in u.dims):
            raise GriddedDataError(
                f"{self.source}: {north!r} has the dimensions {dict(v.sizes)}, {east!r} {dict(u.sizes)}: u and v "
                f"must share one grid (a staggered grid must be interpolated onto one first)",
                north,
            )
        coordinates = {**dict(self.dataset.coords), **dict(u.coords)}
        for name, coordinate in {**dict(self.dataset.data_vars), **coordinates}.items():
            units = str(coordinate.attrs.get("units", "")).lower()
            if name in coordinates:
                geographic = units.startswith("degree") or str(name).lower().split("_")[0] in (
                    "lon",
                    "lat",
                    "nav",
                    "longitude",
                    "latitude",
                )
            else:  # a data variable: longitudes or latitudes by their units, standard_name or name only
                geographic = self._geographic(str(name), coordinate) is not None
            if coordinate.ndim > 1 and geographic and set(coordinate.dims) <= set(u.dims):
                raise GriddedDataError(
                    f"{self.source}: {east!r} is on a curvilinear grid ({str(name)!r} is {coordinate.ndim}-D); only "
                    f"rectilinear grids (1-D coordinates) are supported: regrid it first",
                    east,
                    str(name),
                )
        kinds: dict[str, str] = {}
        squeezed = []
        for dim in u.dims:
            kind = self._kind(dim)
            if kind is None or kind in kinds:
                if u.sizes[dim] == 1:
                    squeezed.append(str(dim))
                    continue
                reason = "is not a recognised axis" if kind is None else f"is a second {kind} axis"
                raise GriddedDataError(
                    f"{self.source}: the dimension {str(dim)!r} ({u.sizes[dim]} values) of {east!r} {reason} "
                    f"(time, depth, longitude/latitude or x/y)",
                    east,
                    str(dim),
                )
            kinds[kind] = str(dim)
        if "lon" in kinds and "lat" in kinds:
            horizontal, metres = (kinds["lon"], kinds["lat"]), False
        elif "x" in kinds and "y" in kinds:
            horizontal, metres = (kinds["x"], kinds["y"]), True
        else:
            raise GriddedDataError(
                f"{self.source}: {east!r} has no horizontal axes: its dimensions {list(map(str, u.dims))} must "
                f"include longitude and latitude (degrees) or x and y (metres)",
                east,
                ", ".join(map(str, u.dims)),
            )
        coordinates = horizontal
        if metres:  # x/y indices with longitudes and latitudes along them: lon(x), lat(y)
            lonlat = self._lonlat_of(horizontal, east)
            if lonlat is not None:
                coordinates, metres = lonlat, False
        for dim, name in zip(horizontal, coordinates, strict=True):
            if name not in self.dataset.variables:
                raise GriddedDataError(
                    f"{self.source}: the dimension {dim!r} of {east!r} has no coordinate values", east, dim
                )
        return _Axes(horizontal, metres, kinds.get("time"), kinds.get("depth"), tuple(squeezed), coordinates)

    def _spatial_axis(self, dim: str, name: str, kind: str, variable: str) -> tuple[FloatArray, IntArray]:
        """Coordinate values (increasing, in degrees or metres) of ``dim`` (held by the variable ``name``: the
        dim's coordinate, or a lon(x)/lat(y)) and the file indices they come from.
        """
        coordinate = self.dataset[name]
        if coordinate.dtype.kind not in "iuf":
            raise GriddedDataError(
                f"{self.source}: the axis {name!r} of {variable!r} holds {coordinate.dtype} values, not numbers",
                variable,
                name,
            )
        values = np.asarray(coordinate.values, dtype=np.float64)
        if coordinate.ndim != 1 or values.size < 2 or not np.isfinite(values).all():
            bad = int(np.count_nonzero(~np.isfinite(values)))
            raise GriddedDataError(
                f"{self.source}: the axis {name!r} of {variable!r} must have at least 2 values, all finite, got "
                f"{values.size}" + (f" ({bad} not finite)" if bad else ""),
                variable,
                name,
            )
        units = str(coordinate.attrs.get("units", "")).strip().lower()
        if kind in ("x", "y"):
            scale = _LENGTH_UNITS.get(units, None) if units else 1.0
            if scale is None:
                raise GriddedDataError(
                    f"{self.source}: the axis {name!r} has units {units!r}; x/y axes must be in m or km", variable, name
                )
            values = values * scale
            extent = float(values.max() - values.min())
            if extent < MIN_XY_EXTENT:
                raise GriddedDataError(
                    f"{self.source}: the axis {name!r} of {variable!r} spans {extent:.3g} m ({values.min():.6g} to "
                    f"{values.max():.6g}{' m' if units else ', no units: read as m'}), less than the "
                    f"{MIN_XY_EXTENT:g} m of MIN_XY_EXTENT: degrees or grid indices? Give it units (degrees_east/"
                    f"degrees_north for longitudes/latitudes, m or km for metres)",
                    variable,
                    name,
                )
        elif units and not units.startswith("degree") and units != "deg":
            raise GriddedDataError(
                f"{self.source}: the axis {name!r} has units {units!r}; longitude/latitude must be in degrees",
                variable,
                name,
            )
        if kind == "lat" and not np.all(np.abs(values) <= 90.0 + 1e-9):
            raise GriddedDataError(
                f"{self.source}: the latitude axis {name!r} of {variable!r} holds {values.min():.6g}° to "
                f"{values.max():.6g}°: latitudes lie within ±90°",
                variable,
                name,
            )
        if kind == "lon" and not np.all(np.abs(values) <= 720.0):
            raise GriddedDataError(
                f"{self.source}: the longitude axis {name!r} of {variable!r} holds {values.min():.6g}° to "
                f"{values.max():.6g}°: longitudes lie within −180…180° or 0…360° (give metres as x/y, units m)",
                variable,
                name,
            )
        if kind == "lon":  # unwrap a crossing of the date line or of the prime meridian (0…360)
            steps = np.diff(values)
            turns = np.round(-steps / 360.0) * (np.abs(steps) > 180.0)
            values = values + 360.0 * np.concatenate([[0.0], np.cumsum(turns)])
        steps = np.diff(values)
        order = np.arange(values.size)
        if np.all(steps < 0):
            order = order[::-1]
            values = values[::-1]
        elif not np.all(steps > 0):
            where = int(np.argmax(steps <= 0)) if steps[0] > 0 else int(np.argmax(steps >= 0))
            raise GriddedDataError(
                f"{self.source}: the axis {name!r} of {variable!r} is not strictly monotone (at index {where + 1}: "
                f"{values[where]:.6g} then {values[where + 1]:.6g}); only rectilinear grids with ordered axes are "
                f"supported",
                variable,
                name,
            )
        if kind == "lon" and values[-1] - values[0] >= 360.0:
            raise GriddedDataError(
                f"{self.source}: the longitude axis {name!r} of {variable!r} spans {values[-1] - values[0]:.6g}° "
                f"(more than once round the Earth)",
                variable,
                name,
            )
        return values, order

    def _time_axis(
        self, dim: str, variable: str, start: Any, time_units: str | None
    ) -> tuple[FloatArray, float, str, str, Any]:
        """Seconds after the first time of the axis, the start (s on that scale), and labels for messages."""
        coordinate = self.dataset.coords.get(dim)
        if coordinate is None:
            raise GriddedDataError(f"{self.source}: the time axis {dim!r} has no values", variable, dim)
        raw = np.asarray(coordinate.values)
        if raw.ndim != 1 or raw.size == 0:
            raise GriddedDataError(f"{self.source}: the time axis {dim!r} must be 1-D", variable, dim)
        decoded = raw.dtype.kind in "mMO"
        if decoded and time_units is not None:
            raise GriddedDataError(
                f"{self.source}: time_units={time_units!r} given, but the time axis {dim!r} already holds "
                f"{'durations' if raw.dtype.kind == 'm' else 'dates'}, decoded from its units; time_units= is for a "
                f"numeric axis (from_path reads the file's numbers when it is given)",
                variable,
                dim,
            )
        scale = 1.0
        if not decoded:
            raw, scale = self._numeric_times(dim, variable, coordinate, raw, time_units)
        if raw.dtype.kind in "mM":
            missing = np.isnat(raw)
        elif raw.dtype == object:
            missing = np.array([value is None or (isinstance(value, float) and math.isnan(value)) for value in raw])
        else:
            missing = ~np.isfinite(raw)
        if missing.any():
            where = int(np.argmax(missing))
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} of {variable!r} holds {int(missing.sum())} missing time(s) "
                f"(NaN or NaT), the first at index {where} of {raw.size}: every time must be a date or a finite number",
                variable,
                dim,
            )
        dates = raw.dtype.kind == "M" or raw.dtype == object
        if raw.dtype.kind in "mM":
            seconds = (raw - raw[0]) / np.timedelta64(1, "s")
            first = raw[0] if dates else float(raw[0] / np.timedelta64(1, "s"))
            label_of = _date_label(first, dates=dates)
        elif raw.dtype == object:  # cftime dates (a non-standard calendar)
            try:
                seconds = np.array([(value - raw[0]).total_seconds() for value in raw], dtype=np.float64)
            except (TypeError, AttributeError, ValueError) as error:
                raise GriddedDataError(
                    f"{self.source}: the time axis {dim!r} of {variable!r} holds {type(raw[0]).__name__} values, not "
                    f"dates or numbers",
                    variable,
                    dim,
                ) from error
            label_of = _date_label(raw[0], dates=True)
        else:  # numbers in a unit of duration
            seconds = (raw - raw[0]) * scale
            label_of = _date_label(float(raw[0]) * scale, dates=False)
        steps = np.diff(seconds)
        if not np.all(steps > 0):
            where = int(np.argmax(~(steps > 0)))
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} of {variable!r} must be strictly increasing (at index "
                f"{where + 1}: {label_of(seconds[where])} then {label_of(seconds[where + 1])})",
                variable,
                dim,
            )
        extent = f"{label_of(0.0)} to {label_of(float(seconds[-1]))}"
        if start is None:
            offset = 0.0
        elif isinstance(start, (int, float, np.integer, np.floating)) and not isinstance(start, (bool, np.bool_)):
            offset = float(start)
        elif dates:
            offset = self._start_offset(start, raw[0], dim, variable)
        else:
            raise TypeError(
                f"start must be a number of seconds after the first time: the time axis {dim!r} holds numbers, got "
                f"{start!r}"
            )
        if not (math.isfinite(offset) and 0.0 <= offset <= seconds[-1]):
            raise GriddedDataError(
                f"{self.source}: time: the start {label_of(offset) if math.isfinite(offset) else start!r} lies "
                f"outside the data's time axis {dim!r} ({extent})",
                variable,
                dim,
            )
        return seconds, offset, label_of(offset), extent, label_of

    def _numeric_times(
        self, dim: str, variable: str, coordinate: Any, raw: Any, time_units: str | None
    ) -> tuple[Any, float]:
        """A numeric time axis read by its units (``time_units``, else its ``units`` attribute): its dates
        (``<unit> since <date>``, decoded in its calendar) and 1, or its numbers and the seconds per unit.
        """
        if raw.dtype.kind not in "iuf":
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} of {variable!r} holds {raw.dtype} values, not dates or numbers",
                variable,
                dim,
            )
        values = np.asarray(raw, dtype=np.float64)
        given = "time_units=" if time_units is not None else "the units attribute"
        units = time_units if time_units is not None else coordinate.attrs.get("units")
        if units is None or not str(units).strip():
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} of {variable!r} holds numbers ({values[0]:.6g} …) without "
                f"units: give it CF units (a units attribute such as 'hours since 2024-01-01') or pass time_units= "
                f"(e.g. 'hours', 's', 'days since 2024-01-01')",
                variable,
                dim,
            )
        units = str(units).strip()
        unit, since, reference = units.lower().partition(" since ")
        unit = unit.strip()
        calendar = str(coordinate.attrs.get("calendar", coordinate.encoding.get("calendar", "standard"))).lower()
        if unit in _CALENDAR_UNITS and not (since and calendar == "360_day"):
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} of {variable!r} has units {units!r} ({given}): calendar "
                f"months and years are not a fixed duration; convert the axis to seconds, hours or days (since a "
                f"date), or pass time_units=",
                variable,
                dim,
            )
        if unit not in _TIME_UNITS and unit not in _CALENDAR_UNITS:
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} has units {units!r} ({given}); expected dates, or numbers in "
                f"seconds (s, min, h, days) or since a date ('hours since 2024-01-01'), or pass time_units=",
                variable,
                dim,
            )
        if not since:
            return values, _TIME_UNITS[unit]
        if not np.isfinite(values).all():
            return values, 1.0  # refused by the caller, naming the first missing time
        xr = _xarray()
        attrs = {"units": units, "calendar": calendar}
        try:
            dates = xr.decode_cf(xr.Dataset(coords={"time": ("time", values, attrs)}))["time"].values
        except (ValueError, TypeError, OverflowError) as error:
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} of {variable!r} has units {units!r} ({given}) and calendar "
                f"{calendar!r}, which cannot be decoded: {str(error).split(' Try opening')[0]}",
                variable,
                dim,
            ) from error
        if dates.dtype.kind not in "MO":
            raise GriddedDataError(
                f"{self.source}: the time axis {dim!r} has units {units!r} ({given}), which cannot be decoded",
                variable,
                dim,
            )
        return dates, 1.0

    def _start_offset(self, start: Any, first: Any, dim: str, variable: str) -> float:
        """Seconds from the first time ``first`` (``numpy.datetime64`` or a cftime date) to the date ``start``,
        read in the axis' calendar.
        """
        calendar = getattr(first, "calendar", None)
        try:
            if isinstance(first, np.datetime64):
                return float((np.datetime64(start) - first) / np.timedelta64(1, "s"))
            if calendar is None or hasattr(start, "calendar"):  # python dates, or a cftime date
                return float((start - first).total_seconds())
        except (TypeError, ValueError) as error:
            raise TypeError(f"start must be a date or seconds after the first time, got {start!r}") from error
        parts = _date_parts(start)
        if parts is None:
            raise TypeError(f"start must be a date or seconds after the first time, got {start!r}")
        import cftime

        try:
            date = cftime.datetime(*parts, calendar=calendar, has_year_zero=getattr(first, "has_year_zero", None))
        except ValueError as error:
            raise GriddedDataError(
                f"{self.source}: time: the start {start!r} is not a date of the {calendar!r} calendar of the time "
                f"axis {dim!r} ({error})",
                variable,
                dim,
            ) from error
        return float((date - first).total_seconds())

    def _select_depth(self, dim: str, variable: str, depth: float | None) -> int:
        coordinate = self.dataset.coords.get(dim)
        levels = np.arange(self.dataset[variable].sizes[dim], dtype=np.float64)
        if coordinate is not None:
            levels = np.asarray(coordinate.values, dtype=np.float64)
        if depth is None:
            return int(np.argmin(np.abs(levels)))
        low, high = float(np.min(levels)), float(np.max(levels))
        tolerance = 1e-6 * max(1.0, abs(high - low))
        if not (low - tolerance <= depth <= high + tolerance):
            raise GriddedDataError(
                f"{self.source}: depth {depth:g} lies outside the data's depth axis {dim!r} [{low:g}, {high:g}]",
                variable,
                dim,
            )
        return int(np.argmin(np.abs(levels - depth)))

    def _mask_land_value(self, variable: Any, name: str) -> float:
        """The value of the mask ``variable`` that marks land: its flags, else its name's convention."""
        meanings = str(variable.attrs.get("flag_meanings", "")).lower().split()
        flags = np.atleast_1d(np.asarray(variable.attrs.get("flag_values", []), dtype=np.float64))
        if meanings and flags.size == len(meanings):
            for meaning, value in zip(meanings, flags, strict=True):
                if "land" in meaning:
                    return float(value)
            for meaning, value in zip(meanings, flags, strict=True):
                if "sea" in meaning or "ocean" in meaning or "water" in meaning:
                    return float(1.0 - value) if set(flags.tolist()) <= {0.0, 1.0} else math.nan
        standard = str(variable.attrs.get("standard_name", ""))
        for key in (standard, name, name.lower()):
            if key in _MASK_LAND_VALUE:
                return _MASK_LAND_VALUE[key]
        return _MASK_LAND_VALUE["mask"]

    def _find_mask(self, mask: str | Literal[False] | None, axes: _Axes) -> str | None:
        if mask is False:
            return None
        variables = self.dataset.variables
        if mask is not None:
            if mask not in variables:
                raise GriddedDataError(f"{self.source}: no mask variable {mask!r} (mask=)", mask)
            return mask
        spatial = set(axes.horizontal)
        for name, variable in variables.items():
            key = str(variable.attrs.get("standard_name", "")) or str(name)
            if (key in _MASK_LAND_VALUE or str(name) in _MASK_LAND_VALUE) and spatial <= set(map(str, variable.dims)):
                return str(name)
        return None

    # -- the current ---------------------------------------------------------------------------------------------

    def build(
        self,
        cls: type[GriddedCurrent],
        east: str,
        north: str,
        axes: _Axes,
        *,
        region: tuple[float, float, float, float] | None,
        region_lonlat: tuple[float, float, float, float] | None,
        origin: tuple[float, float] | None,
        start: Any,
        depth: float | None,
        mask: str | Literal[False] | None,
        velocity_units: str | None,
        time_units: str | None = None,
    ) -> GriddedCurrent:
        dataset = self.dataset
        x_dim, y_dim = axes.horizontal
        x_coord, y_coord = axes.coordinates
        x_kind, y_kind = ("x", "y") if axes.metres else ("lon", "lat")
        x_values, x_order = self._spatial_axis(x_dim, x_coord, x_kind, east)
        y_values, y_order = self._spatial_axis(y_dim, y_coord, y_kind, east)

        # what the velocities hold, and their units
        scales = []
        for name in (east, north):
            kind = dataset[name].dtype.kind
            if kind not in "iuf":
                what = {"c": "complex numbers", "b": "booleans"}.get(kind, f"{dataset[name].dtype} values")
                raise GriddedDataError(
                    f"{self.source}: the velocity {name!r} holds {what}; expected real numbers (one variable per "
                    f"component: eastward and northward)",
                    name,
                )
            units = velocity_units if velocity_units is not None else dataset[name].attrs.get("units")
            scale = None if units is None else _velocity_scale(str(units))
            if scale is None:
                shown = "no units attribute" if units is None else f"units {str(units)!r}"
                raise GriddedDataError(
                    f"{self.source}: the velocity {name!r} has {shown}; expected m/s (m s-1, m.s-1, meter "
                    f"second-1), cm/s or knots (or pass velocity_units=)",
                    name,
                )
            scales.append(scale)

        # the frame and the region
        if axes.metres:
            if region_lonlat is not None or origin is not None:
                raise GriddedDataError(
                    f"{self.source}: the data are on x/y axes in metres ({x_dim!r}, {y_dim!r}): give region in "
                    f"metres, not region_lonlat or origin",
                    east,
                    x_dim,
                )
            frame_origin = None
            xs, ys = x_values, y_values
        else:
            given = origin is not None
            if origin is not None:
                origin = self._origin(origin, x_values, y_values, x_coord, y_coord)
            if region_lonlat is not None:
                region_lonlat = _lonlat_region(region_lonlat, x_values)
                self._inside("longitude", x_coord, east, region_lonlat[:2], x_values, "°")
                self._inside("latitude", y_coord, east, region_lonlat[2:], y_values, "°")
            if origin is None:
                if region_lonlat is not None:
                    origin = (0.5 * (region_lonlat[0] + region_lonlat[1]), 0.5 * (region_lonlat[2] + region_lonlat[3]))
                else:
                    origin = (0.5 * (x_values[0] + x_values[-1]), 0.5 * (y_values[0] + y_values[-1]))
            frame_origin = (float(origin[0]), float(origin[1]))
            if abs(frame_origin[1]) > 90.0 - POLE_MARGIN:
                how = "origin=" if given else ("the centre of region_lonlat" if region_lonlat else "the data's centre")
                raise GriddedDataError(
                    f"{self.source}: origin: the projection's origin ({how}) is at latitude {frame_origin[1]:.6g}°, "
                    f"within {POLE_MARGIN:g}° of a pole (POLE_MARGIN), where the equirectangular frame fails (x "
                    f"scales by cos φ₀); the data's latitudes ({y_coord!r}): {y_values[0]:.6g}° to "
                    f"{y_values[-1]:.6g}°",
                    east,
                    "origin",
                )
            xs, _ = _project(x_values, frame_origin[1], frame_origin, wrap=False)
            _, ys = _project(frame_origin[0], y_values, frame_origin, wrap=False)
            if region_lonlat is not None:
                lons, lats = np.array(region_lonlat[:2]), np.array(region_lonlat[2:])
                corner_x, corner_y = _project(lons, lats, frame_origin, wrap=False)
                region = (float(corner_x[0]), float(corner_x[1]), float(corner_y[0]), float(corner_y[1]))
        if region is None:
            region = (float(xs[0]), float(xs[-1]), float(ys[0]), float(ys[-1]))
        region = tuple(float(value) for value in region)  # type: ignore[assignment]
        if len(region) != 4 or not all(math.isfinite(value) for value in region):
            raise GriddedDataError(f"region must be 4 finite numbers (x_min, x_max, y_min, y_max) m, got {region}")
        if not (region[1] > region[0] and region[3] > region[2]):
            raise GriddedDataError(f"region must be (x_min, x_max, y_min, y_max) with max > min, in m, got {region}")
        x_name = "x" if axes.metres else f"x ({x_coord})"
        y_name = "y" if axes.metres else f"y ({y_coord})"
        self._inside(x_name, x_coord, east, region[:2], xs, " m")
        self._inside(y_name, y_coord, east, region[2:], ys, " m")
        region = (  # within the nodes (the check allows a rounding error)
            max(region[0], float(xs[0])),
            min(region[1], float(xs[-1])),
            max(region[2], float(ys[0])),
            min(region[3], float(ys[-1])),
        )

        # the nodes that cover the region, with one more on each side to judge NaN (land or missing data)
        x_lo, x_hi = _cover(xs, region[0], region[1])
        y_lo, y_hi = _cover(ys, region[2], region[3])
        x_lo_m, x_hi_m = max(x_lo - 1, 0), min(x_hi + 1, xs.size - 1)
        y_lo_m, y_hi_m = max(y_lo - 1, 0), min(y_hi + 1, ys.size - 1)
        indexers: dict[str, Any] = {
            x_dim: x_order[x_lo_m : x_hi_m + 1],
            y_dim: y_order[y_lo_m : y_hi_m + 1],
        }
        inner = (slice(y_lo - y_lo_m, y_hi - y_lo_m + 1), slice(x_lo - x_lo_m, x_hi - x_lo_m + 1))
        for dim in axes.squeezed:
            indexers[dim] = 0
        if axes.depth is not None:
            indexers[axes.depth] = self._select_depth(axes.depth, east, depth)
        elif depth is not None:
            raise GriddedDataError(
                f"{self.source}: depth={depth:g} given, but {east!r} has no depth axis", east, "depth"
            )

        # time
        if axes.time is not None:
            seconds, offset, start_label, extent, label_of = self._time_axis(axes.time, east, start, time_units)
            first = int(np.searchsorted(seconds, offset, side="right")) - 1
            if seconds.size > 1 and first == seconds.size - 1 and offset > seconds[first] - 1e-9:
                first = max(first - 1, 0)  # a start at the last time keeps the sample before
            indexers[axes.time] = slice(first, None)
            times = seconds[first:] - offset
            time_dim: str | None = axes.time
        else:
            if start is not None:
                raise GriddedDataError(f"{self.source}: start given, but {east!r} has no time axis", east, "time")
            if time_units is not None:
                raise GriddedDataError(f"{self.source}: time_units given, but {east!r} has no time axis", east, "time")
            times, start_label, extent, time_dim, offset = np.zeros(1), "t = 0 s", "steady", None, 0.0
            label_of = _date_label(0.0, dates=False)

        order = [d for d in (time_dim, y_dim, x_dim) if d is not None]
        fields = []
        notes = {}
        for name, scale in zip((east, north), scales, strict=True):
            values = dataset[name].isel({d: i for d, i in indexers.items() if d in dataset[name].dims})
            values, notes[name] = self._missing_values(name, np.asarray(values.transpose(*order).values))
            fields.append((values * scale).reshape((times.size,) + values.shape[-2:]))
        u, v = fields

        mask_name = self._find_mask(mask, axes)
        mask_land = None
        if mask_name is not None:
            mask_land = self._mask(mask_name, indexers, axes, time_dim)

        x_nodes = xs[x_lo_m : x_hi_m + 1]
        y_nodes = ys[y_lo_m : y_hi_m + 1]
        x_labels = (x_values if not axes.metres else xs)[x_lo_m : x_hi_m + 1]
        y_labels = (y_values if not axes.metres else ys)[y_lo_m : y_hi_m + 1]

        def where(k: int | None, j: int, i: int) -> str:
            unit = " m" if axes.metres else "°"
            text = f"{x_coord}={x_labels[i]:.6g}{unit}, {y_coord}={y_labels[j]:.6g}{unit}"
            if k is not None and time_dim is not None:
                text += f", {time_dim}={label_of(float(times[k] + offset))}"
            return text

        land = self._land(east, north, u, v, mask_name, mask_land, inner, where, time_dim or "time", x_coord, notes)
        u, v = u[(slice(None),) + inner], v[(slice(None),) + inner]
        self._check_speeds(east, north, u, v, land, inner, where, x_coord, notes)
        return cls(
            x=x_nodes[inner[1]],
            y=y_nodes[inner[0]],
            times=times,
            u=np.where(land, 0.0, u),
            v=np.where(land, 0.0, v),
            land_nodes=land,
            region=region,  # type: ignore[arg-type]
            origin=frame_origin,
            start_label=start_label,
            time_extent_label=extent,
            source=f"{self.source} ({east}, {north})",
        )

    def _origin(
        self, origin: Any, longitudes: FloatArray, latitudes: FloatArray, x_coord: str, y_coord: str
    ) -> tuple[float, float]:
        """``origin=`` (λ₀, φ₀) checked, its longitude in the data's convention (−180…180 or 0…360): finite, and
        within :data:`ORIGIN_MARGIN` of the data's longitude/latitude box.
        """
        try:
            lon0, lat0 = (float(value) for value in origin)
        except (TypeError, ValueError):
            raise GriddedDataError(
                f"{self.source}: origin must be 2 finite numbers (λ₀, φ₀) degrees, got {origin!r}",
                coordinate="origin",
            ) from None
        if not (math.isfinite(lon0) and math.isfinite(lat0)):
            raise GriddedDataError(
                f"{self.source}: origin must be 2 finite numbers (λ₀, φ₀) degrees, got {origin!r}",
                coordinate="origin",
            )
        if abs(lat0) > 90.0 - POLE_MARGIN:
            raise GriddedDataError(
                f"{self.source}: origin: latitude φ₀ = {lat0:.6g}° must be within ±{90.0 - POLE_MARGIN:g}° "
                f"(POLE_MARGIN {POLE_MARGIN:g}° from a pole, where the equirectangular frame fails: x scales by "
                f"cos φ₀)",
                coordinate="origin",
            )
        lon0 += 360.0 * round((0.5 * (longitudes[0] + longitudes[-1]) - lon0) / 360.0)
        for label, value, values, coordinate in (
            ("longitude λ₀", lon0, longitudes, x_coord),
            ("latitude φ₀", lat0, latitudes, y_coord),
        ):
            if not (values[0] - ORIGIN_MARGIN <= value <= values[-1] + ORIGIN_MARGIN):
                raise GriddedDataError(
                    f"{self.source}: origin: the {label} = {value:.6g}° lies more than {ORIGIN_MARGIN:g}° "
                    f"(ORIGIN_MARGIN) outside the data's {coordinate!r} [{values[0]:.6g}, {values[-1]:.6g}]°; the "
                    f"frame's x scale (cos φ₀) would not be the data's; choose an origin in or near the data",
                    coordinate="origin",
                )
        return lon0, lat0

    def _missing_values(self, name: str, data: Any) -> tuple[FloatArray, str]:
        """The values of the velocity ``name`` (``data``, as read) in its units, with NaN where the variable
        declares them missing: equal to its ``_FillValue`` or ``missing_value`` (or, declaring neither, to the
        netCDF default fill value of its type) or outside its ``valid_range`` (``valid_min``, ``valid_max``);
        packed data (``scale_factor``, ``add_offset``) unpacked. Also a note for messages, saying what was
        made missing ("" if nothing).
        """
        variable = self.dataset[name]
        attrs, encoding = variable.attrs, variable.encoding
        stored = np.dtype(encoding.get("dtype", data.dtype))
        if "scale_factor" in attrs or "add_offset" in attrs:  # packed, not decoded: unpack
            factor, shift = float(attrs.get("scale_factor", 1.0)), float(attrs.get("add_offset", 0.0))
            raw = np.asarray(data, dtype=np.float64)
            stored = np.dtype(data.dtype)
            values = raw * factor + shift
            packed = True
        elif "scale_factor" in encoding or "add_offset" in encoding:  # decoded by xarray: the stored numbers back
            factor, shift = float(encoding.get("scale_factor", 1.0)), float(encoding.get("add_offset", 0.0))
            values = np.asarray(data, dtype=np.float64)
            raw = (values - shift) / factor
            packed = True
        else:
            values = raw = np.asarray(data, dtype=np.float64)
            packed = False
        values = values.copy()
        integer = stored.kind in "iu"
        reasons = []

        def matches(fill: float) -> BoolArray:
            if integer:
                return np.rint(raw) == fill
            return np.isclose(raw, fill, rtol=1e-6, atol=0.0)

        fills = [(key, attrs[key]) for key in ("_FillValue", "missing_value") if key in attrs]
        if not fills and not any(key in encoding for key in ("_FillValue", "missing_value")):
            default = _NETCDF_DEFAULT_FILL.get(stored.str[1:])
            if default is not None:
                fills = [("the netCDF default fill value", default)]
        missing = np.zeros(values.shape, dtype=bool)
        for key, declared in fills:
            for fill in np.atleast_1d(np.asarray(declared, dtype=np.float64)).ravel():
                if math.isnan(fill):
                    continue
                hit = matches(float(fill))
                if hit.any():
                    missing |= hit
                    reasons.append(f"{_count(hit.sum(), 'value')} equal to {key} {fill:.6g}")
        if np.isnan(values).any():  # decoded by xarray: say which of its declarations make NaN
            for key in ("_FillValue", "missing_value"):
                declared = np.atleast_1d(np.asarray(encoding.get(key, math.nan), dtype=np.float64))
                if not np.isnan(declared).all():
                    shown = ", ".join(f"{value:.6g}" for value in declared.ravel()[:4])
                    reasons.append(f"the values equal to its {key} {shown} (NaN as read)")

        def bound(key: str, value: Any) -> tuple[float, BoolArray | FloatArray]:
            array = np.asarray(value)
            if array.dtype.kind not in "iuf" or not np.isfinite(np.asarray(array, dtype=np.float64)).all():
                raise GriddedDataError(
                    f"{self.source}: the velocity {name!r} has a {key} {value!r}: not a finite number", name
                )
            # in the stored (packed) numbers if the attribute is of their kind, else in the unpacked ones
            compared = raw if packed and array.dtype.kind in "iu" and integer else values
            return float(array.ravel()[0]) if array.size else math.nan, compared

        if "valid_range" in attrs:
            array = np.atleast_1d(np.asarray(attrs["valid_range"]))
            if array.size != 2 or array.dtype.kind not in "iuf" or not array[0] <= array[1]:
                raise GriddedDataError(
                    f"{self.source}: the velocity {name!r} has a valid_range {attrs['valid_range']!r}: expected two "
                    f"numbers, min ≤ max",
                    name,
                )
            limits = [("valid_range", array[:1], ">="), ("valid_range", array[1:], "<=")]
        else:
            limits = [(key, attrs[key], op) for key, op in (("valid_min", ">="), ("valid_max", "<=")) if key in attrs]
        outside = np.zeros(values.shape, dtype=bool)
        for key, value, op in limits:
            limit, compared = bound(key, value)
            with np.errstate(invalid="ignore"):
                out = (compared < limit) if op == ">=" else (compared > limit)
            out &= ~missing
            if out.any():
                outside |= out
                side = "below" if op == ">=" else "above"
                reasons.append(f"{_count(out.sum(), 'value')} {side} its {key} {limit:.6g}")
        values[missing | outside] = np.nan
        note = f" ({name!r}: {'; '.join(reasons)} read as missing)" if reasons else ""
        return values, note

    def _check_speeds(
        self,
        east: str,
        north: str,
        u: FloatArray,
        v: FloatArray,
        land: BoolArray,
        inner: tuple[slice, slice],
        where: Any,
        x_coord: str,
        notes: dict[str, str],
    ) -> None:
        """Refuse a speed above :data:`MAX_CURRENT_SPEED` at a sea node (an undeclared fill value, wrong units)."""
        with np.errstate(invalid="ignore", over="ignore"):
            speed = np.hypot(u, v)
        fast = ~(speed <= MAX_CURRENT_SPEED) & ~land[None]
        if not fast.any():
            return
        k, j, i = np.argwhere(fast)[0]
        name = east if not abs(v[k, j, i]) > abs(u[k, j, i]) else north
        raise GriddedDataError(
            f"{self.source}: {name!r} is {(u if name == east else v)[k, j, i]:.4g} m/s at "
            f"{where(k, j + inner[0].start, i + inner[1].start)}, a current of {speed[k, j, i]:.4g} m/s ("
            f"{_count(fast.sum(), 'value')} faster than "
            f"{MAX_CURRENT_SPEED:g} m/s, MAX_CURRENT_SPEED, which no ocean current reaches): an undeclared fill value "
            f"(declare it as _FillValue, missing_value or valid_min/valid_max) or wrong units (velocity_units=)"
            f"{notes.get(name, '')}",
            name,
            x_coord,
        )

    def _inside(
        self, coordinate: str, dim: str, variable: str, bounds: Sequence[float], values: FloatArray, unit: str
    ) -> None:
        low, high = float(bounds[0]), float(bounds[1])
        first, last = float(values[0]), float(values[-1])
        tolerance = 1e-9 * max(1.0, abs(last - first))
        if not (low <= high and first - tolerance <= low and high <= last + tolerance):
            raise GriddedDataError(
                f"{self.source}: the region's {coordinate} [{low:.6g}, {high:.6g}]{unit} lies outside the data's "
                f"{coordinate} [{first:.6g}, {last:.6g}]{unit}",
                variable,
                dim,
            )

    def _mask(self, name: str, indexers: dict[str, Any], axes: _Axes, time_dim: str | None) -> BoolArray:
        variable = self.dataset[name]
        land_value = self._mask_land_value(variable, name)
        picks = {d: i for d, i in indexers.items() if d in variable.dims}
        if time_dim is not None and time_dim in picks:
            picks[time_dim] = picks[time_dim].start  # the mask at the window's first time
        missing = [dim for dim in axes.horizontal if dim not in variable.dims]
        if missing:
            raise GriddedDataError(
                f"{self.source}: the mask {name!r} lacks the dimension {missing[0]!r} of the velocity", name, missing[0]
            )
        selected = variable.isel(picks)
        others = [str(d) for d in selected.dims if str(d) not in axes.horizontal]
        if others:
            raise GriddedDataError(
                f"{self.source}: the mask {name!r} has dimensions {others} besides {list(axes.horizontal)}",
                name,
                others[0],
            )
        values = np.asarray(selected.transpose(axes.horizontal[1], axes.horizontal[0]).values, dtype=np.float64)
        if math.isnan(land_value) or not np.all(np.isin(values, (0.0, 1.0))):
            raise GriddedDataError(
                f"{self.source}: the mask {name!r} must hold 0 and 1 (its flag_values/flag_meanings, or its name, "
                f"say which is land), got values {np.unique(values)[:6]}",
                name,
            )
        return values == land_value

    def _land(
        self,
        east: str,
        north: str,
        u: FloatArray,
        v: FloatArray,
        mask_name: str | None,
        mask_land: BoolArray | None,
        inner: tuple[slice, slice],
        where: Any,
        time_dim: str,
        x_coord: str,
        notes: dict[str, str],
    ) -> BoolArray:
        """Land nodes of the inner grid from the NaN of u and v (and the mask); refuses NaN that is missing data.

        NaN is land when it is in u and v alike, at every time of the window, and (with a mask) where the mask
        says land, or (without one) in a patch at least two nodes wide somewhere (a 2 × 2 block of NaN nodes:
        the window's edge counts as continuing beyond it). Anything else is missing data: NaN in one component,
        NaN that comes and goes, NaN where the mask says sea, an isolated NaN node or a stripe one node wide.
        """
        nan_u, nan_v = np.isnan(u), np.isnan(v)
        inside = np.zeros(u.shape[1:], dtype=bool)
        inside[inner] = True
        mismatch = (nan_u != nan_v) & inside
        if mismatch.any():
            k, j, i = np.argwhere(mismatch)[0]
            name, other = (east, north) if nan_u[k, j, i] else (north, east)
            raise GriddedDataError(
                f"{self.source}: {name!r} is NaN where {other!r} is not, at {where(k, j, i)} "
                f"({_count(mismatch.sum(), 'value')}){notes.get(name, '')}",
                name,
                x_coord,
            )
        nan = nan_u
        land = nan[0]
        changing = (nan != land[None]) & inside
        if changing.any():
            k, j, i = np.argwhere(changing)[0]
            count = int(changing[k].sum())
            state = "NaN" if nan[k, j, i] else "finite"
            before = "finite" if nan[k, j, i] else "NaN"
            raise GriddedDataError(
                f"{self.source}: {east!r} is NaN inside the sea: {state} at {where(k, j, i)} but {before} in the first "
                f"time step ({_count(count, 'node')} differ from the first time step there, the first time any does; "
                f"land "
                f"must be NaN at every time: NaN that comes and goes is missing data){notes.get(east, '')}",
                east,
                time_dim,
            )
        if mask_land is not None:
            wet_nan = land & ~mask_land & inside
            if wet_nan.any():
                j, i = np.argwhere(wet_nan)[0]
                raise GriddedDataError(
                    f"{self.source}: {east!r} is NaN inside the sea at {where(None, j, i)}, where the mask "
                    f"{mask_name!r} says sea ({_count(wet_nan.sum(), 'node')}: missing data){notes.get(east, '')}",
                    east,
                    x_coord,
                )
            land = land | mask_land
        else:
            thin = _thin_nan(land) & inside
            if thin.any():
                from scipy import ndimage

                labels, _ = ndimage.label(_thin_nan(land), structure=np.ones((3, 3), dtype=bool))
                j, i = np.argwhere(thin)[0]
                count = int(np.count_nonzero(labels == labels[j, i]))
                if count == 1:
                    shape = "an isolated node (its neighbours are sea)"
                else:
                    shape = f"one of {count} NaN nodes in a patch one node wide (a stripe or a speck: no 2 × 2 block)"
                raise GriddedDataError(
                    f"{self.source}: {east!r} is NaN inside the sea at {where(None, j, i)}, {shape}: missing data, not "
                    f"land, at every time; fill it, or give a land mask that says it is land{notes.get(east, '')}",
                    east,
                    x_coord,
                )
        land = land[inner]
        if land.all():
            raise GriddedDataError(
                f"{self.source}: {east!r} is NaN (land) over the whole region{notes.get(east, '')}", east, x_coord
            )
        return land


def _thin_nan(nan: BoolArray) -> BoolArray:
    """The NaN nodes of ``nan`` (ny, nx) in patches (8-connected) that hold no 2 × 2 block of NaN nodes: one node
    wide everywhere. The grid's edge is taken to continue beyond it (a coast along the edge is thick).
    """
    from scipy import ndimage

    if not nan.any():
        return np.zeros_like(nan)
    padded = np.pad(nan, 1, mode="edge")
    block = padded[:-1, :-1] & padded[1:, :-1] & padded[:-1, 1:] & padded[1:, 1:]
    thick = np.zeros_like(padded)
    for dj in (0, 1):
        for di in (0, 1):
            thick[dj : dj + block.shape[0], di : di + block.shape[1]] |= block
    labels, _ = ndimage.label(padded, structure=np.ones((3, 3), dtype=bool))
    wide = np.unique(labels[thick & padded])
    return (padded & ~np.isin(labels, wide))[1:-1, 1:-1]


def _count(number: Any, noun: str) -> str:
    """``3 values``, ``1 value``."""
    return f"{int(number)} {noun}{'' if int(number) == 1 else 's'}"


def _cover(nodes: FloatArray, low: float, high: float) -> tuple[int, int]:
    """Indices of the last node ≤ ``low`` and the first node ≥ ``high`` (the nodes that cover [low, high])."""
    first = int(np.clip(np.searchsorted(nodes, low, side="right") - 1, 0, nodes.size - 2))
    last = int(np.clip(np.searchsorted(nodes, high, side="left"), first + 1, nodes.size - 1))
    return first, last


def _lonlat_region(region: Sequence[float], longitudes: FloatArray) -> tuple[float, float, float, float]:
    """``region`` (lon_min, lon_max, lat_min, lat_max) with its longitudes shifted by 360° towards the data's."""
    values = tuple(float(value) for value in region)
    if len(values) != 4 or not all(math.isfinite(value) for value in values):
        raise GriddedDataError(
            f"region_lonlat must be 4 finite numbers (lon_min, lon_max, lat_min, lat_max), got {region}"
        )
    lon_min, lon_max, lat_min, lat_max = values
    centre = 0.5 * (longitudes[0] + longitudes[-1])
    shift = 360.0 * round((centre - 0.5 * (lon_min + lon_max)) / 360.0)
    return lon_min + shift, lon_max + shift, lat_min, lat_max


def _date_label(first: Any, dates: bool) -> Any:
    """A function from seconds after ``first`` to a readable time (ISO date, or seconds on the file's axis)."""
    if not dates:
        return lambda seconds: f"{first + seconds:.6g} s"
    if isinstance(first, np.datetime64):
        return lambda seconds: str(
            np.datetime_as_string(first + np.timedelta64(int(round(seconds * 1e3)), "ms"), unit="s")
        )
    return lambda seconds: str(first + datetime.timedelta(seconds=float(seconds)))


_ISO_DATE = re.compile(
    r"\s*(-?\d{1,4})-(\d{1,2})-(\d{1,2})(?:[T ](\d{1,2})(?::(\d{1,2})(?::(\d{1,2})(?:\.(\d{1,6})\d*)?)?)?)?\s*Z?\s*"
)


def _date_parts(value: Any) -> tuple[int, ...] | None:
    """(year, month, day, hour, minute, second, microsecond) of an ISO date string, a ``datetime`` or a
    ``numpy.datetime64``, for a date in another calendar (a cftime date); None if it is none of these.
    """
    if isinstance(value, np.datetime64):
        if np.isnat(value):
            return None
        value = value.astype("datetime64[us]").item()
    if isinstance(value, datetime.datetime):
        return value.year, value.month, value.day, value.hour, value.minute, value.second, value.microsecond
    if isinstance(value, datetime.date):
        return value.year, value.month, value.day, 0, 0, 0, 0
    if isinstance(value, str):
        match = _ISO_DATE.fullmatch(value)
        if match is None:
            return None
        year, month, day, hour, minute, second, fraction = match.groups()
        micro = int((fraction or "0").ljust(6, "0"))
        return int(year), int(month), int(day), int(hour or 0), int(minute or 0), int(second or 0), micro
    return None
