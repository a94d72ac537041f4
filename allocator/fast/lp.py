"""P2, P4 and P5 as dense LPs refilled in place, and the warm-started engines that re-solve them.

Each program has two-sided rows ``bl ≤ A x ≤ bu``. Only the numbers change from
sample to sample: each program's A, bu, bl are preallocated and refilled in place
(`LPData`), and one solver workspace per program is updated and re-solved,
warm-started from the previous sample (`Engine`: DAQP's active set, `HighsEngine`:
HiGHS' basis; `make_engine` picks one by a cost model). Used by `allocator.fast.batch`
over a trajectory and by `allocator.fast.monitor` one instant at a time.

Forms (FORMULATIONS.md; a = J_iᵀ h_o^d, c = J_iᵀ h_Δ per joint):
    P2: max Σk  s.t. −τ_max − τ' ≤ a k_i + c α_i ≤ τ_max − τ', Σα = 1, k ≥ 0, α ≥ 0.
    P4: max λ   s.t. Σ G_i h_i − λ h_o^d = 0, −τ_max − τ' ≤ J_iᵀ h_i ≤ τ_max − τ', λ ≥ 0.
    P5: min u   s.t. Σ G_i h_i = h_o^d, J_iᵀ h_i − u τ_max ≤ −τ', J_iᵀ h_i + u τ_max ≥ −τ', u ≥ 0.
Their values equal programs.build_p2 / build_p4 / build_p5_lp solved by any backend.
"""

from __future__ import annotations

from typing import Any

import daqp
import numpy as np

from ..errors import AllocatorError, SolverFailed, SolverNotFound
from ..sample import Sample
from ..solvers.daqp_ import DEFAULTS as DAQP_DEFAULTS
from ..solvers.daqp_ import EQUALITY
from .stacked import ClosedForms, Stacked, Team

DAQP_SETTINGS = {  # DAQP's LP mode is proximal point; these make it agree with HiGHS to ~1e-9
    **DAQP_DEFAULTS,  # the backend's primal tolerance
    "eta_prox": 1e-12,  # proximal stopping tolerance; the default stops ~1e-5 short of λ*
}
# G_i's entries that depend on r_i: (row, column within arm i's block, component of r, sign)
_G_ENTRIES = {3: ((2, 0, 2, 1.0), (2, 1, 0, -1.0)),  # t_y += r_z f_x − r_x f_z
              6: ((3, 1, 2, -1.0), (3, 2, 1, 1.0), (4, 0, 2, 1.0), (4, 2, 0, -1.0),
                  (5, 0, 1, -1.0), (5, 1, 0, 1.0))}  # t += S(r) f


class LPData:
    """One program's DAQP data for S samples: min fᵀx s.t. bl ≤ [x; A x] ≤ bu.

    Subclasses set the constant entries once (`__init__`) and write the numbers
    of each sample in place: `fill` for S samples in stacked form (P4 also has
    `fill_sample`, one `Sample` into row 0 without stacking: the λ* hot path). Entries
    are written through flat indices into ``A`` viewed as (S, m·n).
    Attributes: ``f`` (n,), ``A`` (S, m, n), ``bu``, ``bl`` (S, n + m), ``sense`` (n + m,).
    """

    name = ""

    def __init__(self, team: Team, n: int, m: int, size: int) -> None:
        self.team, self.n, self.m = team, n, m
        self.f = np.zeros(n)
        self.A = np.zeros((size, m, n))
        self.A2 = self.A.reshape(size, m * n)  # a view
        self.bu = np.full((size, n + m), np.inf)
        self.bl = np.full((size, n + m), -np.inf)
        self.sense = np.zeros(n + m, dtype=np.intc)

    def equalities(self, rows: slice) -> None:
        """Mark ``rows`` of A as equalities (bl = bu)."""
        self.sense[self.n + rows.start:self.n + rows.stop] = EQUALITY

    def grasp_blocks(self, row0: int) -> None:
        """Write the constant identity parts of [G_1 … G_N] (rows row0…row0+d, columns of h).

        Also keeps the flat indices of the r_i-dependent entries, for `fill_grasp`.
        """
        d, N = self.team.d, self.team.n_arms
        for i in range(N):
            self.A[:, row0 + np.arange(d), i * d + np.arange(d)] = 1.0
        ent = _G_ENTRIES[d]
        rows = np.array([row0 + e[0] for _ in range(N) for e in ent])
        cols = np.array([i * d + e[1] for i in range(N) for e in ent])
        self._g_flat = rows * self.n + cols
        self._g_src = np.repeat(np.arange(N), len(ent)) * 3 + np.tile([e[2] for e in ent], N)
        self._g_sign = np.tile([e[3] for e in ent], N)

    def fill_grasp(self, r: np.ndarray, S: int) -> None:
        """G_i's r-dependent entries from r (S, N, 3) [m]."""
        self.A2[:S, self._g_flat] = self._g_sign * r.reshape(S, -1)[:, self._g_src]

    def jt_flat(self, row0: int) -> np.ndarray:
        """Flat indices of the stacked J_iᵀ entries, block-diagonal under the h columns."""
        d, team = self.team.d, self.team
        rows = np.repeat(row0 + np.arange(team.n_total), d)
        cols = (team.arm_of_joint[:, None] * d + np.arange(d)).reshape(-1)
        return rows * self.n + cols

    def jt_views(self, row0: int) -> list[np.ndarray]:
        """Views of row 0's A on each arm's J_iᵀ block, for `fill_sample`."""
        d, team = self.team.d, self.team
        return [self.A[0, row0 + a:row0 + a + k, i * d:(i + 1) * d]
                for i, (a, k) in enumerate(zip(team.starts, team.n_joints, strict=True))]

    def fill(self, st: Stacked, cf: ClosedForms | None) -> None:
        """Write the numbers of the samples ``st`` into rows 0…len(st) (P2 needs ``cf``)."""
        raise NotImplementedError

    def dynamic(self) -> np.ndarray:
        """Flat indices (into A[k] of shape (m, n)) of the entries `fill` writes."""
        raise NotImplementedError

    @property
    def pattern(self) -> np.ndarray:
        """(m, n) bool: every entry that can be nonzero (constant ones and those `fill` writes)."""
        out = self.A[0] != 0
        out.reshape(-1)[self.dynamic()] = True
        return out


