"""P3′'s branch and bound over cells of u (`_Search`), warm from sample to sample.

`p3_consistent` solves one sample: the plane's envelope where it applies, else the
cells.
"""

from __future__ import annotations

import dataclasses
import heapq
from time import perf_counter
from typing import Any

import numpy as np

from ...errors import AllocatorError, SolverFailed
from ...sample import Sample
from ...solvers.warm import LeanDaqpEngine, StackedDaqp, WarmEngine, make_engine, polish
from .cells import _above, _candidate, _carved, _Cell, _Cells, _pieces, _result
from .envelope import DEFER
from .layout import (
    CLOSE,
    ENGINES,
    GAP,
    HIGHS_OPTIONS,
    HOLD,
    JUMP,
    K_CAP,
    MAX_LPS,
    MIN_WIDTH,
    OPTIMAL_TOL,
    POINT_TOL,
    PRECISE_BAND,
    SEARCHES,
    SPLIT_AROUND,
    ConsistentResult,
    _Layout,
    _Stack,
    _stack_of,
)
from .plane import PlaneSearch, _plane_data, _plane_fields, _plane_rows, _row_arms


class _Search:
    """P3′ of one team sample after sample: the cell LP, its warm engines, the last optimum.

    Along a trajectory μ* moves continuously. A search started from a previous
    sample extrapolates the optimum from the last ones (`_predicted`) and evaluates it.
    With p = 1 it cuts the last sample's cells around it (`_carved`); with K̲ at the
    incumbent the other cells usually close at once, and the small cell's candidate
    point reaches the optimum. With p = 2 it searches from the root (in a box the slabs
    beside a small cell are long and thin where they touch the optimum, and cost more
    to split than the root's halves). Whatever does not close is searched as from the
    root. The incumbent is made exact where a bound near it decides (`_settle`).
    """

    def __init__(self, engine: str = "daqp") -> None:
        if engine not in ENGINES:
            raise AllocatorError(f"P3′: engine must be one of {', '.join(ENGINES)}, got {engine!r}")
        self.engine = engine
        self._lps: dict[tuple[tuple[int, ...], int], tuple[_Layout, WarmEngine]] = {}
        self._precise: dict[tuple[tuple[int, ...], int], WarmEngine] = {}
        self._stacked: dict[tuple[tuple[int, ...], int], StackedDaqp | None] = {}
        self.stacked: StackedDaqp | None = None  # the cells of a layout at once (DAQP only)
        self.at: np.ndarray | None = None  # the last optimum, as fractions of the root box
        self.at_prev: np.ndarray | None = None  # and the one before
        self.at_prev2: np.ndarray | None = None  # and the one before that
        self.key: tuple[tuple[int, ...], int] | None = None
        # the sample being solved (`solve` resets them)
        self.cells: _Cells
        self.best, self.best_x, self.best_u = -np.inf, np.empty(0), np.zeros(0)  # incumbent
        self.stuck = self.pruned = -np.inf  # bounds of cells too small to split / closed
        self.heap: list[tuple[float, int, _Cell]] = []
        self.closed: list[_Cell] = []  # cells closed at this sample
        self.cover: list[_Cell] | None = None  # the last sample's cells (p = 1), in order
        self.tried: set[tuple[float, ...]] = set()  # points evaluated
        self.k_cap = K_CAP  # K̄ of the points
        self.y: np.ndarray | None = None  # the multipliers of the last cell LP
        self.n_lps = self.n_cells = self.counter = 0
        self.precise_points = False  # every point by HiGHS (a second search)
        self.gap = GAP  # of the sample being solved
        self.lam: np.ndarray | None = None  # DAQP's multipliers of the last LP
        # the last cell LP: lo, hi, K̄, K̲, x and DAQP's multipliers (None by HiGHS)
        self.last_cell: tuple[Any, ...] = ()
        self.best_lam: np.ndarray | None = None  # and of the incumbent's
        self.best_exact = False  # the incumbent's value is its LP's to `POINT_TOL` (`_settle`)
        self.best_checked = False  # `_settle` tried at this incumbent
        self.exact_prev: tuple[float, np.ndarray, np.ndarray, np.ndarray | None] | None = None
        self.n_settled = 0  # incumbents made exact at this sample

    # --- the LPs ---------------------------------------------------------------------------
    def _layout(self, sample: Sample, p: int) -> _Layout:
        key = (tuple(J.shape[1] for J in sample.jacobians), p)
        if key not in self._lps:
            lay = _Layout(key[0], p)
            eng = LeanDaqpEngine(lay) if self.engine == "daqp" \
                else make_engine(lay, "highs", **HIGHS_OPTIONS)
            self._lps[key] = (lay, eng)
            self._stacked[key] = StackedDaqp(lay) if self.engine == "daqp" else None
        if key != self.key:
            self.at, self.at_prev, self.at_prev2, self.key = None, None, None, key
        self.stacked = self._stacked[key]
        return self._lps[key][0]

    def _engine(self, precise: bool) -> WarmEngine:
        assert self.key is not None
        lay, main = self._lps[self.key]
        if not precise or self.engine == "highs":
            return main
        if self.key not in self._precise:
            self._precise[self.key] = make_engine(lay, "highs", **HIGHS_OPTIONS)
        return self._precise[self.key]

    def _lp(self, lo: np.ndarray, hi: np.ndarray, k_bar: float, point: bool = False,
            precise: bool = False, k_low: float = 0.0) -> tuple[str, float, float, np.ndarray]:
        """Solve the LP over the cell [lo, hi] (u coordinates; a point where lo = hi), K ≤ K̄.

        Returns:
            (status, Σk at the solution, safe upper bound, x); status ``"optimal"`` or
            ``"infeasible"`` (value and bound −inf). At a point the "bound" is the value.
            With ``k_low`` = K̲ > 0 the bound holds for the points with K ≥ K̲ and is
            reported as at least K̲ (`_Cells.fill`).

        Raises:
            SolverFailed: the LP layer found neither an optimum nor infeasibility.
        """
        c = self.cells
        lay = c.lay
        k_bar = min(k_bar, K_CAP)
        k_low = min(k_low, k_bar) if not point else 0.0
        c.fill_own(lo, hi, k_bar, point, k_low)
        eng = self._engine(precise)
        # DAQP's answer as it is: a cell's enters only its safe bound and a candidate point;
        # a point's only the incumbent, and the reported incumbent is checked as a point of
        # its LP (`_exact_point`, else polished or re-solved by HiGHS) before it is reported
        out = eng.solve_unchecked() if isinstance(eng, LeanDaqpEngine) else eng.solve()
        self.n_lps += 1
        if out == "optimal":
            val = float(eng.x[lay.ik].sum())
            self.lam = eng.lam.copy() if isinstance(eng, LeanDaqpEngine) else None
            x = eng.x.copy()
            if point:
                self.y = None
                return out, val, val, x
            ub = max(c.bound(eng.y, lay.A[0], lay.bl[0], lay.bu[0]), k_low)
            if ub > self.best + 0.5 * self.gap and isinstance(eng, LeanDaqpEngine) \
                    and not eng.admits(eng.x):
                # the cell stays open on this answer: DAQP's LP mode may report an optimum
                # of an infeasible cell, so HiGHS settles it
                out = eng.settle(0)
                if out != "optimal":
                    self.y = self.lam = None
                    if out == "infeasible":
                        return out, -np.inf, -np.inf, np.empty(0)
                    raise SolverFailed(eng.backend, eng.status,
                                       why=f"P3′ cell LP at t = {c.t:.4f} s")
                x, self.lam = eng.x.copy(), None
                val = float(x[lay.ik].sum())
                ub = max(c.bound(eng.y, lay.A[0], lay.bl[0], lay.bu[0]), k_low)
            self.y = eng.y.copy()
            self.last_cell = (lo, hi, k_bar, k_low, x, self.lam)
            return out, val, ub, x
        self.y = self.lam = None
        if out == "infeasible":
            return out, -np.inf, -np.inf, np.empty(0)
        raise SolverFailed(eng.backend, eng.status, why=f"P3′ cell LP at t = {c.t:.4f} s")

    def _u(self, frac: np.ndarray) -> np.ndarray:
        c = self.cells
        return c.root_lo + frac * (c.root_hi - c.root_lo)

    # --- the search ------------------------------------------------------------------------
    def _evaluate(self, u: np.ndarray) -> None:
        """V(u), kept if it improves the incumbent."""
        key = tuple(u.tolist())
        if key in self.tried:
            return
        self.tried.add(key)
        status, val, _, x = self._lp(u, u, self.k_cap, point=True, precise=self.precise_points)
        if status == "optimal" and val > self.best:
            if self.best_exact:  # kept: DAQP's value may lie above V(u) (`_settle`)
                self.exact_prev = (self.best, self.best_x, self.best_u, self.best_lam)
            self.best, self.best_x, self.best_u, self.best_lam = val, x, u.copy(), self.lam
            self.best_exact = self.precise_points or self.engine == "highs"
            self.best_checked = self.best_exact

    def _exact_point(self, u: np.ndarray, x: np.ndarray) -> bool:
        """Whether x is a point of the LP at u to `POINT_TOL` (then no simplex is needed)."""
        lay = self.cells.lay
        A, bl, bu = lay.A[0], lay.bl[0], lay.bu[0]
        self.cells.fill_own(u, u, self.k_cap, True)
        r = np.concatenate([x, A @ x])
        return bool(np.all(r >= bl - POINT_TOL) and np.all(r <= bu + POINT_TOL))

    def _k_low(self, gap: float) -> float:
        """K̲ of the cells: only points above the incumbent by a quarter of the gap need a bound."""
        return self.best + 0.25 * gap if self.best > 0 else 0.0

    def _settle(self, ub: float) -> None:
        """Make the incumbent exact before a bound ``ub`` within `PRECISE_BAND` of it decides.

        DAQP's point meets its rows to ~1e-9, so its Σk may lie ~1e-9 above or below
        V(u). Below, every cell around the optimum keeps a bound above it by more than
        the gap and is split to `MIN_WIDTH` in vain; above, cells close against a
        value that is not there, and the reported point (made exact at the end) misses
        the gap. So where a cell's bound is within `PRECISE_BAND` of the incumbent and
        closes or splits on it, the incumbent is made exact once: DAQP's answer is kept
        where it meets every row to `POINT_TOL` and its own multipliers' safe bound is
        within `OPTIMAL_TOL` of its Σk (then it is V(u) to that), else the same test on
        it polished on its working set (`polish`), else the point's LP by HiGHS' simplex.
        Every bound stays valid whatever the incumbent (a cell's bound is at least its
        K̲), so nothing is bounded again; where the exact value lies below the last exact
        incumbent's, that one is the incumbent again.
        """
        if self.best_checked or not ub > self.best - PRECISE_BAND or self.cells.lay.p == 0:
            return
        self.best_checked = self.best_exact = True
        self.n_settled += 1
        u, lay = self.best_u, self.cells.lay
        exact: tuple[float, np.ndarray] | None = None
        lam = self.best_lam
        if lam is not None:
            A, bl, bu = lay.A[0], lay.bl[0], lay.bu[0]
            if self._exact_point(u, self.best_x) and self.cells.bound(  # (fills the point's LP)
                    -lam[lay.n:], A, bl, bu) - self.best <= OPTIMAL_TOL:
                exact = self.best, self.best_x  # a point, and V(u) by its own multipliers
            else:  # polished on DAQP's working set
                sol = polish(A, bl, bu, lay.f, self.best_x, lam)
                if sol is not None and self._exact_point(u, sol[0]):
                    val = float(sol[0][lay.ik].sum())
                    if self.cells.bound(sol[1], A, bl, bu) - val <= OPTIMAL_TOL:
                        exact = val, sol[0]
        if exact is None:
            st, val, _, x = self._lp(u, u, self.k_cap, point=True, precise=True)
            if st == "optimal":
                exact = val, x
        prev = self.exact_prev
        if exact is not None and (prev is None or exact[0] >= prev[0]):
            self.best, self.best_x = exact
        elif prev is not None:  # the last exact incumbent is better
            self.best, self.best_x, self.best_u, self.best_lam = prev
        else:  # the simplex finds no point there: the reported point's check settles it
            self.best_exact = False

    def _open(self, cell: _Cell, parent_ub: float, gap: float) -> None:
        """Bound a cell by its LP (K̄ from ``parent_ub``); push it unless it closes."""
        lo, hi = self._u(cell.lo), self._u(cell.hi)
        k_bar, k_low = _above(parent_ub), self._k_low(gap)
        if cell.y is not None:  # the multipliers of its last LP, at an earlier sample
            lay = self.cells.lay
            self.cells.fill(lo, hi, min(k_bar, K_CAP), False, lay.A[0], lay.bl[0], lay.bu[0],
                            min(k_low, k_bar))
            ub = max(self.cells.bound(cell.y, lay.A[0], lay.bl[0], lay.bu[0]), k_low)
            if ub <= self.best + CLOSE * gap:
                self._settle(ub)
            if ub <= self.best + CLOSE * gap:  # still valid (any multipliers are): closed
                self.pruned = max(self.pruned, ub)
                cell.empty = ub <= k_low
                self.closed.append(cell)
                return
        st, _, ub, x = self._lp(lo, hi, k_bar, k_low=k_low)
        cell.y = self.y
        self.n_cells += 1
        if st != "optimal":
            cell.empty = True  # no point in the cell
            self.closed.append(cell)
            return
        ub = min(ub, parent_ub)
        if ub > self.best + CLOSE * gap:
            before = self.best
            self._evaluate(_candidate(self.cells, x, lo, hi))
            if self.best > before + CLOSE * gap and ub > self.best + CLOSE * gap:
                # a better incumbent raises K̲: the same cell once more, tighter
                st, _, ub2, _ = self._lp(lo, hi, _above(ub), precise=self.precise_points,
                                         k_low=self._k_low(gap))
                if st == "optimal" and ub2 < ub:
                    ub, cell.y = ub2, self.y
                elif st != "optimal":
                    ub = -np.inf
        if ub <= self.best + PRECISE_BAND:
            self._settle(ub)
        if self.best + CLOSE * gap < ub <= self.best + PRECISE_BAND:
            ub = min(ub, self._precise_bound(cell))
        if ub > self.best + CLOSE * gap:
            heapq.heappush(self.heap, (-ub, self.counter, cell))
            self.counter += 1
        else:
            self.pruned = max(self.pruned, ub)
            cell.empty = ub <= self._k_low(gap)
            self.closed.append(cell)

    def _precise_bound(self, cell: _Cell) -> float:
        """The last cell LP's bound with exact multipliers: DAQP's polished, else HiGHS'.

        DAQP's multipliers are accurate to ~1e-9, so a bound within `PRECISE_BAND` of the
        incumbent may be above it by their error only. The cell LP is filled again and
        DAQP's answer polished on its working set (`polish`); where that fails, HiGHS'
        simplex solves it. Either bound is safe (`_Cells.bound`); ``cell.y`` takes the
        multipliers of the smaller.
        """
        lo, hi, k_bar, k_low, x, lam = self.last_cell
        c, lay = self.cells, self.cells.lay
        if lam is not None:
            c.fill_own(lo, hi, k_bar, False, k_low)
            A, bl, bu = lay.A[0], lay.bl[0], lay.bu[0]
            sol = polish(A, bl, bu, lay.f, x, lam)
            if sol is not None:
                ub = max(c.bound(sol[1], A, bl, bu), k_low)
                cell.y = sol[1]
                return ub
        st, _, ub, _ = self._lp(lo, hi, k_bar, precise=True, k_low=k_low)
        if st != "optimal":
            return -np.inf
        cell.y = self.y
        return ub

    def _open_many(self, cells: list[_Cell], parent_ub: float, gap: float) -> None:
        """`_open` of many cells at once: filled and bounded as stacked arrays.

        Every cell is filled at once (`_Cells.fill_many`). A cell with the multipliers
        of its LP at an earlier sample is bounded by them first (any multipliers give a
        valid bound, so stale ones can only fail to close it); the cells left open are
        solved in one call (`StackedDaqp`, one DAQP model warm through them) and bounded
        by their new multipliers (`_Cells.bounds`). A cell whose bound is then within
        the gap (`CLOSE`) of the incumbent closes; every other goes through `_open`.
        """
        if not cells:
            return
        if self.stacked is None or self.precise_points or len(cells) == 1:
            for cell in cells:
                self._open(cell, parent_ub, gap)
            return
        c = self.cells
        k_bar = min(_above(parent_ub), K_CAP)
        k_low = min(self._k_low(gap), k_bar)
        width = c.root_hi - c.root_lo
        lo = c.root_lo + np.array([cl.lo for cl in cells]) * width
        hi = c.root_lo + np.array([cl.hi for cl in cells]) * width
        A, bl, bu = c.fill_many(lo, hi, k_bar, k_low)
        ub = np.full(len(cells), np.inf)
        old = [j for j, cl in enumerate(cells) if cl.y is not None]
        if old:
            Y = np.array([cells[j].y for j in old])
            ub[old] = c.bounds(Y, A[old], bl[old], bu[old])
        thr = self.best + CLOSE * gap
        todo = np.flatnonzero(np.maximum(ub, k_low) > thr)
        if todo.size:
            _, Y, ok = self.stacked.solve(A[todo], bl[todo], bu[todo])
            self.n_lps += todo.size
            self.n_cells += todo.size
            new = c.bounds(Y, A[todo], bl[todo], bu[todo])
            for j, yj, bj, okj in zip(todo.tolist(), Y, new.tolist(), ok.tolist(), strict=True):
                if okj and bj < ub[j]:
                    ub[j] = bj
                    cells[j].y = yj
        ub = np.minimum(np.maximum(ub, k_low), parent_ub)
        near = ub[(ub <= thr) & (ub > self.best - PRECISE_BAND)]
        if near.size:
            self._settle(float(near.max()))
            thr = self.best + CLOSE * gap
        for j, cell in enumerate(cells):
            if ub[j] <= thr:  # closed
                self.pruned = max(self.pruned, float(ub[j]))
                cell.empty = bool(ub[j] <= k_low)
                self.closed.append(cell)
            else:
                cell.y = None  # its bound at this sample is known: solve it alone
                self._open(cell, parent_ub, gap)

    def _cold_start(self, mu_start: np.ndarray | None, mu0: np.ndarray, E: np.ndarray,
                    gap: float, first: np.ndarray | None = None) -> str:
        """Bound the root with K ≤ `K_CAP`; its first points. Returns the root's status.

        ``first`` (fractions of the root box, e.g. the extrapolated optimum) is evaluated
        before ``mu_start``'s projection and the root's candidate.
        """
        c, p = self.cells, self.cells.lay.p
        st, val0, ub0, x0 = self._lp(c.root_lo, c.root_hi, K_CAP, precise=p == 0)
        self.n_cells += 1
        if st != "optimal":
            return st
        if p == 0:  # one point: the root LP is exact
            self.best, self.best_x, self.best_u = val0, x0, np.zeros(0)
            self.stuck = ub0
            return st
        if ub0 < K_CAP * (1 - 1e-9):  # points need no larger K̄ than the root's bound
            self.k_cap = _above(ub0)
        if first is not None:
            self._evaluate(self._u(first))
        if mu_start is not None and np.all(np.isfinite(mu_start)):
            self._evaluate(np.clip(E @ (np.asarray(mu_start, float) - mu0), c.root_lo,
                                   c.root_hi))
        self._evaluate(_candidate(c, x0, c.root_lo, c.root_hi))
        heapq.heappush(self.heap, (-ub0, self.counter, _Cell(np.zeros(p), np.ones(p))))
        self.counter += 1
        return st

    def _predicted(self) -> tuple[np.ndarray, np.ndarray]:
        """The optimum extrapolated from the last three samples, and the half-width around it.

        Both as fractions of the root box: second order from three, first from two, none
        across a jump of the optimum (another local maximum took over).
        """
        assert self.at is not None
        p = self.cells.lay.p
        step = np.zeros(p) if self.at_prev is None else self.at - self.at_prev
        if self.at_prev2 is not None and self.at_prev is not None:
            before = self.at_prev - self.at_prev2
            if np.max(np.abs(step)) > JUMP * np.max(np.abs(before)) + 1e-4:
                step = np.zeros(p)  # the optimum jumped
            else:  # the second difference too
                step = step + (step - before)
        return np.clip(self.at + step, 0.0, 1.0), np.clip(2.0 * np.abs(step), 1e-6, 0.05)

    def _warm_start(self, k_bar: float, gap: float) -> None:
        """The last sample's cells (p = 1), cut around the optimum extrapolated from the last."""
        at, half = self._predicted()
        self.k_cap = k_bar
        self._evaluate(self._u(at))
        pieces = _carved(self.cover, at, half) if self.cover \
            else _pieces(np.zeros(1), np.ones(1), at, half)[0]
        self._open(pieces[0], k_bar, gap)  # the middle one first: its candidate lifts the incumbent
        self._open_many(pieces[1:], k_bar, gap)
        if self.heap:
            self.k_cap = min(self.k_cap, _above(max(-self.heap[0][0], self.best, self.pruned)))

    def _split(self, cell: _Cell, ub: float, gap: float) -> None:
        """Split a cell along its longest side: around the incumbent if inside, else in halves."""
        q = int(np.argmax(cell.hi - cell.lo))
        w = cell.hi[q] - cell.lo[q]
        width = self.cells.root_hi - self.cells.root_lo
        at = (self.best_u - self.cells.root_lo) / np.where(width > 0, width, 1.0) \
            if self.best_u.size else None
        if cell.cut is not None and cell.lo[0] < cell.cut < cell.hi[0]:  # a merge, undone
            pieces = [_Cell(cell.lo, np.array([cell.cut]), hold=HOLD),
                      _Cell(np.array([cell.cut]), cell.hi, hold=HOLD)]
        elif at is not None and at.size == 1 and cell.lo[0] < at[0] < cell.hi[0]:
            half = np.where(np.arange(at.size) == q, SPLIT_AROUND * w, np.inf)
            half[q] = max(half[q], MIN_WIDTH / max(width[q], MIN_WIDTH))
            pieces, _ = _pieces(cell.lo, cell.hi, at, half)
        else:
            mid = 0.5 * (cell.lo[q] + cell.hi[q])
            axis = np.arange(cell.lo.size) == q
            pieces = [_Cell(cell.lo, np.where(axis, mid, cell.hi)),
                      _Cell(np.where(axis, mid, cell.lo), cell.hi)]
        for piece in pieces:
            self._open(piece, ub, gap)

    def solve(self, sample: Sample, gap: float = GAP, max_lps: int = MAX_LPS,
              mu_start: np.ndarray | None = None, stacked: _Stack | None = None,
              s: int = 0) -> ConsistentResult:
        """P3′ at one sample (`p3_consistent`), warm from the last sample solved here.

        ``stacked``: the sample's numbers as row ``s`` of a `stack` (else computed here).
        """
        if not gap > 0:
            raise AllocatorError(f"P3′: gap must be positive, got {gap}")
        t0 = perf_counter()
        if stacked is None:
            stacked, s = _stack_of(sample), 0
        p = int(stacked.p[s])
        mu0, E = stacked.mu0[s], stacked.E[s, :p]
        lay = self._layout(sample, p)
        c = self.cells = _Cells(lay, stacked=stacked, s=s)
        self.n_lps = self.n_cells = self.counter = 0
        self.best, self.best_x, self.best_u = -np.inf, np.empty(0), np.zeros(0)
        self.best_lam, self.gap = None, gap
        self.best_exact = self.best_checked = False
        self.n_settled, self.exact_prev = 0, None
        self.stuck = self.pruned = -np.inf
        self.heap, self.tried, self.closed, self.k_cap = [], set(), [], K_CAP
        k_bar = c.k_bar() if p else np.inf
        if self.at is not None and p == 1 and k_bar < K_CAP * (1 - 1e-9):
            self._warm_start(k_bar, gap)
        elif self._cold_start(mu_start, mu0, E, gap, self._predicted()[0]
                              if self.at is not None and p else None) == "infeasible":
            return self._done(sample, "infeasible", t0)
        width = c.root_hi - c.root_lo
        while self.heap and self.n_lps < max_lps:
            neg_ub, _, cell = self.heap[0]
            ub = -neg_ub
            if ub <= self.best + PRECISE_BAND:
                self._settle(ub)
            if ub - self.best <= CLOSE * gap:
                break
            heapq.heappop(self.heap)
            if ub <= self.best + CLOSE * gap:  # the incumbent rose since the cell was pushed
                self.pruned = max(self.pruned, ub)
                self.closed.append(cell)
                continue
            q = int(np.argmax(cell.hi - cell.lo))
            if (cell.hi[q] - cell.lo[q]) * width[q] <= MIN_WIDTH:
                self.stuck = max(self.stuck, ub)
                self.closed.append(cell)
                continue
            self._split(cell, ub, gap)
        if self.best == -np.inf:
            # the relaxation is feasible but no point was: only an exhausted search proves that
            exhausted = not self.heap and self.stuck == -np.inf
            return self._done(sample, "infeasible" if exhausted else "gap_not_reached", t0)
        if self.engine == "daqp" and p and not self.precise_points:
            self._settle(np.inf)  # the reported point exact (a no-op if it is already)
            rest = max(self.stuck, -self.heap[0][0] if self.heap else -np.inf)
            if not self.best_exact or (self.pruned - self.best > gap and rest - self.best <= gap):
                # no exact point at the incumbent's u, or cells closed against a DAQP value
                # above the exact one by more than the gap allows (and nothing else keeps
                # the gap open): search again with every point solved by HiGHS
                self.precise_points, first = True, (self.n_lps, self.n_cells)
                try:
                    r = self.solve(sample, gap, max_lps, mu_start, stacked, s)
                finally:
                    self.precise_points = False
                return dataclasses.replace(r, n_lps=r.n_lps + first[0],
                                           n_cells=r.n_cells + first[1])
        open_ub = -self.heap[0][0] if self.heap else -np.inf
        upper = max(self.best, self.stuck, self.pruned, open_ub)
        self.at_prev2 = self.at_prev
        self.at_prev = self.at
        self.at = (self.best_u - c.root_lo) / np.where(width > 0, width, 1.0)
        self.cover = sorted(self.closed + [h[2] for h in self.heap],
                            key=lambda cl: float(cl.lo[0])) if p == 1 else None
        return _result(sample, c, self.best_x, self.best_u, mu0, E, self.best, upper, gap,
                       self.n_lps, self.n_cells, perf_counter() - t0)

    def _done(self, sample: Sample, status: str, t0: float) -> ConsistentResult:
        self.at = self.at_prev = self.at_prev2 = self.cover = None
        return _nan_result(sample, status, self.n_lps, self.n_cells, perf_counter() - t0)


