"""The capability programs P0–P3, each defined once as the blocks it stacks.

Each program is a `BlockLP` (`allocator.programs.lp`): its variables, its objective and
its blocks (`allocator.programs.blocks`). The fast engine fills ``size`` samples of it at
once and re-solves them warm; the ``build_*`` functions fill one `Sample` and return it as
a `Program` in the one minimisation form of :mod:`allocator.programs.form`, for any
backend (the reference engine). P4 and P5 (the load distributions) are in
:mod:`allocator.programs.load`.

For a given number of arms, joints, task dimension and options, the matrix pattern of a
program is the same at every sample: only the numbers change.

Notation (FORMULATIONS.md): a_i = J_iᵀ h_o^d, τ'_i the bias torque, τ_max,i the
limits, G_i the grasp matrices, t_Δ = (Σ β_i r_i) × f_o, h_Δ = (0, −t_Δ).
"""

from __future__ import annotations

import numpy as np

from ..errors import AllocatorError
from ..sample import Sample, Samples
from .blocks import (
    Along,
    CounterShare,
    CounterUnit,
    MomentArm,
    MomentShare,
    Rate,
    Shift,
    Sum,
    Torque,
    Variable,
)
from .closed_form import DEFAULT_RULE, capability_p0, disturbance_moment, rule_coefficients
from .form import Program
from .lp import BlockLP
from .stacked import T_DELTA_EPS, ClosedForms, Stacked, Team, closed_forms, stack_one, team_of

__all__ = [
    "T_DELTA_EPS", "P0Data", "P1Data", "P2Data", "P3Data", "P3FixedMoment", "as_samples",
    "build_p0", "build_p1", "build_p2", "build_p3_lp", "p2_alpha", "rule_beta", "t_delta",
]

SUM_TOL = 1e-9  # accepted |Σβ − 1|, |Σα − 1|


# --- helpers ------------------------------------------------------------------------


def _coefficients(v: np.ndarray, n_arms: int, what: str, nonneg: bool = True) -> np.ndarray:
    v = np.asarray(v, float).reshape(-1)
    if v.shape != (n_arms,) or not np.all(np.isfinite(v)):
        raise AllocatorError(f"{what} must be {n_arms} finite numbers, got {v}")
    if abs(v.sum() - 1.0) > SUM_TOL or (nonneg and np.any(v < 0)):
        raise AllocatorError(f"{what} must be {'non-negative and ' if nonneg else ''}"
                             f"sum to 1, got {v}")
    return v


def as_samples(sample: Sample) -> Samples:
    """One `Sample` as a `Samples` of length 1, for the vectorised closed forms."""
    return Samples(t=np.array([sample.t]), wrench_object=sample.wrench_object[None],
                   grasp_offsets=sample.grasp_offsets[None],
                   jacobians=tuple(J[None] for J in sample.jacobians),
                   tau_bias=tuple(b[None] for b in sample.tau_bias), tau_max=sample.tau_max,
                   arm_names=tuple(f"arm{i + 1}" for i in range(sample.n_arms)),
                   tau_centre=tuple(c[None] for c in sample.tau_centre),
                   tau_scale=tuple(s[None] for s in sample.tau_scale),
                   contacts=None if sample.contacts is None else sample.contacts.stacked())


def rule_beta(sample: Sample, rule: str = DEFAULT_RULE) -> np.ndarray:
    """β of a named rule of `closed_form.RULES` (default: β ∝ k from P0), shape (N,)."""
    _, beta = rule_coefficients(rule, capability_p0(as_samples(sample)))
    return beta[0]


def t_delta(sample: Sample, beta: np.ndarray) -> np.ndarray:
    """t_Δ = (Σ β_i r_i) × f_o, shape (3,) [N·m] (`closed_form.disturbance_moment`)."""
    return disturbance_moment(as_samples(sample), np.asarray(beta, float)[None])[0]


# --- the programs ---------------------------------------------------------------------