class P2Data(LPData):
    """P2, joint α with β fixed (x = [k (N), α (N)]); α ≥ 0 unless ``alpha_nonneg=False``."""

    name = "P2"

    def __init__(self, team: Team, size: int, alpha_nonneg: bool = True) -> None:
        N, J = team.n_arms, team.n_total
        super().__init__(team, 2 * N, 1 + J, size)
        self.f[:N] = -1.0
        self.A[:, 0, N:] = 1.0
        self.bu[:, 2 * N] = self.bl[:, 2 * N] = 1.0  # Σα = 1
        self.equalities(slice(0, 1))
        self.bl[:, :N] = 0.0
        if alpha_nonneg:
            self.bl[:, N:2 * N] = 0.0
        rows = 1 + np.arange(J)
        self._k_flat = rows * self.n + team.arm_of_joint
        self._a_flat = rows * self.n + N + team.arm_of_joint

    def fill(self, st: Stacked, cf: ClosedForms | None) -> None:
        """See `LPData.fill`."""
        if cf is None:
            raise AllocatorError("P2 needs the closed forms (a = J_iᵀ h_o^d, c = J_iᵀ h_Δ)")
        S, n = len(st), self.n
        self.A2[:S, self._k_flat] = cf.rate
        self.A2[:S, self._a_flat] = cf.counter
        np.subtract(self.team.tau_max, st.bias, out=self.bu[:S, n + 1:])
        np.subtract(-self.team.tau_max, st.bias, out=self.bl[:S, n + 1:])

    def dynamic(self) -> np.ndarray:
        """See `LPData.dynamic`."""
        return np.concatenate([self._k_flat, self._a_flat])


class P4Data(LPData):
    """P4, the optimal load distribution λ* (x = [h (N·d), λ])."""

    name = "P4"

    def __init__(self, team: Team, size: int) -> None:
        d, N, J = team.d, team.n_arms, team.n_total
        super().__init__(team, N * d + 1, d + J, size)
        self.f[-1] = -1.0
        self.grasp_blocks(0)
        self.equalities(slice(0, d))
        self.bu[:, self.n:self.n + d] = self.bl[:, self.n:self.n + d] = 0.0
        self.bl[:, N * d] = 0.0  # λ ≥ 0
        self._j_flat = self.jt_flat(d)
        self._j_views = self.jt_views(d)

    def fill(self, st: Stacked, cf: ClosedForms | None = None) -> None:
        """See `LPData.fill`."""
        S, n, d = len(st), self.n, self.team.d
        self.fill_grasp(st.grasp_offsets, S)
        np.negative(st.wrench_object, out=self.A[:S, :d, n - 1])
        self.A2[:S, self._j_flat] = st.Jt.reshape(S, -1)
        np.subtract(self.team.tau_max, st.bias, out=self.bu[:S, n + d:])
        np.subtract(-self.team.tau_max, st.bias, out=self.bl[:S, n + d:])

    def dynamic(self) -> np.ndarray:
        """See `LPData.dynamic`."""
        d = self.team.d
        return np.concatenate([self._g_flat, self._j_flat, np.arange(d) * self.n + self.n - 1])

    def fill_sample(self, sample: Sample) -> None:
        """One `Sample` into row 0 (its shapes checked by the caller)."""
        n, d = self.n, self.team.d
        self.A2[0, self._g_flat] = self._g_sign * sample.grasp_offsets.reshape(-1)[self._g_src]
        np.negative(sample.wrench_object, out=self.A[0, :d, n - 1])
        for view, J in zip(self._j_views, sample.jacobians, strict=True):
            view[...] = J.T
        bias = np.concatenate(sample.tau_bias)
        np.subtract(self.team.tau_max, bias, out=self.bu[0, n + d:])
        np.subtract(-self.team.tau_max, bias, out=self.bl[0, n + d:])


