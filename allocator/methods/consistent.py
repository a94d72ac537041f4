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

Every bound is a safe dual bound (`_Cells.bound`): valid for any multipliers,
tight for the solver's. The LPs are one dense program per sample refilled in
place: DAQP (warm-started) bounds the cells and evaluates the points. Where
precision decides (a cell whose bound is within `PRECISE_BAND` of the incumbent,
the reported point unless DAQP's meets every row to `POINT_TOL`), DAQP's answer is
polished on its working set (`solvers.warm.polish`); where that fails, HiGHS'
simplex re-solves it. Along a trajectory (`p3_consistent_series`) the samples'
numbers are computed at once (`stack`), and the cells kept from the last sample are
bounded together (`_Search._open_many`).

In the plane (p = 1, K bounded) the search here is replaced by the exact envelope of
V (`consistent_plane`), which needs no relaxation; ``search="cells"`` keeps this one.
"""

from __future__ import annotations

import dataclasses
import heapq
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from ..errors import AllocatorError, SolverFailed
from ..sample import Sample, Samples
from ..solvers.warm import LeanDaqpEngine, LPArrays, StackedDaqp, WarmEngine, make_engine, polish
from ..spatial import force_part
from .consistent_plane import DEFER, INFEASIBLE, PlaneData, PlaneOutcome, PlaneSearch

GAP = 1e-9  # default absolute gap on Σk (dimensionless) between the bound and the value
K_CAP = 1e6  # bound on K = Σk; a value at the cap is reported as unbounded (inf)
MAX_LPS = 20000  # LPs per sample before the search stops with the gap it reached
RANK_TOL = 1e-10  # [N·m] singular value of the c_i below which their hull is flat there
MIN_WIDTH = 1e-13  # [N·m] cell width below which a cell is not split further
POINT_TOL = 1e-10  # [utilisation] a DAQP point within this of every row and bound is exact
OPTIMAL_TOL = 1e-10  # a point whose safe bound is this close to its Σk is V(u) to it
HOLD = 20  # samples before the halves of a failed merge may merge again
JUMP = 4.0  # a step of the optimum this many times the last one is a jump, not a motion
SPLIT_AROUND = 1e-3  # a cell holding the incumbent is cut to 2·this of its width around it
CLOSE = 1.0  # a cell closes where its bound is within this fraction of the gap of the incumbent
SLACK_COST = 1.0  # cost of the slack e in a cell's objective Σk − SLACK_COST·e (any ≥ 0 is valid)
PRECISE_BAND = 1e-7  # a DAQP bound this close above the incumbent is re-solved by HiGHS
STACK = 256  # samples whose cell numbers a series computes at once
ENGINES = ("daqp", "highs")  # the LP layer's engines a search can run on
SEARCHES = ("auto", "cells")  # the plane's exact envelope where it applies, or cells always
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
    mu0, E, U, p = moment_hulls(sample.wrench_object[None], sample.grasp_offsets[None])
    q = int(p[0])
    return mu0[0], E[0, :q], U[0, :, :q]


def moment_hulls(wrench: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, ...]:
    """`moment_hull` of S samples at once: wrench (S, d), offsets (S, N, 3).

    Returns:
        μ₀ (S, 3); E (S, 2, 3) and U (S, N, 2), of which the first p[s] rows (columns)
        are sample s's; p (S,) int.
    """
    S, N = offsets.shape[:2]
    f = force_part(wrench)[:, None, :]  # (S, 1, 3)
    r = offsets
    c = np.empty_like(r)  # −(r × f), written out
    c[..., 0] = r[..., 2] * f[..., 1] - r[..., 1] * f[..., 2]
    c[..., 1] = r[..., 0] * f[..., 2] - r[..., 2] * f[..., 0]
    c[..., 2] = r[..., 1] * f[..., 0] - r[..., 0] * f[..., 1]  # [N·m]
    E = np.zeros((S, 2, 3))
    U = np.zeros((S, N, 2))
    if wrench.shape[1] == 3:  # the plane's moment is the y component: E = e_y where it varies
        c[..., 0] = c[..., 2] = 0.0
        mu0 = c.mean(axis=1)
        D = c[..., 1] - mu0[:, 1:2]  # (S, N)
        p = (np.sqrt(np.einsum("sn,sn->s", D, D)) > RANK_TOL).astype(int)
        if N < 2:
            p[:] = 0
        E[p == 1, 0, 1] = 1.0
        U[:, :, 0] = np.where(p[:, None] == 1, D, 0.0)
        return mu0, E, U, p
    mu0 = c.mean(axis=1)
    D = c - mu0[:, None, :]
    _, sv, vt = np.linalg.svd(D, full_matrices=False)  # (S, min(N, 3)), (S, ·, 3)
    p = np.minimum(np.sum(sv > RANK_TOL, axis=1), 2) if N >= 2 else np.zeros(S, int)
    p[~np.any(D.reshape(S, -1), axis=1)] = 0
    for q in range(2):
        has = p > q
        E[has, q] = vt[has, q]
    one = p == 1  # one orientation of the line, so that its fractions carry along
    if one.any():
        e = E[one, 0]
        E[one, 0] = e * np.sign(e[np.arange(e.shape[0]), np.argmax(np.abs(e), axis=1)])[:, None]
    U = np.einsum("snk,sqk->snq", D, E)
    return mu0, E, U, p


class _Layout(LPArrays):
    """The cell LP's index structure, fixed for a team and p; numbers filled per sample.

    Columns: k (N), K, α (N), w (N·p), u (p), z (p). Rows: the torque rows (scaled
    by 1/τ_max), Σα = 1, Σk = K, Σ u_i k_i = z, Σ w_i = u, then the McCormick rows of
    z = u K (K ∈ [0, K̄]) and of w_i = α_i u (α_i ∈ [0, 1]), four per product, whose
    coefficients and bounds depend on the cell [lo, hi] and on K̄ (`_Cells.fill`).
    Every column has a finite box, which the safe bound (`_Cells.bound`) needs.
    One instance (``size`` 1) is what the warm engines solve.
    """

    def __init__(self, joints: tuple[int, ...], p: int) -> None:
        N = len(joints)
        n = 2 * N + 1 + N * p + 2 * p + 1
        nt = sum(joints)
        m = nt + 2 + 2 * p + 4 * p + 4 * N * p + 1
        super().__init__(n, m, maximise=True, name="P3′ cell")
        self.N, self.p, self.nt = N, p, nt
        self.ik = np.arange(N)
        self.iK = N
        self.ia = N + 1 + np.arange(N)
        self.iw = (2 * N + 1 + np.arange(N * p)).reshape(N, p)
        self.iu = 2 * N + 1 + N * p + np.arange(p)
        self.iz = 2 * N + 1 + N * p + p + np.arange(p)
        self.ie = n - 1  # the slack e of the rows that hold only where K ≥ K̲
        self.r_low = m - 1  # K + e ≥ K̲
        self.torque_rows = np.repeat(np.arange(N), joints)  # arm of each torque row
        self.f[self.ik] = -1.0  # minimise −Σk
        self.f[self.ie] = SLACK_COST
        A = np.zeros((m, n))  # the entries that are the same for every sample
        A[self.r_low, self.iK] = A[self.r_low, self.ie] = 1.0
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
        lo_e, hi_e, kb_e, kl_e, blocks = [], [], [], [], []
        for q in range(p):
            z, u = self.iz[q], self.iu[q]
            # z − lo K − K̲ u ≥ −lo K̲;  z − hi K − K̲ u ≤ −hi K̲;  z − hi K − K̄ u ≥ −hi K̄;
            # z − lo K − K̄ u ≤ −lo K̄  (K ∈ [K̲, K̄])
            A[r:r + 4, z] = 1.0
            A[r, self.ie], A[r + 1, self.ie] = 1.0, -1.0
            kl_e += [(r, u, q), (r + 1, u, q)]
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
        self.kl_pos, _, _ = arr(kl_e)
        b = np.array(blocks, int).reshape(-1, 3)
        self.b = n + b[:, 0]  # positions of each block's first row in [x; A x]
        self.bq, self.b_of_z = b[:, 1], b[:, 2] == 1
        self.qw = np.tile(np.arange(p), N)  # q of each w column, in iw.reshape(-1) order
        pattern = A != 0
        pattern.reshape(-1)[np.concatenate([self.lo_pos, self.hi_pos, self.kb_pos,
                                            self.kl_pos])] = True
        arm, rows = self.torque_rows, np.arange(nt)
        pattern[rows, self.ik[arm]] = pattern[rows, self.ia[arm]] = True
        pattern[rows[:, None], self.iw[arm]] = True
        pattern[self.r_sum[:, None], self.ik[None]] = True
        self._pattern = pattern
        self.A0_flat = A.reshape(-1).copy()
        self.pos_k = rows * n + self.ik[arm]  # where a sample writes its numbers in A
        self.pos_a = rows * n + self.ia[arm]
        self.pos_w = rows[:, None] * n + self.iw[arm]  # (nt, p)
        self.pos_sum = self.r_sum[:, None] * n + self.ik[None]  # (p, N)
        # the bounds of [x; A x] at a cell and at a point, before the per-cell numbers
        bl, bu = np.full(n + m, -np.inf), np.full(n + m, np.inf)
        bl[self.ik], bl[self.iK], bl[self.ia], bu[self.ia] = 0.0, 0.0, 0.0, 1.0
        bl[n + nt:n + nt + 2 + 2 * p] = bu[n + nt:n + nt + 2 + 2 * p] = 0.0
        bl[n + nt] = bu[n + nt] = 1.0  # Σα = 1
        bl[self.ie] = bu[self.ie] = 0.0  # no slack unless K̲ > 0
        bl[n + self.r_low] = 0.0
        cell_l, cell_u = bl.copy(), bu.copy()
        bb = self.b
        cell_l[bb] = 0.0  # z − lo K ≥ 0 (and w)
        cell_u[bb + 1] = 0.0  # z − hi K ≤ 0
        point_l, point_u = bl.copy(), bu.copy()  # the first row an equality, the rest free
        point_l[bb] = point_u[bb] = 0.0
        self.templates = {False: (cell_l, cell_u), True: (point_l, point_u)}
        self.sides_ok = {mode: (np.isfinite(t[0][n:]), np.isfinite(t[1][n:]))
                         for mode, t in self.templates.items()}
        self.gathers = {mode: self._gathers(mode) for mode in (False, True)}
        # the one instance's A, bl, bu as views of one buffer, which a cell writes at once
        mn = m * n
        self.buf = np.concatenate((self.A.reshape(-1), self.bl.reshape(-1), self.bu.reshape(-1)))
        self.A = self.buf[:mn].reshape(1, m, n)
        self.A2 = self.A.reshape(1, mn)
        self.bl = self.buf[mn:mn + n + m].reshape(1, n + m)
        self.bu = self.buf[mn + n + m:].reshape(1, n + m)
        self.scatter = {}  # per mode: (where in buf, θ index, ±1), the gathers in one
        for mode, g in self.gathers.items():
            pos = np.concatenate((g["A"][0], mn + g["bl"][0], mn + n + m + g["bu"][0]))
            src = np.concatenate((g["A"][1], g["bl"][1], g["bu"][1]))
            sign = np.concatenate((g["A"][2], g["bl"][2], g["bu"][2]))
            self.scatter[mode] = (pos, src, sign)

    # θ, the numbers a cell writes: lo, hi, lo0 = min(lo, 0), hi0 = max(hi, 0), K̄ lo0,
    # K̄ hi0, −K̄ hi, −K̄ lo, −K̲ lo, −K̲ hi (p each), then K̄, K̲, e_max
    _THETA = ("lo", "hi", "lo0", "hi0", "kb_lo0", "kb_hi0", "nkb_hi", "nkb_lo", "nkl_lo",
              "nkl_hi")

    def _gathers(self, point: bool) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Where each number of θ goes, at a cell or a point: {A, bl, bu: (where, θ index, ±1)}."""
        p, n = self.p, self.n
        k = {name: j * p for j, name in enumerate(self._THETA)}
        KB, KL, EM = 10 * p, 10 * p + 1, 10 * p + 2
        out: dict[str, list[tuple[int, int, float]]] = {"A": [], "bl": [], "bu": []}
        for pos, q in zip(self.lo_pos, self.lo_q, strict=True):
            out["A"].append((pos, k["lo"] + q, -1.0))
        for pos, q in zip(self.hi_pos, self.hi_q, strict=True):
            out["A"].append((pos, k["hi"] + q, -1.0))
        out["A"] += [(pos, KB, -1.0) for pos in self.kb_pos]
        out["A"] += [(pos, KL, -1.0) for pos in self.kl_pos]
        for c, q in zip(self.iw.reshape(-1).tolist(), self.qw.tolist(), strict=True):
            out["bl"].append((c, k["lo0"] + q, 1.0))
            out["bu"].append((c, k["hi0"] + q, 1.0))
        for q in range(p):
            out["bl"] += [(self.iu[q], k["lo"] + q, 1.0), (self.iz[q], k["kb_lo0"] + q, 1.0)]
            out["bu"] += [(self.iu[q], k["hi"] + q, 1.0), (self.iz[q], k["kb_hi0"] + q, 1.0)]
        out["bu"] += [(c, KB, 1.0) for c in (*self.ik, self.iK)]
        if not point:
            for b, q, of_z in zip(self.b, self.bq, self.b_of_z, strict=True):
                if of_z:
                    out["bl"] += [(b + 2, k["nkb_hi"] + q, 1.0), (b, k["nkl_lo"] + q, 1.0)]
                    out["bu"] += [(b + 3, k["nkb_lo"] + q, 1.0), (b + 1, k["nkl_hi"] + q, 1.0)]
                else:
                    out["bl"].append((b + 2, k["hi"] + q, -1.0))
                    out["bu"].append((b + 3, k["lo"] + q, -1.0))
            out["bl"].append((n + self.r_low, KL, 1.0))
            out["bu"].append((self.ie, EM, 1.0))

        def arrays(e: list[tuple[int, int, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            a = np.array(e, dtype=float).reshape(-1, 3)
            return a[:, 0].astype(np.intp), a[:, 1].astype(np.intp), a[:, 2]

        return {key: arrays(e) for key, e in out.items()}

    @property
    def pattern(self) -> np.ndarray:
        """Every entry a cell or a sample can make nonzero (for HiGHS)."""
        return self._pattern


@dataclass(frozen=True)
class _Stack:
    """The numbers of S samples' cell LPs, computed at once (`stack`); `_Cells` takes one row.

    Attributes (nt torque rows of the team, scaled by 1/τ_max):
        t (S,); p (S,) the hull's dimension; mu0 (S, 3), E (S, 2, 3), U (S, N, 2) the
        hull (`moment_hulls`); colk (S, nt) the rows' coefficient of k_i; cola (S, nt)
        of α_i (the moment μ₀); colw (S, nt, 2) of w_i; row_lo, row_hi (S, nt) the rows'
        bounds; root_lo, root_hi (S, 2) the box of the u_i; k_arm (S, N) a bound of each
        k_i from its arm's rows alone, k_bar (S,) their sum, a bound of K (`_Cells.k_bar`);
        plane: whether the samples are planar (the moment is its y component).
    """

    t: np.ndarray
    p: np.ndarray
    mu0: np.ndarray
    E: np.ndarray
    U: np.ndarray
    colk: np.ndarray
    cola: np.ndarray
    colw: np.ndarray
    row_lo: np.ndarray
    row_hi: np.ndarray
    root_lo: np.ndarray
    root_hi: np.ndarray
    k_arm: np.ndarray
    k_bar: np.ndarray
    plane: bool


def stack(wrench: np.ndarray, offsets: np.ndarray, jacobians: tuple[np.ndarray, ...],
          tau_bias: tuple[np.ndarray, ...], tau_max: tuple[np.ndarray, ...],
          t: np.ndarray) -> _Stack:
    """`_Stack` of S samples: wrench (S, d), offsets (S, N, 3), per arm J (S, d, n_i), τ' (S, n_i).

    The same numbers as `moment_hull` and one sample's rows give, for every sample at once.
    """
    mu0, E, U, p = moment_hulls(wrench, offsets)
    S, d = wrench.shape
    tm = np.concatenate(tau_max)
    Js = np.concatenate([np.swapaxes(J, 1, 2) for J in jacobians], axis=1) / tm[:, None]
    b = np.concatenate(tau_bias, axis=1) / tm  # (S, nt)
    if d == 3:
        Mm = np.zeros(Js.shape[:2] + (3,))
        Mm[..., 1] = Js[..., 2]  # the plane's moment is the y component
    else:
        Mm = Js[..., 3:]
    colk = np.einsum("snd,sd->sn", Js, wrench)  # per unit k
    cola = np.einsum("snk,sk->sn", Mm, mu0)
    colw = np.einsum("snk,sqk->snq", Mm, E)
    row_lo, row_hi = -1.0 - b, 1.0 - b
    has = np.arange(2)[None, :] < p[:, None]  # (S, 2) coordinates in use
    root_lo = np.where(has, U.min(axis=1), 0.0)
    root_hi = np.where(has, U.max(axis=1), 0.0)
    # K̄: the moment term of row j, t_j = cola_j + colw_j · u, over the corners of the box
    t_lo, t_hi = cola.copy(), cola.copy()
    for q in range(2):
        ends = np.stack([colw[..., q] * root_lo[:, q:q + 1], colw[..., q] * root_hi[:, q:q + 1]])
        t_lo += ends.min(axis=0)
        t_hi += ends.max(axis=0)
    t_lo, t_hi = np.minimum(t_lo, 0.0), np.maximum(t_hi, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cap = np.where(colk > 1e-12, (row_hi - t_lo) / colk,
                       np.where(colk < -1e-12, (row_lo - t_hi) / colk, np.inf))
    arm = np.repeat(np.arange(len(jacobians)), [J.shape[2] for J in jacobians])
    per_arm = np.full((S, len(jacobians)), np.inf)
    for i in range(len(jacobians)):
        per_arm[:, i] = cap[:, arm == i].min(axis=1)
    k_arm = np.maximum(per_arm, 0.0)
    return _Stack(t=np.asarray(t, float), p=p, mu0=mu0, E=E, U=U, colk=colk, cola=cola,
                  colw=colw, row_lo=row_lo, row_hi=row_hi, root_lo=root_lo, root_hi=root_hi,
                  k_arm=k_arm, k_bar=k_arm.sum(axis=1), plane=d == 3)


def _stack_of(sample: Sample) -> _Stack:
    return stack(sample.wrench_object[None], sample.grasp_offsets[None],
                 tuple(J[None] for J in sample.jacobians),
                 tuple(b[None] for b in sample.tau_bias), sample.tau_max,
                 np.array([sample.t]))


class _Cells:
    """One sample's cell LPs: `_Layout`'s numbers at that sample, filled for many cells at once."""

    def __init__(self, lay: _Layout, sample: Sample | None = None, *,
                 stacked: _Stack | None = None, s: int = 0) -> None:
        """The cells of ``sample``, or of row ``s`` of ``stacked`` (`stack`)."""
        if stacked is None:
            assert sample is not None
            stacked, s = _stack_of(sample), 0
        st = stacked
        self.lay, self.t = lay, float(st.t[s])
        p, nt, n = lay.p, lay.nt, lay.n
        A1 = lay.A0_flat.copy()
        A1[lay.pos_k] = st.colk[s]
        A1[lay.pos_a] = st.cola[s]
        if p:
            A1[lay.pos_w] = st.colw[s, :, :p]
            A1[lay.pos_sum] = st.U[s, :, :p].T  # Σ u_i k_i = z
        self.A1 = A1
        self.A = A1.reshape(lay.m, n)
        self.row_lo, self.row_hi = st.row_lo[s], st.row_hi[s]
        self.root_lo, self.root_hi = st.root_lo[s, :p].copy(), st.root_hi[s, :p].copy()
        self._k_bar = float(st.k_bar[s])
        self.templates = {}
        self.buffers = {}  # per mode: A, bl, bu before a cell's numbers, as ``_Layout.buf``
        for mode, (tl, tu) in lay.templates.items():
            tl, tu = tl.copy(), tu.copy()
            tl[n:n + nt], tu[n:n + nt] = self.row_lo, self.row_hi
            self.templates[mode] = (tl, tu)
            self.buffers[mode] = np.concatenate((A1, tl, tu))

    def fill(self, lo: np.ndarray, hi: np.ndarray, k_bar: float, point: bool,
             A: np.ndarray, bl: np.ndarray, bu: np.ndarray, k_low: float = 0.0) -> None:
        """Write the cell [lo, hi] ((p,) each) with K̲ ≤ K ≤ K̄ into A (m, n), bl, bu (n + m,).

        At a point (lo = hi) each McCormick block reduces to its first row, an equality
        (w_i = α_i u, z = u K); the other three are free, since repeated rows make the
        active set degenerate. With K̲ > 0 the rows of z = u K are those of K ∈ [K̲, K̄],
        which hold only for the points with K ≥ K̲; a slack e ≥ 0 (cost `SLACK_COST` in
        the objective, which then is Σk − SLACK_COST·e) relaxes them with K ≥ K̲ so that
        the LP stays feasible. Every point with K ≥ K̲ is feasible with e = 0, so a bound
        of the LP bounds those points' Σk.
        """
        lay = self.lay
        theta = self._theta(lo, hi, k_bar, 0.0 if point else float(k_low))
        g = lay.gathers[point]
        A2 = A.reshape(-1)
        A2[:] = self.A1
        tl, tu = self.templates[point]
        bl[:] = tl
        bu[:] = tu
        for out, (pos, src, sign) in ((A2, g["A"]), (bl, g["bl"]), (bu, g["bu"])):
            out[pos] = theta[src] * sign

    @staticmethod
    def _theta(lo: np.ndarray, hi: np.ndarray, k_bar: float, k_low: float) -> np.ndarray:
        """θ of the cell [lo, hi] with K̲ ≤ K ≤ K̄ (`_Layout._THETA`)."""
        kb, kl = float(k_bar), float(k_low)
        if lo.size == 1:  # the plane and the line in space: the same numbers, written out
            lw, hg = float(lo[0]), float(hi[0])
            lw0, hg0 = min(lw, 0.0), max(hg, 0.0)
            em = kb * (1.0 + max(abs(lw), abs(hg))) if kl else 0.0
            return np.array((lw, hg, lw0, hg0, kb * lw0, kb * hg0, -kb * hg, -kb * lw,
                             -kl * lw, -kl * hg, kb, kl, em))
        if lo.size == 2:  # a box in space: the same numbers, written out
            a, b = lo.tolist()
            c, d = hi.tolist()
            a0, b0, c0, d0 = min(a, 0.0), min(b, 0.0), max(c, 0.0), max(d, 0.0)
            em = kb * (1.0 + max(abs(a), abs(b), abs(c), abs(d))) if kl else 0.0
            return np.array((a, b, c, d, a0, b0, c0, d0, kb * a0, kb * b0, kb * c0, kb * d0,
                             -kb * c, -kb * d, -kb * a, -kb * b, -kl * a, -kl * b, -kl * c,
                             -kl * d, kb, kl, em))
        lo_l, hi_l = lo.tolist(), hi.tolist()
        lo0, hi0 = [min(v, 0.0) for v in lo_l], [max(v, 0.0) for v in hi_l]
        e_max = kb * (1.0 + max([abs(v) for v in lo_l + hi_l], default=0.0)) if kl else 0.0
        return np.array(lo_l + hi_l + lo0 + hi0 + [kb * v for v in lo0] + [kb * v for v in hi0]
                        + [-kb * v for v in hi_l] + [-kb * v for v in lo_l]
                        + [-kl * v for v in lo_l] + [-kl * v for v in hi_l] + [kb, kl, e_max])

    def fill_own(self, lo: np.ndarray, hi: np.ndarray, k_bar: float, point: bool,
                 k_low: float = 0.0) -> None:
        """`fill` into the layout's own instance (``_Layout.buf``): one copy and one scatter."""
        lay = self.lay
        theta = self._theta(lo, hi, k_bar, 0.0 if point else float(k_low))
        pos, src, sign = lay.scatter[point]
        buf = lay.buf
        buf[:] = self.buffers[point]
        buf[pos] = theta[src] * sign

    def fill_many(self, lo: np.ndarray, hi: np.ndarray, k_bar: float, k_low: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`fill` of C cells at once (lo, hi (C, p)): A (C, m, n), bl and bu (C, n + m)."""
        lay = self.lay
        kb, kl = float(k_bar), float(k_low)
        C = lo.shape[0]
        lo0, hi0 = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        span = np.maximum(np.abs(lo).max(axis=1, initial=0.0), np.abs(hi).max(axis=1, initial=0.0))
        e_max = kb * (1.0 + span) if kl else np.zeros(C)
        theta = np.concatenate((lo, hi, lo0, hi0, kb * lo0, kb * hi0, -kb * hi, -kb * lo,
                                -kl * lo, -kl * hi, np.full((C, 1), kb), np.full((C, 1), kl),
                                e_max[:, None]), axis=1)
        pos, src, sign = lay.scatter[False]
        buf = np.tile(self.buffers[False], (C, 1))  # each row as ``_Layout.buf``
        buf[:, pos] = theta[:, src] * sign
        mn, nm = lay.m * lay.n, lay.n + lay.m
        return (buf[:, :mn].reshape(C, lay.m, lay.n), buf[:, mn:mn + nm], buf[:, mn + nm:])

    def bounds(self, y: np.ndarray, A: np.ndarray, bl: np.ndarray, bu: np.ndarray
               ) -> np.ndarray:
        """`bound` of C cells at once: y (C, m), A (C, m, n), bl and bu (C, n + m); (C,)."""
        n = self.lay.n
        rl, ru = bl[:, n:], bu[:, n:]
        lo_ok, hi_ok = np.isfinite(rl), np.isfinite(ru)
        y_lo = np.where(lo_ok & (y > 0), y, 0.0)
        y_hi = np.where(hi_ok & (y < 0), y, 0.0)
        g = self.lay.f - np.einsum("cm,cmn->cn", y_lo + y_hi, A)
        low = np.minimum(g * bl[:, :n], g * bu[:, :n]).sum(axis=1)
        low += np.einsum("cm,cm->c", y_lo, np.where(lo_ok, rl, 0.0))
        low += np.einsum("cm,cm->c", y_hi, np.where(hi_ok, ru, 0.0))
        return -low

    def bound(self, y: np.ndarray, A: np.ndarray, bl: np.ndarray, bu: np.ndarray) -> float:
        """A rigorous bound on max Σk − SLACK_COST·e over the filled LP from any row multipliers y.

        For any y, −fᵀx = −(f − Aᵀy)ᵀx − yᵀ(A x); each term is bounded over the column
        boxes and the row bounds (y_r is dropped where its side of the row is infinite,
        and where it is NaN). It holds whatever the accuracy of y; a good y makes it tight.
        """
        n = self.lay.n
        rl, ru = bl[n:], bu[n:]
        lo_ok, hi_ok = rl > -np.inf, ru < np.inf
        y_lo = np.where(lo_ok & (y > 0), y, 0.0)  # multipliers of a row's lower side
        y_hi = np.where(hi_ok & (y < 0), y, 0.0)
        g = self.lay.f - (y_lo + y_hi) @ A
        gl, gu = g * bl[:n], g * bu[:n]
        low = np.minimum(gl, gu).sum() + y_lo @ np.where(lo_ok, rl, 0.0) \
            + y_hi @ np.where(hi_ok, ru, 0.0)
        return -float(low)

    def k_bar(self) -> float:
        """A bound on K = Σk from each torque row alone (K̄ of the first cells; inf if none).

        Row j of arm i, b_j + k_i a_j + t_j ≤ 1 and ≥ −1, where the moment term t_j lies
        between its values at α_i = 0 and at α_i = 1 with u at a corner of the hull's box,
        bounds k_i by itself; the least such bound of each arm, summed, bounds K (`stack`).
        """
        return self._k_bar


@dataclass(eq=False)
class _Cell:
    """A cell of the search, as fractions of the root box (u = lo_root + frac · width).

    Kept from sample to sample (p = 1): ``empty`` where its LP showed no point above the
    incumbent; ``cut`` where a cell merged from two splits back; ``hold`` samples before
    a cell split from a merge may merge again.
    """

    lo: np.ndarray
    hi: np.ndarray
    empty: bool = False
    cut: float | None = None
    hold: int = 0
    y: np.ndarray | None = None  # the row multipliers of its last LP


def _pieces(lo: np.ndarray, hi: np.ndarray, at: np.ndarray,
            half: np.ndarray) -> tuple[list[_Cell], _Cell]:
    """The box [lo, hi] cut into a cell [at − half, at + half] (clipped) and 2p slabs around it.

    Returns (every piece, the middle one); together they cover the box exactly.
    """
    out: list[_Cell] = []
    mid_lo, mid_hi = lo.copy(), hi.copy()
    for q in range(lo.size):
        a = min(max(at[q] - half[q], mid_lo[q]), mid_hi[q])
        b = max(min(at[q] + half[q], mid_hi[q]), a)
        if a > mid_lo[q]:
            out.append(_Cell(mid_lo.copy(), np.where(np.arange(lo.size) == q, a, mid_hi)))
        if b < mid_hi[q]:
            out.append(_Cell(np.where(np.arange(lo.size) == q, b, mid_lo), mid_hi.copy()))
        mid_lo[q], mid_hi[q] = a, b
    middle = _Cell(mid_lo, mid_hi)
    return [middle, *out], middle


def _carved(cover: list[_Cell], at: np.ndarray, half: np.ndarray) -> list[_Cell]:
    """The last sample's cells (p = 1) with [at − half, at + half] cut out, that cell first.

    Runs of neighbours that held no point above the incumbent are merged into one (a merge
    that fails splits back at its ``cut``, its last join), so the cells do not pile up
    along the path.
    """
    a, b = max(float(at[0] - half[0]), 0.0), min(float(at[0] + half[0]), 1.0)
    rest: list[_Cell] = []
    for cl in cover:
        lo, hi = float(cl.lo[0]), float(cl.hi[0])
        hold = max(cl.hold - 1, 0)
        if hi <= a or lo >= b:
            rest.append(_Cell(cl.lo, cl.hi, cl.empty, None, hold, cl.y))
            continue
        if lo < a:
            rest.append(_Cell(cl.lo, np.array([a]), cl.empty, None, hold, cl.y))
        if hi > b:
            rest.append(_Cell(np.array([b]), cl.hi, cl.empty, None, hold, cl.y))
    merged: list[_Cell] = []
    j = 0
    while j < len(rest):
        c0 = rest[j]
        c1 = rest[j + 1] if j + 1 < len(rest) else None
        if c1 is not None and c0.empty and c1.empty and not c0.hold and not c1.hold \
                and c0.hi[0] == c1.lo[0]:
            k = j + 2  # and the empty cells after them: one cell, split back at the last join
            while k < len(rest) and rest[k].empty and not rest[k].hold \
                    and rest[k].lo[0] == rest[k - 1].hi[0]:
                k += 1
            merged.append(_Cell(c0.lo, rest[k - 1].hi, cut=float(rest[k - 1].lo[0])))
            j = k
        else:
            merged.append(c0)
            j += 1
    return [_Cell(np.array([a]), np.array([b])), *merged]


def _above(bound: float) -> float:
    """A K̄ a little above a bound of K, so that rounding never cuts a point off."""
    return bound * (1.0 + 1e-12) + 1e-12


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
            exact envelope of V (`consistent_plane`), else by the branch and bound;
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


def _plane_rows(st: _Stack, engine: str, search: str) -> np.ndarray:
    """The samples of a stack P3′ in the plane (`consistent_plane`) takes: p = 1, K bounded."""
    if search != "auto" or engine != "daqp" or not st.plane:
        return np.zeros(st.p.size, bool)
    return (st.p == 1) & (st.k_bar < K_CAP * (1 - 1e-9))


def _plane_data(st: _Stack, rows: np.ndarray) -> PlaneData:
    """`PlaneData` of the stack's samples ``rows`` (E = e_y: u_i = c_i − μ₀)."""
    return PlaneData(colk=st.colk[rows], mcol=st.colw[rows, :, 0], row_lo=st.row_lo[rows],
                     row_hi=st.row_hi[rows], c=st.mu0[rows, 1][:, None] + st.U[rows, :, 0],
                     k_arm=st.k_arm[rows])


def _plane_fields(out: PlaneOutcome, rows: np.ndarray, N: int, gap: float
                  ) -> dict[str, np.ndarray]:
    """The `ConsistentSeries` fields, and ``status``, of samples ``rows`` of a `PlaneSearch.solve`.

    None of ``rows`` is deferred.
    α_i = m_i / s (each ≥ 0 and Σα = 1 by the LP's rows); where s = 0 there is no
    moment to share and α is β. Infeasible: NaN, certified (as the branch and bound).
    """
    x, s = out.x[rows], out.s[rows]
    k = np.maximum(x[:, :N], 0.0)
    K = k.sum(axis=1, keepdims=True)
    beta = np.where(K > 0, k / np.where(K > 0, K, 1.0), 1.0 / N)
    moving = s != 0.0
    alpha = beta.copy()
    if moving.any():
        a = np.clip(x[moving, N:] / s[moving, None], 0.0, None)
        alpha[moving] = a / a.sum(axis=1, keepdims=True)
    mu = np.zeros((rows.size, 3))
    mu[:, 1] = s
    value, upper = out.value[rows], out.upper[rows]
    value = np.where(value > -np.inf, value, np.nan)  # a budget spent before any point
    g = np.maximum(upper - value, 0.0)
    stage = out.stage[rows]
    none = stage == INFEASIBLE
    fields = {"value": value, "k": k, "alpha": alpha, "beta": beta, "mu": mu,
              "upper_bound": np.maximum(upper, value), "gap": g, "certified": g <= gap,
              "n_lps": out.n_lps[rows], "n_cells": np.zeros(rows.size, int)}
    for key in ("value", "k", "alpha", "beta", "mu", "upper_bound"):
        fields[key][none] = np.nan
    fields["gap"][none], fields["certified"][none] = 0.0, True
    fields["status"] = np.where(none, "infeasible",
                                np.where(fields["certified"], "optimal", "gap_not_reached"))
    return fields


def _row_arms(sample: Sample | Samples) -> np.ndarray:
    """(nt,) the arm of each torque row."""
    return np.repeat(np.arange(len(sample.jacobians)),
                     [J.shape[-1] for J in sample.jacobians])


def p3_consistent_series(samples: Samples, gap: float = GAP, max_lps: int = MAX_LPS,
                         engine: str = "daqp", progress: bool = False,
                         search: str = "auto") -> ConsistentSeries:
    """`p3_consistent` at every sample, each warm from the previous one.

    In the plane (p = 1, K bounded, engine ``"daqp"``) the samples of each stack are
    solved by `consistent_plane.PlaneSearch`, its cuts kept from stack to stack; the
    rest, and any sample it leaves, by the branch and bound (`_Search`), warm from the
    previous sample. ``search="cells"`` takes the branch and bound everywhere.
    A sample's ``solve_time`` in the plane is its share of its stack's time.

    Raises:
        AllocatorError: an unknown ``search`` (or as `p3_consistent`).
        SolverFailed: as `p3_consistent`, naming the sample's time.
    """
    from ..progress import progress_bar

    if search not in SEARCHES:
        raise AllocatorError(f"P3′: search must be one of {', '.join(SEARCHES)}, got {search!r}")
    if not gap > 0:
        raise AllocatorError(f"P3′: gap must be positive, got {gap}")
    S, N = len(samples), samples.n_arms
    cols = {"value": np.full(S, np.nan), "k": np.full((S, N), np.nan),
            "alpha": np.full((S, N), np.nan), "beta": np.full((S, N), np.nan),
            "mu": np.full((S, 3), np.nan), "upper_bound": np.full(S, np.nan),
            "gap": np.full(S, np.nan), "certified": np.zeros(S, bool),
            "n_lps": np.zeros(S, int), "n_cells": np.zeros(S, int), "solve_time": np.zeros(S)}
    status = [""] * S
    search_cells = _Search(engine)
    plane = PlaneSearch(_row_arms(samples), N) if S else None
    mu_prev: np.ndarray | None = None
    with progress_bar(S, "P3′", enabled=progress) as tick:
        for start in range(0, S, STACK):
            sl = slice(start, min(start + STACK, S))
            st = stack(samples.wrench_object[sl], samples.grasp_offsets[sl],
                       tuple(J[sl] for J in samples.jacobians),
                       tuple(b[sl] for b in samples.tau_bias), samples.tau_max, samples.t[sl])
            left = np.ones(sl.stop - start, bool)  # the samples the branch and bound solves
            rows = np.flatnonzero(_plane_rows(st, engine, search))
            if rows.size and plane is not None:
                t0 = perf_counter()
                out = plane.solve(_plane_data(st, rows), gap, max_lps)
                took = np.flatnonzero(out.stage != DEFER)
                at = start + rows[took]
                fields = _plane_fields(out, took, N, gap)
                for i, word in zip(at.tolist(), fields.pop("status").tolist(), strict=True):
                    status[i] = word
                for key, v in fields.items():
                    cols[key][at] = v
                cols["solve_time"][at] = (perf_counter() - t0) / rows.size
                left[rows[took]] = False
            for i in range(sl.stop - start):
                g = start + i
                if left[i]:
                    r = search_cells.solve(samples[g], gap, max_lps, mu_prev, st, i)
                    for key, v in cols.items():
                        v[g] = getattr(r, key)
                    status[g] = r.status
                if np.all(np.isfinite(cols["mu"][g])):
                    mu_prev = cols["mu"][g]
                tick(1)
    return ConsistentSeries(**cols, status=tuple(status))
