"""The posture rule of redundant arms, with its exact time derivatives.

A redundant arm (n > 6 joints for a 6-D grasp) has a self-motion: the grasp
pose does not fix q. The rule that picks q is

    q(t) = argmin_q ½‖q − q_ref‖²  s.t.  grasp pose(q) = target(t),

which is what :meth:`ArmModel.inverse_kinematics` with ``q_reference`` converges
to (Levenberg–Marquardt with a null-space pull). Its first-order condition is

    q − q_ref = J(q)ᵀ μ,   J the 6×n world-aligned grasp Jacobian, μ ∈ R⁶,

with μ = J⁺ᵀ (q − q_ref) at the converged IK. Write g(q, μ) = J(q)ᵀ μ and
g_q = ∂g/∂q (μ fixed). Differentiating the condition and J q̇ = v once gives

    [I − g_q  −Jᵀ] [q̇]   [0]
    [J         0 ] [μ̇] = [v],

and once more, with a = J q̈ + J̇ q̇ the grasp frame's classical acceleration,

    [I − g_q  −Jᵀ] [q̈]   [g_qq(q̇, q̇) + 2 J̇(q̇)ᵀ μ̇]
    [J         0 ] [μ̈] = [a − J̇(q̇) q̇             ],

where g_qq(q̇, q̇) = ∂(g_q q̇)/∂q q̇ and J̇(q̇) = ∂(J q̇)/∂q (the directional
derivative of J along q̇). Every term is built by CasADi's AD on the symbolic
Jacobian of :mod:`allocator.arms.symbolic`, so the rates are exact: they are the
time derivatives of the IK's q(t), not the minimum-norm q̇ = J⁺v.

For a non-redundant arm (n = 6) the same system gives q̇ = J⁻¹v and
q̈ = J⁻¹(a − J̇q̇), whatever q_ref is.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as cs
import numpy as np
import pinocchio as pin

from ..errors import AllocatorError, SingularConfiguration
from .model import ArmModel
from .symbolic import SymbolicArm

KKT_CONDITION = 1e10  # cond of the KKT matrix above which the rates are refused
JACOBIAN_AGREEMENT = 1e-10  # largest |J_rule − J_numeric| (relative) accepted by rule_of_arm


class PostureRates(NamedTuple):
    """q̇ [rad/s], q̈ [rad/s²] and the multiplier μ with its rates (world-aligned wrench units)."""

    dq: np.ndarray
    ddq: np.ndarray
    mu: np.ndarray
    dmu: np.ndarray
    ddmu: np.ndarray


@dataclass(frozen=True)
class PostureRule:
    """CasADi functions of the posture rule of one arm (build with :func:`posture_rule`).

    Attributes:
        name: the arm.
        n: number of free joints.
        kkt: (q, μ) -> K = [[I − g_q, −Jᵀ], [J, 0]], (n + 6) × (n + 6).
        velocity_rhs: (q, μ, q̇, μ̇) -> (g_qq(q̇, q̇) + 2 J̇(q̇)ᵀ μ̇ (n,), J̇(q̇) q̇ (6,)).
        residuals: (q, q_ref, μ, q̇, μ̇, q̈, μ̈, v, a) -> the stacked residuals of the
            stationarity (n), velocity (n + 6) and acceleration (n + 6) equations;
            zero on the rule. SX function, for use inside design programs.
    """

    name: str
    n: int
    jacobian: cs.Function
    kkt: cs.Function
    velocity_rhs: cs.Function
    residuals: cs.Function

    def multiplier(self, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """μ = J⁺ᵀ (q − q_ref), the least-squares multiplier of the stationarity condition."""
        J = np.asarray(self.jacobian(q))
        return np.linalg.lstsq(J.T, np.asarray(q, float) - q_ref, rcond=None)[0]

    def rates(self, q: np.ndarray, q_ref: np.ndarray, twist_in_world: np.ndarray,
              accel_in_world: np.ndarray, t: float = 0.0) -> PostureRates:
        """Exact q̇, q̈ of the rule at a converged posture q (see the module docstring).

        Args:
            q: (n,) [rad], on the rule for ``q_ref`` (IK with the pull, converged).
            q_ref: (n,) [rad], the reference posture.
            twist_in_world: (6,) grasp frame (v [m/s], ω [rad/s]), world axes.
            accel_in_world: (6,) its classical acceleration (a [m/s²], ω̇ [rad/s²]).
            t: time [s], for messages only.

        Raises:
            SingularConfiguration: the KKT matrix is singular (J rank deficient,
                or q is a degenerate stationary point).
        """
        q = np.asarray(q, float)
        n = self.n
        mu = self.multiplier(q, np.asarray(q_ref, float))
        K = np.asarray(self.kkt(q, mu))
        cond = float(np.linalg.cond(K))
        if not cond <= KKT_CONDITION:
            raise SingularConfiguration(self.name, t, cond)
        v = np.asarray(twist_in_world, float)
        x = np.linalg.solve(K, np.concatenate([np.zeros(n), v]))
        dq, dmu = x[:n], x[n:]
        top, drift = (np.asarray(e).ravel() for e in self.velocity_rhs(q, mu, dq, dmu))
        y = np.linalg.solve(K, np.concatenate([top, np.asarray(accel_in_world, float) - drift]))
        return PostureRates(dq, y[:n], mu, dmu, y[n:])


_CACHE: dict[int, tuple[cs.Function, PostureRule]] = {}
# (id of the base kinematics, R_b) → (that function, the rule)
_KINDS: dict[tuple[int, bytes], tuple[cs.Function, PostureRule]] = {}


def posture_rule(arm: SymbolicArm) -> PostureRule:
    """The posture rule's CasADi functions for one symbolic arm (cached per arm)."""
    hit = _CACHE.get(id(arm.jacobian))
    if hit is not None and hit[0] is arm.jacobian:
        return hit[1]
    rule = _rule_of_jacobian(arm.name, arm.n, arm.jacobian)
    _CACHE[id(arm.jacobian)] = (arm.jacobian, rule)
    return rule