class P5Data(LPData):
    """P5 LP, the minimum utilisation u* at the nominal load (x = [h (N·d), u])."""

    name = "P5"

    def __init__(self, team: Team, size: int) -> None:
        d, N, J = team.d, team.n_arms, team.n_total
        super().__init__(team, N * d + 1, d + 2 * J, size)
        self.f[-1] = 1.0
        self.grasp_blocks(0)
        self.equalities(slice(0, d))
        self.A[:, d:d + J, -1] = -team.tau_max
        self.A[:, d + J:, -1] = team.tau_max
        self.bl[:, N * d] = 0.0  # u ≥ 0
        self._j_flat = np.concatenate([self.jt_flat(d), self.jt_flat(d + J)])

    def fill(self, st: Stacked, cf: ClosedForms | None = None) -> None:
        """See `LPData.fill`."""
        S, n, d, J = len(st), self.n, self.team.d, self.team.n_total
        self.fill_grasp(st.grasp_offsets, S)
        Jt = st.Jt.reshape(S, -1)
        self.A2[:S, self._j_flat] = np.concatenate([Jt, Jt], axis=1)
        self.bu[:S, n:n + d] = self.bl[:S, n:n + d] = st.wrench_object
        np.negative(st.bias, out=self.bu[:S, n + d:n + d + J])
        np.negative(st.bias, out=self.bl[:S, n + d + J:])

    def dynamic(self) -> np.ndarray:
        """See `LPData.dynamic`."""
        return np.concatenate([self._g_flat, self._j_flat])


class Engine:
    """A DAQP workspace for one program, re-solved with new numbers, warm-started.

    The first solve sets DAQP up; each later one updates A and the bounds in
    place and starts from the previous active set. A failed warm solve is
    retried cold (DAQP's LP mode on fresh data) before `SolverFailed` is raised,
    and the next solve starts cold. DAQP is dense: an update of A costs
    O(m·n²), so this engine is for small programs (`make_engine`).
    """

    backend = "daqp"

    def __init__(self, data: LPData, **settings: float) -> None:
        self.data = data
        self.settings = {**DAQP_SETTINGS, **settings}
        self._model: Any = None
        self.iterations = 0
        self.cold_retries = 0

    def reset(self) -> None:
        """Start the next solve cold."""
        self._model = None

    def _setup(self, k: int) -> bool:
        dt = self.data
        model = daqp.Model()
        flag, _ = model.setup(np.zeros((dt.n, dt.n)), dt.f, dt.A[k], dt.bu[k], dt.bl[k],
                              dt.sense)
        if flag < 0:  # e.g. a row that no x satisfies: left to the cold solve to report
            return False
        s = model.settings
        s.update(self.settings)
        model.settings = s
        self._model = model
        return True

    def solve(self, k: int = 0, t: float = 0.0) -> np.ndarray:
        """X of the program held at row k of the data (filled by the caller)."""
        dt = self.data
        ready = True
        if self._model is None:
            ready = self._setup(k)
        else:
            self._model.update(A=dt.A[k], bupper=dt.bu[k], blower=dt.bl[k])
        if ready:
            x, _, flag, info = self._model.solve()
            self.iterations += info["iterations"]
            if flag == 1:
                return x
            self._model = None
            self.cold_retries += 1
        x, _, flag, info = daqp.solve(None, dt.f, dt.A[k], dt.bu[k], dt.bl[k], dt.sense,
                                      **self.settings)
        if flag == 1:
            return x
        from ..solvers.daqp_ import EXIT_FLAGS

        raise SolverFailed("daqp", f"{flag} ({EXIT_FLAGS.get(flag, 'unknown')})",
                           why=f"program {dt.name} at t = {t:.4f} s")


