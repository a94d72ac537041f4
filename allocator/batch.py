"""The fast path: every metric over many samples, programs built once and refilled in place.

Shared by the whole-trajectory path (`batch_metrics`) and the online monitor
(`allocator.monitor`). The team's joints are stacked: ``Jt`` holds J_iᵀ of every
arm one below the other, shape (S, Σn_i, d), ``bias`` holds τ'_i, (S, Σn_i).

- P0 and P1 by their closed form (capability.py), over all samples at once,
  with the per-arm minimum taken over joint segments (one call for all arms).
- P2 (α ≥ 0, β from the P0-proportional rule), P4 (λ*) and P5 (u*) as dense LPs
  with two-sided rows ``bl ≤ A x ≤ bu``. Only the numbers change from sample to
  sample: each program's A, bu, bl are preallocated and refilled in place, and
  one DAQP workspace (`daqp.Model`) per program is updated and re-solved,
  warm-started from the previous sample's active set.
- One block-sparse LP over all samples was measured against these many small
  ones and is slower by two orders of magnitude (bench/bench_block.py), so it
  is not used.

Forms (FORMULATIONS.md; a = J_iᵀ h_o^d, c = J_iᵀ h_Δ per joint):
    P2: max Σk  s.t. −τ_max − τ' ≤ a k_i + c α_i ≤ τ_max − τ', Σα = 1, k ≥ 0, α ≥ 0.
    P4: max λ   s.t. Σ G_i h_i − λ h_o^d = 0, −τ_max − τ' ≤ J_iᵀ h_i ≤ τ_max − τ', λ ≥ 0.
    P5: min u   s.t. Σ G_i h_i = h_o^d, J_iᵀ h_i − u τ_max ≤ −τ', J_iᵀ h_i + u τ_max ≥ −τ', u ≥ 0.
Their values equal programs.build_p2 / build_p4 / build_p5_lp solved by any backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import daqp
import numpy as np

from .capability import DEFAULT_RULE, RATE_EPS, rule_coefficients
from .certify import Certification, certify_wrenches
from .errors import AllocatorError, SolverFailed
from .sample import Sample, Samples

DAQP_SETTINGS = {  # DAQP's LP mode is proximal point; these make it agree with HiGHS to ~1e-9
    "primal_tol": 1e-9,  # [row units], DAQP's default 1e-6 is looser than our checks
    "eta_prox": 1e-12,  # proximal stopping tolerance; the default stops ~1e-5 short of λ*
}
EQUALITY = 5  # DAQP's sense flag of an equality row
CHUNK = 2048  # samples whose LP data are held at once by `batch_metrics` (bounds memory)
# G_i's entries that depend on r_i: (row, column within arm i's block, component of r, sign)
_G_ENTRIES = {3: ((2, 0, 2, 1.0), (2, 1, 0, -1.0)),  # t_y += r_z f_x − r_x f_z
              6: ((3, 1, 2, -1.0), (3, 2, 1, 1.0), (4, 0, 2, 1.0), (4, 2, 0, -1.0),
                  (5, 0, 1, -1.0), (5, 1, 0, 1.0))}  # t += S(r) f


@dataclass(frozen=True)
class Team:
    """The shape of a team: joints per arm, task dimension and torque limits.

    Attributes:
        d: task dimension, 3 or 6.
        n_joints: n_i per arm.
        tau_max: (Σn_i,) [N·m], stacked.
        starts: (N,) index of each arm's first joint in the stack.
        arm_of_joint: (Σn_i,) the arm each stacked joint belongs to.
        arm_names: per arm.
    """

    d: int
    n_joints: tuple[int, ...]
    tau_max: np.ndarray
    starts: np.ndarray
    arm_of_joint: np.ndarray
    arm_names: tuple[str, ...]

    @classmethod
    def of(cls, tau_max: Sequence[np.ndarray], d: int,
           arm_names: Sequence[str] | None = None) -> Team:
        """The team with limits ``tau_max`` (one (n_i,) array per arm) in task dimension d."""
        if d not in (3, 6):
            raise AllocatorError(f"task dimension must be 3 or 6, got {d}")
        tm = [np.asarray(t, float).reshape(-1) for t in tau_max]
        if not tm or any(t.size == 0 for t in tm):
            raise AllocatorError("a team needs at least one arm with at least one joint")
        if any(np.any(~(t > 0)) or not np.all(np.isfinite(t)) for t in tm):
            raise AllocatorError("torque limits τ_max must be finite and positive")
        n = tuple(t.size for t in tm)
        names = tuple(arm_names) if arm_names is not None else tuple(
            f"arm{i + 1}" for i in range(len(n)))
        if len(names) != len(n):
            raise AllocatorError(f"{len(names)} arm names for {len(n)} arms")
        starts = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.intp)
        return cls(d, n, np.concatenate(tm), starts, np.repeat(np.arange(len(n)), n), names)

    @property
    def n_arms(self) -> int:
        """N."""
        return len(self.n_joints)

    @property
    def n_total(self) -> int:
        """Σ n_i."""
        return int(self.tau_max.size)


@dataclass(frozen=True)
class Stacked:
    """Samples with the arms' joints stacked (see the module docstring).

    Attributes:
        t: (S,) [s]. wrench_object: (S, d) h_o^d [N, N·m]. grasp_offsets: (S, N, 3) r_i [m].
        Jt: (S, Σn_i, d) J_iᵀ stacked. bias: (S, Σn_i) τ'_i [N·m].
    """

    t: np.ndarray
    wrench_object: np.ndarray
    grasp_offsets: np.ndarray
    Jt: np.ndarray
    bias: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def rows(self, sl: slice) -> Stacked:
        """The samples ``sl``."""
        return Stacked(self.t[sl], self.wrench_object[sl], self.grasp_offsets[sl], self.Jt[sl],
                       self.bias[sl])


def team_of(samples: Samples | Sample) -> Team:
    """The `Team` of a `Samples` or a `Sample`."""
    names = getattr(samples, "arm_names", None)
    return Team.of(samples.tau_max, samples.d, names)


def stack(samples: Samples) -> Stacked:
    """A `Samples` in stacked form."""
    return Stacked(np.asarray(samples.t, float), np.asarray(samples.wrench_object, float),
                   np.asarray(samples.grasp_offsets, float),
                   np.concatenate([J.transpose(0, 2, 1) for J in samples.jacobians], axis=1),
                   np.concatenate(samples.tau_bias, axis=1))


def stack_one(sample: Sample) -> Stacked:
    """One `Sample` as a `Stacked` of length 1."""
    return Stacked(np.array([sample.t], float), np.asarray(sample.wrench_object, float)[None],
                   np.asarray(sample.grasp_offsets, float)[None],
                   np.concatenate([J.T for J in sample.jacobians])[None],
                   np.concatenate(sample.tau_bias)[None])


# --- P0, P1: closed forms over joint segments -------------------------------------------


def scale_limit_segments(bias: np.ndarray, rate: np.ndarray, team: Team) -> np.ndarray:
    """capability.scale_limit per arm over stacked joints: max k ≥ 0, |bias + k rate| ≤ τ_max.

    Args:
        bias: (S, Σn_i) [N·m].
        rate: (S, Σn_i) [N·m per unit k].
        team: the arms' joint segments and τ_max.

    Returns:
        (S, N): the largest k per arm; +inf if unbounded; NaN where no k ≥ 0 is feasible.
    """
    return _Rates(rate).limit(bias, team)


class _Rates:
    """The parts of capability.scale_limit that depend on the rate only, shared by P0 and P1."""

    def __init__(self, rate: np.ndarray) -> None:
        absr = np.abs(rate)
        self.active = absr > RATE_EPS
        self.all_active = bool(self.active.all())
        self.inv = 1.0 / (absr if self.all_active else np.where(self.active, absr, 1.0))
        self.sign = np.sign(rate)

    def limit(self, bias: np.ndarray, team: Team) -> np.ndarray:
        """Largest k per arm for ``bias`` (S, Σn_i) [N·m].

        Joint j allows k in [(−τ_j − sign(a_j) b_j)/|a_j|, (τ_j − sign(a_j) b_j)/|a_j|]
        (all k or none where a_j = 0); k is the upper end if the arm's interval meets k ≥ 0.
        """
        shifted = self.sign * bias
        upper = (team.tau_max - shifted) * self.inv
        lower = (-team.tau_max - shifted) * self.inv
        if not self.all_active:
            upper = np.where(self.active, upper, np.inf)
            lower = np.where(self.active, lower, -np.inf)
        k_hi = np.minimum.reduceat(upper, team.starts, axis=1)
        k_lo = np.maximum(np.maximum.reduceat(lower, team.starts, axis=1), 0.0)
        feasible = k_hi >= k_lo
        if not self.all_active:
            idle = ~self.active & (np.abs(bias) > team.tau_max * (1 + 1e-12))
            feasible &= ~np.logical_or.reduceat(idle, team.starts, axis=1)
        return np.where(feasible, k_hi, np.nan)


@dataclass(frozen=True)
class ClosedForms:
    """P0 and P1 at S samples, and the numbers P2 reuses.

    Attributes:
        k0, k1: (S, N) k_i of P0 and of P1 under the rule. alpha, beta: (S, N) the rule's α, β.
        rate: (S, Σn_i) a = J_iᵀ h_o^d. counter: (S, Σn_i) c = J_iᵀ h_Δ [N·m].
        t_delta: (S, 3) t_Δ = (Σ β_i r_i) × f_o [N·m].
    """

    k0: np.ndarray
    k1: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    rate: np.ndarray
    counter: np.ndarray
    t_delta: np.ndarray


def _beta_rule(rule: str, k0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """capability.rule_coefficients, with the default rule (β ∝ k0, α = β) inlined for speed."""
    if rule != "prop":
        return rule_coefficients(rule, k0)
    total = k0.sum(axis=1, keepdims=True)
    positive = total > 0  # False for NaN: uniform β, as capability._proportional
    beta = np.where(positive, k0 / np.where(positive, total, 1.0), 1.0 / k0.shape[1])
    return beta, beta


def closed_forms(st: Stacked, team: Team, rule: str = DEFAULT_RULE,
                 with_k1: bool = True) -> ClosedForms:
    """k_i of P0 and of P1 (named rule of capability.RULES) at every sample of ``st``.

    P1's counter-wrench is h_Δ = (0, −t_Δ), t_Δ = (Σ β_i r_i) × f_o. Without
    ``with_k1`` only what P2 needs is computed (``k1`` is then NaN).
    """
    h = st.wrench_object
    rate = (st.Jt @ h[:, :, None])[:, :, 0]  # a = J_iᵀ h_o^d [N·m]
    rates = _Rates(rate)
    k0 = rates.limit(st.bias, team)
    alpha, beta = _beta_rule(rule, k0)
    delta = (beta[:, None, :] @ st.grasp_offsets)[:, 0]  # Σ β_i r_i [m]
    if team.d == 3:  # f_o = (f_x, 0, f_z); only t_y enters the plane
        td = np.zeros((len(st), 3))
        td[:, 0] = delta[:, 1] * h[:, 1]
        td[:, 1] = delta[:, 2] * h[:, 0] - delta[:, 0] * h[:, 1]
        td[:, 2] = -delta[:, 1] * h[:, 0]
        counter = st.Jt[:, :, 2] * -td[:, 1:2]  # c = J_iᵀ (0, 0, −t_y)
    else:
        f = h[:, :3]
        td = np.stack([delta[:, 1] * f[:, 2] - delta[:, 2] * f[:, 1],
                       delta[:, 2] * f[:, 0] - delta[:, 0] * f[:, 2],
                       delta[:, 0] * f[:, 1] - delta[:, 1] * f[:, 0]], axis=1)
        counter = -(st.Jt[:, :, 3:] @ td[:, :, None])[:, :, 0]  # c = J_iᵀ (0, −t_Δ)
    k1 = (rates.limit(st.bias + alpha[:, team.arm_of_joint] * counter, team) if with_k1
          else np.full_like(k0, np.nan))
    return ClosedForms(k0, k1, alpha, beta, rate, counter, td)


# --- LPs: preallocated data, refilled in place -------------------------------------------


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
        from .solvers.daqp_ import EXIT_FLAGS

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

        from .solvers.base import quiet_stdout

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
    from .errors import SolverNotFound

    raise SolverNotFound(backend, ["auto", "daqp", "highs"], "the fast path's engines")


# --- the whole trajectory ---------------------------------------------------------------


@dataclass(frozen=True)
class BatchMetrics:
    """Every metric at every sample (FORMULATIONS.md names; study column names in `columns`).

    Attributes:
        t: (S,) [s]. arm_names: per arm.
        k0, k1: (S, N) k_i of P0 and P1 (rule ``rule``). K0, K1: (S,) their sums.
        alpha, beta: (S, N) the rule's coefficients (β ∝ k from P0 by default).
        K_alpha: (S,) P2 (α ≥ 0, β from the rule). k_alpha, alpha_opt: (S, N) its k and α.
        lambda_opt: (S,) λ* of P4. wrenches_lambda: (S, N, d) its h_i at scale λ*.
        u_opt: (S,) u* of P5. wrenches_u: (S, N, d) its h_i at the nominal load.
        certification_lambda, certification_u: the allocations h_i/λ* and u*'s h_i
            evaluated at the nominal load (certify.Certification).
        times: seconds spent per stage.
        iterations: solver iterations per program, summed over samples.
        backends: the engine used per program.
    """

    t: np.ndarray
    arm_names: tuple[str, ...]
    rule: str
    k0: np.ndarray
    k1: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    K_alpha: np.ndarray
    k_alpha: np.ndarray
    alpha_opt: np.ndarray
    lambda_opt: np.ndarray
    wrenches_lambda: np.ndarray
    u_opt: np.ndarray
    wrenches_u: np.ndarray
    certification_lambda: Certification
    certification_u: Certification
    times: dict[str, float] = field(default_factory=dict)
    iterations: dict[str, int] = field(default_factory=dict)
    backends: dict[str, str] = field(default_factory=dict)

    @property
    def K0(self) -> np.ndarray:
        """Σ k_i of P0, (S,)."""
        return self.k0.sum(axis=1)

    @property
    def K1(self) -> np.ndarray:
        """Σ k_i of P1, (S,)."""
        return self.k1.sum(axis=1)

    def columns(self) -> dict[str, np.ndarray]:
        """Study columns: K0, K1, K_alpha, lambda_opt, u_opt and per-arm k0_/k1_<arm>."""
        out = {"K0": self.K0, "K1": self.K1, "K_alpha": self.K_alpha,
               "lambda_opt": self.lambda_opt, "u_opt": self.u_opt}
        for i, name in enumerate(self.arm_names):
            out[f"k0_{name}"] = self.k0[:, i]
            out[f"k1_{name}"] = self.k1[:, i]
        return out


def batch_metrics(samples: Samples, rule: str = DEFAULT_RULE, chunk: int = CHUNK,
                  backend: str = "auto", **settings: Any) -> BatchMetrics:
    """k_i, K0, K1, P2, λ*, u* and the certified allocations at every sample.

    The closed forms run over all samples at once; the LPs run sample by sample
    on warm-started DAQP workspaces, their data filled ``chunk`` samples at a
    time (so memory stays bounded for long trajectories).

    Args:
        samples: the trajectory (states.build_samples, or any arrays).
        rule: the K1 rule (capability.RULES); P2's β is the rule's β.
        chunk: samples per fill of the LP data.
        backend: the LP engine, ``"auto"``, ``"daqp"`` or ``"highs"`` (`make_engine`).
        **settings: the engine's settings (DAQP's override `DAQP_SETTINGS`).

    Raises:
        SolverFailed: an LP failed at some sample (its time is in the message).
    """
    team, times = team_of(samples), {}
    t0 = perf_counter()
    st = stack(samples)
    times["stack"] = perf_counter() - t0
    t0 = perf_counter()
    cf = closed_forms(st, team, rule)
    times["closed_forms"] = perf_counter() - t0
    S, size = len(st), max(1, min(chunk, len(st)))
    engines = {D.name: make_engine(D(team, size), backend, **settings)
               for D in (P2Data, P4Data, P5Data)}
    x = {name: np.empty((S, e.data.n)) for name, e in engines.items()}
    times.update({name: 0.0 for name in engines})
    for start in range(0, S, size):
        sl = slice(start, min(S, start + size))
        part, cf_part = st.rows(sl), _rows(cf, sl)
        for name, eng in engines.items():
            t0 = perf_counter()
            eng.data.fill(part, cf_part)
            out = x[name]
            for k in range(sl.stop - sl.start):
                out[start + k] = eng.solve(k, float(part.t[k]))
            times[name] += perf_counter() - t0
    t0 = perf_counter()
    N, d = team.n_arms, team.d
    lam, u = x["P4"][:, -1], x["P5"][:, -1]
    h_lam = x["P4"][:, :N * d].reshape(S, N, d)
    h_u = x["P5"][:, :N * d].reshape(S, N, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        cert_lam = certify_wrenches(samples, h_lam / lam[:, None, None], lam, "lambda_opt")
    cert_u = certify_wrenches(samples, h_u, u, "u_opt", claimed=u <= 1.0)
    times["certify"] = perf_counter() - t0
    return BatchMetrics(st.t, team.arm_names, rule, cf.k0, cf.k1, cf.alpha, cf.beta,
                        x["P2"][:, :N].sum(axis=1), x["P2"][:, :N], x["P2"][:, N:], lam, h_lam,
                        u, h_u, cert_lam, cert_u, times,
                        {name: e.iterations for name, e in engines.items()},
                        {name: e.backend for name, e in engines.items()})


def _rows(cf: ClosedForms, sl: slice) -> ClosedForms:
    return ClosedForms(*(getattr(cf, f)[sl] for f in ClosedForms.__dataclass_fields__))