def model_posture_rule(arm: ArmModel) -> PostureRule:
    """The posture rule of a numeric arm, built once per kind of arm and base rotation.

    J is the base-frame Jacobian of the arm's batched functions
    (:mod:`allocator.arms.batched`, one build per URDF, locks and inertias, shared by
    arms that differ only by their placement) turned into world axes by R_b; arms of
    one kind and one base rotation share the rule's functions (under their own
    ``name``). That J is checked against the numeric model's at ``ik_seed`` (or the
    neutral posture); where adam is missing, cannot build the arm or disagrees, the
    rule is built on :func:`allocator.arms.symbolic.symbolic_arm`, as `posture_rule`
    (whose errors are then the rule's).

    Raises:
        SolverNotFound: no symbolic backend imports.
    """
    try:
        from .batched import _base_functions

        kinematics = _base_functions(arm).kinematics
    except Exception:  # no adam, or a model it cannot build: the symbolic layer decides
        kinematics = None
    R_b = np.asarray(arm.rotation_base_to_world, float)
    key = (id(kinematics), R_b.tobytes())
    hit = _KINDS.get(key)
    rule = hit[1] if hit is not None and hit[0] is kinematics else None
    if rule is None and kinematics is not None:
        q = cs.SX.sym("q", arm.n)
        J_base = kinematics(q)[2]
        Rb = cs.DM(R_b)
        J = cs.vertcat(cs.mtimes(Rb, J_base[:3, :]), cs.mtimes(Rb, J_base[3:, :]))
        jacobian = cs.Function(f"{arm.name}_jacobian", [q], [J], ["q"], ["J"])
        seed = arm.spec.ik_seed
        q0 = np.asarray(seed, float) if seed is not None and len(seed) == arm.n else \
            pin.neutral(arm.model)
        J_num = arm.jacobian_in_world(q0)
        if np.all(np.abs(np.asarray(jacobian(q0)) - J_num) <=
                  JACOBIAN_AGREEMENT * max(1.0, float(np.abs(J_num).max()))):
            rule = _rule_of_jacobian(arm.name, arm.n, jacobian)
            _KINDS[key] = (kinematics, rule)
    if rule is None:
        from .symbolic import symbolic_arm

        return posture_rule(symbolic_arm(arm, np.zeros(3)))
    return rule if rule.name == arm.name else dataclasses.replace(rule, name=arm.name)