class HighsEngine:
    """One persistent HiGHS (dual simplex) for one program, warm-started from the last basis.

    Each solve passes the program's numbers (as arrays, in the fixed sparse pattern
    of `LPData.pattern`) and restarts from the previous optimal basis (HiGHS' hot
    start). Sparse: the cost per solve grows with the number of nonzeros, i.e.
    linearly in the number of arms, but from a floor of ~50 µs per call; it beats
    DAQP's dense update on large programs.
    """

    backend = "highs"

    def __init__(self, data: LPData, **options: Any) -> None:
        import highspy

        from ..solvers.base import quiet_stdout

        self.data, self._hs = data, highspy
        with quiet_stdout():  # the first Highs() prints a banner
            self._h = highspy.Highs()
        self._h.setOptionValue("output_flag", False)
        for key, val in options.items():
            self._h.setOptionValue(key, val)
        rows, cols = np.nonzero(data.pattern.T)  # column-major: cols of A are rows here
        self._start = np.searchsorted(rows, np.arange(data.n + 1)).astype(np.int32)
        self._index = cols.astype(np.int32)
        self._flat = cols * data.n + rows  # positions in A[k].reshape(-1), in CSC order
        self._integrality = np.zeros(data.n, dtype=np.int32)  # all continuous
        self._colwise = int(highspy.MatrixFormat.kColwise)
        self._minimise = int(highspy.ObjSense.kMinimize)
        self._basis: Any = None
        self.iterations = 0
        self.cold_retries = 0

    def reset(self) -> None:
        """Start the next solve without a basis."""
        self._basis = None

    def solve(self, k: int = 0, t: float = 0.0) -> np.ndarray:
        """X of the program held at row k of the data (filled by the caller)."""
        dt, hs, h, n = self.data, self._hs, self._h, self.data.n
        status = h.passModel(n, dt.m, self._index.size, self._colwise, self._minimise, 0.0, dt.f,
                             dt.bl[k, :n], dt.bu[k, :n], dt.bl[k, n:], dt.bu[k, n:],
                             self._start, self._index, dt.A2[k, self._flat], self._integrality)
        if status == hs.HighsStatus.kError:
            raise SolverFailed("highs", "passModel error",
                               why=f"program {dt.name} at t = {t:.4f} s")
        if self._basis is not None:
            h.setBasis(self._basis)
        h.run()
        model_status = h.getModelStatus()
        self.iterations += h.getInfo().simplex_iteration_count
        if model_status == hs.HighsModelStatus.kOptimal:
            self._basis = h.getBasis()
            return np.array(h.getSolution().col_value)
        self._basis = None
        raise SolverFailed("highs", h.modelStatusToString(model_status),
                           why=f"program {dt.name} at t = {t:.4f} s")


# Cost model of one warm re-solve on this project's bench machine [µs] (bench/README.md):
# DAQP refactors its dense data on every update, ≈ DAQP_US_PER_N3 · n³; HiGHS costs
# ≈ HIGHS_US_FLOOR + HIGHS_US_PER_NZ · nnz(A). "auto" takes the cheaper of the two.
DAQP_US_PER_N3 = 3.2e-4
HIGHS_US_FLOOR, HIGHS_US_PER_NZ = 100.0, 0.35


def dense_is_cheaper(data: LPData) -> bool:
    """True if DAQP's estimated re-solve cost is at most HiGHS' (see the cost model above)."""
    nnz = int(data.pattern.sum())
    return DAQP_US_PER_N3 * data.n ** 3 <= HIGHS_US_FLOOR + HIGHS_US_PER_NZ * nnz


def make_engine(data: LPData, backend: str = "auto", **settings: Any) -> Engine | HighsEngine:
    """The engine for one program: ``"daqp"``, ``"highs"``, or ``"auto"``.

    ``"auto"`` takes DAQP where `dense_is_cheaper`, else HiGHS: DAQP for the small
    programs (the paper's team, up to ~16 arms), HiGHS for large ones.
    """
    if backend == "auto":
        backend = "daqp" if dense_is_cheaper(data) else "highs"
    if backend == "daqp":
        return Engine(data, **settings)
    if backend == "highs":
        return HighsEngine(data, **settings)
    raise SolverNotFound(backend, ["auto", "daqp", "highs"], "the fast path's engines")


def solve_samples(engine: Engine | HighsEngine, t: np.ndarray,
                  skip: np.ndarray | None = None) -> np.ndarray:
    """X (S, n) of the engine's rows 0 … S − 1, one after another, warm-started.

    A row the engine cannot solve (``SolverFailed``: infeasible, or a failure) is NaN,
    and the engine is reset so the next row starts cold; rows of ``skip`` are NaN too.
    """
    S = len(t)
    x = np.full((S, engine.data.n), np.nan)
    for k in range(S):
        if skip is not None and skip[k]:
            continue
        try:
            x[k] = engine.solve(k, float(t[k]))
        except SolverFailed:
            engine.reset()
    return x
