"""P3′ (β consistent with k) solved to its global optimum by a parametric LP (FORMULATIONS.md).

P3′, over (k, α, β)::

    max Σ_i k_i
    s.t. |τ'_i + k_i J_iᵀ h_o^d + α_i J_iᵀ (0, T(β))| ≤ τ_max,i   for every arm,
         β_i = k_i / Σ_j k_j,  Σ α = 1,  α ≥ 0,  k ≥ 0,

with T(β) = Σ_i β_i c_i = −t_Δ(β) and c_i = −(r_i × f_o) [N·m]. Every c_i is ⊥ f_o, so
T ranges over the convex hull of the c_i, a set of dimension p ≤ 1 in the plane and
p ≤ 2 in space. Write μ = μ₀ + Eᵀu (μ₀ the mean of the c_i, E (p, 3) an orthonormal
basis of their affine hull, u ∈ ℝᵖ, u_i the coordinates of c_i). For a fixed u the
program is an LP in (k, α): β_i = k_i/K (K = Σk) becomes Σ_i (u_i − u) k_i = 0, and
the moment of arm i is α_i μ. Its value is V(u); P3′ = max_u V(u).

The LP here carries u as variables and the products z = u K, w_i = α_i u as extra
columns: torque rows τ'_i + k_i a_i + α_i M_i μ₀ + M_i Eᵀ w_i, Σα = 1, Σk = K,
Σ_i u_i k_i = z, Σ_i w_i = u. Over a box cell [u_lo, u_hi] the products are replaced
by their McCormick envelopes (K ∈ [0, K̄], α_i ∈ [0, 1]): an LP whose value bounds
V from above on the cell. A degenerate cell (u_lo = u_hi = u*) makes the envelopes
exact, so the same LP gives V(u*). A best-first branch and bound over boxes (1-D
intervals in the plane) with that bound proves the global optimum to an absolute
gap: upper_bound − value ≤ ``gap`` on Σk.

Every bound is a safe dual bound (`_Cells.safe_bound`): valid for any multipliers,
tight for the solver's. The LPs are one dense program per sample refilled in
place: DAQP (warm-started) bounds the cells and evaluates the points; HiGHS'
simplex (one persistent model, only changed entries passed) re-solves the cells
whose bound is within `PRECISE_BAND` of the incumbent and the reported point.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from ..errors import AllocatorError, SolverFailed
from ..sample import Sample, Samples
from ..spatial import force_part

GAP = 1e-9  # default absolute gap on Σk (dimensionless) between the bound and the value
K_CAP = 1e6  # bound on K = Σk; a value at the cap is reported as unbounded (inf)
MAX_LPS = 20000  # LPs per sample before the search stops with the gap it reached
RANK_TOL = 1e-10  # [N·m] singular value of the c_i below which their hull is flat there
MIN_WIDTH = 1e-13  # [N·m] cell width below which a cell is not split further
PRECISE_BAND = 1e-7  # a DAQP bound this close above the incumbent is re-solved by HiGHS
HIGHS_OPTIONS: dict[str, Any] = {
    "output_flag": False,
    "primal_feasibility_tolerance": 1e-10,  # [utilisation] rows of the torque limits
    "dual_feasibility_tolerance": 1e-10,
    "presolve": "off",  # a few dozen rows: presolve costs more than it saves
}


@dataclass(frozen=True)
class ConsistentResult:
    """P3′ at one instant, with its certificate of global optimality.

    Attributes:
        value: Σ k_i at the best point found (NaN if infeasible, inf if unbounded).
        k, alpha, beta: (N,) at that point; β_i = k_i / Σk (uniform where Σk = 0).
            NaN if infeasible.
        mu: (3,) T(β) = −t_Δ(β) = Σ β_i c_i [N·m], world axes.
        m: (N, 3) m_i = α_i μ [N·m], the moment arm i contributes.
        upper_bound: the largest bound over the cells not yet closed (≥ the optimum).
        gap: upper_bound − value, absolute on Σk.
        certified: gap ≤ the requested gap.
        status: ``"optimal"``, ``"infeasible"``, ``"unbounded"`` or ``"gap_not_reached"``.
        dim: p, the dimension of the parameter u (0, 1 or 2).
        n_lps: LPs solved. n_cells: cells bounded.
        solve_time: [s] wall time.
        t: time of the sample [s].
    """

    value: float
    k: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    mu: np.ndarray
    m: np.ndarray
    upper_bound: float
    gap: float
    certified: bool
    status: str
    dim: int
    n_lps: int
    n_cells: int
    solve_time: float
    t: float = 0.0

    @property
    def t_delta(self) -> np.ndarray:
        """t_Δ(β) = −μ, (3,) [N·m]."""
        return -self.mu


@dataclass(frozen=True)
class ConsistentSeries:
    """P3′ at every sample of a trajectory.

    Attributes:
        value, upper_bound, gap: (S,). k, alpha, beta: (S, N). mu: (S, 3) [N·m].
        certified: (S,) bool, gap reached. status: per sample.
        n_lps: (S,) int. solve_time: (S,) [s].
    """

    value: np.ndarray
    k: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    mu: np.ndarray
    upper_bound: np.ndarray
    gap: np.ndarray
    certified: np.ndarray
    status: tuple[str, ...]
    n_lps: np.ndarray
    solve_time: np.ndarray


def moment_hull(sample: Sample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The affine hull of the disturbance moments c_i = −(r_i × f_o).

    Returns:
        μ₀ (3,) [N·m], the mean of the c_i; E (p, 3), an orthonormal basis of their
        affine hull (p = 0 where every c_i is equal, e.g. f_o = 0 or r_i ∥ f_o);
        U (N, p), the coordinates u_i of c_i = μ₀ + Eᵀ u_i.
    """
    f = force_part(sample.wrench_object)
    c = -np.cross(sample.grasp_offsets, f)  # (N, 3) [N·m]
    if sample.d == 3:
        c[:, [0, 2]] = 0.0  # the plane's moment is the y component
    mu0 = c.mean(axis=0)
    D = c - mu0
    if sample.n_arms < 2 or not np.any(D):
        return mu0, np.zeros((0, 3)), np.zeros((sample.n_arms, 0))
    _, s, vt = np.linalg.svd(D, full_matrices=False)
    p = int(np.sum(s > RANK_TOL))
    E = vt[:p]
    return mu0, E, D @ E.T


