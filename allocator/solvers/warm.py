"""Warm LPs: one LP refilled in place, re-solved from its last answer, its outcome classified.

An LP here is, in DAQP's form (the first n entries of the bounds bound x, the next m
bound the rows),

    min fᵀx  s.t.  bl ≤ [x; A x] ≤ bu        (a maximisation stores f = −c),

held for ``size`` instances at once (`LPArrays`: f (n,), A (size, m, n), bl and bu
(size, n + m)), so a trajectory's numbers are written once and instance k is solved
right after instance k − 1, from its answer.

One base, one subclass per solver (toppra's ``solverwrapper``):

- `WarmEngine`: the policy, held here once for every LP of the project;
- `DaqpEngine`: DAQP's dense workspace updated in place, warm-started from the last
  active set (cheap for small programs);
- `HighsEngine`: one persistent HiGHS dual simplex over a fixed sparse pattern,
  hot-started from the last basis (for large programs);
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

import daqp
import highspy
import numpy as np

from ..errors import SolverNotFound
from .base import OUTCOMES, quiet_stdout
from .daqp_ import DEFAULTS as DAQP_DEFAULTS
from .daqp_ import EQUALITY, EXIT_FLAGS

__all__ = [
    "DAQP_SETTINGS", "FAILED", "FEAS_TOL", "INFEASIBLE", "OPTIMAL", "UNBOUNDED", "X_SUSPECT",
    "DaqpEngine", "HighsEngine", "LPArrays", "WarmEngine", "dense_is_cheaper", "make_engine",
    "outcome_names", "points_of", "solve_rows",
]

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


class LPArrays:
    """``size`` instances of min fᵀx s.t. bl ≤ [x; A x] ≤ bu, filled in place by the caller.

    Args:
        n, m: variables and rows.
        size: instances held at once (the rows of A, bl, bu).
        maximise: the program maximises c = −f (its value is −fᵀx).
        name: for messages.

    Attributes: ``f`` (n,), ``A`` (size, m, n) and its flat view ``A2`` (size, m·n),
    ``bu``, ``bl`` (size, n + m) (±inf where a side is open), ``sense`` (n + m,) DAQP's
    flags (`equalities` marks rows with bl = bu).
    """

    name = "LP"
    maximise = False

    def __init__(self, n: int, m: int, size: int = 1, maximise: bool | None = None,
                 name: str | None = None) -> None:
        self.n, self.m, self.size = n, m, size
        if maximise is not None:
            self.maximise = maximise
        if name is not None:
            self.name = name
        self.f = np.zeros(n)
        self.A = np.zeros((size, m, n))
        self.A2 = self.A.reshape(size, m * n)  # a view
        self.bu = np.full((size, n + m), np.inf)
        self.bl = np.full((size, n + m), -np.inf)
        self.sense = np.zeros(n + m, dtype=np.intc)

    def equalities(self, rows: slice) -> None:
        """Mark ``rows`` of A as equalities (the caller writes bl = bu there)."""
        self.sense[self.n + rows.start:self.n + rows.stop] = EQUALITY

    @property
    def pattern(self) -> np.ndarray:
        """(m, n) bool: every entry of A that can be nonzero (here: nonzero in some instance).

        A subclass that fills instances later overrides this with the entries it writes.
        """
        return np.asarray(np.any(self.A != 0, axis=0))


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


def daqp_warm(model: Any, settings: dict[str, float], f: np.ndarray, A: np.ndarray,
              bl: np.ndarray, bu: np.ndarray, sense: np.ndarray, new_f: bool = False
              ) -> tuple[Any, np.ndarray, int, dict[str, Any] | None]:
    """One DAQP solve of min fᵀx s.t. bl ≤ [x; A x] ≤ bu, warm from ``model``'s working set.

    ``model`` None: set up cold with ``settings``; else A and the bounds (and f if
    ``new_f``) are updated in place. Returns (model, x, flag, info); where the set-up
    fails, (None, an empty x, its flag, None).
    """
    if model is None:
        model = daqp.Model()
        flag, _ = model.setup(np.zeros((f.size, f.size)), f, A, bu, bl, sense)
        if flag < 0:
            return None, np.empty(0), flag, None
        s = model.settings
        s.update(settings)
        model.settings = s
    elif new_f:
        model.update(f=f, A=A, bupper=bu, blower=bl)
    else:
        model.update(A=A, bupper=bu, blower=bl)
    x, _, flag, info = model.solve()
    return model, x, flag, info


class DaqpEngine(WarmEngine):
    """DAQP for one `LPArrays`: the dense workspace updated in place, warm from the last active set.

    The first solve sets DAQP up; each later one updates A, the bounds (and f if it
    changed) and starts from the previous active set. DAQP is dense: an update of A
    costs O(m·n²), so this engine is for small programs (`make_engine`).
    """

    backend = "daqp"

    def __init__(self, data: LPArrays, **settings: float) -> None:
        super().__init__(data)
        self.settings = {**DAQP_SETTINGS, **settings}
        self._model: Any = None
        self._f = data.f.copy()

    def reset(self) -> None:
        """Start the next solve cold."""
        self._model = None

    def _solve_warm(self, k: int) -> bool:
        dt = self.data
        cold = self._model is None
        new_f = not cold and self._f.tobytes() != dt.f.tobytes()  # rare
        self._model, x, flag, info = daqp_warm(self._model, self.settings, dt.f, dt.A[k],
                                               dt.bl[k], dt.bu[k], dt.sense, new_f)
        if info is None:  # e.g. a row no x satisfies: left to the cold HiGHS to settle
            self.status = f"daqp setup {flag}"
            return False
        if cold or new_f:
            self._f[:] = dt.f
        self.iterations += info["iterations"]
        if flag != 1:
            self.status = f"daqp {flag} ({EXIT_FLAGS.get(flag, 'unknown')})"
            return False
        self.status = _DAQP_OPTIMAL
        np.copyto(self.x, x)
        self._lam = info["lam"]  # y on demand (`WarmEngine.y`)
        return True


class HighsEngine(WarmEngine):
    """One persistent HiGHS (dual simplex) for one `LPArrays`, hot-started from its last basis.

    The first solve passes the model in the fixed sparse pattern of `LPArrays.pattern`.
    Each later one changes in HiGHS only what differs from the numbers it holds (the
    structure is fixed): the costs (``changeColsCost``), the column and row bounds
    (``changeColsBounds``, ``changeRowsBounds``) and, where few entries of A changed, those
    entries (``changeCoeff``); HiGHS then re-solves from the basis it holds. Where many
    entries changed, the model is passed again and the last basis restored. The cost
    grows with the nonzeros, from a floor of tens of µs per call: it beats DAQP's dense
    update on large programs.
    """

    backend = "highs"
    COEFF_CHANGES = 32  # entries of A changed one by one at most; more: the model passed again

    def __init__(self, data: LPArrays, **options: Any) -> None:
        super().__init__(data)
        self._h = _new_highs(options)
        self._start: np.ndarray | None = None
        self._basis_valid = False  # HiGHS holds an optimal basis of the previous solve
        self.passes = 0  # models passed whole (the first, and where many entries changed)

    def reset(self) -> None:
        """Start the next solve without a basis."""
        self._basis_valid = False

    def _layout(self) -> None:
        dt = self.data
        rows, cols = np.nonzero(dt.pattern.T)  # column-major: cols of A are rows here
        self._start = np.searchsorted(rows, np.arange(dt.n + 1)).astype(np.int32)
        self._index = cols.astype(np.int32)
        self._col_of = rows.astype(np.int32)  # the column of each stored entry
        self._flat = cols * dt.n + rows  # positions in A[k].reshape(-1), in CSC order
        self._values = np.empty(cols.size)  # the entries HiGHS holds
        self._new = np.empty(cols.size)
        self._integrality = np.zeros(dt.n, dtype=np.int32)
        self._cols = np.arange(dt.n, dtype=np.int32)
        self._row_ids = np.arange(dt.m, dtype=np.int32)
        self._f = np.empty(dt.n)  # the numbers HiGHS holds
        self._bl = np.empty(dt.n + dt.m)
        self._bu = np.empty(dt.n + dt.m)

    def _pass(self, k: int, basis: Any) -> bool:
        """Pass instance k whole; restore ``basis`` (if any) for a hot start."""
        dt, h, n = self.data, self._h, self.data.n
        self._values[:] = self._new
        status = h.passModel(n, dt.m, self._index.size, _COLWISE, _MINIMISE, 0.0, dt.f,
                             dt.bl[k, :n], dt.bu[k, :n], dt.bl[k, n:], dt.bu[k, n:],
                             self._start, self._index, self._values, self._integrality)
        self.passes += 1
        if status == highspy.HighsStatus.kError:
            self._start = None  # the next solve lays the model out again
            self.status = "highs passModel error"
            return False
        self._f[:] = dt.f
        self._bl[:] = dt.bl[k]
        self._bu[:] = dt.bu[k]
        if basis is not None:
            h.setBasis(basis)
        return True

    def _update(self, k: int) -> bool:
        """Bring HiGHS' model to instance k by changes only.

        False where many entries changed, or HiGHS refused a change (a NaN, say): the
        caller then passes the model whole, which reports what is wrong.
        """
        dt, h, n = self.data, self._h, self.data.n
        changed = np.flatnonzero(self._new != self._values)
        if changed.size > self.COEFF_CHANGES:
            return False
        status = []
        for e in changed.tolist():
            status.append(h.changeCoeff(int(self._index[e]), int(self._col_of[e]),
                                        float(self._new[e])))
        self._values[changed] = self._new[changed]
        f, bl, bu = dt.f, dt.bl[k], dt.bu[k]
        if f.tobytes() != self._f.tobytes():
            status.append(h.changeColsCost(n, self._cols, f))
            self._f[:] = f
        b_old, b_new = (self._bl[:n], self._bu[:n]), (bl[:n], bu[:n])
        if any(a.tobytes() != b.tobytes() for a, b in zip(b_old, b_new, strict=True)):
            status.append(h.changeColsBounds(n, self._cols, bl[:n], bu[:n]))
        b_old, b_new = (self._bl[n:], self._bu[n:]), (bl[n:], bu[n:])
        if any(a.tobytes() != b.tobytes() for a, b in zip(b_old, b_new, strict=True)):
            status.append(h.changeRowsBounds(dt.m, self._row_ids, bl[n:], bu[n:]))
        self._bl[:] = bl
        self._bu[:] = bu
        return _ERROR not in status

    def _solve_warm(self, k: int) -> bool:
        dt, h = self.data, self._h
        first = self._start is None
        if first:
            self._layout()
        np.take(dt.A2[k], self._flat, out=self._new)
        if first:
            if not self._pass(k, None):
                return False
        elif not self._update(k):
            if not self._pass(k, h.getBasis() if self._basis_valid else None):
                return False
        if not self._basis_valid:
            h.clearSolver()  # no basis: the dual simplex starts from the slack basis
        h.run()
        ms = h.getModelStatus()
        self.iterations += h.getInfo().simplex_iteration_count
        if ms != _HS.kOptimal:
            self._basis_valid = False
            self.status = h.modelStatusToString(ms)
            return False
        self.status = "Optimal"
        self._basis_valid = True
        sol = h.getSolution()
        self.x[:] = sol.col_value
        self._lam = None
        self._y[:] = sol.row_dual
        return True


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


# --- One small dense LP solved many times in a row, with exact multipliers on demand -----------

from scipy.linalg import lapack, qr  # noqa: E402  (LAPACK's LU and QR for `polish`)


class LeanDaqpEngine(DaqpEngine):
    """`DaqpEngine` for a program re-solved many times per second from one instance (k = 0).

    The same policy and check (`WarmEngine`); DAQP's full multipliers are kept in
    ``lam`` (n + m,) (DAQP's KKT: f + [I; A]ᵀ lam = 0; NaN unless the warm solve was
    optimal), so that `polish` can re-solve x and y exactly on DAQP's working set.
    """

    def __init__(self, data: LPArrays, **settings: float) -> None:
        super().__init__(data, **settings)
        self.lam = np.full(data.n + data.m, np.nan)

    def _solve_warm(self, k: int) -> bool:
        """`DaqpEngine`'s warm solve, with DAQP's full multipliers kept in ``lam``."""
        if not super()._solve_warm(k):
            self.lam.fill(np.nan)
            return False
        self.lam[:] = self._lam  # y stays on demand (`WarmEngine.y`)
        return True

    def solve_unchecked(self, k: int = 0) -> str:
        """`solve` without the check that x is a point of the LP.

        For a caller whose use of the answer holds for any x and y (a safe dual bound,
        a candidate it evaluates). DAQP's optimum is taken as it is; anything else is
        settled by the cold HiGHS.
        """
        if self._solve_warm(k):
            self.code, self.outcome = OPTIMAL, OUTCOMES[OPTIMAL]
            return self.outcome
        return self.settle(k)

    def settle(self, k: int) -> str:
        """As `WarmEngine.settle`; ``lam`` is NaN after it (HiGHS' answer has no working set)."""
        self.lam.fill(np.nan)
        return super().settle(k)


POLISH_TOL = 1e-13  # relative violation of a constraint that `polish` moves into its working set
POLISH_PIVOTS = 8  # dual simplex pivots `polish` may take before it gives up
POLISH_ZERO = 1e-12  # a multiplier (relative to the largest) below which its sign is noise
POLISH_NEAR = 1e-6  # relative slack of a constraint that may complete a degenerate working set
POLISH_RESIDUAL = 1e-12  # relative residual of the working set's solve above which W is singular


_EYES: dict[int, np.ndarray] = {}


def _eye(n: int) -> np.ndarray:
    if n not in _EYES:
        _EYES[n] = np.eye(n)
    return _EYES[n]


def polish(A: np.ndarray, bl: np.ndarray, bu: np.ndarray, f: np.ndarray, x: np.ndarray,
           lam: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The point x and row multipliers y of min fᵀx s.t. bl ≤ [x; A x] ≤ bu, exact on a working set.

    An active-set solver's answer meets its rows to its primal tolerance (DAQP: 1e-9),
    and its multipliers are as accurate. This re-solves both in floating point on
    DAQP's working set W, where ``lam`` (f + [I; A]ᵀ lam = 0) is nonzero: the upper
    side of a constraint where lam > 0, the lower where lam < 0. x is moved onto W
    and lam_W re-solved from f + M_Wᵀ lam_W = 0 (where W holds fewer than n constraints,
    a degenerate answer, it is first completed by the constraints nearest to tight,
    with multipliers 0, and else solved by least squares as it is). Where the polished x
    violates a constraint outside W by more than `POLISH_TOL` (relative), W was not quite
    the optimal working set: a dual simplex pivot brings that constraint in and the one
    whose multiplier reaches zero first out (multipliers keep their signs), up to
    `POLISH_PIVOTS` times.

    Returns:
        (x (n,), y (m,)) with y_r = −lam of row r; or None where W is empty or larger
        than n, touches an infinite side, a re-solved multiplier has the wrong sign,
        no pivot restores its signs, or the pivots run out. Neither is to be trusted
        blindly: check x against every row and bound, and use y only in a bound that
        holds for any multipliers (as P3′'s safe bound does).
    """
    m, n = A.shape
    if not np.all(np.isfinite(lam)) or not np.all(np.isfinite(x)):
        return None
    G = np.empty((n + m, n))  # the constraints' normals, [I; A]
    G[:n] = _eye(n)
    G[n:] = A
    W = np.flatnonzero(lam)
    if W.size == 0 or W.size > n:
        return None
    up = lam[W] > 0
    if W.size == n:
        return _pivots(G, bl, bu, f, x, W, up)
    # a degenerate answer: first W completed by the constraints nearest to tight (multipliers
    # 0), a vertex; where that is singular, W as it is, by least squares
    extra = _completion(G, bl, bu, x, W)
    if extra is not None:
        r = G[extra] @ x
        out = _pivots(G, bl, bu, f, x, np.concatenate((W, extra)),
                      np.concatenate((up, bu[extra] - r < r - bl[extra])))
        if out is not None:
            return out
    return _pivots(G, bl, bu, f, x, W, up)


def _completion(G: np.ndarray, bl: np.ndarray, bu: np.ndarray, x: np.ndarray,
                W: np.ndarray) -> np.ndarray | None:
    """The n − |W| constraints that make W a vertex: the nearest to tight of the independent.

    The candidates' normals projected on the null space of W's, weighted by how near to
    tight each is, and picked by QR with column pivoting (the largest remaining first).
    None where no such set is near enough to tight (`POLISH_NEAR`).
    """
    n = G.shape[1]
    d = n - W.size
    _, sv, vt = np.linalg.svd(G[W])
    if sv.size and sv[-1] <= 1e-12 * sv[0]:
        return None  # W itself is dependent
    N = vt[W.size:]  # (d, n) its null space
    r = G @ x
    slack = np.minimum(bu - r, r - bl) / (1.0 + np.abs(r))
    slack[W] = np.inf
    cand = np.flatnonzero(slack <= POLISH_NEAR)
    if cand.size < d:
        return None
    P = (G[cand] @ N.T) / (slack[cand] + 1e-14)[:, None]  # (K, d), the tightest weigh most
    _, R, order = qr(P.T, mode="economic", pivoting=True)
    if abs(R[d - 1, d - 1]) <= 1e-10 * abs(R[0, 0]):
        return None
    return cand[order[:d]]


def _pivots(G: np.ndarray, bl: np.ndarray, bu: np.ndarray, f: np.ndarray, x: np.ndarray,
            W: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """`polish` from the working set W (sides ``up``): solve on W, pivot, up to `POLISH_PIVOTS`."""
    n = G.shape[1]
    m = G.shape[0] - n
    for _ in range(POLISH_PIVOTS + 1):
        side = np.where(up, bu[W], bl[W])
        if not np.all(np.isfinite(side)):
            return None
        M = G[W]
        square = W.size == n
        if square:
            lu, piv, info = lapack.dgetrf(M)
            if info != 0:
                return None  # singular
            x, _ = lapack.dgetrs(lu, piv, side)
            lw, _ = lapack.dgetrs(lu, piv, -f, trans=1)
        else:
            x = x + np.linalg.lstsq(M, side - M @ x, rcond=None)[0]
            lw = np.linalg.lstsq(M.T, -f, rcond=None)[0]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(lw))) \
                or np.abs(M @ x - side).max() > POLISH_RESIDUAL * (1.0 + np.abs(side).max()):
            return None  # (nearly) singular: W does not fix its constraints
        one_sided = bl[W] != bu[W]  # an equality's multiplier may take either sign
        s_k = np.where(up, 1.0, -1.0)
        signed = s_k * lw  # ≥ 0 where the multiplier has its side's sign
        if np.any(one_sided & (signed < -POLISH_ZERO * (1.0 + np.abs(lw).max()))):
            return None
        signed = np.maximum(signed, 0.0)  # a degenerate multiplier: zero, not of either sign
        r = G @ x
        tol = POLISH_TOL * (1.0 + np.abs(r))
        over, under = r - bu - tol, bl - r - tol
        viol = np.maximum(over, under)
        viol[W] = -np.inf
        j = int(np.argmax(viol))
        if viol[j] <= 0:
            y = np.zeros(m)
            rows = W >= n
            y[W[rows] - n] = -lw[rows]
            return x, y
        s_j = 1.0 if over[j] > under[j] else -1.0  # the side of j that is violated
        # a_j = Σ_W v_k a_k; adding j with lam_j = s_j θ moves lam_W to lam_W − s_j θ v
        if square:
            v, _ = lapack.dgetrs(lu, piv, G[j], trans=1)
        else:
            v = np.linalg.lstsq(M.T, G[j], rcond=None)[0]
            if np.abs(M.T @ v - G[j]).max() > 1e-9 * (1.0 + np.abs(G[j]).max()):
                W, up = np.append(W, j), np.append(up, s_j > 0)  # j is independent: add it
                continue
        shrink = one_sided & (s_j * s_k * v > POLISH_ZERO)
        if not shrink.any():
            return None  # no multiplier bounds θ: the constraints cannot all hold
        ratio = np.where(shrink, signed / np.where(shrink, s_j * s_k * v, 1.0), np.inf)
        i = int(np.argmin(ratio))
        W, up = W.copy(), up.copy()
        W[i], up[i] = j, s_j > 0
    return None


class StackedDaqp:
    """C instances of one `LPArrays` program solved in one call, one DAQP model warm through them.

    The instances share f and the sense of every row; each has its own A, bl, bu. One
    block-diagonal program would be the same LP, but DAQP's dense update costs
    O(m·n²) of the whole, so the blocks are solved in turn, each from the last one's
    working set, with nothing but the solve between them. The answers are not
    checked as points here: they are for callers whose use of x and y holds for any
    x and y (a safe dual bound, a candidate to evaluate), and who solve an instance
    alone where it matters.
    """

    def __init__(self, data: LPArrays, **settings: float) -> None:
        self.data = data
        self.settings = {**DAQP_SETTINGS, **settings}
        self._model: Any = None
        self.iterations = 0

    def solve(self, A: np.ndarray, bl: np.ndarray, bu: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Solve instances A (C, m, n), bl and bu (C, n + m) in turn.

        Returns x (C, n), row multipliers y (C, m) and ok (C,): ``ok[c]`` False where
        DAQP did not report an optimum (x, y NaN there; the caller solves that instance
        alone).
        """
        dt = self.data
        n, m = dt.n, dt.m
        C = A.shape[0]
        x = np.full((C, n), np.nan)
        lam = np.full((C, n + m), np.nan)
        ok = np.zeros(C, bool)
        for c in range(C):
            self._model, xc, flag, info = daqp_warm(self._model, self.settings, dt.f, A[c],
                                                    bl[c], bu[c], dt.sense)
            if info is None:
                continue
            self.iterations += info["iterations"]
            if flag == 1:
                x[c], lam[c], ok[c] = xc, info["lam"], True
            else:
                self._model = None  # the next one cold
        return x, -lam[:, n:], ok
