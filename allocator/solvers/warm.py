"""Warm LPs: one LP refilled in place, re-solved from its last answer, its outcome classified.

An LP here is, in DAQP's form (the first n entries of the bounds bound x, the next m
bound the rows),

    min fᵀx  s.t.  bl ≤ [x; A x] ≤ bu        (a maximisation stores f = −c),

held for ``size`` instances at once (`LPArrays`: f (n,), A (size, m, n), bl and bu
(size, n + m)), so a trajectory's numbers are written once and instance k is solved
right after instance k − 1, from its answer.

One base, one subclass per solver (toppra's ``solverwrapper``):

- `WarmEngine`: the policy, held once for every LP of the project (`engine`);
- `DaqpEngine`: DAQP's dense workspace updated in place, warm-started from the last
  active set (cheap for small programs; `daqp_warm`, beside the DAQP backend);
- `HighsEngine`: one persistent HiGHS dual simplex over a fixed sparse pattern,
  hot-started from the last basis (for large programs; `highs_warm`);
- `make_engine`: one of the two by a cost model (`dense_is_cheaper`);
- `solve_rows`: the one loop over instances, into value / x / outcome arrays.

The policy. Each solve ends in one word of `allocator.solvers.base.OUTCOMES`:

- ``optimal``: kept only if x is a point of its LP: every bound and every row holds to
  `FEAS_TOL` (relative) and every |x_j| ≤ `X_SUSPECT` (`WarmEngine.admits`). DAQP's LP
  mode (proximal point) can report an optimum of an infeasible LP, or of an unbounded
  one at its internal infinity;
- anything else (DAQP failed, or flagged the LP, or its answer is not a point of the
  LP; a warm HiGHS that is not optimal) is settled by a cold HiGHS dual simplex without
  presolve (presolve cannot tell infeasible from unbounded), on the exact sparsity of
  the instance. Its status decides: ``optimal``, ``infeasible`` or ``unbounded``; where
  HiGHS says "infeasible or unbounded", the same rows with a zero cost decide (feasible:
  unbounded). Anything else is ``failed`` (the raw status in the engine's ``status``).

After a solve: ``engine.outcome``, ``engine.value`` (in the program's sense: −fᵀx for a
maximisation; +inf for an unbounded maximisation, −inf for an unbounded minimisation,
NaN where infeasible or failed), ``engine.x`` (n,) and ``engine.y`` (m,) row
multipliers with f − Aᵀy the reduced costs (NaN unless optimal). ``x`` and ``y`` are
buffers reused by the next solve: copy what you keep.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import SolverNotFound
from .base import OUTCOMES
from .daqp_warm import DaqpEngine, LeanDaqpEngine, StackedDaqp, daqp_warm, polish
from .engine import (
    DAQP_SETTINGS,
    FAILED,
    FEAS_TOL,
    INFEASIBLE,
    OPTIMAL,
    UNBOUNDED,
    X_SUSPECT,
    LPArrays,
    WarmEngine,
    points_of,
)
from .highs_warm import HighsEngine

__all__ = [  # the layer's front door: every engine, the policy's constants, the one loop
    "DAQP_SETTINGS", "FAILED", "FEAS_TOL", "INFEASIBLE", "OPTIMAL", "UNBOUNDED", "X_SUSPECT",
    "DaqpEngine", "HighsEngine", "LPArrays", "LeanDaqpEngine", "StackedDaqp", "WarmEngine",
    "daqp_warm", "dense_is_cheaper", "make_engine", "outcome_names", "points_of", "polish",
    "solve_rows",
]

# Cost model of one warm re-solve on this project's bench machine [µs] (bench/README.md):
# DAQP refactors its dense data on every update, ≈ DAQP_US_PER_N3 · n³; HiGHS costs
# ≈ HIGHS_US_FLOOR + HIGHS_US_PER_NZ · nnz(A). "auto" takes the cheaper of the two.
DAQP_US_PER_N3 = 3.2e-4
HIGHS_US_FLOOR, HIGHS_US_PER_NZ = 100.0, 0.35
ENGINES = ("auto", "daqp", "highs")


def dense_is_cheaper(data: LPArrays) -> bool:
    """True if DAQP's estimated re-solve cost is at most HiGHS' (see the cost model above)."""
    nnz = int(data.pattern.sum())
    return DAQP_US_PER_N3 * data.n ** 3 <= HIGHS_US_FLOOR + HIGHS_US_PER_NZ * nnz


def make_engine(data: LPArrays, backend: str = "auto", **settings: Any) -> WarmEngine:
    """The engine for one `LPArrays`: ``"daqp"``, ``"highs"``, or ``"auto"``.

    ``"auto"`` takes DAQP where `dense_is_cheaper`, else HiGHS: DAQP for the small
    programs (the paper's team, up to ~16 arms), HiGHS for large ones. ``settings``
    are DAQP settings or HiGHS options.

    Raises:
        SolverNotFound: ``backend`` is none of `ENGINES`.
    """
    if backend == "auto":
        backend = "daqp" if dense_is_cheaper(data) else "highs"
    if backend == "daqp":
        return DaqpEngine(data, **settings)
    if backend == "highs":
        return HighsEngine(data, **settings)
    raise SolverNotFound(backend, list(ENGINES), "the warm LP engines")


def solve_rows(engine: WarmEngine, count: int | None = None, *, start: int = 0,
               skip: np.ndarray | None = None, x: np.ndarray | None = None,
               value: np.ndarray | None = None, code: np.ndarray | None = None,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The one loop over instances: solve instances 0 … count − 1 of the engine's data in turn.

    Each warm answer is checked as `WarmEngine.solve` checks it (`points_of`), here all
    at once after the loop; an answer that fails is settled by the cold HiGHS.

    Args:
        engine: any `WarmEngine` (its data filled for ``count`` instances).
        count: instances to solve (default: the data's ``size``).
        start: where instance 0 goes in the outputs (for data filled in chunks).
        skip: (count,) bool, instances not to solve: NaN, outcome ``failed``.
        x: (S, n) output, S ≥ start + count; made if not given.
        value: (S,) output; made if not given.
        code: (S,) int8 output; made if not given.

    Returns:
        (x, value, code): x NaN and value NaN / ±inf wherever the instance is not optimal
        (see the module); ``OUTCOMES[code]`` is each instance's outcome.
    """
    dt = engine.data
    count = dt.size if count is None else count
    S = start + count
    x = np.full((S, dt.n), np.nan) if x is None else x
    value = np.full(S, np.nan) if value is None else value
    code = np.full(S, FAILED, dtype=np.int8) if code is None else code
    out = slice(start, S)
    xs, vs, cs = x[out], value[out], code[out]
    warm = np.zeros(count, bool)  # a warm optimum, to be checked (all at once, below)
    skipped = [False] * count if skip is None else np.asarray(skip, bool).tolist()
    solve_warm, answer = engine._solve_warm, engine.x  # x: the engine's buffer, written in place
    for k in range(count):
        if skipped[k]:
            xs[k], vs[k], cs[k] = np.nan, np.nan, FAILED
        elif solve_warm(k):
            xs[k] = answer
            warm[k] = True
        else:
            engine.settle(k)
            xs[k], vs[k], cs[k] = answer, engine.value, engine.code
    ok = warm.copy()
    if warm.any():
        ok[warm] = points_of(xs[warm], dt.A[:count][warm], dt.bl[:count][warm],
                             dt.bu[:count][warm])
    for k in np.flatnonzero(warm & ~ok).tolist():  # not a point of its LP: the arbiter
        engine.settle(k)
        xs[k], vs[k], cs[k] = engine.x, engine.value, engine.code
    if ok.any():
        v = xs[ok] @ dt.f
        vs[ok] = -v if dt.maximise else v
        cs[ok] = OPTIMAL
    return x, value, code


def outcome_names(code: np.ndarray) -> np.ndarray:
    """The words of `OUTCOMES` for an array of outcome codes."""
    return np.asarray(OUTCOMES, dtype=object)[np.asarray(code, dtype=np.intp)]