class _Cells:
    """The LP of one sample over a cell, dense, with the entries a cell changes.

    Columns: k (N), K, α (N), w (N·p), u (p), z (p). Rows: the torque rows (scaled
    by 1/τ_max), Σα = 1, Σk = K, Σ u_i k_i = z, Σ w_i = u, then the McCormick rows of
    z = u K (K ∈ [0, K̄]) and of w_i = α_i u (α_i ∈ [0, 1]), whose coefficients and
    bounds depend on the cell [lo, hi] and on K̄ (`fill`). Every column has a finite
    box, which the safe bound (`safe_bound`) needs.
    """

    def __init__(self, sample: Sample, mu0: np.ndarray, E: np.ndarray, U: np.ndarray) -> None:
        N, p = sample.n_arms, E.shape[0]
        self.N, self.p, self.t = N, p, sample.t
        rows = [2] if sample.d == 3 else [3, 4, 5]
        self.ik = np.arange(N)
        self.iK = N
        self.ia = N + 1 + np.arange(N)
        self.iw = (2 * N + 1 + np.arange(N * p)).reshape(N, p)
        self.iu = 2 * N + 1 + N * p + np.arange(p)
        self.iz = 2 * N + 1 + N * p + p + np.arange(p)
        n = self.n = 2 * N + 1 + N * p + 2 * p
        nt = sum(J.shape[1] for J in sample.jacobians)
        m = self.m = nt + 2 + 2 * p + 4 * p + 4 * N * p
        A = self.A = np.zeros((m, n))
        self.bl, self.bu = np.full(n + m, -np.inf), np.full(n + m, np.inf)  # DAQP's [x; A x]
        self.col_lo, self.col_hi = self.bl[:n], self.bu[:n]  # views
        self.row_lo, self.row_hi = self.bl[n:], self.bu[n:]
        r = 0
        for i, (J, b, tm) in enumerate(zip(sample.jacobians, sample.tau_bias, sample.tau_max,
                                           strict=True)):
            Mm = np.zeros((J.shape[1], 3))  # utilisation per N·m of moment, (n_i, 3)
            if sample.d == 3:
                Mm[:, 1] = J[rows[0]] / tm
            else:
                Mm[:] = J[rows].T / tm[:, None]
            sl = slice(r, r + J.shape[1])
            A[sl, self.ik[i]] = J.T @ sample.wrench_object / tm  # per unit k
            A[sl, self.ia[i]] = Mm @ mu0
            A[sl, self.iw[i]] = Mm @ E.T
            self.row_lo[sl], self.row_hi[sl] = -1.0 - b / tm, 1.0 - b / tm
            r += J.shape[1]
        eq = [r, r + 1]
        A[r, self.ia] = 1.0  # Σα = 1
        self.row_lo[r] = self.row_hi[r] = 1.0
        A[r + 1, self.ik], A[r + 1, self.iK] = 1.0, -1.0  # Σk = K
        self.row_lo[r + 1] = self.row_hi[r + 1] = 0.0
        r += 2
        for q in range(p):
            A[r, self.ik], A[r, self.iz[q]] = U[:, q], -1.0  # Σ u_i k_i = z
            A[r + 1, self.iw[:, q]], A[r + 1, self.iu[q]] = 1.0, -1.0  # Σ w_i = u
            self.row_lo[r:r + 2] = self.row_hi[r:r + 2] = 0.0
            eq += [r, r + 1]
            r += 2
        self.n_eq_rows = np.array(eq)
        # McCormick rows: (row, column) of the entries −lo, −hi, −K̄, and rows whose
        # lower bound is −hi (·K̄) or upper bound is −lo (·K̄); q of each
        lo_e, hi_e, kb_e, blocks = [], [], [], []
        for q in range(p):
            z, u = self.iz[q], self.iu[q]
            # z − lo K ≥ 0;  z − hi K ≤ 0;  z − hi K − K̄ u ≥ −hi K̄;  z − lo K − K̄ u ≤ −lo K̄
            A[r:r + 4, z] = 1.0
            lo_e += [(r, self.iK, q), (r + 3, self.iK, q)]
            hi_e += [(r + 1, self.iK, q), (r + 2, self.iK, q)]
            kb_e += [(r + 2, u, q), (r + 3, u, q)]
            blocks.append((r, q, 1))
            r += 4
            for i in range(N):
                w, al = self.iw[i, q], self.ia[i]
                # w − lo α ≥ 0;  w − hi α ≤ 0;  w − hi α − u ≥ −hi;  w − lo α − u ≤ −lo
                A[r:r + 4, w] = 1.0
                A[r + 2:r + 4, u] = -1.0
                lo_e += [(r, al, q), (r + 3, al, q)]
                hi_e += [(r + 1, al, q), (r + 2, al, q)]
                blocks.append((r, q, 0))
                r += 4
        def arr(e: list[tuple[int, int, int]]) -> tuple[np.ndarray, ...]:
            a = np.array(e, int).reshape(-1, 3)
            return a[:, 0], a[:, 1], a[:, 2]

        self.lo_e, self.hi_e, self.kb_e = arr(lo_e), arr(hi_e), arr(kb_e)
        self.blocks = arr(blocks)
        self.f = np.zeros(n)
        self.f[self.ik] = -1.0  # minimise −Σk
        self.col_lo[self.ik], self.col_lo[self.iK] = 0.0, 0.0
        self.col_lo[self.ia], self.col_hi[self.ia] = 0.0, 1.0
        # flat indices of what `fill` writes
        self._A1 = A.reshape(-1)  # a view
        self._a_idx = np.concatenate([self.lo_e[0] * n + self.lo_e[1],
                                      self.hi_e[0] * n + self.hi_e[1],
                                      self.kb_e[0] * n + self.kb_e[1]])
        self._a_q = np.concatenate([self.lo_e[2], self.hi_e[2]])
        self._n_lo = self.lo_e[0].size
        qw = np.tile(np.arange(p), N)
        self._qw = qw
        self._lo_cols = np.concatenate([self.iw.reshape(-1), self.iu, self.iz])
        self._hi_cols = np.concatenate([self.ik, [self.iK], self.iw.reshape(-1), self.iu,
                                        self.iz])
        b, bq, withk = self.blocks
        self._b, self._bq = n + b, bq
        self._bscale_k = withk == 1
        self._mode = ""
        self._ones_k = np.ones(N + 1)
        self._lo_ok = self._hi_ok = np.zeros(m, bool)

    def fill(self, lo: np.ndarray, hi: np.ndarray, k_bar: float,
             point: bool | None = None) -> None:
        """Write the cell [lo, hi] and K ≤ K̄ into A and the bounds.

        At a point (lo = hi) each McCormick block reduces to its first row, an
        equality (w_i = α_i u, z = u K); the other three are made free, since
        repeated rows make the active set degenerate.
        """
        kb = float(k_bar)
        nq = self._a_q.size
        vals = np.empty(self._a_idx.size)
        vals[:self._n_lo] = -lo[self._a_q[:self._n_lo]]
        vals[self._n_lo:nq] = -hi[self._a_q[self._n_lo:]]
        vals[nq:] = -kb
        self._A1[self._a_idx] = vals
        b, bl, bu = self._b, self.bl, self.bu
        if point is None:
            point = lo.tolist() == hi.tolist()
        mode = "point" if point else "cell"
        if mode != self._mode:
            self._mode = mode
            bl[b], bl[b + 1], bu[b + 2], bl[b + 3] = 0.0, -np.inf, np.inf, -np.inf
            if mode == "point":
                bu[b], bu[b + 1], bl[b + 2], bu[b + 3] = 0.0, np.inf, -np.inf, np.inf
            else:
                bu[b], bu[b + 1] = np.inf, 0.0
                bl[b + 2], bu[b + 3] = 0.0, 0.0  # finite; the values follow
            self._lo_ok, self._hi_ok = np.isfinite(self.row_lo), np.isfinite(self.row_hi)
        if mode == "cell":
            scale = np.where(self._bscale_k, kb, 1.0)
            bl[b + 2] = -hi[self._bq] * scale
            bu[b + 3] = -lo[self._bq] * scale
        lo0, hi0 = np.minimum(0.0, lo), np.maximum(0.0, hi)
        bl[self._lo_cols] = np.concatenate([lo0[self._qw], lo, kb * lo0])
        bu[self._hi_cols] = np.concatenate([self._ones_k * kb, hi0[self._qw], hi, kb * hi0])

    def safe_bound(self, y: np.ndarray) -> float:
        """A rigorous upper bound on max Σk over the filled cell from any row multipliers y.

        For any y, Σk = −fᵀx = −(f − Aᵀy)ᵀx − yᵀ(A x); each term is bounded over the
        column boxes and the row bounds (y_r is dropped where its side of the row is
        infinite). It holds whatever the accuracy of y; a good y makes it tight.
        """
        y = np.where((y > 0) & ~self._lo_ok, 0.0, y)
        y = np.where((y < 0) & ~self._hi_ok, 0.0, y)
        g = self.f - y @ self.A
        low = np.minimum(g * self.col_lo, g * self.col_hi).sum()
        low += (np.maximum(y, 0.0) @ np.where(self._lo_ok, self.row_lo, 0.0)
                + np.minimum(y, 0.0) @ np.where(self._hi_ok, self.row_hi, 0.0))
        return -float(low)


