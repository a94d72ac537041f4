"""The fast engine: every program over a whole trajectory from arrays built once.

- `stacked`: the samples stacked into dense arrays, the closed forms over all of them;
- `lp`: the LPs P2, P4 and P5 as data updated in place, and the DAQP / HiGHS engines
  that solve them warm-started from sample to sample;
- `batch`: `batch_metrics`, the LP metrics of a whole trajectory;
- `monitor`: `CapabilityMonitor`, the same at control rate, one tick at a time.

May import: `allocator.programs`, `allocator.solvers` (its backends' constants),
`allocator.sample`, `allocator.spatial`, `allocator.errors`, numpy, daqp, highspy; the
monitor also `allocator.arms` and `allocator.scene` (to build itself from a scenario).
"""

from .batch import BatchMetrics, batch_metrics
from .monitor import CapabilityMonitor, Metrics

__all__ = ["BatchMetrics", "CapabilityMonitor", "Metrics", "batch_metrics"]
