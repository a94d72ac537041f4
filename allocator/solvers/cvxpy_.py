"""cvxpy as a modelling layer, solved by Clarabel by default (LP, QP, SOCP).

The program is restated in cvxpy's terms (min ½xᵀPx + cᵀx + c0, A_eq x = b_eq,
A_ub x ≤ b_ub, finite bounds, SOC(x[idx[0]], x[idx[1:]])), so this backend checks
our own Clarabel data against cvxpy's canonicalisation.
"""

from __future__ import annotations

import warnings
from typing import Any

import cvxpy as cp

from ..errors import SolverFailed
from ..programs.form import Program
from .base import Backend, Solution, Timer, finish, finite_bounds

NAME = "cvxpy"


def problem(program: Program) -> tuple[cp.Problem, cp.Variable]:
    """The cvxpy Problem (minimisation form, c0 included) and its variable."""
    x = cp.Variable(program.n)
    f = program.c @ x + program.c0
    if program.P is not None:
        f = f + 0.5 * cp.quad_form(x, cp.psd_wrap(program.P))
    cons = []
    if program.b_eq.size:
        cons.append(program.A_eq @ x == program.b_eq)
    if program.b_ub.size:
        cons.append(program.A_ub @ x <= program.b_ub)
    lo, hi = finite_bounds(program)
    if lo.size:
        cons.append(x[lo] >= program.lb[lo])
    if hi.size:
        cons.append(x[hi] <= program.ub[hi])
    cons += [cp.SOC(x[int(i[0])], x[i[1:]]) for i in program.cones]
    return cp.Problem(cp.Minimize(f), cons), x


def solve(program: Program, time_limit: float | None = None, max_iter: int | None = None,
          solver: str = "CLARABEL", **raw: Any) -> Solution:
    """Solve through cvxpy; ``raw`` go to the chosen solver (Clarabel's settings by default)."""
    with Timer() as tb:
        prob, x = problem(program)
    opts = dict(raw)
    if time_limit is not None:
        opts["time_limit"] = float(time_limit)
    if max_iter is not None:
        opts["max_iter"] = int(max_iter)
    with Timer() as ts:
        try:
            with warnings.catch_warnings():  # an inaccurate result is reported by its status
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=solver, **opts)
        except cp.error.SolverError as e:
            raise SolverFailed(NAME, "SolverError", program, str(e)) from e
    ok = prob.status == cp.OPTIMAL and x.value is not None
    stats = prob.solver_stats
    return finish(program, NAME, ok, prob.status, x.value,
                  None if not ok else float(prob.value) - program.c0, tb.seconds, ts.seconds,
                  outcome={cp.INFEASIBLE: "infeasible", cp.UNBOUNDED: "unbounded"}.get(prob.status),
                  backend=solver, iterations=getattr(stats, "num_iters", None),
                  solver_time=getattr(stats, "solve_time", None))


BACKEND = Backend(NAME, frozenset({"LP", "QP", "SOCP"}), solve, "pip install cvxpy clarabel")
