"""The front door: ``solve(program, solver="highs", **options) -> Solution``.

Options every backend understands: ``time_limit`` [s] and ``max_iter``. Any other
keyword is passed to the backend as a raw setting (see each backend's docstring).
"""

from __future__ import annotations

from typing import Any

from ..errors import SolverFailed, SolverNotFound
from ..programs.form import Program
from .backends import BACKENDS, INSTALL
from .base import KINDS, Backend, Solution

# HiGHS: the most robust LP backend here. DAQP is ~20× faster on these small LPs but
# stops at its iteration limit on some degenerate P2 (α free) instances of the paper.
DEFAULT_SOLVER = "highs"


def installed_solvers(kind: str | None = None) -> list[str]:
    """Names of the installed backends, optionally only those solving ``kind`` (LP, QP, SOCP)."""
    if kind is not None and kind not in KINDS:
        raise SolverNotFound(kind, KINDS, "program classes are " + ", ".join(KINDS))
    return [name for name, b in BACKENDS.items() if kind is None or kind in b.kinds]


def backend(name: str, kind: str | None = None) -> Backend:
    """The backend ``name``, checked to be installed and to solve programs of ``kind``.

    Raises:
        SolverNotFound: unknown or uninstalled, or it cannot solve ``kind``; the
            message lists the installed backends (that solve ``kind``).
    """
    if name not in BACKENDS:
        hint = (f"install it with `{INSTALL[name]}`" if name in INSTALL
                else f"known backends: {', '.join(INSTALL)}")
        raise SolverNotFound(name, installed_solvers(), hint)
    found = BACKENDS[name]
    if kind is not None and kind not in found.kinds:
        raise SolverNotFound(name, installed_solvers(kind),
                             f"'{name}' solves {'/'.join(sorted(found.kinds))}, not {kind}; "
                             f"listed are the installed backends that solve {kind}")
    return found


def solve(program: Program, solver: str = DEFAULT_SOLVER, **options: Any) -> Solution:
    """Solve ``program`` with the backend ``solver``.

    Args:
        program: any `Program` (its ``kind`` decides which backends apply).
        solver: a name from `installed_solvers`.
        **options: ``time_limit`` [s], ``max_iter``, or raw backend settings.

    Returns:
        An optimal `Solution`; ``objective`` is in the program's sense (λ*, u*, Σk).

    Raises:
        SolverNotFound: see `backend`.
        SolverFailed: the backend did not report an optimal solution (raw status kept).
    """
    sol = backend(solver, program.kind).solve(program, **options)
    if not sol.found:
        raise SolverFailed(solver, sol.status, program, f"program {program.name} ({program.kind})",
                           outcome=sol.outcome)
    return sol


def solve_all(program: Program, solvers: list[str] | None = None,
              **options: Any) -> dict[str, Solution]:
    """Solve with every installed backend for the program's class (or those listed)."""
    names = installed_solvers(program.kind) if solvers is None else solvers
    return {name: solve(program, name, **options) for name in names}
