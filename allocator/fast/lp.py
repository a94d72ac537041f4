"""P2, P4 and P5 as dense LPs refilled in place, on the warm engines of `allocator.solvers.warm`.

Each program has two-sided rows ``bl ≤ A x ≤ bu``. Only the numbers change from
sample to sample: each program's A, bu, bl are preallocated and refilled in place
(`LPData`, an `allocator.solvers.warm.LPArrays` that knows the team), and one warm
engine per program (`DaqpEngine`, `HighsEngine`; `make_engine` picks one by a cost
model) re-solves it from the previous sample's answer, with the layer's one policy
(its feasibility check, its cold HiGHS, its outcome per solve). Used by
`allocator.fast.loop` over a trajectory and by `allocator.fast.monitor` one instant
at a time.

Forms (FORMULATIONS.md; a = J_iᵀ h_o^d, c = J_iᵀ h_Δ per joint):
    P2: max Σk  s.t. −τ_max − τ' ≤ a k_i + c α_i ≤ τ_max − τ', Σα = 1, k ≥ 0, α ≥ 0.
    P4: max λ   s.t. Σ G_i h_i − λ h_o^d = 0, −τ_max − τ' ≤ J_iᵀ h_i ≤ τ_max − τ', λ ≥ 0.
    P5: min u   s.t. Σ G_i h_i = h_o^d, J_iᵀ h_i − u τ_max ≤ −τ', J_iᵀ h_i + u τ_max ≥ −τ', u ≥ 0.
Their values equal programs.build_p2 / build_p4 / build_p5_lp solved by any backend.
"""

from __future__ import annotations

import numpy as np

from ..errors import AllocatorError
from ..sample import Sample
from ..solvers.daqp_ import EQUALITY
from ..solvers.warm import (
    DAQP_SETTINGS,
    DaqpEngine,
    HighsEngine,
    LPArrays,
    WarmEngine,
    dense_is_cheaper,
    make_engine,
)
from .stacked import ClosedForms, Stacked, Team

__all__ = ["DAQP_SETTINGS", "EQUALITY", "G_ENTRIES", "DaqpEngine", "HighsEngine", "LPData",
           "P2Data", "P4Data", "P5Data", "WarmEngine", "dense_is_cheaper", "make_engine"]

# G_i's entries that depend on r_i: (row, column within arm i's block, component of r, sign)
G_ENTRIES = {3: ((2, 0, 2, 1.0), (2, 1, 0, -1.0)),  # t_y += r_z f_x − r_x f_z
              6: ((3, 1, 2, -1.0), (3, 2, 1, 1.0), (4, 0, 2, 1.0), (4, 2, 0, -1.0),
                  (5, 0, 1, -1.0), (5, 1, 0, 1.0))}  # t += S(r) f


class LPData(LPArrays):
    """One program's data for S samples of a team: min fᵀx s.t. bl ≤ [x; A x] ≤ bu.

    Subclasses set the constant entries once (`__init__`) and write the numbers
    of each sample in place: `fill` for S samples in stacked form (P4 also has
    `fill_sample`, one `Sample` into row 0 without stacking: the λ* hot path). Entries
    are written through flat indices into ``A`` viewed as (S, m·n).
    Attributes: those of `LPArrays`, and ``team``.
    """

    name = ""

    def __init__(self, team: Team, n: int, m: int, size: int) -> None:
        super().__init__(n, m, size)
        self.team = team

    def grasp_blocks(self, row0: int) -> None:
        """Write the constant identity parts of [G_1 … G_N] (rows row0…row0+d, columns of h).

        Also keeps the flat indices of the r_i-dependent entries, for `fill_grasp`.
        """
        d, N = self.team.d, self.team.n_arms
        for i in range(N):
            self.A[:, row0 + np.arange(d), i * d + np.arange(d)] = 1.0
        ent = G_ENTRIES[d]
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
    maximise = True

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
        # β is NaN where K0 = inf (inf/inf): t_Δ, hence h_Δ, is undefined and α has no
        # effect there (as in the reference scaling, fast.series.P2sData): c = 0
        self.A2[:S, self._a_flat] = np.where(np.isfinite(cf.counter), cf.counter, 0.0)
        np.subtract(self.team.tau_max, st.bias, out=self.bu[:S, n + 1:])
        np.subtract(-self.team.tau_max, st.bias, out=self.bl[:S, n + 1:])

    def dynamic(self) -> np.ndarray:
        """See `LPData.dynamic`."""
        return np.concatenate([self._k_flat, self._a_flat])


class P4Data(LPData):
    """P4, the optimal load distribution λ* (x = [h (N·d), λ])."""

    name = "P4"
    maximise = True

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


