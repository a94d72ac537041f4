"""The allocation programs P0–P5 as plain data: build once, then hand to any backend.

Every program is a `Program` in the one minimisation form of
:mod:`allocator.programs.form`: min ½ xᵀ P x + cᵀ x + c0 s.t. A_eq x = b_eq,
A_ub x ≤ b_ub, lb ≤ x ≤ ub and second-order cones. P0–P3 (the capabilities) are
built here; P4 and P5 (the load distributions, with `Friction`) are built in
:mod:`allocator.programs.load` and importable from here too.

The builders take a `Sample` (arrays only). For a given number of arms, joints,
task dimension and options, the matrix pattern of a program is the same at every
sample: only the numbers change (dense storage, structural zeros included).

Notation (FORMULATIONS.md): a_i = J_iᵀ h_o^d, τ'_i the bias torque, τ_max,i the
limits, G_i the grasp matrices, t_Δ = (Σ β_i r_i) × f_o, h_Δ = (0, −t_Δ).
"""

from __future__ import annotations

import numpy as np

from ..errors import AllocatorError
from ..sample import Sample, Samples
from ..spatial import force_part, moment_wrench
from .closed_form import DEFAULT_RULE, capability_p0, disturbance_moment, rule_coefficients
from .form import Program, stacked_limits, torque_rows, variable_layout

__all__ = [
    "as_samples", "build_p0", "build_p1", "build_p2", "build_p3_lp", "p2_alpha", "rule_beta",
    "t_delta",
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
                   arm_names=tuple(f"arm{i + 1}" for i in range(sample.n_arms)))


def rule_beta(sample: Sample, rule: str = DEFAULT_RULE) -> np.ndarray:
    """β of a named rule of `closed_form.RULES` (default: β ∝ k from P0), shape (N,)."""
    _, beta = rule_coefficients(rule, capability_p0(as_samples(sample)))
    return beta[0]


def t_delta(sample: Sample, beta: np.ndarray) -> np.ndarray:
    """t_Δ = (Σ β_i r_i) × f_o, shape (3,) [N·m] (`closed_form.disturbance_moment`)."""
    return disturbance_moment(as_samples(sample), np.asarray(beta, float)[None])[0]


# --- P0, P1, P2: capabilities with given or joint α -----------------------------------


def build_p1(sample: Sample, alpha: np.ndarray, beta: np.ndarray) -> Program:
    """P1 for all arms at once: max Σ k_i s.t. |τ'_i + k_i a_i + α_i J_iᵀ h_Δ| ≤ τ_max,i, k ≥ 0.

    The program is separable, so each k_i at the optimum is arm i's P1 value. α is
    taken as given (it need not sum to 1; α = 0 gives P0). Unlike the closed form
    (capability.capability_p1), the LP also finds k_i > 0 when k = 0 is infeasible.
    Variables: ``k`` (N,).
    """
    N = sample.n_arms
    beta = _coefficients(beta, N, "beta")
    alpha = np.asarray(alpha, float).reshape(N)
    h_delta = moment_wrench(-t_delta(sample, beta), sample.d)
    layout, n = variable_layout(("k", (N,)))
    bias, tmax, rows = stacked_limits(sample)
    T = np.zeros((bias.size, n))
    bias = bias.copy()
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ sample.wrench_object
        bias[sl] += alpha[i] * (J.T @ h_delta)
    A_ub, b_ub = torque_rows(T, bias, tmax)
    return Program(name="P1", sense="max", c=-np.ones(n), A_eq=np.zeros((0, n)),
                   b_eq=np.zeros(0), A_ub=A_ub, b_ub=b_ub, lb=np.zeros(n),
                   ub=np.full(n, np.inf), layout=layout, meta={"alpha": alpha, "beta": beta})


def build_p0(sample: Sample, arm: int) -> Program:
    """P0 of one arm, a 1-D LP: max k s.t. |τ'_i + k J_iᵀ h_o^d| ≤ τ_max,i, k ≥ 0."""
    J, b, tm = sample.jacobians[arm], sample.tau_bias[arm], sample.tau_max[arm]
    A_ub, b_ub = torque_rows((J.T @ sample.wrench_object)[:, None], b, tm)
    return Program(name="P0", sense="max", c=-np.ones(1), A_eq=np.zeros((0, 1)),
                   b_eq=np.zeros(0), A_ub=A_ub, b_ub=b_ub, lb=np.zeros(1),
                   ub=np.full(1, np.inf), layout={"k": (slice(0, 1), ())}, meta={"arm": arm})


T_DELTA_EPS = 1e-12  # ‖t_Δ‖ [N·m] below which h_Δ = 0 and α has no effect


