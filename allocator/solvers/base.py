"""What every backend returns (`Solution`) and how a backend is described (`Backend`).

A backend is one function ``solve(program, time_limit=None, max_iter=None, **raw)``
that builds its own form of a `Program`, runs, and returns a `Solution`. It never
raises for a non-optimal status: it returns ``found = False`` with the raw status,
and `allocator.solvers.dispatch.solve` turns that into `SolverFailed`. Exceptions of the
wrapped package are re-raised as `SolverFailed` from the original.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import numpy as np

from ..errors import SolverFailed
from ..programs.form import Program, Residuals

KINDS = ("LP", "QP", "SOCP")
OUTCOMES = ("optimal", "infeasible", "unbounded", "failed")  # `Solution.outcome`, any backend


@dataclass
class Solution:
    """The result of one backend on one program.

    Attributes:
        program: the program solved.
        solver: backend name.
        found: True only for an optimal solution.
        status: the backend's raw status.
        x: the primal solution (None if not found).
        objective: the program's value at x in its own sense (λ*, u*, Σk), c0 included.
        build_time: [s] to turn the program into the backend's form.
        solve_time: [s] wall time of the backend's solve call.
        extras: backend-specific data (iterations, solver-reported time, duals).
        outcome: the status in one vocabulary for every backend (`OUTCOMES`):
            ``optimal``, ``infeasible`` (no feasible point), ``unbounded``, or
            ``failed`` (the backend gave up: a numerical failure, a limit, ...).
    """

    program: Program
    solver: str
    found: bool
    status: str
    x: np.ndarray | None = None
    objective: float | None = None
    build_time: float = 0.0
    solve_time: float = 0.0
    extras: dict[str, Any] = field(default_factory=dict)
    outcome: str = "failed"

    def part(self, name: str) -> np.ndarray:
        """Variable ``name`` of the program (``"h"``, ``"lam"``, ``"k"``, ...) at x."""
        return self.program.part(self._x(), name)

    def residuals(self) -> Residuals:
        """Largest violation of each constraint family at x."""
        return self.program.residuals(self._x())

    def max_violation(self) -> float:
        """The worst of `residuals`."""
        return self.program.max_violation(self._x())

    @property
    def value(self) -> float:
        """`objective` of a found solution; raises `SolverFailed` if there is none."""
        if self.objective is None:
            raise SolverFailed(self.solver, self.status, self.program, "no solution",
                               outcome=self.outcome)
        return self.objective

    @property
    def x_found(self) -> np.ndarray:
        """`x` of a found solution; raises `SolverFailed` if there is none."""
        return self._x()

    def _x(self) -> np.ndarray:
        if self.x is None:
            raise SolverFailed(self.solver, self.status, self.program, "no solution",
                               outcome=self.outcome)
        return self.x


@dataclass(frozen=True)
class Backend:
    """A registered solver backend.

    Attributes:
        name: the ``solver=`` name.
        kinds: program classes it solves (subset of LP, QP, SOCP).
        solve: ``solve(program, time_limit=None, max_iter=None, **raw) -> Solution``.
        install: what to install to get it.
    """

    name: str
    kinds: frozenset[str]
    solve: Callable[..., Solution]
    install: str


def finish(program: Program, solver: str, ok: bool, status: Any, x: Any,
           min_objective: float | None, t_build: float, t_solve: float,
           outcome: str | None = None, **extras: Any) -> Solution:
    """Assemble a Solution from a backend's raw outputs.

    ``outcome`` is the backend's status mapped to `OUTCOMES` when it is not optimal
    (default ``failed``: only a backend's own word makes a program infeasible or unbounded).

    ``objective`` is the program's value at x (`Program.value`), so every backend
    is judged on the same formula. The backend's own figure, ``min_objective``
    (½xᵀPx + cᵀx without c0), goes to ``extras["solver_objective"]`` in the
    program's sense; some solvers include a regularisation term in it.
    """
    if not ok or x is None:
        return Solution(program=program, solver=solver, found=False, status=str(status),
                        build_time=t_build, solve_time=t_solve, extras=extras,
                        outcome=outcome if outcome in OUTCOMES[1:] else "failed")
    x = np.asarray(x, float).reshape(-1)
    if min_objective is not None:
        f = float(min_objective) + program.c0
        extras["solver_objective"] = -f if program.sense == "max" else f
    return Solution(program=program, solver=solver, found=True, status=str(status), x=x,
                    objective=program.value(x), build_time=t_build, solve_time=t_solve,
                    extras=extras, outcome="optimal")


class Timer:
    """``with Timer() as t: ...; t.seconds``."""

    def __enter__(self) -> Timer:
        self._t0 = perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.seconds = perf_counter() - self._t0


def finite_bounds(program: Program) -> tuple[np.ndarray, np.ndarray]:
    """Indices of finite lower and upper bounds."""
    return np.flatnonzero(np.isfinite(program.lb)), np.flatnonzero(np.isfinite(program.ub))


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout (the banners qpOASES and HiGHS print when built)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # e.g. a notebook kernel: C writes to fd 1
        fd = 1
    try:
        sys.stdout.flush()
    except (AttributeError, OSError, ValueError):
        pass
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