class P0Data(BlockLP):
    """P0 of every arm at once: max Σ k_i s.t. τ_lower ≤ τ'_i + k_i J_iᵀ h_o^d ≤ τ_upper, k ≥ 0.

    Separable: each k_i at the optimum is arm i's P0 value. x = [k (N)].
    """

    def __init__(self, team: Team, size: int = 1) -> None:
        N = team.n_arms
        super().__init__(team, size, [Variable("k", (N,), 0.0)], [Torque(Rate("k"))],
                         {"k": -1.0}, maximise=True, name="P0")


class P1Data(BlockLP):
    """P1 of every arm at once: max Σ k_i s.t. |τ'_i + k_i a_i + α_i J_iᵀ h_Δ| ≤ τ_max,i, k ≥ 0.

    α and β are the closed forms' (``cf``, their rule or given ones). x = [k (N)].
    """

    def __init__(self, team: Team, size: int = 1) -> None:
        N = team.n_arms
        super().__init__(team, size, [Variable("k", (N,), 0.0)],
                         [Torque(Rate("k"), shift=Shift())], {"k": -1.0}, maximise=True,
                         name="P1")


class P2Data(BlockLP):
    """P2, joint α with β fixed (the closed forms' β): x = [k (N), s (N)].

    max Σ k_i s.t. Σ s_i = ‖t_Δ‖ (`CounterShare`) and
    τ_lower ≤ τ'_i + k_i a_i + s_i J_iᵀ (0, −t_Δ/‖t_Δ‖) ≤ τ_upper (`Torque`), k ≥ 0, and
    s ≥ 0 unless ``alpha_nonneg=False``. s_i = α_i ‖t_Δ‖ [N·m] is the moment arm i applies
    against t_Δ: this is P2 exactly, but scaled, since where t_Δ is tiny the α-free optimum
    needs huge α (internal moments m_i = α_i t_Δ of ordinary size). Where
    ‖t_Δ‖ < `T_DELTA_EPS`, h_Δ = 0 and α has no effect: s = 0 (α = β). Read α with
    `alpha_of`.
    """

    def __init__(self, team: Team, size: int = 1, alpha_nonneg: bool = True) -> None:
        N = team.n_arms
        self.alpha_nonneg = alpha_nonneg
        super().__init__(team, size, [Variable("k", (N,), 0.0), Variable("s", (N,))],
                         [CounterShare("s", alpha_nonneg), Torque(Rate("k"), CounterUnit("s"))],
                         {"k": -1.0}, maximise=True, name="P2" if alpha_nonneg else "P2_free")

    @staticmethod
    def alpha_of(x: np.ndarray, cf: ClosedForms) -> np.ndarray:
        """α (S, N) of solutions x (S, 2N): s / ‖t_Δ‖, or β where t_Δ ≈ 0 (no effect there)."""
        N = cf.beta.shape[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where((cf.t_norm < T_DELTA_EPS)[:, None], cf.beta,
                            x[:, N:2 * N] / cf.t_norm[:, None])


class P3Data(BlockLP):
    """P3 as an LP in (k, m, β), m_i = α_i (−t_Δ(β)) the moment arm i contributes.

    max Σ k_i s.t. Σ m_i + Σ β_i (r_i × f_o) = 0 (`MomentShare`), Σ β = 1 (`Sum`),
    τ_lower ≤ τ'_i + k_i a_i + J_iᵀ (0, m_i) ≤ τ_upper (`Torque`), k ≥ 0, β ≥ 0, and
    m ≥ 0 (``sign=+1``), m ≤ 0 (``sign=−1``) or m free (``sign=0``).

    - m free: in the plane this is P3 exactly (a supremum where t_Δ = 0). In space m_i ∈ R³
      may point anywhere, so it bounds P3 (α_i scalar) from above.
    - α ≥ 0 (plane only): m_i has the sign of −t_Δ; the better of the two sign LPs is P3's
      global optimum.

    x = [k (N), m (N) in the plane or (N, 3) in space [N·m], β (N)].
    """

    def __init__(self, team: Team, size: int = 1, sign: int = 0) -> None:
        if sign not in (1, -1, 0):
            raise AllocatorError(f"sign must be +1, −1 or 0, got {sign}")
        if sign and team.d != 3:
            raise AllocatorError("P3 with α ≥ 0 in space is non-convex (m_i ∥ t_Δ); "
                                 "build the α-free LP, an upper bound")
        N = team.n_arms
        p = 1 if team.d == 3 else 3
        self.p, self.sign = p, sign
        m_lo, m_hi = {1: (0.0, np.inf), -1: (-np.inf, 0.0), 0: (-np.inf, np.inf)}[sign]
        super().__init__(team, size,
                         [Variable("k", (N,), 0.0),
                          Variable("m", (N,) if p == 1 else (N, 3), m_lo, m_hi),
                          Variable("beta", (N,), 0.0)],
                         [MomentShare("m", "beta"), Sum("beta", 1.0),
                          Torque(Rate("k"), MomentArm("m"))],
                         {"k": -1.0}, maximise=True,
                         name={1: "P3_pos", -1: "P3_neg", 0: "P3_free"}[sign])


# --- one sample as a Program (the reference engine) -------------------------------------


class P3FixedMoment(BlockLP):
    """P3′'s joint torques at a fixed moment μ = μ₀ + Eᵀu, in its lifted form (FORMULATIONS.md).

    |τ'_i + k_i a_i + α_i J_iᵀ (0, μ₀) + Σ_q w_iq J_iᵀ (0, E_q)| ≤ τ_max,i over k (N),
    α (N) and w (N, p), w_i = α_i u. The cell LP of `allocator.methods.consistent` adds its
    sharing rows, its McCormick rows and its cell bounds to these rows (`torque_rows`) and
    keeps its own multipliers; the rows themselves are the `Torque` block's.
    """

    def __init__(self, team: Team, size: int = 1, p: int = 2) -> None:
        N = team.n_arms
        self.mu0, self.E = Along("alpha"), Along("w")
        super().__init__(team, size, [Variable("k", (N,)), Variable("alpha", (N,)),
                                      Variable("w", (N, p))],
                         [Torque(Rate("k"), self.mu0, self.E)], {}, maximise=True,
                         name="P3′ fixed moment")

    def torque_rows(self, st: Stacked, mu0: np.ndarray, E: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows at S ≤ size samples: coefficients of k_i, α_i, w_i (per joint) and bounds.

        Args:
            st: the samples.
            mu0: (S, 3) μ₀ [N·m].
            E: (S, p, 3) the hull's basis.

        Returns:
            colk (S, Σn_i), cola (S, Σn_i), colw (S, Σn_i, p), lower and upper (S, Σn_i):
            lower ≤ colk_j k_i + cola_j α_i + colw_j · w_i ≤ upper at joint j of arm i.
        """
        S, n, arm = len(st), self.n, self.team.arm_of_joint
        self.mu0.directions, self.E.directions = mu0, E
        self.fill(st)
        torque = self.blocks[0]
        rows = self.A[:S, torque.row0:torque.row0 + self.team.n_total]
        joints = np.arange(self.team.n_total)
        colk = rows[:, joints, self.column("k")[arm]]
        cola = rows[:, joints, self.column("alpha")[arm]]
        colw = rows[:, joints[:, None], self.column("w").reshape(self.team.n_arms, -1)[arm]]
        a = n + torque.row0
        return (colk, cola, colw, self.bl[:S, a:a + self.team.n_total],
                self.bu[:S, a:a + self.team.n_total])


def _given(sample: Sample, alpha: np.ndarray, beta: np.ndarray) -> tuple[Stacked, ClosedForms]:
    """The sample stacked, and its closed forms with the given α and β."""
    st = stack_one(sample)
    with np.errstate(invalid="ignore", divide="ignore"):
        cf = closed_forms(st, team_of(sample), with_k1=False,
                          coefficients=(np.asarray(alpha, float)[None],
                                        np.asarray(beta, float)[None]))
    return st, cf


def build_p1(sample: Sample, alpha: np.ndarray, beta: np.ndarray) -> Program:
    """P1 for all arms at once (`P1Data`) with the given α and β.

    The program is separable, so each k_i at the optimum is arm i's P1 value. α is
    taken as given (it need not sum to 1; α = 0 gives P0). Unlike the closed form
    (`closed_form.capability_p1`), the LP also finds k_i > 0 when k = 0 is infeasible.
    Variables: ``k`` (N,).
    """
    N = sample.n_arms
    beta = _coefficients(beta, N, "beta")
    alpha = np.asarray(alpha, float).reshape(N)
    lp = P1Data(team_of(sample))
    lp.fill(*_given(sample, alpha, beta))
    return lp.program(alpha=alpha, beta=beta)


def build_p0(sample: Sample, arm: int) -> Program:
    """P0 of one arm, a 1-D LP: max k s.t. |τ'_i + k J_iᵀ h_o^d| ≤ τ_max,i, k ≥ 0."""
    one = Sample(wrench_object=sample.wrench_object, grasp_offsets=sample.grasp_offsets[[arm]],
                 jacobians=(sample.jacobians[arm],), tau_bias=(sample.tau_bias[arm],),
                 tau_max=(sample.tau_max[arm],), t=sample.t)
    lp = P0Data(team_of(one))
    lp.fill(stack_one(one))
    return lp.program(arm=arm)


def build_p2(sample: Sample, beta: np.ndarray | None = None,
             alpha_nonneg: bool = True) -> Program:
    """P2 (`P2Data`), joint α: max Σ k_i over k ≥ 0 and α, β fixed.

    β None takes the default rule (β ∝ k from P0, `rule_beta`). Variables ``k`` (N,) and
    ``s`` (N,), s_i = α_i ‖t_Δ‖ [N·m]; read α with `p2_alpha`.
    """
    N = sample.n_arms
    beta = _coefficients(rule_beta(sample) if beta is None else beta, N, "beta")
    st, cf = _given(sample, beta, beta)
    lp = P2Data(team_of(sample), 1, alpha_nonneg)
    lp.fill(st, cf)
    td = cf.t_delta[0]
    return lp.program(beta=beta, t_delta=td, t_norm=float(np.linalg.norm(td)),
                      alpha_nonneg=alpha_nonneg)


def p2_alpha(program: Program, x: np.ndarray) -> np.ndarray:
    """α of a P2 solution: s / ‖t_Δ‖, or β where t_Δ ≈ 0 (α has no effect there)."""
    t_norm = program.meta["t_norm"]
    if t_norm < T_DELTA_EPS:
        return np.asarray(program.meta["beta"], float).copy()
    return program.part(x, "s") / t_norm


def build_p3_lp(sample: Sample, alpha_nonneg: bool = False, sign: int = 1) -> Program:
    """P3 as an LP in (k, m, β) (`P3Data`): m free, or with α ≥ 0 (plane only) of ``sign``.

    Variables: ``k`` (N,), ``m`` (N,) in the plane or (N, 3) in space [N·m], ``beta`` (N,).
    """
    if alpha_nonneg and sample.d != 3:
        raise AllocatorError("P3 with α ≥ 0 in space is non-convex (m_i ∥ t_Δ); "
                             "build the α-free LP, an upper bound")
    if alpha_nonneg and sign not in (1, -1):
        raise AllocatorError(f"sign must be +1 or −1, got {sign}")
    lp = P3Data(team_of(sample), 1, sign if alpha_nonneg else 0)
    lp.fill(stack_one(sample))
    return lp.program(alpha_nonneg=alpha_nonneg, sign=sign if alpha_nonneg else 0)
