"""HiGHS (highspy): dual simplex for LPs, its active-set solver for convex QPs.

Rows are [A_eq; A_ub] with bounds [b_eq, b_eq] and [−inf, b_ub]; HiGHS minimises
½xᵀQx + cᵀx with Q given as its lower triangle, column-wise.
"""

from __future__ import annotations

from typing import Any

import highspy
import numpy as np
import scipy.sparse as sp

from ..errors import SolverFailed
from ..programs.form import Program
from .base import Backend, Solution, Timer, finish, quiet_stdout

NAME = "highs"
# HiGHS regularises QPs by 1e-7 by default, which moves P5's QP optimum by ~1e-5
# relative on the spatial scenarios; 1e-11 agrees with Clarabel and DAQP to 1e-9.
QP_DEFAULTS = {"qp_regularization_value": 1e-11}
OUTCOMES = {highspy.HighsModelStatus.kInfeasible: "infeasible",
            highspy.HighsModelStatus.kUnbounded: "unbounded"}


def _model(program: Program) -> tuple[highspy.HighsLp, highspy.HighsHessian | None]:
    lp = highspy.HighsLp()
    lp.num_col_ = program.n
    lp.num_row_ = program.b_eq.size + program.b_ub.size
    lp.col_cost_ = program.c
    lp.col_lower_ = program.lb
    lp.col_upper_ = program.ub
    lp.row_lower_ = np.concatenate([program.b_eq, np.full(program.b_ub.size, -np.inf)])
    lp.row_upper_ = np.concatenate([program.b_eq, program.b_ub])
    A = sp.csc_matrix(np.vstack([program.A_eq, program.A_ub]))
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = program.n, lp.num_row_
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = A.indptr, A.indices, A.data
    if program.P is None:
        return lp, None
    Q = sp.csc_matrix(np.tril(program.P))
    hess = highspy.HighsHessian()
    hess.dim_, hess.format_ = program.n, highspy.HessianFormat.kTriangular
    hess.start_, hess.index_, hess.value_ = Q.indptr, Q.indices, Q.data
    return lp, hess


def solve(program: Program, time_limit: float | None = None, max_iter: int | None = None,
          **raw: Any) -> Solution:
    """Solve an LP or QP with HiGHS; ``raw`` are HiGHS options (e.g. ``presolve="off"``)."""
    with Timer() as tb:
        with quiet_stdout():  # the first Highs() prints a banner
            h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        opts: dict[str, Any] = dict(QP_DEFAULTS if program.P is not None else {}, **raw)
        if time_limit is not None:
            opts["time_limit"] = float(time_limit)
        if max_iter is not None:
            for key in ("simplex_iteration_limit", "ipm_iteration_limit", "qp_iteration_limit"):
                opts[key] = int(max_iter)
        for key, val in opts.items():
            if h.setOptionValue(key, val) != highspy.HighsStatus.kOk:
                raise SolverFailed(NAME, "invalid option", program, f"{key} = {val!r}")
        lp, hess = _model(program)
        h.passModel(lp)
        if hess is not None:
            h.passHessian(hess)
    with Timer() as ts:
        try:
            h.run()
        except Exception as e:  # highspy raises HighsError on malformed models
            raise SolverFailed(NAME, type(e).__name__, program, str(e)) from e
    either = highspy.HighsModelStatus.kUnboundedOrInfeasible
    status = h.getModelStatus()
    if status == either:
        h.setOptionValue("presolve", "off")  # presolve cannot tell the two apart; simplex can
        h.run()
        status = h.getModelStatus()
    outcome, said = OUTCOMES.get(status), h.modelStatusToString(status)
    if status == either:  # still undecided (the caller allowed it): the rows decide
        outcome = _rows_feasible(h, program.n)
        said += f" ({'rows feasible with a zero cost' if outcome == 'unbounded' else 'rows'})"
    ok = status == highspy.HighsModelStatus.kOptimal
    info = h.getInfo()
    x = np.array(h.getSolution().col_value) if ok else None
    return finish(program, NAME, ok, said, x,
                  info.objective_function_value if ok else None, tb.seconds, ts.seconds,
                  outcome=outcome,
                  iterations=info.simplex_iteration_count + info.qp_iteration_count
                  + info.ipm_iteration_count)


def _rows_feasible(h: highspy.Highs, n: int) -> str | None:
    """The outcome of an LP HiGHS calls "unbounded or infeasible", from its rows alone.

    ``unbounded`` where its rows and bounds hold at some point (the LP with a zero cost
    has an optimum), ``infeasible`` where they cannot, None where HiGHS cannot tell.
    """
    h.changeColsCost(n, np.arange(n, dtype=np.int32), np.zeros(n))
    h.setOptionValue("allow_unbounded_or_infeasible", False)
    h.run()
    return {highspy.HighsModelStatus.kOptimal: "unbounded",
            highspy.HighsModelStatus.kInfeasible: "infeasible"}.get(h.getModelStatus())


BACKEND = Backend(NAME, frozenset({"LP", "QP"}), solve, "pip install highspy")
