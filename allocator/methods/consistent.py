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
from ..solvers.warm import LPArrays, WarmEngine, make_engine
from ..spatial import force_part

GAP = 1e-9  # default absolute gap on Σk (dimensionless) between the bound and the value
K_CAP = 1e6  # bound on K = Σk; a value at the cap is reported as unbounded (inf)
MAX_LPS = 20000  # LPs per sample before the search stops with the gap it reached
RANK_TOL = 1e-10  # [N·m] singular value of the c_i below which their hull is flat there
MIN_WIDTH = 1e-13  # [N·m] cell width below which a cell is not split further
PRECISE_BAND = 1e-7  # a DAQP bound this close above the incumbent is re-solved by HiGHS
ENGINES = ("daqp", "highs")  # the LP layer's engines a search can run on
HIGHS_OPTIONS: dict[str, Any] = {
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
        n_lps, n_cells: (S,) int. solve_time: (S,) [s].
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
    n_cells: np.ndarray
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
    if p == 1:  # one orientation of the line, so that its fractions carry from sample to sample
        E = E * np.sign(E[0, np.argmax(np.abs(E[0]))])
    return mu0, E, D @ E.T


class _Layout(LPArrays):
    """The cell LP's index structure, fixed for a team and p; numbers filled per sample.

    Columns: k (N), K, α (N), w (N·p), u (p), z (p). Rows: the torque rows (scaled
    by 1/τ_max), Σα = 1, Σk = K, Σ u_i k_i = z, Σ w_i = u, then the McCormick rows of
    z = u K (K ∈ [0, K̄]) and of w_i = α_i u (α_i ∈ [0, 1]), four per product, whose
    coefficients and bounds depend on the cell [lo, hi] and on K̄ (`_Cells.fill`).
    Every column has a finite box, which the safe bound (`_Cells.bounds`) needs.
    One instance (``size`` 1) is what the warm engines solve.
    """

    def __init__(self, joints: tuple[int, ...], p: int) -> None:
        N = len(joints)
        n = 2 * N + 1 + N * p + 2 * p
        nt = sum(joints)
        m = nt + 2 + 2 * p + 4 * p + 4 * N * p
        super().__init__(n, m, maximise=True, name="P3′ cell")
        self.N, self.p, self.nt = N, p, nt
        self.ik = np.arange(N)
        self.iK = N
        self.ia = N + 1 + np.arange(N)
        self.iw = (2 * N + 1 + np.arange(N * p)).reshape(N, p)
        self.iu = 2 * N + 1 + N * p + np.arange(p)
        self.iz = 2 * N + 1 + N * p + p + np.arange(p)
        self.torque_rows = np.repeat(np.arange(N), joints)  # arm of each torque row
        self.f[self.ik] = -1.0  # minimise −Σk
        A = np.zeros((m, n))  # the entries that are the same for every sample
        r = nt
        A[r, self.ia] = 1.0  # Σα = 1
        A[r + 1, self.ik], A[r + 1, self.iK] = 1.0, -1.0  # Σk = K
        self.equalities(slice(r, r + 2 + 2 * p))
        self.r_sum = r + 2 + 2 * np.arange(p)  # rows Σ u_i k_i = z (k entries per sample)
        r += 2
        for q in range(p):
            A[r, self.iz[q]] = -1.0
            A[r + 1, self.iw[:, q]], A[r + 1, self.iu[q]] = 1.0, -1.0  # Σ w_i = u
            r += 2
        # McCormick rows: (row, column, q) of the entries −lo, −hi, −K̄; blocks (row, q, of z)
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
        self.A0 = A

        def arr(e: list[tuple[int, int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            a = np.array(e, int).reshape(-1, 3)
            return a[:, 0] * n + a[:, 1], a[:, 1], a[:, 2]

        self.lo_pos, _, self.lo_q = arr(lo_e)
        self.hi_pos, _, self.hi_q = arr(hi_e)
        self.kb_pos, _, _ = arr(kb_e)
        b = np.array(blocks, int).reshape(-1, 3)
        self.b = n + b[:, 0]  # positions of each block's first row in [x; A x]
        self.bq, self.b_of_z = b[:, 1], b[:, 2] == 1
        self.qw = np.tile(np.arange(p), N)  # q of each w column, in iw.reshape(-1) order
        pattern = A != 0
        pattern.reshape(-1)[np.concatenate([self.lo_pos, self.hi_pos, self.kb_pos])] = True
        arm, rows = self.torque_rows, np.arange(nt)
        pattern[rows, self.ik[arm]] = pattern[rows, self.ia[arm]] = True
        pattern[rows[:, None], self.iw[arm]] = True
        pattern[self.r_sum[:, None], self.ik[None]] = True
        self._pattern = pattern
        # the bounds of [x; A x] at a cell and at a point, before the per-cell numbers
        bl, bu = np.full(n + m, -np.inf), np.full(n + m, np.inf)
        bl[self.ik], bl[self.iK], bl[self.ia], bu[self.ia] = 0.0, 0.0, 0.0, 1.0
        bl[n + nt:n + nt + 2 + 2 * p] = bu[n + nt:n + nt + 2 + 2 * p] = 0.0
        bl[n + nt] = bu[n + nt] = 1.0  # Σα = 1
        cell_l, cell_u = bl.copy(), bu.copy()
        bb = self.b
        cell_l[bb] = 0.0  # z − lo K ≥ 0 (and w)
        cell_u[bb + 1] = 0.0  # z − hi K ≤ 0
        point_l, point_u = bl.copy(), bu.copy()  # the first row an equality, the rest free
        point_l[bb] = point_u[bb] = 0.0
        self.templates = {False: (cell_l, cell_u), True: (point_l, point_u)}

    @property
    def pattern(self) -> np.ndarray:
        """Every entry a cell or a sample can make nonzero (for HiGHS)."""
        return self._pattern


class _Cells:
    """One sample's cell LPs: `_Layout`'s numbers at that sample, filled for many cells at once."""

    def __init__(self, lay: _Layout, sample: Sample, mu0: np.ndarray, E: np.ndarray,
                 U: np.ndarray) -> None:
        self.lay, self.t = lay, sample.t
        p, nt = lay.p, lay.nt
        A = lay.A0.copy()
        J = np.concatenate([Ji.T for Ji in sample.jacobians])  # (nt, d) stacked Jᵢᵀ
        tm = np.concatenate(sample.tau_max)
        b = np.concatenate(sample.tau_bias)
        Js = J / tm[:, None]  # utilisation per unit wrench
        if sample.d == 3:
            Mm = np.zeros((nt, 3))
            Mm[:, 1] = Js[:, 2]  # the plane's moment is the y component
        else:
            Mm = Js[:, 3:]
        arm = lay.torque_rows
        rows = np.arange(nt)
        A[rows, lay.ik[arm]] = Js @ sample.wrench_object  # per unit k
        A[rows, lay.ia[arm]] = Mm @ mu0
        if p:
            A[rows[:, None], lay.iw[arm]] = Mm @ E.T
            A[lay.r_sum[:, None], lay.ik[None]] = U.T  # Σ u_i k_i = z
        self.A = A
        self.row_lo, self.row_hi = -1.0 - b / tm, 1.0 - b / tm
        self.root_lo = U.min(axis=0) if p else np.zeros(0)
        self.root_hi = U.max(axis=0) if p else np.zeros(0)

    def fill(self, lo: np.ndarray, hi: np.ndarray, k_bar: np.ndarray, point: bool,
             A: np.ndarray, bl: np.ndarray, bu: np.ndarray) -> None:
        """Write L cells [lo, hi] ((L, p) each) with K ≤ K̄ ((L,)) into A (L, m, n), bl, bu.

        At a point (lo = hi) each McCormick block reduces to its first row, an equality
        (w_i = α_i u, z = u K); the other three are free, since repeated rows make the
        active set degenerate.
        """
        lay = self.lay
        n, nt = lay.n, lay.nt
        L = lo.shape[0]
        A2 = A.reshape(L, -1)
        A2[:] = self.A.reshape(-1)
        A2[:, lay.lo_pos] = -lo[:, lay.lo_q]
        A2[:, lay.hi_pos] = -hi[:, lay.hi_q]
        A2[:, lay.kb_pos] = -k_bar[:, None]
        tl, tu = lay.templates[point]
        bl[:] = tl
        bu[:] = tu
        bl[:, n:n + nt], bu[:, n:n + nt] = self.row_lo, self.row_hi
        if not point:
            scale = np.where(lay.b_of_z[None], k_bar[:, None], 1.0)
            bl[:, lay.b + 2] = -hi[:, lay.bq] * scale
            bu[:, lay.b + 3] = -lo[:, lay.bq] * scale
        lo0, hi0 = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        iw = lay.iw.reshape(-1)
        bl[:, iw], bu[:, iw] = lo0[:, lay.qw], hi0[:, lay.qw]
        bl[:, lay.iu], bu[:, lay.iu] = lo, hi
        bl[:, lay.iz], bu[:, lay.iz] = k_bar[:, None] * lo0, k_bar[:, None] * hi0
        bu[:, lay.ik] = k_bar[:, None]
        bu[:, lay.iK] = k_bar

    def bounds(self, Y: np.ndarray, A: np.ndarray, bl: np.ndarray, bu: np.ndarray) -> np.ndarray:
        """Rigorous upper bounds on max Σk over L filled cells from any row multipliers Y (L, m).

        For any y, Σk = −fᵀx = −(f − Aᵀy)ᵀx − yᵀ(A x); each term is bounded over the
        column boxes and the row bounds (y_r is dropped where its side of the row is
        infinite). It holds whatever the accuracy of y; a good y makes it tight.
        """
        n = self.lay.n
        rl, ru = bl[:, n:], bu[:, n:]
        lo_ok, hi_ok = np.isfinite(rl), np.isfinite(ru)
        Y = np.where(((Y > 0) & ~lo_ok) | ((Y < 0) & ~hi_ok) | np.isnan(Y), 0.0, Y)
        G = self.lay.f - np.einsum("lm,lmn->ln", Y, A)
        low = np.minimum(G * bl[:, :n], G * bu[:, :n]).sum(axis=1)
        low += (np.maximum(Y, 0.0) * np.where(lo_ok, rl, 0.0)).sum(axis=1)
        low += (np.minimum(Y, 0.0) * np.where(hi_ok, ru, 0.0)).sum(axis=1)
        return -low

    def k_bar(self) -> float:
        """A bound on K = Σk from each torque row alone (K̄ of the first cells; inf if none).

        Row j of arm i, b_j + k_i a_j + t_j ≤ 1 and ≥ −1, where the moment term t_j lies
        between its values at α_i = 0 and at α_i = 1 with u at a corner of the hull's box,
        bounds k_i by itself; the least such bound of each arm, summed, bounds K.
        """
        lay = self.lay
        nt, arm = lay.nt, lay.torque_rows
        a = self.A[np.arange(nt), lay.ik[arm]]
        corners = np.array(np.meshgrid(*zip(self.root_lo, self.root_hi, strict=True),
                                       indexing="ij")).reshape(lay.p, -1)
        t = self.A[np.arange(nt), lay.ia[arm]][:, None]
        if lay.p:
            Wt = self.A[np.arange(nt)[:, None], lay.iw[arm]]  # (nt, p)
            t = t + Wt @ corners
        t_lo, t_hi = np.minimum(t.min(axis=1), 0.0), np.maximum(t.max(axis=1), 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(a > 1e-12, (self.row_hi - t_lo) / a,
                           np.where(a < -1e-12, (self.row_lo - t_hi) / a, np.inf))
        per_arm = np.full(lay.N, np.inf)
        np.minimum.at(per_arm, arm, cap)
        return float(np.maximum(per_arm, 0.0).sum())


@dataclass(eq=False)
class _Node:
    """A cell of the search, as fractions of the root box, with the multipliers of its last LP.

    ``y`` (m,) makes a valid bound of the cell at any later sample (`_Cells.bounds`);
    None where the cell's last LP was infeasible. ``children`` are its two halves once split.
    """

    lo: np.ndarray
    hi: np.ndarray
    y: np.ndarray | None = None
    children: list[_Node] | None = None


def _preorder(root: _Node) -> list[_Node]:
    out, stack = [], [root]
    while stack:
        node = stack.pop()
        out.append(node)
        if node.children:
            stack.extend(reversed(node.children))
    return out


def _trimmed(root: _Node, at: np.ndarray) -> _Node:
    """The tree kept for the next sample: the path to the cell holding ``at`` and its siblings.

    The cells off the path become leaves (their multipliers kept), so the tree stays
    as deep as the search went, not as wide as the trajectory has wandered.
    """
    node = root
    while node.children:
        inside = [ch for ch in node.children if np.all(ch.lo <= at) and np.all(at <= ch.hi)]
        nxt = inside[0] if inside else node.children[0]
        for ch in node.children:
            if ch is not nxt:
                ch.children = None
        node = nxt
    return root


def _above(bound: float) -> float:
    """A K̄ a little above a bound of K, so that rounding never cuts a point off."""
    return bound * (1.0 + 1e-12) + 1e-12


class _Search:
    """P3′ of one team sample after sample: the cell LP, its warm engines and the last tree.

    Along a trajectory μ* and the cells near it move continuously. With p = 1 the
    search tree of the previous sample (in fractions of the root interval) is kept:
    every node is first bounded at the new sample with the multipliers of its last LP,
    all nodes at once (`_Cells.bounds`, valid for any multipliers), the previous
    optimum is evaluated, and only the nodes those bounds cannot close are solved
    again; a node whose old multipliers close it drops its subtree.
    """

    def __init__(self, engine: str = "daqp") -> None:
        if engine not in ENGINES:
            raise AllocatorError(f"P3′: engine must be one of {', '.join(ENGINES)}, got {engine!r}")
        self.engine = engine
        self._lps: dict[tuple[tuple[int, ...], int], tuple[_Layout, WarmEngine]] = {}
        self._precise: dict[tuple[tuple[int, ...], int], WarmEngine] = {}
        self.tree: _Node | None = None  # the last sample's tree (p = 1)
        self.at: np.ndarray | None = None  # the last optimum, as fractions of the root box
        self.key: tuple[tuple[int, ...], int] | None = None
        # the sample being solved (`solve` resets them)
        self.cells: _Cells
        self.root: _Node
        self.best, self.best_x, self.best_u = -np.inf, np.empty(0), np.zeros(0)  # incumbent
        self.stuck = self.pruned = -np.inf  # bounds of cells too small to split / closed
        self.heap: list[tuple[float, int, _Node, bool]] = []
        self.tried: list[np.ndarray] = []  # points evaluated
        self.k_cap = K_CAP  # K̄ of the points
        self.y: np.ndarray | None = None  # multipliers of the last LP
        self.n_lps = self.n_cells = self.counter = 0

    # --- the LPs ---------------------------------------------------------------------------
    def _layout(self, sample: Sample, p: int) -> _Layout:
        key = (tuple(J.shape[1] for J in sample.jacobians), p)
        if key not in self._lps:
            lay = _Layout(key[0], p)
            opts = {} if self.engine == "daqp" else HIGHS_OPTIONS
            self._lps[key] = (lay, make_engine(lay, self.engine, **opts))
        if key != self.key:
            self.tree, self.at, self.key = None, None, key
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
            precise: bool = False) -> tuple[str, float, float, np.ndarray]:
        """Solve the LP over the cell [lo, hi] (u coordinates; a point where lo = hi), K ≤ K̄.

        Returns:
            (status, Σk at the solution, safe upper bound, x); status ``"optimal"`` or
            ``"infeasible"`` (value and bound −inf). At a point the "bound" is the value.
            The multipliers are left in ``self.y``.

        Raises:
            SolverFailed: the LP layer found neither an optimum nor infeasibility.
        """
        c = self.cells
        lay = c.lay
        c.fill(lo[None], hi[None], np.array([min(k_bar, K_CAP)]), point, lay.A, lay.bl, lay.bu)
        eng = self._engine(precise)
        out = eng.solve()
        self.n_lps += 1
        if out == "optimal":
            val = eng.value
            self.y = eng.y.copy()
            ub = val if point else float(c.bounds(self.y[None], lay.A, lay.bl, lay.bu)[0])
            return out, val, ub, eng.x.copy()
        self.y = None
        if out == "infeasible":
            return out, -np.inf, -np.inf, np.empty(0)
        raise SolverFailed(eng.backend, eng.status, why=f"P3′ cell LP at t = {c.t:.4f} s")

    def _u(self, frac: np.ndarray) -> np.ndarray:
        c = self.cells
        return c.root_lo + frac * (c.root_hi - c.root_lo)

    # --- the search ------------------------------------------------------------------------
    def _evaluate(self, u: np.ndarray) -> None:
        """V(u), kept if it improves the incumbent."""
        if any(np.array_equal(u, v) for v in self.tried):
            return
        self.tried.append(u.copy())
        status, val, _, x = self._lp(u, u, self.k_cap, point=True)
        if status == "optimal" and val > self.best:
            self.best, self.best_x, self.best_u = val, x, u.copy()

    def _open(self, node: _Node, parent_ub: float, gap: float) -> None:
        """Bound a cell by its LP (its bound ≤ ``parent_ub``); push it unless it closes."""
        lo, hi = self._u(node.lo), self._u(node.hi)
        k_bar = _above(parent_ub)
        st, _, ub, x = self._lp(lo, hi, k_bar)
        if st == "optimal" and self.best + gap < ub <= self.best + PRECISE_BAND:
            st, _, ub, x = self._lp(lo, hi, k_bar, precise=True)
        node.y = self.y
        self.n_cells += 1
        if st != "optimal":
            return  # no point in the cell
        ub = min(ub, parent_ub)
        if ub <= self.best + gap:
            self.pruned = max(self.pruned, ub)
            return
        self._evaluate(_candidate(self.cells, x, lo, hi))
        if ub > self.best + gap:
            self._push(node, ub, fresh=True)
        else:
            self.pruned = max(self.pruned, ub)

    def _push(self, node: _Node, ub: float, fresh: bool) -> None:
        heapq.heappush(self.heap, (-ub, self.counter, node, fresh))
        self.counter += 1

    def _cold_root(self, mu_start: np.ndarray | None, mu0: np.ndarray,
                   E: np.ndarray) -> str:
        """Bound the root with K ≤ `K_CAP`; its first points. Returns the root's status."""
        c, p = self.cells, self.cells.lay.p
        root = self.root = _Node(np.zeros(p), np.ones(p))
        st, val0, ub0, x0 = self._lp(c.root_lo, c.root_hi, K_CAP, precise=p == 0)
        root.y = self.y
        self.n_cells += 1
        if st != "optimal":
            return st
        if p == 0:  # one point: the root LP is exact
            self.best, self.best_x, self.best_u = val0, x0, np.zeros(0)
            self.stuck = ub0
            return st
        if ub0 < K_CAP * (1 - 1e-9):  # points need no larger K̄ than the root's bound
            self.k_cap = _above(ub0)
        if mu_start is not None and np.all(np.isfinite(mu_start)):
            self._evaluate(np.clip(E @ (np.asarray(mu_start, float) - mu0), c.root_lo,
                                   c.root_hi))
        self._evaluate(_candidate(c, x0, c.root_lo, c.root_hi))
        self._push(root, ub0, fresh=True)
        return st

    def _warm_root(self, tree: _Node, gap: float) -> None:
        """The last tree at this sample: every node bounded by its old multipliers, at once."""
        c = self.cells
        lay = c.lay
        nodes = _preorder(tree)
        L = len(nodes)
        lo = self._u(np.array([nd.lo for nd in nodes]))
        hi = self._u(np.array([nd.hi for nd in nodes]))
        Y = np.array([np.zeros(lay.m) if nd.y is None else nd.y for nd in nodes])
        A = np.empty((L, lay.m, lay.n))
        bl, bu = np.empty((L, lay.n + lay.m)), np.empty((L, lay.n + lay.m))
        parent = {id(ch): j for j, nd in enumerate(nodes) for ch in (nd.children or ())}
        k_bar = c.k_bar()
        for _ in range(2):  # K̄ from the rows alone, then from the tree's own bounds
            c.fill(lo, hi, np.full(L, k_bar), False, A, bl, bu)
            ub = c.bounds(Y, A, bl, bu)
            eff = ub.copy()  # a node's bound, or its children's if smaller
            kids_max = np.full(L, -np.inf)
            for j in range(L - 1, -1, -1):
                if nodes[j].children:
                    eff[j] = min(eff[j], kids_max[j])
                if j:
                    pj = parent[id(nodes[j])]
                    kids_max[pj] = max(kids_max[pj], eff[j])
            new = _above(float(eff[0]))
            if not new < k_bar:
                break
            k_bar = new
        self.k_cap = min(k_bar, K_CAP)
        self.root = tree
        if self.at is not None:
            self._evaluate(self._u(self.at))
        stack = [0]
        index = {id(nd): j for j, nd in enumerate(nodes)}
        while stack:
            j = stack.pop()
            node = nodes[j]
            if ub[j] <= self.best + gap:
                self.pruned = max(self.pruned, float(ub[j]))
                node.children = None  # closed as a whole: its subtree is not needed
            elif node.children:
                stack.extend(index[id(ch)] for ch in node.children)
            else:
                self._push(node, float(min(ub[j], self.k_cap)), fresh=False)

    def solve(self, sample: Sample, gap: float = GAP, max_lps: int = MAX_LPS,
              mu_start: np.ndarray | None = None) -> ConsistentResult:
        """P3′ at one sample (`p3_consistent`), warm from the last sample solved here."""
        if not gap > 0:
            raise AllocatorError(f"P3′: gap must be positive, got {gap}")
        t0 = perf_counter()
        mu0, E, U = moment_hull(sample)
        p = E.shape[0]
        lay = self._layout(sample, p)
        c = self.cells = _Cells(lay, sample, mu0, E, U)
        self.n_lps = self.n_cells = self.counter = 0
        self.best, self.best_x, self.best_u = -np.inf, np.empty(0), np.zeros(0)
        self.stuck = self.pruned = -np.inf
        self.heap, self.tried, self.k_cap, self.y = [], [], K_CAP, None
        tree = self.tree
        self.tree = None
        if tree is not None and p == 1 and c.k_bar() < K_CAP * (1 - 1e-9):
            self._warm_root(tree, gap)
        elif self._cold_root(mu_start, mu0, E) == "infeasible":
            return _nan_result(sample, "infeasible", self.n_lps, self.n_cells,
                               perf_counter() - t0)
        width = c.root_hi - c.root_lo
        while self.heap and self.n_lps < max_lps:
            neg_ub, _, node, fresh = self.heap[0]
            ub = -neg_ub
            if ub - self.best <= gap:
                break
            heapq.heappop(self.heap)
            if ub <= self.best + gap:  # the incumbent rose since the cell was pushed
                self.pruned = max(self.pruned, ub)
                continue
            if not fresh:  # bounded by old multipliers only: its own LP first
                self._open(node, ub, gap)
                continue
            q = int(np.argmax(node.hi - node.lo))
            if (node.hi[q] - node.lo[q]) * width[q] <= MIN_WIDTH:
                self.stuck = max(self.stuck, ub)
                continue
            mid = 0.5 * (node.lo[q] + node.hi[q])
            axis = np.arange(p) == q
            node.children = [_Node(node.lo, np.where(axis, mid, node.hi)),
                             _Node(np.where(axis, mid, node.lo), node.hi)]
            for child in node.children:
                self._open(child, ub, gap)
        open_ub = -self.heap[0][0] if self.heap else -np.inf
        upper = max(self.best, self.stuck, self.pruned, open_ub)
        dt = perf_counter() - t0
        if self.best == -np.inf:
            self.at = None
            # the relaxation is feasible but no point was: only an exhausted search proves that
            if not self.heap and self.stuck == -np.inf:
                return _nan_result(sample, "infeasible", self.n_lps, self.n_cells, dt)
            return _nan_result(sample, "gap_not_reached", self.n_lps, self.n_cells, dt)
        self.at = (self.best_u - c.root_lo) / np.where(width > 0, width, 1.0)
        if p == 1:
            self.tree = _trimmed(self.root, self.at)
        return _result(sample, c, self.best_x, self.best_u, mu0, E, self.best, upper, gap,
                       self.n_lps, self.n_cells, dt)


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
                  max_lps: int = MAX_LPS, engine: str = "daqp") -> ConsistentResult:
    """P3′ at one instant, globally, by branch and bound over μ = T(β) (module docstring).

    Args:
        sample: the instant.
        gap: the absolute gap on Σk to prove: stop when upper_bound − value ≤ gap.
        mu_start: (3,) [N·m] a guess of the optimal μ (e.g. the previous sample's);
            its projection onto the hull of the c_i is the first point evaluated.
        max_lps: stop after this many LPs, reporting the gap reached.
        engine: ``"daqp"`` (dense, warm-started; HiGHS where the LP layer's check
            fails or where precision decides) or ``"highs"`` (HiGHS' simplex only).

    Returns:
        The optimum and its certificate. ``status`` is ``"infeasible"`` (value NaN)
        when no (k, α, β) satisfies the limits, ``"unbounded"`` (value inf) when Σk
        reaches `K_CAP`, ``"gap_not_reached"`` (``certified`` False) when the search
        stops at ``max_lps`` short of its gap. Every bound is a safe dual bound
        (`_Cells.bounds`), so the gap does not rest on the LP solver's tolerances.

    Raises:
        AllocatorError: ``gap`` not positive, or an unknown engine.
        SolverFailed: the LP layer returned neither an optimum nor infeasibility.
    """
    return _Search(engine).solve(sample, gap, max_lps, mu_start)


def _candidate(cells: _Cells, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The point of a cell to evaluate: the u its relaxed k implies, z / K, in the cell."""
    lay = cells.lay
    K = float(x[lay.iK])
    if K > 1e-12:
        return np.clip(x[lay.iz] / K, lo, hi)
    return 0.5 * (lo + hi)


def _result(sample: Sample, cells: _Cells, x: np.ndarray, u: np.ndarray, mu0: np.ndarray,
            E: np.ndarray, value: float, upper: float, gap: float, n_lps: int, n_cells: int,
            dt: float) -> ConsistentResult:
    N, lay = sample.n_arms, cells.lay
    k = np.maximum(x[lay.ik], 0.0)
    alpha = np.clip(x[lay.ia], 0.0, 1.0)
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
                         engine: str = "daqp", progress: bool = False) -> ConsistentSeries:
    """`p3_consistent` at every sample, each warm from the previous one (`_Search`).

    Raises:
        SolverFailed: as `p3_consistent`, naming the sample's time.
    """
    from ..progress import progress_bar

    S, N = len(samples), samples.n_arms
    runs: list[ConsistentResult] = []
    search = _Search(engine)
    mu_prev: np.ndarray | None = None
    with progress_bar(S, "P3′", enabled=progress) as tick:
        for s in range(S):
            r = search.solve(samples[s], gap, max_lps, mu_prev)
            runs.append(r)
            if np.all(np.isfinite(r.mu)):
                mu_prev = r.mu
            tick(1)
    if not runs:
        empty = np.zeros((0, N))
        return ConsistentSeries(value=np.zeros(0), k=empty, alpha=empty, beta=empty,
                                mu=np.zeros((0, 3)), upper_bound=np.zeros(0), gap=np.zeros(0),
                                certified=np.zeros(0, bool), status=(),
                                n_lps=np.zeros(0, int), n_cells=np.zeros(0, int),
                                solve_time=np.zeros(0))
    return ConsistentSeries(
        value=np.array([r.value for r in runs]), k=np.array([r.k for r in runs]),
        alpha=np.array([r.alpha for r in runs]), beta=np.array([r.beta for r in runs]),
        mu=np.array([r.mu for r in runs]), upper_bound=np.array([r.upper_bound for r in runs]),
        gap=np.array([r.gap for r in runs]), certified=np.array([r.certified for r in runs]),
        status=tuple(r.status for r in runs), n_lps=np.array([r.n_lps for r in runs]),
        n_cells=np.array([r.n_cells for r in runs]),
        solve_time=np.array([r.solve_time for r in runs]))
