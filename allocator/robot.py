"""Arms through Pinocchio: the only module that talks to it.

An :class:`ArmModel` is a URDF reduced by ``buildReducedModel`` (locked joints
removed) and placed in the world by a base pose. The Pinocchio model lives in
the arm's base frame; results are rotated to world axes at the edge, and
gravity is taken in the base frame, so an arm may be mounted in any
orientation.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .errors import (FrameNotFound, JointLimitViolated, JointNotFound, ScenarioError,
                     SingularConfiguration, Unreachable)
from .scenario import ArmSpec, rpy_matrix

IK_TOL = 1e-11  # ‖log6‖ at which IK stops [m, rad]
IK_ACCEPT = 1e-9  # largest ‖log6‖ accepted as reached
SINGULAR_CONDITION = 1e6  # cond(J) above which joint rates are refused
LIMIT_SLACK = 1e-9  # [rad]


@dataclass(frozen=True)
class JointState:
    """q, q̇, q̈ of one arm [rad, rad/s, rad/s²]."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray


class ArmModel:
    """A reduced Pinocchio model of one arm with its base pose in the world."""

    def __init__(self, spec: ArmSpec) -> None:
        self.spec = spec
        self.name = spec.name
        try:
            full = pin.buildModelFromUrdf(str(spec.urdf))
        except (ValueError, RuntimeError) as e:
            raise ScenarioError("", f"arm '{spec.name}' urdf", f"Pinocchio cannot read "
                                f"{spec.urdf}: {e}") from e
        joint_names = list(full.names)[1:]
        for j in spec.locked_joints:
            if j not in joint_names:
                raise JointNotFound(spec.urdf.name, j, joint_names)
        for link in spec.massless_links:
            if not full.existBodyName(link):
                raise FrameNotFound(spec.urdf.name, link, [f.name for f in full.frames])
            full.inertias[full.frames[full.getBodyId(link)].parentJoint] = pin.Inertia.Zero()
        q_lock = pin.neutral(full)
        for j, v in spec.locked_joints.items():
            jm = full.joints[full.getJointId(j)]
            if jm.nq != 1:
                raise ScenarioError("", f"arm '{spec.name}' locked_joints.{j}",
                                    "only one-DoF joints can be locked")
            q_lock[jm.idx_q] = v
        lock_ids = [full.getJointId(j) for j in spec.locked_joints]
        self.model = pin.buildReducedModel(full, lock_ids, q_lock) if lock_ids else full
        if not spec.damping:
            self.model.damping[:] = 0.0
        self.data = self.model.createData()
        if not self.model.existFrame(spec.ee_frame):
            raise FrameNotFound(spec.urdf.name, spec.ee_frame,
                                [f.name for f in self.model.frames])
        self.frame_id = self.model.getFrameId(spec.ee_frame)
        self.n = self.model.nv
        if self.model.nq != self.model.nv:
            raise ScenarioError("", f"arm '{spec.name}' urdf",
                                "only joints with nq == nv (revolute, prismatic) are supported")
        self.joint_names = tuple(self.model.names[1:])
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        tl = np.asarray(spec.torque_limit, dtype=float)
        if tl.ndim and tl.size != self.n:
            raise ScenarioError("", f"arm '{spec.name}' torque_limit",
                                f"has {tl.size} entries, the arm has {self.n} free joints "
                                f"({', '.join(self.joint_names)})")
        self.tau_max = np.broadcast_to(tl, (self.n,)).astype(float)  # [N·m]
        self.rotation_base_to_world = rpy_matrix(spec.base_rpy_deg)
        self.position_base_in_world = self._base_position(spec)

    def _base_position(self, spec: ArmSpec) -> np.ndarray:
        R = self.rotation_base_to_world
        if spec.placement_joint is None:
            return np.asarray(spec.position, float)
        if spec.placement_joint not in self.joint_names:
            raise JointNotFound(spec.urdf.name, spec.placement_joint, self.joint_names)
        pin.forwardKinematics(self.model, self.data, pin.neutral(self.model))
        jid = self.model.getJointId(spec.placement_joint)
        # The joint's origin does not depend on its own angle, only on its parents'.
        if self.model.parents[jid] != 0:
            raise ScenarioError("", f"arm '{spec.name}' placement.joint",
                                f"'{spec.placement_joint}' must be the first free joint of the "
                                f"reduced model, so its origin is fixed in the base frame")
        joint_in_base = self.data.oMi[jid].translation
        return np.asarray(spec.position, float) - R @ joint_in_base

    # --- kinematics -----------------------------------------------------------------
    def base_to_world(self) -> pin.SE3:
        return pin.SE3(self.rotation_base_to_world, self.position_base_in_world)

    def grasp_pose_in_world(self, q: np.ndarray) -> pin.SE3:
        """Pose of the end-effector frame in the world."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.base_to_world() * self.data.oMf[self.frame_id]

    def jacobian_in_world(self, q: np.ndarray) -> np.ndarray:
        """6×n world-aligned Jacobian of the end-effector frame (linear rows first)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        R = self.rotation_base_to_world
        return np.vstack([R @ J[:3], R @ J[3:]])

    def inverse_kinematics(self, target_in_world: pin.SE3, q_start: np.ndarray, t: float = 0.0,
                           q_reference: np.ndarray | None = None) -> np.ndarray:
        """q with the end-effector frame at ``target_in_world``, from ``q_start``.

        Levenberg–Marquardt on log6 in the local frame. For redundant arms the
        null space is pulled toward ``q_reference``. Raises :class:`Unreachable`.
        """
        target = self.base_to_world().actInv(target_in_world)
        q = np.array(q_start, dtype=float)
        m, d, fid = self.model, self.data, self.frame_id
        redundant = self.n > 6 and q_reference is not None
        err = np.full(6, np.inf)
        for _ in range(300):
            pin.framesForwardKinematics(m, d, q)
            err = pin.log6(d.oMf[fid].actInv(target)).vector
            if np.linalg.norm(err) < IK_TOL and not redundant:
                break
            J = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL)
            lam = 1e-10 + 1e-3 * float(err @ err)
            step = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), err)
            if redundant:
                Jp = np.linalg.pinv(J)
                null_step = (np.eye(self.n) - Jp @ J) @ (0.5 * (q_reference - q))
                step = step + null_step
                if np.linalg.norm(err) < IK_TOL and np.linalg.norm(null_step) < 1e-10:
                    break
            q = pin.integrate(m, q, step)
        dist = float(np.linalg.norm(err))
        if not np.isfinite(dist) or dist > IK_ACCEPT:
            raise Unreachable(self.name, t, float(np.linalg.norm(err[:3])) if np.isfinite(
                dist) else float("inf"))
        return self._wrap_into_limits(q)

    def _wrap_into_limits(self, q: np.ndarray) -> np.ndarray:
        q = q.copy()
        for k in range(self.n):
            for shift in (-2 * np.pi, 2 * np.pi):
                if not (self.lower[k] <= q[k] <= self.upper[k]) and \
                        self.lower[k] <= q[k] + shift <= self.upper[k]:
                    q[k] += shift
        return q

    def check_limits(self, q: np.ndarray, t: float) -> None:
        """Raise :class:`JointLimitViolated` if q leaves the position limits."""
        for k in range(self.n):
            if q[k] < self.lower[k] - LIMIT_SLACK or q[k] > self.upper[k] + LIMIT_SLACK:
                raise JointLimitViolated(self.name, self.joint_names[k], t, float(q[k]),
                                         float(self.lower[k]), float(self.upper[k]))

    def joint_rates(self, q: np.ndarray, twist_in_world: np.ndarray,
                    accel_in_world: np.ndarray, rows: tuple[int, ...], t: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact q̇ and q̈ from the grasp frame's twist and classical acceleration.

        J q̇ = v and J q̈ = a − J̇ q̇, with J̇ q̇ Pinocchio's classical acceleration
        at q̈ = 0. Only the task ``rows`` (of the 6-D world-aligned twist) are
        solved; the rest must follow, or the arm leaves the task space.
        """
        m, d, fid = self.model, self.data, self.frame_id
        J = self.jacobian_in_world(q)
        Jt = J[list(rows)]
        sv = np.linalg.svd(Jt, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
        if len(sv) < len(rows) or cond > SINGULAR_CONDITION:
            raise SingularConfiguration(self.name, t, cond if len(sv) >= len(rows) else np.inf)
        if cond > 1e3:
            warnings.warn(f"arm '{self.name}' at t = {t:.4f} s: Jacobian condition number "
                          f"{cond:.3g}", stacklevel=2)
        dq = np.linalg.lstsq(Jt, twist_in_world[list(rows)], rcond=None)[0]
        pin.forwardKinematics(m, d, q, dq, np.zeros(self.n))
        R = self.rotation_base_to_world
        drift_base = pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        drift = np.concatenate([R @ drift_base.linear, R @ drift_base.angular])
        ddq = np.linalg.lstsq(Jt, (accel_in_world - drift)[list(rows)], rcond=None)[0]
        return dq, ddq

    # --- dynamics -------------------------------------------------------------------
    def bias_torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                    gravity_in_world: np.ndarray) -> np.ndarray:
        """τ' = M q̈ + C q̇ + g + D q̇ [N·m], gravity taken in the base frame."""
        self.model.gravity.linear = self.rotation_base_to_world.T @ gravity_in_world
        tau = pin.rnea(self.model, self.data, q, dq, ddq)
        return tau + self.model.damping * dq

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def nonlinear_effects(self, q: np.ndarray, dq: np.ndarray,
                          gravity_in_world: np.ndarray) -> np.ndarray:
        self.model.gravity.linear = self.rotation_base_to_world.T @ gravity_in_world
        return pin.nonLinearEffects(self.model, self.data, q, dq)
