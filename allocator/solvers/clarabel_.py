"""Clarabel through its own API: interior point for LP, QP and SOCP.

Clarabel solves min ½xᵀPx + qᵀx s.t. A x + s = b, s ∈ K. Rows, in order:
A_eq (zero cone), A_ub and finite bounds (non-negative cone: −x ≤ −lb, x ≤ ub),
then each cone as s = x[idx] (second-order cone). P is given as its upper triangle.
"""

from __future__ import annotations

from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp

from ..errors import SolverFailed
from ..programs.form import Program
from .base import Backend, Solution, Timer, finish, finite_bounds

NAME = "clarabel"


def data(program: Program) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, list]:
    """(P_upper, q, A, b, cones) in Clarabel's form."""
    n = program.n
    lo, hi = finite_bounds(program)
    eye = np.eye(n)
    blocks = [program.A_eq, program.A_ub, -eye[lo], eye[hi]]
    rhs = [program.b_eq, program.b_ub, -program.lb[lo], program.ub[hi]]
    cones: list = [clarabel.ZeroConeT(program.b_eq.size),
                   clarabel.NonnegativeConeT(program.b_ub.size + lo.size + hi.size)]
    for idx in program.cones:
        blocks.append(-eye[idx])
        rhs.append(np.zeros(idx.size))
        cones.append(clarabel.SecondOrderConeT(idx.size))
    P = np.zeros((n, n)) if program.P is None else np.triu(program.P)
    return (sp.csc_matrix(P), program.c.astype(float), sp.csc_matrix(np.vstack(blocks)),
            np.concatenate(rhs), cones)


def solve(program: Program, time_limit: float | None = None, max_iter: int | None = None,
          **raw: Any) -> Solution:
    """Solve with Clarabel; ``raw`` are DefaultSettings fields (e.g. ``tol_gap_rel``)."""
    with Timer() as tb:
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        if time_limit is not None:
            settings.time_limit = float(time_limit)
        if max_iter is not None:
            settings.max_iter = int(max_iter)
        for key, val in raw.items():
            setattr(settings, key, val)
        P, q, A, b, cones = data(program)
    with Timer() as ts:
        try:
            sol = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
        except Exception as e:  # Clarabel raises on malformed data or settings
            raise SolverFailed(NAME, type(e).__name__, program, str(e)) from e
    ok = sol.status == clarabel.SolverStatus.Solved
    return finish(program, NAME, ok, sol.status, np.array(sol.x) if ok else None,
                  sol.obj_val if ok else None, tb.seconds, ts.seconds,
                  outcome={clarabel.SolverStatus.PrimalInfeasible: "infeasible",
                           clarabel.SolverStatus.DualInfeasible: "unbounded"}.get(sol.status),
                  iterations=sol.iterations, solver_time=sol.solve_time)


BACKEND = Backend(NAME, frozenset({"LP", "QP", "SOCP"}), solve, "pip install clarabel")
