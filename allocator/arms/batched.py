"""One arm's kinematics and dynamics evaluated at many samples in one call.

The arm's fk, J and τ' (adam, as in :mod:`allocator.arms.adam_`) are mapped over
samples with ``casadi.Function.map``, so a whole chunk of a trajectory costs one
call per quantity instead of one Pinocchio call per sample. On top of it:

- :meth:`MappedArm.solve_ik`, Gauss–Newton on the grasp pose at every sample at
  once, for arms whose IK solution is locally unique (n ≤ 6 joints, J of full
  column rank): e(q) = (p* − p(q), log₃(R* R(q)ᵀ)) in world axes, and
  q ← q + (JᵀJ)⁻¹ Jᵀ e until ‖e‖ ≤ ``NEWTON_TOL``;
- :meth:`MappedArm.drift`, J̇(q̇) q̇ = ∂(J q̇)/∂q q̇, the grasp frame's classical
  acceleration at q̈ = 0 (world axes), so q̈ = J⁺(a − J̇ q̇) exactly;
- :meth:`MappedArm.tau_bias`, τ' = M q̈ + C q̇ + g + D q̇ [N·m].

The numbers are those of the numeric model (:class:`ArmModel`, Pinocchio) to
rounding: :meth:`MappedArm.agrees_with` checks it at one state before use.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import casadi as cs
import numpy as np
import pinocchio as pin

from .model import ArmModel

NEWTON_TOL = 1e-14  # ‖e‖ at which the batched IK stops [m, rad]
NEWTON_ACCEPT = 1e-12  # largest ‖e‖ accepted from it; above, the sequential IK decides
NEWTON_ITERATIONS = 30
AGREEMENT = 1e-10  # largest |symbolic − numeric| of p, R, J, τ' accepted at the check state


class _BaseFunctions(NamedTuple):
    """An arm's CasADi functions in its base frame (one set per URDF, locks and inertias)."""

    kinematics: cs.Function  # q -> (p_base (3,) [m], R_base (3, 3), J_base (6, n))
    drift: cs.Function  # (q, q̇) -> J̇(q̇) q̇ (6,), base axes
    tau_bias: cs.Function  # (q, q̇, q̈, g_base) -> τ' (n,) [N·m], damping included


_KINDS: dict[tuple, _BaseFunctions] = {}


def _base_functions(arm: ArmModel) -> _BaseFunctions:
    """The base-frame functions of ``arm`` by adam, built once per kind of arm in a process.

    As ``adam_.build_raw`` (reduced URDF, MIXED representation = LOCAL_WORLD_ALIGNED,
    armature added), with gravity in the base frame an input instead of a constant,
    so that arms that differ only by their base placement share one build.
    """
    from adam.casadi import KinDynComputations
    from adam.core.constants import Representations

    from .adam_ import reduced_urdf

    urdf = reduced_urdf(arm)
    key = (urdf, arm.joint_names, arm.spec.ee_frame, tuple(arm.model.armature),
           tuple(arm.model.damping))
    if key in _KINDS:
        return _KINDS[key]
    n = arm.n
    q, dq, ddq, g = (cs.SX.sym(x, k) for x, k in (("q", n), ("dq", n), ("ddq", n), ("g", 3)))
    kd = KinDynComputations(urdf, list(arm.joint_names))
    kd.set_frame_velocity_representation(Representations.MIXED_REPRESENTATION)
    kd.g = cs.vertcat(g, cs.SX.zeros(3))  # [m/s²], an input of tau_bias
    base = np.eye(4)
    frame = arm.spec.ee_frame
    H = kd.forward_kinematics(frame, base, q)
    J = kd.jacobian(frame, base, q)[:, 6:]
    M = kd.mass_matrix(base, q)[6:, 6:] + cs.diag(cs.DM(arm.model.armature))
    h = kd.bias_force(base, q, np.zeros(6), dq)[6:]  # C q̇ + g [N·m]
    tau = cs.mtimes(M, ddq) + h + cs.DM(arm.model.damping) * dq
    opts = {"cse": True}
    funcs = _BaseFunctions(
        kinematics=cs.Function("kinematics", [q], [H[:3, 3], H[:3, :3], J], opts),
        drift=cs.Function("drift", [q, dq], [cs.jtimes(cs.mtimes(J, dq), q, dq)], opts),
        tau_bias=cs.Function("tau_bias", [q, dq, ddq, g], [tau], opts),
    )
    _KINDS[key] = funcs
    return funcs


