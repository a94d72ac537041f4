"""CasADi's ``conic`` interface for LPs and QPs (IPOPT for the NLPs lives elsewhere).

``conic`` solves min ½xᵀHx + gᵀx s.t. lba ≤ A x ≤ uba, lbx ≤ x ≤ ubx; rows are
[A_eq; A_ub]. The plugin defaults to qpOASES (dense active set, handles LPs with
H = 0); ``plugin="highs"`` uses the HiGHS bundled with CasADi. Patterns are dense.

A solver is built for every call and dropped after it. qpOASES is an online active-set
method: a built solver remembers its last active set and hot-starts the next call from
it, and after a failed solve it refuses every later one ("Unable to perform homotopy
as previous QP is not solved"). A solver shared between programs would carry one
program's warm start, or its failure, into an unrelated program; building one costs
microseconds (the workspace is allocated at the call either way).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..errors import SolverFailed
from ..programs.form import Program
from .base import Backend, Solution, Timer, finish, quiet_stdout

NAME = "casadi"


def _options(plugin: str, time_limit: float | None, max_iter: int | None) -> dict[str, Any]:
    opts: dict[str, Any] = {"error_on_fail": False}
    if plugin == "qpoases":
        opts.update(printLevel="none", sparse=False)
        if max_iter is not None:
            opts["nWSR"] = int(max_iter)
        if time_limit is not None:
            opts["CPUtime"] = float(time_limit)
    elif plugin == "highs":
        hopts: dict[str, Any] = {"output_flag": False}
        if max_iter is not None:
            hopts["simplex_iteration_limit"] = hopts["qp_iteration_limit"] = int(max_iter)
        if time_limit is not None:
            hopts["time_limit"] = float(time_limit)
        opts["highs"] = hopts
    return opts


def _solver(plugin: str, program: Program, opts: dict[str, Any]) -> ca.Function:
    """A new ``conic`` for this program's shape: nothing is carried over from other calls."""
    n, m = program.n, program.b_eq.size + program.b_ub.size
    h = ca.Sparsity.dense(n, n) if program.P is not None else ca.Sparsity(n, n)
    with quiet_stdout():
        return ca.conic("allocator_conic", plugin, {"h": h, "a": ca.Sparsity.dense(m, n)}, opts)


def solve(program: Program, time_limit: float | None = None, max_iter: int | None = None,
          plugin: str = "qpoases", opts: dict[str, Any] | None = None) -> Solution:
    """Solve an LP or QP with CasADi ``conic``; ``opts`` are extra plugin options."""
    with Timer() as tb:
        options = {**_options(plugin, time_limit, max_iter), **(opts or {})}
        try:
            f = _solver(plugin, program, options)
        except RuntimeError as e:
            raise SolverFailed(NAME, "init error", program, f"plugin {plugin}: {e}") from e
        A = np.vstack([program.A_eq, program.A_ub])
        args = dict(g=program.c, a=A, lbx=program.lb, ubx=program.ub,
                    lba=np.concatenate([program.b_eq, np.full(program.b_ub.size, -np.inf)]),
                    uba=np.concatenate([program.b_eq, program.b_ub]))
        if program.P is not None:
            args["h"] = program.P
    with Timer() as ts:
        try:
            out = f(**args)
        except RuntimeError as e:
            raise SolverFailed(NAME, "runtime error", program, f"plugin {plugin}: {e}") from e
    stats = f.stats()
    ok = bool(stats.get("success", False))
    x = np.array(out["x"]).ravel() if ok else None
    status = stats.get("return_status", "unknown")
    return finish(program, NAME, ok, status, x,
                  float(out["cost"]) if ok else None, tb.seconds, ts.seconds,
                  outcome=_outcome(str(status)), plugin=plugin,
                  iterations=stats.get("iter_count"))


def _outcome(status: str) -> str | None:
    """The plugin's own word for a program without an optimum, else None (``failed``).

    qpOASES: "Initial QP could not be solved due to unboundedness!" / "... infeasibility!",
    "QP problem is unbounded" / "... infeasible"; HiGHS: "Unbounded", "Infeasible". A
    status naming both ("primal infeasible or unbounded") decides nothing.
    """
    s = status.lower()
    unbounded, infeasible = "unbounded" in s, "infeasib" in s
    if unbounded != infeasible:
        return "unbounded" if unbounded else "infeasible"
    return None


BACKEND = Backend(NAME, frozenset({"LP", "QP"}), solve, "pip install casadi")