class _Daqp:
    """DAQP on `_Cells`: the dense data updated in place, warm-started from the last active set."""

    def __init__(self, cells: _Cells) -> None:
        import daqp

        from ..fast.lp import DAQP_SETTINGS, EQUALITY

        self.daqp, self.cells, self.settings = daqp, cells, DAQP_SETTINGS
        self.sense = np.zeros(cells.n + cells.m, dtype=np.intc)
        self.sense[cells.n + cells.n_eq_rows] = EQUALITY
        self.model: Any = None

    def solve(self) -> tuple[str, np.ndarray, np.ndarray]:
        """(status, x, row multipliers); status ``"optimal"`` or ``"failed"``."""
        c = self.cells
        bu, bl = c.bu, c.bl
        if self.model is None:
            model = self.daqp.Model()
            flag, _ = model.setup(np.zeros((c.n, c.n)), c.f, c.A, bu, bl, self.sense)
            if flag < 0:
                return "failed", np.empty(0), np.empty(0)
            st = model.settings
            st.update(self.settings)
            model.settings = st
            self.model = model
        else:
            self.model.update(A=c.A, bupper=bu, blower=bl)
        x, _, flag, info = self.model.solve()
        if flag != 1:
            self.model = None
            return "failed", np.empty(0), np.empty(0)
        y = -np.asarray(info["lam"])[c.n:]  # DAQP's KKT: f + [I; A]ᵀλ = 0
        return "optimal", np.asarray(x), y


