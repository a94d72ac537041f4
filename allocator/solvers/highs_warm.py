"""The HiGHS engine of the warm LP layer: one persistent dual simplex, hot-started.

`HighsEngine` keeps one HiGHS over a fixed sparse pattern and re-solves it from its last
basis (for large programs), under `allocator.solvers.engine.WarmEngine`'s policy.
"""

from __future__ import annotations

from typing import Any

import highspy
import numpy as np

from . import engine as _engine  # `_engine._new_highs`: one place to make (or patch) a HiGHS
from .engine import _COLWISE, _ERROR, _HS, _MINIMISE, LPArrays, WarmEngine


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
        self._h = _engine._new_highs(options)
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
