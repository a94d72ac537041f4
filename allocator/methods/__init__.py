"""The methods: what each number is, how it is evaluated, and every backend compared.

- `method`: the `Method` record (column, program, claim, evaluation, certificate) and
  `MethodValue`;
- `registry`: `METHODS`, one entry per method of FORMULATIONS.md, with `evaluate` (one
  instant), `series` (a trajectory, certified) and the study provider;
- `exact`: P3 by its exact LP reformulation;
- `compare`: every method on every installed backend along a trajectory.

May import: `allocator.programs`, `allocator.solvers`, `allocator.fast`,
`allocator.sample`, `allocator.spatial`, `allocator.errors`, `allocator.progress`.
"""

from .compare import compare
from .method import DEFAULT_SOLVER, Method, MethodValue
from .registry import METHODS, certify_method, evaluate, series

__all__ = ["DEFAULT_SOLVER", "METHODS", "Method", "MethodValue", "certify_method", "compare",
           "evaluate", "series"]
