"""The partition of Q among the vessels and the coverage cost, docs/model.md §4: one entry point.

:func:`partition_statistics` gives, for B copies of a fleet, each grid point's owner (the vessel of least
travel cost, Euclidean or flow-warped), every cell's mass, centroid and cost, and the unreachable mass
(:class:`CellStatistics`). It runs the compiled kernels where they apply and the numpy reference
otherwise, with the same labels and costs to rounding (tested). Beside it, in this package:

* :mod:`.cells`: the grid (:class:`Grid`) and the numpy reference of the statistics
  (:func:`cell_statistics` from a cost array, :func:`assign_cells`);
* :mod:`.metric`: the travel cost (:class:`MetricConfig`, :func:`travel_cost`, the closed-form
  :func:`travel_time` and the fixed point :func:`warped_travel_time`), the numpy reference;
* :mod:`.fast`: :class:`FastPartition`, the compiled path (tiles, mean-current panels) for one scenario;
* :mod:`.kernels`: the numba kernels themselves.
"""

from flowcov_env.partition.cells import CellStatistics, Grid, assign_cells, cell_statistics
from flowcov_env.partition.fast import FastPartition, partition_statistics, require_at_sea
from flowcov_env.partition.metric import MetricConfig, travel_cost, travel_time, warped_travel_time
from flowcov_env.partition.reach import GridFlow, ReachConfig, reach_partition, reach_times

__all__ = [
    "partition_statistics",
    "require_at_sea",
    "CellStatistics",
    "Grid",
    "FastPartition",
    "MetricConfig",
    "assign_cells",
    "cell_statistics",
    "travel_cost",
    "travel_time",
    "warped_travel_time",
    "GridFlow",
    "ReachConfig",
    "reach_partition",
    "reach_times",
]