def _rule_of_jacobian(name: str, n: int, jacobian: cs.Function) -> PostureRule:
    """The rule's functions on the world-aligned Jacobian function q -> J (6, n).

    J's expression is the function's own, already shared (CSE'd) where it was built;
    a CSE pass over the rule's expressions would cost ~50× the build here and leave
    about as many instructions, so none is run.
    """
    q, q_ref = cs.SX.sym("q", n), cs.SX.sym("q_ref", n)
    dq, ddq = cs.SX.sym("dq", n), cs.SX.sym("ddq", n)
    mu, dmu, ddmu = cs.SX.sym("mu", 6), cs.SX.sym("dmu", 6), cs.SX.sym("ddmu", 6)
    v, a = cs.SX.sym("twist", 6), cs.SX.sym("accel", 6)
    J = jacobian(q)
    g = cs.mtimes(J.T, mu)  # J(q)ᵀ μ
    g_q = cs.jacobian(g, q)  # n × n
    g_qq = cs.jtimes(cs.mtimes(g_q, dq), q, dq)  # ∂(g_q q̇)/∂q q̇
    Jdot_dq = cs.jtimes(cs.mtimes(J, dq), q, dq)  # J̇(q̇) q̇
    Jdot_T_dmu = cs.jtimes(cs.mtimes(J.T, dmu), q, dq)  # J̇(q̇)ᵀ μ̇
    A = cs.SX.eye(n) - g_q
    K = cs.vertcat(cs.horzcat(A, -J.T), cs.horzcat(J, cs.SX.zeros(6, 6)))
    top = g_qq + 2 * Jdot_T_dmu
    residuals = cs.vertcat(
        q - q_ref - g,
        cs.mtimes(A, dq) - cs.mtimes(J.T, dmu), cs.mtimes(J, dq) - v,
        cs.mtimes(A, ddq) - cs.mtimes(J.T, ddmu) - top, cs.mtimes(J, ddq) + Jdot_dq - a,
    )
    return PostureRule(
        name=name, n=n, jacobian=jacobian,
        kkt=cs.Function(f"{name}_posture_kkt", [q, mu], [K], ["q", "mu"], ["K"]),
        velocity_rhs=cs.Function(f"{name}_posture_rhs", [q, mu, dq, dmu], [top, Jdot_dq],
                                 ["q", "mu", "dq", "dmu"], ["top", "Jdot_dq"]),
        residuals=cs.Function(f"{name}_posture_residuals",
                              [q, q_ref, mu, dq, dmu, ddq, ddmu, v, a], [residuals],
                              ["q", "q_ref", "mu", "dq", "dmu", "ddq", "ddmu", "twist", "accel"],
                              ["residuals"]),
    )