_BUFFERS: dict[tuple[int, int], tuple[cs.Function, object, object]] = {}
_BUFFERS_MAX = 64
_LOCK = threading.Lock()


def evaluate_mapped(f: cs.Function, *args: np.ndarray) -> list[np.ndarray]:
    """``f.map(S)`` at S samples, straight between numpy arrays (CasADi's buffer interface).

    Inputs are (S, r) arrays, one row per sample, for f's column inputs (r, 1);
    outputs are (S, r, c) for f's (r, c) outputs. The mapped functions are kept
    per (f, S).
    """
    S = args[0].shape[0]
    key = (id(f), S)
    cols = [np.ascontiguousarray(a, dtype=float) for a in args]
    outs = [np.empty((S, f.size2_out(i), f.size1_out(i))) for i in range(f.n_out())]
    with _LOCK:
        hit = _BUFFERS.get(key)
        if hit is None or hit[0] is not f:
            if len(_BUFFERS) >= _BUFFERS_MAX:
                _BUFFERS.clear()
            buf, run = f.map(S).buffer()  # type: ignore[assignment]  # casadi's stubs
            hit = _BUFFERS[key] = (f, buf, run)
        _, buf, run = hit  # type: ignore[assignment]
        for i, a in enumerate(cols):
            buf.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]
        for i, o in enumerate(outs):
            buf.set_res(i, memoryview(o))  # type: ignore[call-arg, arg-type]
        run()  # type: ignore[operator]
    return [o.transpose(0, 2, 1) for o in outs]


