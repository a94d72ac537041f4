"""The per-sample constraints of the design NLPs, built in CasADi, and IPOPT.

The grasp program (:mod:`allocator.design.grasp.optimise`) and the time-scaling program
(:mod:`allocator.design.period`) share one block of rows per design sample t_k.
With x_k the free arms' joint states (q, q̇, q̈) and the wrench variables, the
block states, for λ (P4)::

    fk_i(q_ik) = the grasp pose of arm i at t_k          (IK as equalities)
    J_i(q_ik) q̇_ik = v_ik,  J_i q̈_ik + J̇_i q̇_ik = a_ik   (exact rates)
    τ'_ik = M_i q̈_ik + C_i q̇_ik + g_i + D_i q̇_ik
    Σ_i G_i(r_i) h_ik = λ h_o^d(t_k),  |τ'_ik + J_iᵀ h_ik| ≤ τ_max,i
    q_lower + m ≤ q_ik ≤ q_upper − m,  κ_F(J_i(q_ik)) ≤ c_max

and for K1 (P1 under a named α/β rule, k0 of P0 in its closed form) the wrench
rows are Σ_i k1_ik ≥ t with |τ'_ik + α_i J_iᵀ h_Δ + k1_ik J_iᵀ h_o^d| ≤ τ_max,i,
k1 ≥ 0. `sample_block` builds it as one `casadi.Function`, which each program maps
over its K samples; `run_ipopt` solves the NLP and reports the largest violation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as cs
import numpy as np

from ..arms.states import load_arms, task_rows
from ..arms.symbolic import SymbolicArm, symbolic_arm
from ..errors import AllocatorError, ScenarioError, SolverFailed
from ..methods.nlp import ACCEPTED, FEAS_TOL  # noqa: F401  IPOPT statuses and violation every NLP accepts
from ..programs.closed_form import DEFAULT_RULE, RATE_EPS, RULES, capability_k1
from ..sample import Samples
from ..scene.contact import refuse_contacts
from ..scene.scenario import Scenario
from ..scene.trajectory import ObjectMotion
from ..solvers.ipopt import DESIGN_OPTIONS
from ..spatial import object_wrench
from .samples import METRICS, p4_wrenches

IPOPT_OPTIONS: dict[str, Any] = DESIGN_OPTIONS
MAX_CONDITION = 100.0  # largest κ_F(J) = ‖J‖_F / σ_min(J) of a free arm's task Jacobian: keeps
# the arms off singular (stretched) postures, where the path between samples may leave reach
LIMIT_MARGIN = 0.01  # [rad] joint limits are tightened by this at the design samples, so
# that the motion between them stays within the URDF limits
N_MOTION = 24  # rows of one sample's motion parameters (see `motion_parameters`)


def motion_parameters(motion: ObjectMotion) -> np.ndarray:
    """(24, S): per sample p_o (3), R_o (9, column-major), v_o, a_o, ω, ω̇ (3 each)."""
    R = motion.rotation.transpose(0, 2, 1).reshape(-1, 9)  # column-major vec of each R_o
    return np.hstack([motion.position, R, motion.velocity, motion.accel, motion.omega,
                      motion.omega_dot]).T


def object_wrenches(scenario: Scenario, motion: ObjectMotion) -> np.ndarray:
    """h_o^d per sample, (S, d), as ``build_samples`` computes it."""
    Iw = motion.rotation @ scenario.object.inertia @ motion.rotation.transpose(0, 2, 1)
    return object_wrench(scenario.object.mass, Iw, motion.accel, motion.omega, motion.omega_dot,
                         scenario.gravity, scenario.d)


def vee(E: cs.SX) -> cs.SX:
    """The axial vector of the skew part of E: (E − Eᵀ)/2 = S(vee(E))."""
    return 0.5 * cs.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])


def arm_sample_function(sym: SymbolicArm, rows: tuple[int, ...]) -> cs.Function:
    """One arm at one sample: (x = (q, q̇, q̈), grasp (12), motion (24)) -> (e, τ', J, r).

    e stacks, on the task ``rows``, the pose error (position [m], then
    vee(R R_tᵀ − R_t Rᵀ)/2 [-]), J q̇ − v and J q̈ + J̇ q̇ − a; J is (d × n),
    column-major, and r = R_o r_i the grasp offset in world axes [m].
    """
    n = sym.n
    x = cs.SX.sym("x", 3 * n)
    q, dq, ddq = x[:n], x[n:2 * n], x[2 * n:]
    grasp, mo = cs.SX.sym("grasp", 12), cs.SX.sym("motion", N_MOTION)
    r_obj, R_go = grasp[:3], cs.reshape(grasp[3:], 3, 3)
    p_o, R_o = mo[:3], cs.reshape(mo[3:12], 3, 3)
    v_o, a_o, w, al = mo[12:15], mo[15:18], mo[18:21], mo[21:24]
    r = cs.mtimes(R_o, r_obj)
    p_t, R_t = p_o + r, cs.mtimes(R_o, R_go)
    twist = cs.vertcat(v_o + cs.cross(w, r), w)
    accel = cs.vertcat(a_o + cs.cross(al, r) + cs.cross(w, cs.cross(w, r)), al)
    p, R = sym.fk(q)
    J = sym.jacobian(q)
    drift = cs.jtimes(cs.mtimes(J, dq), q, dq)  # J̇ q̇ [m/s², rad/s²]
    pose = cs.vertcat(p - p_t, vee(cs.mtimes(R, R_t.T)))
    rl = list(rows)
    e = cs.vertcat(pose[rl], cs.mtimes(J[rl, :], dq) - twist[rl],
                   cs.mtimes(J[rl, :], ddq) + drift[rl] - accel[rl])
    tau = sym.tau_bias(q, dq, ddq)
    return cs.Function(f"{sym.name}_sample", [x, grasp, mo], [e, tau, cs.vec(J[rl, :]), r],
                       ["x", "grasp", "motion"], ["e", "tau", "J", "r"])


def _grasp_matrix(r: cs.SX, d: int) -> cs.SX:
    if d == 3:
        return cs.vertcat(cs.horzcat(1, 0, 0), cs.horzcat(0, 1, 0), cs.horzcat(r[2], -r[0], 1))
    S = cs.vertcat(cs.horzcat(0, -r[2], r[1]), cs.horzcat(r[2], 0, -r[0]),
                   cs.horzcat(-r[1], r[0], 0))
    return cs.vertcat(cs.horzcat(cs.SX.eye(3), cs.SX.zeros(3, 3)), cs.horzcat(S, cs.SX.eye(3)))


@dataclass(frozen=True)
class SampleBlock:
    """The per-sample function of a design NLP and the bounds of its x and rows.

    ``fn(x, lam, grasp, motion, h_o, fixed) -> g``. x holds the free arms'
    (q, q̇, q̈) then ``h`` (N, d) for λ, or ``k1`` (N,) for K1; ``grasp`` holds 12
    numbers per free arm; ``fixed`` holds τ' (n), J (d n) and r (3) of each fixed arm.
    """

    fn: cs.Function
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    free: tuple[int, ...]  # arm indices with joint-state variables
    n_joints: tuple[int, ...]  # per arm
    n_fixed: int  # length of the ``fixed`` input


def sample_block(scenario: Scenario, free: tuple[int, ...], metric: str = "lambda",
                 rule: str = DEFAULT_RULE, backend: str | None = None,
                 limit_margin: float = LIMIT_MARGIN,
                 max_condition: float | None = MAX_CONDITION) -> SampleBlock:
    """The constraints of one sample for the free arms ``free`` (indices).

    Their joint angles are bounded by the URDF limits tightened by
    ``limit_margin`` [rad], and κ_F(J) ≤ ``max_condition`` (`conditioning_rows`).
    """
    if metric not in METRICS:
        raise AllocatorError(f"metric must be one of {', '.join(METRICS)}, got '{metric}'")
    refuse_contacts(scenario, "the design programs in CasADi")
    models = load_arms(scenario)
    d, rows = scenario.d, task_rows(scenario)
    for i in free:
        if models[i].n != d:
            raise AllocatorError(
                f"arm '{models[i].name}' has {models[i].n} joints for a {d}-D task: its "
                f"posture is not fixed by the grasp (design the posture instead)")
    for i in free:
        if not models[i].drive.speed_free:
            raise ScenarioError(scenario.path, f"arms[{i}].torque_speed",
                                f"arm '{models[i].name}': the grasp design's program does not "
                                f"take torque that falls with speed yet; remove torque_speed")
    N = len(models)
    n_joints = tuple(m.n for m in models)
    x_arm = [cs.SX.sym(f"x_{models[i].name}", 3 * models[i].n) for i in free]
    w = cs.SX.sym("w", N * d if metric == "lambda" else N)
    lam = cs.SX.sym("lam")
    grasp, mo = cs.SX.sym("grasp", 12 * len(free)), cs.SX.sym("motion", N_MOTION)
    h_o = cs.SX.sym("h_o", d)
    fixed_arms = [i for i in range(N) if i not in free]
    n_fixed = sum(n_joints[i] * (1 + d) + 3 for i in fixed_arms)
    fixed = cs.SX.sym("fixed", n_fixed)
    taus: list[Any] = [None] * N
    Js: list[Any] = [None] * N
    rs: list[Any] = [None] * N
    eq: list[Any] = []
    cond: list[Any] = []
    for j, i in enumerate(free):
        f = arm_sample_function(symbolic_arm(models[i], scenario.gravity, backend), rows)
        e, tau, J, r = f(x_arm[j], grasp[12 * j:12 * (j + 1)], mo)
        eq.append(e)
        # about the middle of the range, as the fixed arms' samples (`allocator.drives`)
        taus[i] = tau - cs.DM(models[i].drive.centre)
        Js[i], rs[i] = cs.reshape(J, d, n_joints[i]), r
        if max_condition is not None:
            cond.append(conditioning_rows(Js[i], max_condition))
    at = 0
    for i in fixed_arms:
        n = n_joints[i]
        taus[i] = fixed[at:at + n]
        Js[i] = cs.reshape(fixed[at + n:at + n + d * n], d, n)
        rs[i] = fixed[at + n + d * n:at + n + d * n + 3]
        at += n + d * n + 3
    tmax = [m.tau_max for m in models]
    lbx = [np.concatenate([np.concatenate([models[i].lower + limit_margin,
                                           np.full(2 * models[i].n, -np.inf)]) for i in free])]
    ubx = [np.concatenate([np.concatenate([models[i].upper - limit_margin,
                                           np.full(2 * models[i].n, np.inf)]) for i in free])]
    if metric == "lambda":
        h = cs.reshape(w, d, N)
        balance = sum(cs.mtimes(_grasp_matrix(rs[i], d), h[:, i]) for i in range(N)) - lam * h_o
        torque = [(taus[i] + cs.mtimes(Js[i].T, h[:, i])) / tmax[i] for i in range(N)]
        g = cs.vertcat(*eq, balance, *torque, *cond)
        n_eq, n_box, n_ge = sum(e.numel() for e in eq) + d, sum(n_joints), 0
        lbx.append(np.full(N * d, -np.inf))
        ubx.append(np.full(N * d, np.inf))
    else:
        g, n_eq, n_box, n_ge = _k1_rows(eq, taus, Js, rs, tmax, w, lam, h_o, d, rule)
        g = cs.vertcat(g, *cond)
        lbx.append(np.zeros(N))
        ubx.append(np.full(N, np.inf))
    fn = cs.Function("sample", [cs.vertcat(*x_arm, w), lam, grasp, mo, h_o, fixed], [g],
                     ["x", "lam", "grasp", "motion", "h_o", "fixed"], ["g"])
    n_ge += sum(c.numel() for c in cond)
    lbg = np.concatenate([np.zeros(n_eq), -np.ones(n_box), np.zeros(n_ge)])
    ubg = np.concatenate([np.zeros(n_eq), np.ones(n_box), np.full(n_ge, np.inf)])
    return SampleBlock(fn, np.concatenate(lbx), np.concatenate(ubx), lbg, ubg, tuple(free),
                       n_joints, n_fixed)


def condition_frobenius(J: np.ndarray) -> np.ndarray:
    """κ_F(J) = ‖J‖_F / σ_min(J) over the last two axes (inf where J is rank deficient)."""
    sv = np.linalg.svd(J, compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.linalg.norm(J, axis=(-2, -1)) / sv[..., -1]


def conditioning_rows(J: cs.SX, max_condition: float) -> cs.SX:
    """Rows ≥ 0 iff κ_F(J) ≤ c: the leading minors of (JᵀJ − ‖J‖_F²/c² I) / ‖J‖_F².

    κ_F ≤ c ⇔ λ_min(JᵀJ) ≥ ‖J‖_F²/c² ⇔ that matrix is PSD; Sylvester's leading
    minors (≥ 0, here at their positive-definite interior) state it smoothly.
    """
    A = cs.mtimes(J.T, J)
    s = cs.trace(A)
    M = (A - s / max_condition**2 * cs.SX.eye(A.shape[0])) / s
    return cs.vertcat(*[cs.det(M[:j, :j]) for j in range(1, A.shape[0] + 1)])


def _k1_rows(eq, taus, Js, rs, tmax, k1, t, h_o, d, rule):
    """K1 of one sample as rows: equalities, |·| ≤ 1 utilisation rows, Σ k1 − t ≥ 0."""
    N = len(taus)
    a = [cs.mtimes(Js[i].T, h_o) for i in range(N)]  # J_iᵀ h_o^d [N·m]
    k0 = []
    for i in range(N):
        active = cs.fabs(a[i]) > RATE_EPS
        ratio = cs.if_else(active, (tmax[i] - cs.sign(a[i]) * taus[i]) / cs.fabs(a[i]), 1e9)
        k0.append(cs.fmax(cs.mmin(ratio), 0))
    k0 = cs.vertcat(*k0)
    spec = RULES[rule]
    beta = k0 / cs.sum1(k0) if spec.beta == "prop" else cs.DM.ones(N) / N
    alpha = beta if spec.alpha == "beta" else cs.DM.ones(N) / N
    delta = sum(beta[i] * rs[i] for i in range(N))
    f_o = cs.vertcat(h_o[0], 0, h_o[1]) if d == 3 else h_o[:3]
    t_delta = cs.cross(delta, f_o)
    h_delta = cs.vertcat(0, 0, -t_delta[1]) if d == 3 else cs.vertcat(0, 0, 0, -t_delta)
    rows = []
    for i in range(N):
        bias = taus[i] + alpha[i] * cs.mtimes(Js[i].T, h_delta)
        rows += [taus[i] / tmax[i], bias / tmax[i], (bias + k1[i] * a[i]) / tmax[i]]
    g = cs.vertcat(*eq, *rows, cs.sum1(k1) - t)
    n_eq = sum(e.numel() for e in eq)
    return g, n_eq, 3 * sum(x.numel() for x in taus), 1


def fixed_parameters(samples: Samples, fixed: list[int]) -> np.ndarray:
    """(n_fixed, S): per fixed arm τ' (n), J (d n, column-major) and r (3) at every sample."""
    cols = []
    for k in range(len(samples)):
        cols.append(np.concatenate([np.concatenate([
            samples.tau_bias[i][k], samples.jacobians[i][k].ravel(order="F"),
            samples.grasp_offsets[k, i]]) for i in fixed]) if fixed else np.zeros(0))
    return np.array(cols).T.reshape(-1, len(samples))


def arm_states(samples: Samples, free: tuple[int, ...]) -> np.ndarray:
    """(Σ 3 n_i, S): (q, q̇, q̈) of every free arm at every sample."""
    return np.vstack([np.hstack([samples.q[i], samples.dq[i], samples.ddq[i]]).T for i in free])


def run_ipopt(solver: cs.Function, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lbg: np.ndarray, ubg: np.ndarray) -> tuple[np.ndarray, str, float]:
    """(x, IPOPT's return status, the largest row or bound violation at x)."""
    try:
        out = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    except RuntimeError as e:
        raise SolverFailed("ipopt", "runtime error", None, str(e)) from e
    x, g = np.array(out["x"]).ravel(), np.array(out["g"]).ravel()
    viol = float(max(np.max(lbg - g, initial=0), np.max(g - ubg, initial=0),
                     np.max(lbx - x, initial=0), np.max(x - ubx, initial=0)))
    return x, str(solver.stats().get("return_status", "unknown")), viol


def start_wrenches(samples: Samples, metric: str, rule: str = DEFAULT_RULE,
                   solver: str = "highs") -> tuple[np.ndarray, np.ndarray]:
    """The wrench variables of a `SampleBlock` at every sample, from the numeric pipeline.

    Returns (w, c): for λ, w = P4's optimal h (column-major (d, N), shape (N d, S))
    and c = λ*_k; for K1, w = k1 of the closed form (N, S) and c = Σ_i k1_ik.
    """
    if metric == "lambda":
        lam_k, h = p4_wrenches(samples, solver)
        return h.reshape(len(samples), -1).T, lam_k
    k1 = capability_k1(samples, rule)
    return k1.T, k1.sum(axis=1)
