"""The warm LP layer's base: the policy every engine follows (`WarmEngine`) on an `LPArrays`.

`WarmEngine` holds the policy of `allocator.solvers.warm` once: the check that an
answer is a point of its LP (`admits`, `points_of`), the cold HiGHS dual simplex that
settles every other case (`_ColdHighs`), and the outcome. The engines that implement
it sit beside their backends: `daqp_warm` (DAQP) and `highs_warm` (HiGHS).
"""

from __future__ import annotations

from typing import Any

import highspy
import numpy as np

from ..programs.form import LPArrays
from .base import OUTCOMES, quiet_stdout
from .daqp_ import DEFAULTS as DAQP_DEFAULTS
from .daqp_ import EXIT_FLAGS

OPTIMAL, INFEASIBLE, UNBOUNDED, FAILED = range(4)  # codes: OUTCOMES[code]
FEAS_TOL = 1e-7  # relative violation of a bound or row above which an answer is not a point
X_SUSPECT = 1e10  # |x_j| above which an answer is not trusted (DAQP reads an unbounded LP
# as an optimum at its internal infinity; the physical values of this project are ≪ 1e10)
DAQP_SETTINGS = {  # DAQP's LP mode is proximal point; these make it agree with HiGHS to ~1e-9
    **DAQP_DEFAULTS,  # the backend's primal tolerance
    "eta_prox": 1e-12,  # proximal stopping tolerance; the default stops ~1e-5 short of λ*
}
_HS = highspy.HighsModelStatus
_DAQP_OPTIMAL = f"daqp 1 ({EXIT_FLAGS[1]})"
_X_SUSPECT2 = X_SUSPECT * X_SUSPECT  # ‖[x; A x]‖² below which every |x_j| ≤ X_SUSPECT


class WarmEngine:
    """One solver's workspace for one `LPArrays`, re-solved instance after instance, warm.

    Subclasses implement `_solve_warm`; the base holds the policy (module docstring):
    the check that an answer is a point of its LP (`admits`), the cold HiGHS that
    settles every other case, and the outcome.

    Attributes:
        data: the `LPArrays`.
        backend: ``"daqp"`` or ``"highs"``.
        outcome: the last solve's word of `OUTCOMES`; ``code`` its index.
        status: the raw status that decided it (``"daqp 1 (optimal)"``, HiGHS' string).
        value, x, y: the last answer (module docstring).
        iterations: solver iterations, summed. fallbacks: solves settled by the cold HiGHS.
    """

    backend = ""

    def __init__(self, data: LPArrays) -> None:
        self.data = data
        n, m = data.n, data.m
        # the check's buffers, kept between solves: [x; A x] (x is a view of its head)
        self._z = np.full(n + m, np.nan)
        self.x = self._z[:n]
        self._z_other = np.empty(n + m)  # for a point other than ``x`` (`admits`)
        self._scaled = np.empty(n + m)
        self._excess = np.empty(n + m)
        self._below = np.empty(n + m)
        self._y = np.full(m, np.nan)
        self._lam: np.ndarray | None = None  # DAQP's multipliers, read into y when asked for
        self.value = np.nan
        self.code, self.outcome, self.status = FAILED, "failed", "not solved"
        self.iterations = 0
        self.fallbacks = 0
        self._cold: _ColdHighs | None = None

    @property
    def y(self) -> np.ndarray:
        """(m,) the last answer's row multipliers (a buffer reused by the next solve)."""
        if self._lam is not None:  # DAQP's KKT: f + [I; A]ᵀλ = 0
            np.negative(self._lam[self.data.n:], out=self._y)
            self._lam = None
        return self._y

    def reset(self) -> None:
        """Start the next solve cold."""

    def solve(self, k: int = 0) -> str:
        """Solve instance k (filled by the caller); returns the outcome (see the module)."""
        if self._solve_warm(k) and self.admits(self.x, k):
            return self._finish(OPTIMAL)
        return self.settle(k)

    def settle(self, k: int) -> str:
        """Instance k by the cold HiGHS (the arbiter); the next warm solve starts cold."""
        self.reset()
        self.fallbacks += 1
        if self._cold is None:
            self._cold = _ColdHighs(self.data)
        self._lam = None
        code, self.status = self._cold.solve(k, self.x, self._y)
        self.iterations += self._cold.iterations
        return self._finish(code)

    def admits(self, x: np.ndarray, k: int = 0) -> bool:
        """Whether x is a point of instance k: the predicate of `points_of`, for one instance.

        The hot path of every solve: one preallocated matrix-vector product and a few
        ufuncs into buffers kept between calls (no stacking, no allocation of arrays).
        Where [x; A x] is not finite or ‖[x; A x]‖ > `X_SUSPECT` (so some |x_j| may exceed
        it), `points_of` itself decides; so both always agree.
        """
        dt = self.data
        n = dt.n
        if x is self.x:
            z = self._z
        else:
            z = self._z_other
            z[:n] = x
        rows = z[n:]
        np.dot(dt.A[k], z[:n], out=rows)
        if not float(z @ z) <= _X_SUSPECT2:  # NaN, ±inf or large: the stacked check decides
            return bool(points_of(z[None, :n], dt.A[k:k + 1], dt.bl[k:k + 1],
                                  dt.bu[k:k + 1])[0])
        excess, below, scaled = self._excess, self._below, self._scaled
        np.subtract(z, dt.bu[k], out=excess)  # above the upper side
        np.subtract(dt.bl[k], z, out=below)  # below the lower side
        np.maximum(excess, below, out=excess)
        np.abs(z, out=scaled)
        scaled *= FEAS_TOL
        excess -= scaled  # as points_of: max(v − bu, bl − v) − FEAS_TOL·|v| ≤ FEAS_TOL
        return bool(excess[excess.argmax()] <= FEAS_TOL)  # NaN (a NaN bound) fails

    def _solve_warm(self, k: int) -> bool:
        """Try instance k warm: True with ``x``, ``y`` written if the solver reports an optimum."""
        raise NotImplementedError

    def _finish(self, code: int) -> str:
        self.code, self.outcome = code, OUTCOMES[code]
        dt = self.data
        if code == OPTIMAL:
            v = float(dt.f @ self.x)
            self.value = -v if dt.maximise else v
        else:
            self.x.fill(np.nan)
            self._lam = None
            self._y.fill(np.nan)
            self.value = (np.inf if dt.maximise else -np.inf) if code == UNBOUNDED else np.nan
        return self.outcome