class MappedArm:
    """CasADi functions of one arm, evaluated over S samples at once (arrays (S, ·)).

    World quantities from base-frame ones: p = R_b p_base + p_b, R = R_b R_base,
    J = diag(R_b, R_b) J_base, gravity taken in the base frame as R_bᵀ g.
    """

    def __init__(self, arm: ArmModel, gravity_in_world: np.ndarray) -> None:
        self.n = arm.n
        self._f = _base_functions(arm)
        self._R = arm.rotation_base_to_world
        self._p = arm.position_base_in_world  # [m]
        self._g = self._R.T @ np.asarray(gravity_in_world, float)  # [m/s²], base frame

    def evaluate(self, f: cs.Function, *args: np.ndarray) -> list[np.ndarray]:
        """Any CasADi function of column inputs at S samples: inputs (S, r), outputs (S, r, c)."""
        return evaluate_mapped(f, *args)

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grasp frame position (S, 3) [m], rotation to world (S, 3, 3), J (S, 6, n) at q (S, n)."""
        p, R, J = evaluate_mapped(self._f.kinematics, q)
        Rb = self._R
        return (p[..., 0] @ Rb.T + self._p, Rb @ R,
                np.concatenate([Rb @ J[:, :3], Rb @ J[:, 3:]], axis=1))

    def drift(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """J̇(q̇) q̇ (S, 6), world axes (linear [m/s²] rows first, then angular [rad/s²])."""
        d = evaluate_mapped(self._f.drift, q, dq)[0][..., 0]
        return np.concatenate([d[:, :3] @ self._R.T, d[:, 3:] @ self._R.T], axis=1)

    def tau_bias(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """τ' = M q̈ + C q̇ + g + D q̇ (S, n) [N·m], gravity as given at construction."""
        g = np.broadcast_to(self._g, (q.shape[0], 3))
        return evaluate_mapped(self._f.tau_bias, q, dq, ddq, g)[0][..., 0]

    def solve_ik(self, rotation: np.ndarray, position: np.ndarray, q_guess: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Batched Gauss–Newton IK from ``q_guess`` (S, n) to the targets (S, 3, 3), (S, 3).

        The iteration runs in the arm's base frame (targets moved into it once),
        where it is the same iteration as in world axes. Returns q (S, n), ‖e‖
        (S,) at q, and the world-aligned J (S, 6, n) at q. Samples with ‖e‖ >
        ``NEWTON_ACCEPT`` (or not finite) did not converge.
        """
        Rb = self._R
        target_R = Rb.T @ rotation  # grasp frame to base
        target_p = (position - self._p) @ Rb  # [m], base axes
        q = np.array(q_guess, dtype=float)
        kinematics = self._f.kinematics
        with np.errstate(all="ignore"):
            for i in range(NEWTON_ITERATIONS + 1):
                p, R, J = evaluate_mapped(kinematics, q)
                e = np.concatenate([target_p - p[..., 0],
                                    log3(target_R @ R.transpose(0, 2, 1))], axis=1)
                err = np.linalg.norm(e, axis=1)
                todo = ~(err <= NEWTON_TOL)
                if i == NEWTON_ITERATIONS or not todo.any():
                    break
                if todo.all():
                    todo = slice(None)
                Jt = J[todo].transpose(0, 2, 1)
                try:
                    step = np.linalg.solve(Jt @ J[todo], Jt @ e[todo][..., None])[..., 0]
                except np.linalg.LinAlgError:
                    break
                if not np.isfinite(step).all():
                    break
                q[todo] += step
        return q, err, np.concatenate([Rb @ J[:, :3], Rb @ J[:, 3:]], axis=1)

    def agrees_with(self, arm: ArmModel, q: np.ndarray, gravity_in_world: np.ndarray) -> bool:
        """Whether p, R, J, J̇q̇ and τ' equal the numeric model's at q (and made-up q̇, q̈)."""
        q = np.asarray(q, float)
        dq, ddq = np.linspace(0.3, -0.4, arm.n), np.linspace(-0.5, 0.6, arm.n)
        p, R, J = (x[0] for x in self.kinematics(q[None]))
        pose = arm.grasp_pose_in_world(q)
        pin.forwardKinematics(arm.model, arm.data, q, dq, np.zeros(arm.n))
        Rb = arm.rotation_base_to_world
        a = pin.getFrameClassicalAcceleration(arm.model, arm.data, arm.frame_id,
                                              pin.LOCAL_WORLD_ALIGNED)
        drift = np.concatenate([Rb @ a.linear, Rb @ a.angular])
        tau = arm.bias_torque(q, dq, ddq, gravity_in_world)
        gaps = (p - pose.translation, R - pose.rotation, J - arm.jacobian_in_world(q),
                self.drift(q[None], dq[None])[0] - drift,
                self.tau_bias(q[None], dq[None], ddq[None])[0] - tau)
        return all(np.all(np.abs(g) <= AGREEMENT * max(1.0, np.abs(ref).max()))
                   for g, ref in zip(gaps, (p, R, J, drift, tau)))


def log3(E: np.ndarray) -> np.ndarray:
    """log₃ of rotations E (S, 3, 3): the rotation vectors θ u (S, 3) [rad], θ ∈ [0, π).

    θ = atan2(‖s‖, (tr E − 1)/2) with s = vee(E − Eᵀ)/2 = sin θ u, accurate near
    the identity, where the IK's residuals live.
    """
    s = 0.5 * np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0],
                        E[:, 1, 0] - E[:, 0, 1]], axis=1)
    ns = np.linalg.norm(s, axis=1)
    th = np.arctan2(ns, 0.5 * (np.trace(E, axis1=1, axis2=2) - 1.0))
    small = ns < 1e-8
    factor = np.where(small, 1.0 + ns**2 / 6.0, th / np.where(small, 1.0, ns))
    return s * factor[:, None]


def wrap_into_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``ArmModel._wrap_into_limits`` at every sample of q (S, n): shift by ∓2π into the limits."""
    q = q.copy()
    for shift in (-2 * np.pi, 2 * np.pi):
        moved = q + shift
        fix = ~((lower <= q) & (q <= upper)) & (lower <= moved) & (moved <= upper)
        q[fix] = moved[fix]
    return q
