"""Solvers: one front door, `solve(program, solver=...)`, over one backend per file.

- `base`: `Solution` (what every backend returns) and `Backend` (how one is described);
- `backends`: the registry ``BACKENDS`` (each backend registered only if its package
  imports) and ``INSTALL``;
- `dispatch`: `solve`, `solve_all`, `installed_solvers`: check that the backend handles
  the program's class and raise `SolverFailed` (with its ``outcome``) on a non-optimal
  status;
- `highs_`, `clarabel_`, `daqp_`, `cvxpy_`, `casadi_`: the backends;
- `ipopt`: the IPOPT settings every NLP of the toolkit uses;
- `warm`: the warm LP layer every LP of the project runs on: `LPArrays` filled in place,
  `DaqpEngine` / `HighsEngine` (one base, `WarmEngine`) re-solving it warm, the
  feasibility check, the cold HiGHS that settles every other case, and the outcome of
  each solve (`OUTCOMES`); `solve_rows` is the one loop over instances.

The backends import the program form (`allocator.programs.form`), `allocator.errors`
and their own package only, as qpsolvers' backends import only its problem and
solution: they never import the modules that call them. No module outside this folder
imports highspy, daqp or clarabel, or calls scipy's ``linprog``.
"""

from .backends import BACKENDS, INSTALL
from .base import KINDS, OUTCOMES, Backend, Solution
from .dispatch import DEFAULT_SOLVER, installed_solvers, solve, solve_all

__all__ = ["BACKENDS", "DEFAULT_SOLVER", "INSTALL", "KINDS", "OUTCOMES", "Backend", "Solution",
           "installed_solvers", "solve", "solve_all"]
