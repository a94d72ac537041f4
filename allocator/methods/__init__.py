"""The methods: what each number is, how it is evaluated, and every backend compared.

- `method`: the `Method` record (column, program, claim, evaluation at one instant and
  on the fast engine, what it needs, its columns, certificate) and `MethodValue`;
- `registry`: `METHODS`, one entry per method of FORMULATIONS.md, with `evaluate` (one
  instant) and `series` (a trajectory, certified, on either engine);
- `exact`: P3 by its exact LP reformulation;
- `compare`: every method on every installed backend along a trajectory.

Two words keep one meaning across the package:

- **engine**: how a whole trajectory is computed, one of `registry.ENGINES`: ``fast``
  (LP data built once and re-solved warm from sample to sample, `allocator.fast.series`;
  the batched tracker of `allocator.arms.stream` for the samples) or ``reference`` (one
  program built and solved per method per sample; the per-sample tracker). The study,
  `registry.series`, `allocator.arms.states.build_samples` and ``allocator study
  --engine`` take it.
- **backend**: a third-party package behind one of the project's interfaces, chosen by
  name: a solver backend (`allocator.solvers.backends.BACKENDS`: highs, daqp, clarabel,
  cvxpy, casadi; ``solver=`` picks one for the reference path, ``backend="auto"`` lets
  the fast engine pick daqp or highs per LP) or a symbolic-kinematics backend
  (`allocator.arms.symbolic`: pinocchio, adam).

May import: `allocator.programs`, `allocator.solvers`, `allocator.fast`,
`allocator.sample`, `allocator.spatial`, `allocator.errors`, `allocator.progress`.
"""

from .compare import compare
from .method import DEFAULT_SOLVER, Method, MethodValue
from .registry import METHODS, certify_method, evaluate, series

__all__ = ["DEFAULT_SOLVER", "METHODS", "Method", "MethodValue", "certify_method", "compare",
           "evaluate", "series"]