class _Highs:
    """HiGHS on `_Cells`: one persistent model, only changed entries passed, hot-started."""

    def __init__(self, cells: _Cells, options: dict[str, Any], h: Any = None) -> None:
        import highspy

        self.hs, self.cells = highspy, cells
        self.h = _new_highs(options) if h is None else h
        self.loaded = False
        self.A = cells.A.copy()
        self.rl, self.ru = cells.row_lo.copy(), cells.row_hi.copy()

    def _load(self) -> None:
        c, hs = self.cells, self.hs
        pattern = c.A != 0
        pattern[c.lo_e[0], c.lo_e[1]] = pattern[c.hi_e[0], c.hi_e[1]] = True
        pattern[c.kb_e[0], c.kb_e[1]] = True
        rows, cols = np.nonzero(pattern.T)  # CSC: by column
        start = np.searchsorted(rows, np.arange(c.n + 1)).astype(np.int32)
        inf = hs.kHighsInf
        status = self.h.passModel(
            c.n, c.m, cols.size, int(hs.MatrixFormat.kColwise), int(hs.ObjSense.kMinimize), 0.0,
            c.f, c.col_lo, c.col_hi, np.nan_to_num(c.row_lo, neginf=-inf),
            np.nan_to_num(c.row_hi, posinf=inf), start, cols.astype(np.int32),
            c.A[cols, rows], np.zeros(c.n, np.int32))
        if status == hs.HighsStatus.kError:
            raise SolverFailed("highs", "passModel error", why=f"P3′ at t = {c.t:.4f} s")
        self.A[:] = c.A
        self.rl[:], self.ru[:] = c.row_lo, c.row_hi
        self.loaded = True

    def solve(self) -> tuple[str, np.ndarray, np.ndarray]:
        """(status, x, row duals); status ``"optimal"``, ``"infeasible"`` or ``"failed"``."""
        c, h, hs = self.cells, self.h, self.hs
        if not self.loaded:
            self._load()
        else:
            for r, col in zip(*np.nonzero(self.A != c.A), strict=True):
                h.changeCoeff(int(r), int(col), float(c.A[r, col]))
            self.A[:] = c.A
            changed = np.nonzero((self.rl != c.row_lo) | (self.ru != c.row_hi))[0]
            inf = hs.kHighsInf
            for r in changed:
                h.changeRowBounds(int(r), max(float(c.row_lo[r]), -inf),
                                  min(float(c.row_hi[r]), inf))
            self.rl[:], self.ru[:] = c.row_lo, c.row_hi
            h.changeColsBounds(c.n, np.arange(c.n, dtype=np.int32), c.col_lo, c.col_hi)
        for attempt in range(2):  # a failed hot start is retried from scratch
            if attempt:
                h.clearSolver()
            h.run()
            ms = h.getModelStatus()
            if ms == hs.HighsModelStatus.kOptimal:
                sol = h.getSolution()
                return "optimal", np.array(sol.col_value), np.array(sol.row_dual)
            if ms == hs.HighsModelStatus.kInfeasible:
                return "infeasible", np.empty(0), np.empty(0)
        return "failed", np.empty(0), np.empty(0)


