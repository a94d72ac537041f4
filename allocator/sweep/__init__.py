"""Design-space sweeps: one study per point of a grid, zip or random design, on Dask.

A sweep file (TOML) names a scenario file, the metrics to summarise and the axes:
each axis sets one key path of the scenario's TOML (``object.mass``,
``arms.*.torque_limit``, ``arms.arm1.grasp.point[2]``) to a list of values. Every
point's scenario goes through the scenario loader and its checks, then through
`allocator.study.run_study`; the point keeps each metric's minimum, mean and the time
of the minimum, or the error that stopped it.

What lives here:

- `allocator.sweep.spec`: the sweep file (`load_sweep`, `parse_sweep`, `SweepSpec`,
  `Axis`, `Point`) and the key paths (`set_key`);
- `allocator.sweep.run`: one point (`evaluate_point`), a batch of points, the part store
  that keeps finished points on disk, and `run_sweep` (in-process, a `LocalCluster`,
  or a running Dask cluster);
- `allocator.sweep.outputs`: ``sweep.parquet``, ``sweep.json`` and ``sweep.png``;
- `allocator.sweep.page`: ``atlas.html``, the atlas as a page (``--html``).

Imports: the scene loader, `allocator.study`, `allocator.report` (atomic files and
plot helpers) and `allocator.errors`; Dask, pyarrow and matplotlib inside the functions
that use them. Nothing below `allocator.study` imports this package.
"""

from __future__ import annotations

from .outputs import read_table, write_outputs
from .run import SweepResult, evaluate_point, run_sweep
from .spec import Axis, Point, SweepSpec, load_sweep, parse_sweep, set_key

__all__ = [
    "Axis", "Point", "SweepResult", "SweepSpec", "evaluate_point", "load_sweep", "parse_sweep",
    "read_table", "run_sweep", "set_key", "write_outputs",
]