def posture_rates(arm: SymbolicArm | PostureRule, q: np.ndarray, q_ref: np.ndarray,
                  twist_in_world: np.ndarray, accel_in_world: np.ndarray,
                  t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Exact (q̇ [rad/s], q̈ [rad/s²]) of the posture rule at a converged posture q.

    See :meth:`PostureRule.rates`; this returns only q̇ and q̈.

    Raises:
        AllocatorError: q or q_ref has the wrong length.
        SingularConfiguration: see :meth:`PostureRule.rates`.
    """
    rule = arm if isinstance(arm, PostureRule) else posture_rule(arm)
    for what, x in (("q", q), ("q_ref", q_ref)):
        if np.shape(x) != (rule.n,):
            raise AllocatorError(f"arm '{rule.name}': {what} must have {rule.n} entries, "
                                 f"got shape {np.shape(x)}")
    r = rule.rates(q, q_ref, twist_in_world, accel_in_world, t)
    return r.dq, r.ddq


def self_motion_curvature(J: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, float]:
    """The curvature of the rule along the self-motion: (z, c).

    z is a unit null vector of the 6×n J (zeros if n = 6), and c the least
    eigenvalue of Zᵀ ½(A + Aᵀ) Z over an orthonormal basis Z of the null space
    (inf if n = 6).

    With A = I − g_q (the top-left block of the KKT matrix), c > 0 means q is a
    strict local minimum of ‖q − q_ref‖² on the grasp pose: the posture that IK
    with the pull converges to. c = 1 at q = q_ref.
    """
    n = J.shape[1]
    if n <= J.shape[0]:
        return np.zeros(n), float("inf")
    Z = np.linalg.svd(J)[2][J.shape[0]:].T  # (n, n − 6)
    H = Z.T @ (0.5 * (A + A.T)) @ Z
    return Z[:, 0].copy(), float(np.linalg.eigvalsh(H).min())


@dataclass(frozen=True)
class RuleStates:
    """One arm on the posture rule at S instants (numeric).

    Attributes:
        q, dq, ddq: (S, n) [rad, rad/s, rad/s²]. mu, dmu, ddmu: (S, 6).
        z: (S, n) unit null vectors of J. curvature: (S,) see `self_motion_curvature`.
        jacobian: (S, 6, n) world-aligned. tau_bias: (S, n) τ' [N·m].
    """

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    mu: np.ndarray
    dmu: np.ndarray
    ddmu: np.ndarray
    z: np.ndarray
    curvature: np.ndarray
    jacobian: np.ndarray
    tau_bias: np.ndarray


def follow_rule(arm: ArmModel, rule: PostureRule, targets: list[tuple], times: np.ndarray,
                q_ref: np.ndarray, gravity_in_world: np.ndarray,
                q_start: np.ndarray | None = None) -> RuleStates:
    """The arm on the rule for ``q_ref`` at each target (pose, twist, accel) in turn.

    IK with the null-space pull starts from ``q_start`` (default q_ref) and then
    from the previous instant's q; q̇, q̈ are the rule's exact rates; τ' and J come
    from the numeric model.

    Raises:
        Unreachable, JointLimitViolated: from the arm.
        SingularConfiguration: see :meth:`PostureRule.rates`.
    """
    q_ref = np.asarray(q_ref, float)
    q = q_ref.copy() if q_start is None else np.asarray(q_start, float)
    cols: dict[str, list[Any]] = {k: [] for k in RuleStates.__dataclass_fields__}
    for (pose, twist, accel), t in zip(targets, times, strict=True):
        q = arm.inverse_kinematics(pose, q, t=float(t), q_reference=q_ref)
        arm.check_limits(q, float(t))
        r = rule.rates(q, q_ref, twist, accel, float(t))
        J = arm.jacobian_in_world(q)
        z, c = self_motion_curvature(J, np.asarray(rule.kkt(q, r.mu))[:arm.n, :arm.n])
        values = dict(q=q, dq=r.dq, ddq=r.ddq, mu=r.mu, dmu=r.dmu, ddmu=r.ddmu, z=z,
                      curvature=c, jacobian=J,
                      tau_bias=arm.bias_torque(q, r.dq, r.ddq, gravity_in_world))
        for k, v in values.items():
            cols[k].append(v)
    return RuleStates(**{k: np.array(v) for k, v in cols.items()})
