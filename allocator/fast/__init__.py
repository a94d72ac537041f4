"""The fast engine: every program over a whole trajectory from arrays built once.

- `stacked`: the samples stacked into dense arrays, the closed forms over all of them;
- `lp`: the LPs P2, P4 and P5 as data updated in place (`LPData`), for the warm
  engines of `allocator.solvers.warm` that solve them from sample to sample;
- `loop`: the one loop over samples (`lp_series`) and the one policy every trajectory
  path follows (+inf unbounded, NaN infeasible, λ*'s allocation P5's where an arm
  cannot move itself or P4 is unbounded);
- `batch`: `batch_metrics`, the LP metrics of a whole trajectory;
- `series`: every method over a trajectory, the study's fast engine;
- `monitor`: `CapabilityMonitor`, the same at control rate, one tick at a time.

May import: `allocator.programs`, `allocator.solvers` (the warm layer and its backends'
constants), `allocator.sample`, `allocator.spatial`, `allocator.errors`, numpy; the
monitor also `allocator.arms` and `allocator.scene` (to build itself from a scenario).
Never a solver package itself (tests/test_layout.py).
"""

from .batch import BatchMetrics, batch_metrics
from .monitor import CapabilityMonitor, Metrics

__all__ = ["BatchMetrics", "CapabilityMonitor", "Metrics", "batch_metrics"]