def build_p2(sample: Sample, beta: np.ndarray | None = None,
             alpha_nonneg: bool = True) -> Program:
    """P2, joint α: max Σ k_i over k ≥ 0 and α.

    s.t. |τ'_i + k_i J_iᵀ h_o^d + α_i J_iᵀ h_Δ| ≤ τ_max,i for every arm, Σ α_i = 1,
    and α ≥ 0 when ``alpha_nonneg`` (else α free: opposing internal moments allowed).
    β is fixed; None takes the default rule (β ∝ k from P0, `rule_beta`).

    The variables are ``k`` (N,) and ``s`` (N,), s_i = α_i ‖t_Δ‖ [N·m], the moment
    arm i applies against t_Δ: the counter term is s_i J_iᵀ (0, −t_Δ/‖t_Δ‖) and
    Σ s_i = ‖t_Δ‖. This is P2 exactly, but scaled: where t_Δ is tiny the α-free
    optimum needs huge α (internal moments m_i = α_i t_Δ of ordinary size), which
    leaves α's program ill-conditioned. Read α with `p2_alpha`. Where
    ‖t_Δ‖ < `T_DELTA_EPS`, h_Δ = 0 and α has no effect; s is fixed at 0 (α = β).
    """
    N = sample.n_arms
    beta = _coefficients(rule_beta(sample) if beta is None else beta, N, "beta")
    td = t_delta(sample, beta)
    t_norm = float(np.linalg.norm(td))
    active = t_norm >= T_DELTA_EPS
    h_unit = moment_wrench(-td / t_norm if active else np.zeros(3), sample.d)
    layout, n = variable_layout(("k", (N,)), ("s", (N,)))
    bias, tmax, rows = stacked_limits(sample)
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ sample.wrench_object
        T[sl, N + i] = J.T @ h_unit
    A_ub, b_ub = torque_rows(T, bias, tmax)
    A_eq = np.concatenate([np.zeros(N), np.ones(N)])[None]
    if active:
        lb_s = np.zeros(N) if alpha_nonneg else np.full(N, -np.inf)
        ub_s = np.full(N, np.inf)
    else:
        lb_s = ub_s = np.zeros(N)
    lb = np.concatenate([np.zeros(N), lb_s])
    ub = np.concatenate([np.full(N, np.inf), ub_s])
    c = np.concatenate([-np.ones(N), np.zeros(N)])
    return Program(name="P2" if alpha_nonneg else "P2_free", sense="max", c=c, A_eq=A_eq,
                   b_eq=np.array([t_norm if active else 0.0]), A_ub=A_ub, b_ub=b_ub, lb=lb,
                   ub=ub, layout=layout, meta={"beta": beta, "t_delta": td, "t_norm": t_norm,
                         "alpha_nonneg": alpha_nonneg})


def p2_alpha(program: Program, x: np.ndarray) -> np.ndarray:
    """α of a P2 solution: s / ‖t_Δ‖, or β where t_Δ ≈ 0 (α has no effect there)."""
    t_norm = program.meta["t_norm"]
    if t_norm < T_DELTA_EPS:
        return np.asarray(program.meta["beta"], float).copy()
    return program.part(x, "s") / t_norm


# --- P3: joint α and β, exact LP reformulation ----------------------------------------


def build_p3_lp(sample: Sample, alpha_nonneg: bool = False, sign: int = 1) -> Program:
    """P3 as an LP in (k, m, β), with m_i = α_i (−t_Δ(β)) the moment arm i contributes.

    max Σ k_i s.t. |τ'_i + k_i J_iᵀ h_o^d + J_iᵀ (0, m_i)| ≤ τ_max,i,
    Σ m_i = −t_Δ(β) = −Σ β_i (r_i × f_o), Σ β = 1, β ≥ 0, k ≥ 0.

    - α free: m free. In the plane this is P3 exactly (a supremum where t_Δ = 0).
      In space m_i ∈ R³ may point anywhere, so it bounds P3 (α_i scalar) from above.
    - α ≥ 0 (plane only): m_i has the sign of −t_Δ; ``sign = +1`` is m ≥ 0,
      ``sign = −1`` is m ≤ 0. The better of the two LPs is P3's global optimum.

    Variables: ``k`` (N,), ``m`` (N,) in the plane or (N, 3) in space [N·m], ``beta`` (N,).
    """
    N, d = sample.n_arms, sample.d
    if alpha_nonneg and d != 3:
        raise AllocatorError("P3 with α ≥ 0 in space is non-convex (m_i ∥ t_Δ); "
                             "build the α-free LP, an upper bound")
    if alpha_nonneg and sign not in (1, -1):
        raise AllocatorError(f"sign must be +1 or −1, got {sign}")
    p = 1 if d == 3 else 3
    mom_rows = [2] if d == 3 else [3, 4, 5]  # moment rows of the task wrench
    layout, n = variable_layout(("k", (N,)), ("m", (N,) if p == 1 else (N, 3)), ("beta", (N,)))
    bias, tmax, rows = stacked_limits(sample)
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(sample.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ sample.wrench_object
        T[sl, N + p * i:N + p * (i + 1)] = J[mom_rows].T
    A_ub, b_ub = torque_rows(T, bias, tmax)
    r_cross_f = np.cross(sample.grasp_offsets, force_part(sample.wrench_object))  # (N, 3)
    A_eq = np.zeros((p + 1, n))
    A_eq[:p, N:N + p * N] = np.tile(np.eye(p), N)  # Σ m_i
    A_eq[:p, N + p * N:] = (r_cross_f[:, [1]] if p == 1 else r_cross_f).T  # + t_Δ(β)
    A_eq[p, N + p * N:] = 1.0
    b_eq = np.concatenate([np.zeros(p), [1.0]])
    lb = np.concatenate([np.zeros(N), np.full(p * N, -np.inf), np.zeros(N)])
    ub = np.full(n, np.inf)
    if alpha_nonneg:
        (lb if sign > 0 else ub)[N:N + p * N] = 0.0
    c = np.concatenate([-np.ones(N), np.zeros(n - N)])
    name = "P3_free" if not alpha_nonneg else ("P3_pos" if sign > 0 else "P3_neg")
    return Program(name=name, sense="max", c=c, A_eq=A_eq, b_eq=b_eq, A_ub=A_ub, b_ub=b_ub,
                   lb=lb, ub=ub, layout=layout,
                   meta={"alpha_nonneg": alpha_nonneg, "sign": sign if alpha_nonneg else 0})