def _nan_result(sample: Sample, status: str, n_lps: int, n_cells: int, dt: float,
                value: float = np.nan) -> ConsistentResult:
    N = sample.n_arms
    nan = np.full(N, np.nan)
    return ConsistentResult(value=value, k=nan, alpha=nan.copy(), beta=nan.copy(),
                            mu=np.full(3, np.nan), m=np.full((N, 3), np.nan),
                            upper_bound=value, gap=0.0 if status == "infeasible" else np.nan,
                            certified=status == "infeasible", status=status, dim=-1,
                            n_lps=n_lps, n_cells=n_cells, solve_time=dt, t=sample.t)


def p3_consistent(sample: Sample, gap: float = GAP, mu_start: np.ndarray | None = None,
                  max_lps: int = MAX_LPS, engine: str = "daqp",
                  search: str = "auto") -> ConsistentResult:
    """P3′ at one instant, globally: in the plane by its exact envelope, else by branch and bound.

    Args:
        sample: the instant.
        gap: the absolute gap on Σk to prove: stop when upper_bound − value ≤ gap.
        mu_start: (3,) [N·m] a guess of the optimal μ (e.g. the previous sample's);
            its projection onto the hull of the c_i is the branch and bound's first point
            evaluated (the plane's envelope needs none).
        max_lps: stop after this many LPs, reporting the gap reached.
        engine: ``"daqp"`` (dense, warm-started; HiGHS where the LP layer's check
            fails or where precision decides) or ``"highs"`` (HiGHS' simplex only).
        search: ``"auto"``: in the plane (p = 1, K bounded, engine ``"daqp"``) by the
            exact envelope of V (`plane`), else by the branch and bound;
            ``"cells"``: the branch and bound always.

    Returns:
        The optimum and its certificate. ``status`` is ``"infeasible"`` (value NaN)
        when no (k, α, β) satisfies the limits, ``"unbounded"`` (value inf) when Σk
        reaches `K_CAP`, ``"gap_not_reached"`` (``certified`` False) when the search
        stops at ``max_lps`` short of its gap. Every bound is a safe dual bound
        (`_Cells.bound`), so the gap does not rest on the LP solver's tolerances.

    Raises:
        AllocatorError: ``gap`` not positive, an unknown engine or search.
        SolverFailed: the LP layer returned neither an optimum nor infeasibility.
    """
    if search not in SEARCHES:
        raise AllocatorError(f"P3′: search must be one of {', '.join(SEARCHES)}, got {search!r}")
    cells = _Search(engine)
    if not gap > 0:
        raise AllocatorError(f"P3′: gap must be positive, got {gap}")
    st = _stack_of(sample)
    if _plane_rows(st, engine, search)[0]:
        t0 = perf_counter()
        out = PlaneSearch(_row_arms(sample), sample.n_arms).solve(
            _plane_data(st, np.array([0])), gap, max_lps)
        if out.stage[0] != DEFER:
            f = {key: v[0].item() if v.ndim == 1 else v[0]
                 for key, v in _plane_fields(out, np.array([0]), sample.n_arms, gap).items()}
            return ConsistentResult(**f, m=f["alpha"][:, None] * f["mu"][None],
                                    dim=1 if f["status"] != "infeasible" else -1,
                                    solve_time=perf_counter() - t0, t=sample.t)
    return cells.solve(sample, gap, max_lps, mu_start, st, 0)
