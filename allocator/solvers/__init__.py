"""Solvers: one front door, `solve(program, solver=...)`, over one backend per file.

- `base`: `Solution` (what every backend returns) and `Backend` (how one is described);
- `backends`: the registry ``BACKENDS`` (each backend registered only if its package
  imports) and ``INSTALL``;
- `dispatch`: `solve`, `solve_all`, `installed_solvers`: check that the backend handles
  the program's class and raise `SolverFailed` (with its ``outcome``) on a non-optimal
  status;
- `highs_`, `clarabel_`, `daqp_`, `cvxpy_`, `casadi_`: the backends;
- `ipopt`: the IPOPT settings every NLP of the toolkit uses.

The backends import the program form (`allocator.programs.form`), `allocator.errors`
and their own package only, as qpsolvers' backends import only its problem and
solution: they never import the modules that call them.
"""

from .backends import BACKENDS, INSTALL
from .base import KINDS, OUTCOMES, Backend, Solution
from .dispatch import DEFAULT_SOLVER, installed_solvers, solve, solve_all

__all__ = ["BACKENDS", "DEFAULT_SOLVER", "INSTALL", "KINDS", "OUTCOMES", "Backend", "Solution",
           "installed_solvers", "solve", "solve_all"]
