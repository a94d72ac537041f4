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
  each solve (`OUTCOMES`); `solve_rows` is the one loop over instances. Its front door;
  the policy and `LPArrays` are in `engine`, the engines beside their backends
  (`daqp_warm` by `daqp_`, `highs_warm` by `highs_`).

The backends import the program form (`allocator.programs.form`), `allocator.errors`
and their own package only, as qpsolvers' backends import only its problem and
solution: they never import the modules that call them. No module outside this folder
imports highspy, daqp or clarabel, or calls scipy's ``linprog``.

Each name below is imported from its module on first use (PEP 562), so that the warm
layer (`allocator.solvers.warm`) comes without the registry's backends (cvxpy and
CasADi take ~0.4 s to import).
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .backends import BACKENDS, INSTALL
    from .base import KINDS, OUTCOMES, Backend, Solution
    from .dispatch import DEFAULT_SOLVER, installed_solvers, solve, solve_all

_HOME = {"BACKENDS": "backends", "INSTALL": "backends", "KINDS": "base", "OUTCOMES": "base",
         "Backend": "base", "Solution": "base", "DEFAULT_SOLVER": "dispatch",
         "installed_solvers": "dispatch", "solve": "dispatch", "solve_all": "dispatch"}

__all__ = ["BACKENDS", "DEFAULT_SOLVER", "INSTALL", "KINDS", "OUTCOMES", "Backend", "Solution",
           "installed_solvers", "solve", "solve_all"]


def __getattr__(name: str) -> Any:
    """The names of `_HOME`, imported from their module on first use."""
    if name in _HOME:
        value = getattr(import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'allocator.solvers' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOME})