def _new_highs(options: dict[str, Any]) -> Any:
    """A ``highspy.Highs`` with ``options`` set (its banner silenced)."""
    import highspy

    from ..solvers.base import quiet_stdout

    with quiet_stdout():
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)  # no banner, no log on stdout
    for key, val in options.items():
        h.setOptionValue(key, val)
    return h


class _Bounder:
    """Bounds P3′ on cells: DAQP first, HiGHS where DAQP fails or where precision decides.

    DAQP's LP mode (proximal point) is fast but its multipliers are accurate to
    ~1e-9 only; its safe bound is valid but can be too loose to close a 1e-9 gap.
    `bound_cell` with ``precise=True`` (or the ``"highs"`` engine) solves by HiGHS'
    simplex, whose multipliers make the safe bound tight to ~1e-10.
    """

    def __init__(self, cells: _Cells, engine: str, options: dict[str, Any],
                 highs: Any = None) -> None:
        if engine not in ("daqp", "highs"):
            raise AllocatorError(f"P3′: engine must be 'daqp' or 'highs', got {engine!r}")
        self.cells, self.options, self._h = cells, options, highs
        self.daqp = _Daqp(cells) if engine == "daqp" else None
        self.highs: _Highs | None = None
        self.n_lps = 0
        self.n_highs = 0

    def bound_cell(self, lo: np.ndarray, hi: np.ndarray, k_bar: float,
                   precise: bool = False) -> tuple[str, float, float, np.ndarray]:
        """Solve the LP over the cell [lo, hi] (a point where lo = hi), K ≤ K̄.

        Returns:
            (status, Σk at the solution, safe upper bound, x); status ``"optimal"`` or
            ``"infeasible"`` (bound −inf). At a point the "bound" is the value itself.

        Raises:
            SolverFailed: HiGHS found neither an optimum nor infeasibility.
        """
        c = self.cells
        same = lo.tolist() == hi.tolist()
        c.fill(lo, hi, min(float(k_bar), K_CAP), same)
        point = lo.size > 0 and same  # a point: its value counts, not a bound
        if self.daqp is not None and not precise:
            self.n_lps += 1
            status, x, y = self.daqp.solve()
            if status == "optimal":
                val = float(x[c.ik].sum())
                return status, val, val if point else c.safe_bound(y), x
        if self.highs is None:
            self.highs = _Highs(c, self.options, self._h)
        self.n_lps += 1
        self.n_highs += 1
        status, x, y = self.highs.solve()
        if status == "optimal":
            val = float(x[c.ik].sum())
            return status, val, val if point else c.safe_bound(y), x
        if status == "infeasible":
            return status, -np.inf, -np.inf, x
        raise SolverFailed("highs", self.highs.h.modelStatusToString(self.highs.h.getModelStatus()),
                           why=f"P3′ cell LP at t = {c.t:.4f} s")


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
                  max_lps: int = MAX_LPS, engine: str = "daqp", highs: Any = None,
                  _precise_points: bool = False, **highs_options: Any) -> ConsistentResult:
    """P3′ at one instant, globally, by branch and bound over μ = T(β) (module docstring).

    Args:
        sample: the instant.
        gap: the absolute gap on Σk to prove: stop when upper_bound − value ≤ gap.
        mu_start: (3,) [N·m] a guess of the optimal μ (e.g. the previous sample's);
            its projection onto the hull of the c_i is the first point evaluated.
        max_lps: stop after this many LPs, reporting the gap reached.
        engine: ``"daqp"`` (dense, warm-started; HiGHS where DAQP fails or where
            precision decides) or ``"highs"`` (HiGHS' simplex only).
        highs: a ``highspy.Highs`` to reuse (its options already set), e.g. one per
            trajectory; a new one is made if None.
        **highs_options: HiGHS options over `HIGHS_OPTIONS`.

    Returns:
        The optimum and its certificate. ``status`` is ``"infeasible"`` (value NaN)
        when no (k, α, β) satisfies the limits, ``"unbounded"`` (value inf) when Σk
        reaches `K_CAP`. Every bound is a safe dual bound (`_Cells.safe_bound`), so
        the gap does not rest on the LP solver's tolerances.

    Raises:
        AllocatorError: ``gap`` not positive, or an unknown engine.
        SolverFailed: HiGHS returned neither an optimum nor a proof of infeasibility.
    """
    if not gap > 0:
        raise AllocatorError(f"P3′: gap must be positive, got {gap}")
    t0 = perf_counter()
    precise_points = _precise_points
    mu0, E, U = moment_hull(sample)
    p = E.shape[0]
    cells = _Cells(sample, mu0, E, U)
    lp = _Bounder(cells, engine, {**HIGHS_OPTIONS, **highs_options}, highs)
    root_lo = U.min(axis=0) if p else np.zeros(0)
    root_hi = U.max(axis=0) if p else np.zeros(0)
    width0 = np.maximum(root_hi - root_lo, MIN_WIDTH)
    best_val, best_x, best_u = -np.inf, np.empty(0), np.zeros(0)
    found = False

    k_cap = K_CAP

    def evaluate(u: np.ndarray) -> None:
        """V(u); with DAQP, an improving value is re-solved by HiGHS if ``precise_points``."""
        nonlocal best_val, best_x, best_u, found
        status, val, _, x = lp.bound_cell(u, u, k_cap)
        if status == "optimal" and val <= best_val:
            return
        if lp.daqp is not None and precise_points:
            status, val, _, x = lp.bound_cell(u, u, k_cap, precise=True)
        if status == "optimal" and val > best_val:
            best_val, best_x, best_u, found = val, x, u.copy(), True

    status, val0, ub0, x0 = lp.bound_cell(root_lo, root_hi, K_CAP, precise=p == 0)
    n_cells = 1
    if status == "infeasible":
        return _nan_result(sample, "infeasible", lp.n_lps, n_cells, perf_counter() - t0)
    heap: list[tuple[float, int, np.ndarray, np.ndarray]] = []
    stuck_ub = -np.inf  # bounds of cells too small to split
    pruned_ub = -np.inf  # the largest bound of a cell closed within the gap
    if p == 0:  # one point: the root LP is exact
        best_val, best_x, best_u, found = val0, x0, np.zeros(0), True
        stuck_ub = ub0
    else:
        if ub0 < K_CAP * (1 - 1e-9):  # points need no larger K̄ than the root's bound
            k_cap = ub0 * (1.0 + 1e-12) + 1e-12
        if mu_start is not None and np.all(np.isfinite(mu_start)):
            evaluate(np.clip(E @ (np.asarray(mu_start, float) - mu0), root_lo, root_hi))
        evaluate(_candidate(cells, x0, root_lo, root_hi))
        heap.append((-ub0, 0, root_lo, root_hi))
    counter = 1
    axis = np.arange(p)
    while heap and lp.n_lps < max_lps:
        neg_ub, _, lo, hi = heap[0]
        if -neg_ub - best_val <= gap:
            break
        heapq.heappop(heap)
        if -neg_ub <= best_val + gap:  # the incumbent rose since the cell was pushed
            pruned_ub = max(pruned_ub, -neg_ub)
            continue
        q = int(np.argmax((hi - lo) / width0))
        if hi[q] - lo[q] <= MIN_WIDTH:
            stuck_ub = max(stuck_ub, -neg_ub)
            continue
        mid = 0.5 * (lo[q] + hi[q])
        k_bar = -neg_ub * (1.0 + 1e-12) + 1e-12  # the parent's bound holds on the child
        for c_lo, c_hi in ((lo, np.where(axis == q, mid, hi)), (np.where(axis == q, mid, lo), hi)):
            st, _, ub, x = lp.bound_cell(c_lo, c_hi, k_bar)
            if st == "optimal" and best_val + gap < ub <= best_val + PRECISE_BAND:
                st, _, ub, x = lp.bound_cell(c_lo, c_hi, k_bar, precise=True)
            n_cells += 1
            if st != "optimal":
                continue
            ub = min(ub, -neg_ub)
            if ub <= best_val + gap:
                pruned_ub = max(pruned_ub, ub)
                continue
            evaluate(_candidate(cells, x, c_lo, c_hi))
            if ub > best_val + gap:
                heapq.heappush(heap, (-ub, counter, c_lo, c_hi))
                counter += 1
    if found and lp.daqp is not None and not precise_points:  # the reported point, by simplex
        st, val, _, x = lp.bound_cell(best_u, best_u, k_cap, precise=True)
        if st != "optimal" or max([pruned_ub, stuck_ub] + ([-heap[0][0]] if heap else [])) \
                - val > gap:
            # DAQP's incumbent was above the simplex's by more than the gap allows: redo
            # the search with every improving point solved by HiGHS
            return p3_consistent(sample, gap, mu_start, max_lps, engine, highs,
                                 _precise_points=True, **highs_options)
        best_val, best_x = val, x
    upper = max([best_val, stuck_ub, pruned_ub] + ([-heap[0][0]] if heap else []))
    dt = perf_counter() - t0
    if not found:
        # the relaxation is feasible but no point was: only an exhausted search proves that
        if not heap and stuck_ub == -np.inf:
            return _nan_result(sample, "infeasible", lp.n_lps, n_cells, dt)
        return _nan_result(sample, "gap_not_reached", lp.n_lps, n_cells, dt)
    return _result(sample, cells, best_x, best_u, mu0, E, best_val, upper, gap, lp.n_lps,
                   n_cells, dt)


