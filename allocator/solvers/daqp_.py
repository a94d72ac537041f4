"""DAQP: a dual active-set solver for small dense LPs and QPs.

DAQP solves min ½xᵀHx + fᵀx s.t. blower ≤ A x ≤ bupper, where the first n entries
of the bounds are simple bounds on x. Rows are [A_eq (sense 5 = equality); A_ub].
LPs are passed with H = None; DAQP then solves them by proximal-point iterations.
"""

from __future__ import annotations

from typing import Any

import daqp
import numpy as np

from ..errors import SolverFailed
from ..programs.form import EQUALITY, Program
from .base import Backend, Solution, Timer, finish

NAME = "daqp"
EXIT_FLAGS = {  # DAQP exit flags (https://darnstrom.github.io/daqp/parameters)
    1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
    -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial active set",
}
DEFAULTS = {"primal_tol": 1e-9}  # DAQP's default 1e-6 [row units] is looser than our checks


def data(program: Program) -> tuple[Any, ...]:
    """(H, f, A, bupper, blower, sense) in DAQP's form."""
    m_eq, m_ub = program.b_eq.size, program.b_ub.size
    A = np.ascontiguousarray(np.vstack([program.A_eq, program.A_ub]), dtype=float)
    bupper = np.concatenate([program.ub, program.b_eq, program.b_ub])
    blower = np.concatenate([program.lb, program.b_eq, np.full(m_ub, -np.inf)])
    sense = np.concatenate([np.zeros(program.n), np.full(m_eq, EQUALITY),
                            np.zeros(m_ub)]).astype(np.intc)
    H = None if program.P is None else np.ascontiguousarray(program.P, dtype=float)
    return H, program.c.astype(float), A, bupper, blower, sense


def solve(program: Program, time_limit: float | None = None, max_iter: int | None = None,
          **raw: Any) -> Solution:
    """Solve with DAQP; ``raw`` are DAQP settings (e.g. ``primal_tol``, ``eps_prox``)."""
    with Timer() as tb:
        args = data(program)
        opts = {**DEFAULTS, **raw}
        if time_limit is not None:
            opts["time_limit"] = float(time_limit)
        if max_iter is not None:
            opts["iter_limit"] = int(max_iter)
    with Timer() as ts:
        try:
            x, fval, flag, info = daqp.solve(*args, **opts)
        except (TypeError, ValueError) as e:
            raise SolverFailed(NAME, type(e).__name__, program, str(e)) from e
    ok = flag == 1
    return finish(program, NAME, ok, f"{flag} ({EXIT_FLAGS.get(flag, 'unknown')})", x,
                  fval if ok else None, tb.seconds, ts.seconds,
                  outcome={-1: "infeasible", -3: "unbounded"}.get(flag),
                  iterations=info.get("iterations"), solver_time=info.get("solve_time"))


BACKEND = Backend(NAME, frozenset({"LP", "QP"}), solve, "pip install daqp")
