"""P3′'s numbers: constants, results, the c_i's moment hull, the cell LP's layout, `stack`.

The cell LP's columns and rows (`_Layout`) and the samples' numbers computed at once for
a whole stack of samples (`stack`, `_Stack`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...programs.joint import P3FixedMoment
from ...programs.stacked import Stacked, Team
from ...sample import Sample
from ...solvers.warm import LPArrays
from ...spatial import force_part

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
    # the rows scaled by 1/τ_max: the unit team's `Torque` rows of P3′ at a fixed moment
    Js = np.concatenate([np.swapaxes(J, 1, 2) for J in jacobians], axis=1) / tm[:, None]
    b = np.concatenate(tau_bias, axis=1) / tm  # (S, nt)
    lp = _fixed_moment(tuple(J.shape[2] for J in jacobians), d, S)
    colk, cola, colw, row_lo, row_hi = lp.torque_rows(
        Stacked(np.asarray(t, float), wrench, offsets, Js, b), mu0, E)
    colk, cola, colw = colk.copy(), cola.copy(), colw.copy()
    row_lo, row_hi = row_lo.copy(), row_hi.copy()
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


_FIXED = threading.local()  # per thread (a Dask worker's threads fill their own arrays)


def _fixed_moment(joints: tuple[int, ...], d: int, size: int) -> P3FixedMoment:
    """The unit team's (τ_max = 1) `P3FixedMoment` for ``size`` samples, kept per team shape."""
    kept: dict[tuple[tuple[int, ...], int], P3FixedMoment] = _FIXED.__dict__.setdefault(
        "programs", {})
    lp = kept.get((joints, d))
    if lp is None or lp.size < size:
        team = Team.of([np.ones(n) for n in joints], d)
        lp = kept[joints, d] = P3FixedMoment(team, max(size, STACK))
    return lp


def _stack_of(sample: Sample) -> _Stack:
    return stack(sample.wrench_object[None], sample.grasp_offsets[None],
                 tuple(J[None] for J in sample.jacobians),
                 tuple(b[None] for b in sample.tau_bias), sample.tau_max,
                 np.array([sample.t]))