def _candidate(cells: _Cells, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The point of a cell to evaluate: the u its relaxed k implies, z / K, in the cell."""
    K = float(x[cells.iK])
    if K > 1e-12:
        return np.clip(x[cells.iz] / K, lo, hi)
    return 0.5 * (lo + hi)


def _result(sample: Sample, cells: _Cells, x: np.ndarray, u: np.ndarray, mu0: np.ndarray,
            E: np.ndarray, value: float, upper: float, gap: float, n_lps: int, n_cells: int,
            dt: float) -> ConsistentResult:
    N = sample.n_arms
    k = np.maximum(x[cells.ik], 0.0)
    alpha = np.clip(x[cells.ia], 0.0, 1.0)
    alpha = alpha / alpha.sum()
    K = float(k.sum())
    beta = k / K if K > 0 else np.full(N, 1.0 / N)
    mu = mu0 + E.T @ u
    common = {"k": k, "alpha": alpha, "beta": beta, "mu": mu, "m": alpha[:, None] * mu[None],
              "dim": E.shape[0], "n_lps": n_lps, "n_cells": n_cells, "solve_time": dt,
              "t": sample.t}
    if K >= K_CAP * (1 - 1e-9):
        return ConsistentResult(value=np.inf, upper_bound=np.inf, gap=0.0, certified=True,
                                status="unbounded", **common)
    g = max(upper - value, 0.0)
    return ConsistentResult(value=value, upper_bound=max(upper, value), gap=g,
                            certified=g <= gap,
                            status="optimal" if g <= gap else "gap_not_reached", **common)


def p3_consistent_series(samples: Samples, gap: float = GAP, max_lps: int = MAX_LPS,
                         engine: str = "daqp", progress: bool = False,
                         **highs_options: Any) -> ConsistentSeries:
    """`p3_consistent` at every sample, each started from the previous optimum's μ.

    Raises:
        SolverFailed: as `p3_consistent`, naming the sample's time.
    """
    from ..progress import progress_bar

    S, N = len(samples), samples.n_arms
    runs: list[ConsistentResult] = []
    mu_prev: np.ndarray | None = None
    highs = _new_highs({**HIGHS_OPTIONS, **highs_options})
    with progress_bar(S, "P3′", enabled=progress) as tick:
        for s in range(S):
            r = p3_consistent(samples[s], gap, mu_prev, max_lps, engine, highs)
            runs.append(r)
            if np.all(np.isfinite(r.mu)):
                mu_prev = r.mu
            tick(1)
    if not runs:
        empty = np.zeros((0, N))
        return ConsistentSeries(np.zeros(0), empty, empty, empty, np.zeros((0, 3)), np.zeros(0),
                                np.zeros(0), np.zeros(0, bool), (), np.zeros(0, int),
                                np.zeros(0))
    return ConsistentSeries(
        value=np.array([r.value for r in runs]), k=np.array([r.k for r in runs]),
        alpha=np.array([r.alpha for r in runs]), beta=np.array([r.beta for r in runs]),
        mu=np.array([r.mu for r in runs]), upper_bound=np.array([r.upper_bound for r in runs]),
        gap=np.array([r.gap for r in runs]), certified=np.array([r.certified for r in runs]),
        status=tuple(r.status for r in runs), n_lps=np.array([r.n_lps for r in runs]),
        solve_time=np.array([r.solve_time for r in runs]))