def points_of(x: np.ndarray, A: np.ndarray, bl: np.ndarray, bu: np.ndarray) -> np.ndarray:
    """(K,) bool: x[k] is a point of its LP, bl ≤ [x; A x] ≤ bu to `FEAS_TOL`, |x| ≤ `X_SUSPECT`.

    Every bound and every row is checked: max(v − bu, bl − v) − FEAS_TOL·|v| ≤ FEAS_TOL
    (a violation of at most FEAS_TOL · (1 + |v|)) for each of its values v; NaN anywhere
    fails. x (K, n), A (K, m, n), bl and bu (K, n + m).
    `WarmEngine.admits` is the same predicate for one instance.
    """
    rows = np.concatenate([x, np.einsum("kmn,kn->km", A, x)], axis=1)
    with np.errstate(invalid="ignore"):
        excess = np.maximum(rows - bu, bl - rows) - FEAS_TOL * np.abs(rows)
        ok = (excess <= FEAS_TOL).all(axis=1)
        return np.asarray(ok & (np.abs(x).max(axis=1, initial=0.0) <= X_SUSPECT))


_ERROR = highspy.HighsStatus.kError
_COLWISE = int(highspy.MatrixFormat.kColwise)
_MINIMISE = int(highspy.ObjSense.kMinimize)


def _new_highs(options: dict[str, Any]) -> Any:
    """A ``highspy.Highs`` with ``options`` set, its banner and log silenced."""
    with quiet_stdout():  # the first Highs() prints a banner
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    for key, val in options.items():
        h.setOptionValue(key, val)
    return h


class _ColdHighs:
    """The arbiter: HiGHS' dual simplex, no presolve, no basis, on one instance's exact sparsity."""

    def __init__(self, data: LPArrays) -> None:
        self.data = data
        self._h = _new_highs({"presolve": "off"})
        self.iterations = 0

    def solve(self, k: int, x: np.ndarray, y: np.ndarray) -> tuple[int, str]:
        """(outcome code, raw status) of instance k; x and y written where optimal."""
        dt, h, n = self.data, self._h, self.data.n
        self.iterations = 0
        A = dt.A[k]
        if not (np.isfinite(A).all() and np.isfinite(dt.f).all()
                and not np.isnan(dt.bl[k]).any() and not np.isnan(dt.bu[k]).any()):
            return FAILED, "non-finite LP data"
        ms = self._run(A, dt.f, k)
        if ms == _HS.kUnboundedOrInfeasible:  # the same rows, no cost: feasible → unbounded
            ms = self._run(A, np.zeros(n), k)
            if ms == _HS.kOptimal:
                return UNBOUNDED, "unbounded (rows feasible with a zero cost)"
            return (INFEASIBLE if ms == _HS.kInfeasible else FAILED), h.modelStatusToString(ms)
        status = h.modelStatusToString(ms)
        if ms == _HS.kOptimal:
            sol = h.getSolution()
            x[:] = sol.col_value
            y[:] = sol.row_dual
            return OPTIMAL, status
        return {_HS.kInfeasible: INFEASIBLE, _HS.kUnbounded: UNBOUNDED}.get(ms, FAILED), status

    def _run(self, A: np.ndarray, f: np.ndarray, k: int) -> Any:
        dt, h, n = self.data, self._h, self.data.n
        cols, rows = np.nonzero(A.T)  # CSC of A
        start = np.searchsorted(cols, np.arange(n + 1)).astype(np.int32)
        status = h.passModel(n, dt.m, rows.size, _COLWISE, _MINIMISE, 0.0, f,
                             dt.bl[k, :n], dt.bu[k, :n], dt.bl[k, n:], dt.bu[k, n:],
                             start, rows.astype(np.int32), A[rows, cols],
                             np.zeros(n, dtype=np.int32))
        if status == highspy.HighsStatus.kError:
            return _HS.kModelError
        h.clearSolver()
        h.run()
        self.iterations += h.getInfo().simplex_iteration_count
        return h.getModelStatus()
