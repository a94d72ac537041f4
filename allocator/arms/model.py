"""Arms through Pinocchio: the only module that talks to it.

An :class:`ArmModel` is a URDF reduced by ``buildReducedModel`` (locked joints
removed) and placed in the world by a base pose. The Pinocchio model lives in
the arm's base frame; results are rotated to world axes at the edge, and
gravity is taken in the base frame, so an arm may be mounted in any
orientation.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..drives import Drive
from ..errors import (
    ConditioningWarning,
    FrameNotFound,
    JointLimitViolated,
    JointNotFound,
    LimitWarning,
    ScenarioError,
    SingularConfiguration,
    Unreachable,
)
from ..scene.scenario import ArmSpec, Scenario, rpy_matrix
from .urdf import UrdfText, check_mimics, read_urdf_text

IK_TOL = 1e-11  # ‖log6‖ at which IK stops [m, rad]
IK_ACCEPT = 1e-9  # largest ‖log6‖ accepted as reached
SINGULAR_CONDITION = 1e6  # cond(J) above which joint rates are refused
WARN_CONDITION = 1e3  # cond(J) above which a ConditioningWarning is given
LIMIT_SLACK = 1e-9  # [rad]
_EYE6 = np.eye(6)


@dataclass(frozen=True)
class JointState:
    """q, q̇, q̈ of one arm [rad, rad/s, rad/s²]."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray


class ArmModel:
    """A reduced Pinocchio model of one arm with its base pose in the world.

    ``path`` and ``where`` (the scenario file and the arm's key, ``arms[2]``) only
    make error messages point at the file; without them errors name the arm.
    """

    def __init__(self, spec: ArmSpec, *, path: str = "", where: str = "") -> None:
        self.spec = spec
        self.cache: dict[str, object] = {}  # objects built once per arm (posture rule)
        self.name = spec.name
        self._path, self._where = str(path), where
        label = f"arm '{spec.name}' ({spec.urdf.name})"
        full, text = _read_urdf(spec.urdf, spec.massless_links, self._fail)
        joint_names = list(full.names)[1:]
        for j in spec.locked_joints:
            if j not in joint_names:
                raise JointNotFound(label, j, joint_names)
        q_lock = pin.neutral(full)
        for j, v in spec.locked_joints.items():
            jm = full.joints[full.getJointId(j)]
            if jm.nq != 1 or jm.nv != 1:
                raise self._fail(f"locked_joints.{j}", "only one-DoF joints (revolute, prismatic) "
                                 f"can be locked, '{j}' has nq = {jm.nq}, nv = {jm.nv}")
            lo, hi = full.lowerPositionLimit[jm.idx_q], full.upperPositionLimit[jm.idx_q]
            if not lo - LIMIT_SLACK <= v <= hi + LIMIT_SLACK:
                raise self._fail(f"locked_joints.{j}", f"{v:.4g} is outside the joint's limits "
                                 f"[{lo:.4g}, {hi:.4g}]")
            q_lock[jm.idx_q] = v
        check_mimics(text.mimics, spec.locked_joints, self._fail)
        lock_ids = [full.getJointId(j) for j in spec.locked_joints]
        self.model = pin.buildReducedModel(full, lock_ids, q_lock) if lock_ids else full
        if not spec.damping:
            self.model.damping[:] = 0.0
        self.data = self.model.createData()
        if not self.model.existFrame(spec.ee_frame):
            raise FrameNotFound(label, spec.ee_frame,
                                list(dict.fromkeys(f.name for f in self.model.frames)))
        self.frame_id = self.model.getFrameId(spec.ee_frame)
        self.n = self.model.nv
        if self.model.nq != self.model.nv:
            raise self._fail("urdf", "only joints with nq == nv (revolute, prismatic) are "
                                     "supported; lock the others")
        self.joint_names = tuple(self.model.names[1:])
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.set_limits(spec)
        self.rotation_base_to_world = rpy_matrix(spec.base_rpy_deg)
        self.position_base_in_world = self._base_position(spec)
        self._check_seed_units(spec)

    def set_limits(self, spec: ArmSpec) -> None:
        """The drive, τ_max (its half-range [N·m]) and the speed limits [rad/s] from ``spec``."""
        self.drive = self.drive_of(spec)
        self.tau_max = self.drive.half_range  # [N·m] about drive.centre
        self.velocity_max = self.velocity_limits(spec)  # [rad/s], inf: no limit

    def drive_of(self, spec: ArmSpec) -> Drive:
        """The joints' torque ranges (`allocator.drives.Drive`) from the arm's spec.

        ``torque_range`` ([lower, upper] per free joint, or one pair), else ``torque_limit`` τ
        (one value, or one a joint: the range [−τ, τ]), else each free joint's URDF
        ``effort``; ``torque_speed.no_load_speed`` ω₀ (one value, or one a joint).

        Raises:
            ScenarioError: a list whose length is not the arm's number of free joints; no
                limit given and a joint whose URDF gives no effort (or 0); a torque–speed line
                on a joint whose range does not hold 0 strictly inside.
        """
        effort = np.asarray(self.model.effortLimit, float)[:self.n]
        if spec.torque_range is not None:
            tr = np.asarray(spec.torque_range, float).reshape(-1, 2)
            if tr.shape[0] not in (1, self.n):
                raise self._fail("torque_range", f"has {tr.shape[0]} pairs, arm '{self.name}' "
                                 f"has {self.n} free joints ({', '.join(self.joint_names)})")
            tr = np.broadcast_to(tr, (self.n, 2))
            lower, upper = tr[:, 0].copy(), tr[:, 1].copy()
            self._warn_over_effort("torque_range", np.maximum(-lower, upper), effort)
        elif spec.torque_limit is None:
            missing = [j for j in range(self.n) if not effort[j] > 0 or
                       not np.isfinite(effort[j])]
            if missing:
                names = ", ".join(f"'{self.joint_names[j]}'" for j in missing)
                plural = "s" if len(missing) > 1 else ""
                raise self._fail("torque_limit", f"is not given and the URDF of arm "
                                 f"'{self.name}' has no effort limit for joint{plural} "
                                 f"{names}; set torque_limit [N·m]")
            lower, upper = -effort, effort.copy()
        else:
            tl = np.asarray(spec.torque_limit, dtype=float)
            if tl.ndim and tl.size != self.n:
                raise self._fail("torque_limit", f"has {tl.size} entries, arm '{self.name}' "
                                 f"has {self.n} free joints ({', '.join(self.joint_names)})")
            upper = np.broadcast_to(tl, (self.n,)).astype(float)
            lower = -upper
            self._warn_over_effort("torque_limit", upper, effort)
        w0 = np.full(self.n, np.inf)
        if spec.no_load_speed is not None:
            v = np.asarray(spec.no_load_speed, dtype=float)
            if v.ndim and v.size != self.n:
                raise self._fail("torque_speed.no_load_speed", f"has {v.size} entries, arm "
                                 f"'{self.name}' has {self.n} free joints "
                                 f"({', '.join(self.joint_names)})")
            w0 = np.broadcast_to(v, (self.n,)).astype(float)
            bad = [j for j in range(self.n) if not lower[j] < 0 < upper[j]]
            if bad:
                joints = "; ".join(f"joint '{self.joint_names[j]}' [{lower[j]:.4g}, "
                                   f"{upper[j]:.4g}] N·m" for j in bad)
                raise self._fail("torque_speed", f"needs each joint's torque range to hold 0 "
                                 f"strictly inside (the drive turns both ways): {joints}")
        return Drive(lower=lower, upper=upper, no_load_speed=w0)

    def _warn_over_effort(self, key: str, limit: np.ndarray, effort: np.ndarray) -> None:
        """A `LimitWarning` where ``limit`` [N·m] is above a joint's URDF effort."""
        over = (effort > 0) & (limit > effort * (1 + 1e-12))  # 0: the URDF says nothing
        if over.any():
            joints = "; ".join(f"joint '{self.joint_names[j]}' {limit[j]:.4g} N·m, its "
                               f"URDF effort {effort[j]:.4g} N·m" for j in np.flatnonzero(over))
            where = f"{self._path}: {self._where}.{key}" if self._path else \
                f"arm '{self.name}': {key}"
            warnings.warn(f"{where} is above the URDF's effort limit of arm '{self.name}': "
                          f"{joints} (the study assumes the drives give it)", LimitWarning,
                          stacklevel=5)

    def velocity_limits(self, spec: ArmSpec) -> np.ndarray:
        """|q̇| limits [rad/s] per free joint from ``spec.velocity_limit`` (inf: none).

        None: no limit; ``"urdf"``: each joint's URDF ``velocity`` (inf where it gives none,
        or 0); else one value, or one a joint.

        Raises:
            ScenarioError: a list whose length is not the arm's number of free joints.
        """
        if spec.velocity_limit is None:
            return np.full(self.n, np.inf)
        if isinstance(spec.velocity_limit, str):
            urdf = np.asarray(self.model.velocityLimit, float)[:self.n]
            return np.where(urdf > 0, urdf, np.inf)
        vl = np.asarray(spec.velocity_limit, dtype=float)
        if vl.ndim and vl.size != self.n:
            raise self._fail("velocity_limit", f"has {vl.size} entries, arm '{self.name}' has "
                             f"{self.n} free joints ({', '.join(self.joint_names)})")
        return np.broadcast_to(vl, (self.n,)).astype(float)

    def _check_seed_units(self, spec: ArmSpec) -> None:
        """An ik_seed entry must lie in its joint's limits (up to a full turn).

        A revolute entry beyond a full turn, or outside the limits, gets the hint
        that ik_seed is in radians (degrees are the likely cause).
        """
        if spec.ik_seed is None or len(spec.ik_seed) != self.n:
            return  # the length is checked by states.load_arms
        for k, v in enumerate(spec.ik_seed):
            revolute = "Prismatic" not in self.model.joints[k + 1].shortname()
            hint = f"ik_seed is in radians; if it is in degrees, {v:g}° = {np.radians(v):.4g} rad"
            if revolute and abs(v) > 2 * np.pi:
                raise self._fail("ik_seed", f"entry {k} (joint '{self.joint_names[k]}') is "
                                 f"{v:g} rad, more than a full turn: {hint}")
            lo, hi = self.lower[k] - LIMIT_SLACK, self.upper[k] + LIMIT_SLACK
            inside = any(lo <= v + shift <= hi for shift in
                         ((0.0, -2 * np.pi, 2 * np.pi) if revolute else (0.0,)))
            if not inside:
                raise self._fail("ik_seed", f"entry {k} (joint '{self.joint_names[k]}') is "
                                 f"{v:g}, outside the joint's limits [{self.lower[k]:.4g}, "
                                 f"{self.upper[k]:.4g}]" + (f"; {hint}" if revolute else ""))

    def _fail(self, key: str, why: str) -> ScenarioError:
        where = f"{self._where}.{key}" if self._where else f"arm '{self.name}' {key}"
        return ScenarioError(self._path, where, why)

    def _base_position(self, spec: ArmSpec) -> np.ndarray:
        R = self.rotation_base_to_world
        if spec.placement_joint is None:
            return np.asarray(spec.position, float)
        if spec.placement_joint in spec.locked_joints:
            raise self._fail("placement.joint", f"'{spec.placement_joint}' is locked; name a "
                             f"free joint: {', '.join(self.joint_names)}")
        if spec.placement_joint not in self.joint_names:
            raise JointNotFound(f"arm '{self.name}' ({spec.urdf.name})", spec.placement_joint,
                                self.joint_names)
        pin.forwardKinematics(self.model, self.data, pin.neutral(self.model))
        jid = self.model.getJointId(spec.placement_joint)
        # The joint's origin does not depend on its own angle, only on its parents'.
        if self.model.parents[jid] != 0:
            raise self._fail("placement.joint",
                             f"'{spec.placement_joint}' must be the first free joint of the "
                             f"reduced model ({self.joint_names[0]}), so its origin is fixed in "
                             f"the base frame")
        joint_in_base = self.data.oMi[jid].translation
        return np.asarray(spec.position, float) - R @ joint_in_base

    # --- kinematics -----------------------------------------------------------------
    def base_to_world(self) -> pin.SE3:
        """Pose of the arm's base frame in the world."""
        return pin.SE3(self.rotation_base_to_world, self.position_base_in_world)

    def grasp_pose_in_world(self, q: np.ndarray) -> pin.SE3:
        """Pose of the end-effector frame in the world."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.base_to_world() * self.data.oMf[self.frame_id]

    def joint_positions_in_world(self, q: np.ndarray) -> np.ndarray:
        """The arm's skeleton for drawing: base, each free joint's origin, the grasp frame.

        Returns (n + 2, 3) [m], world: the base frame's origin, the origins of the n
        joints of the reduced model in order, and the end-effector frame's origin.
        """
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        world = self.base_to_world()
        joints = [world.act(self.data.oMi[j].translation) for j in range(1, self.model.njoints)]
        ee = world.act(self.data.oMf[self.frame_id].translation)
        return np.array([world.translation, *joints, ee])

    def jacobian_in_world(self, q: np.ndarray) -> np.ndarray:
        """6×n world-aligned Jacobian of the end-effector frame (linear rows first)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        R = self.rotation_base_to_world
        return np.concatenate([R @ J[:3], R @ J[3:]])

    def inverse_kinematics(self, target_in_world: pin.SE3, q_start: np.ndarray, t: float = 0.0,
                           q_reference: np.ndarray | None = None) -> np.ndarray:
        """Joint angles q with the end-effector frame at ``target_in_world``, from ``q_start``.

        Levenberg–Marquardt on log6 in the local frame. For redundant arms the
        null space is pulled toward ``q_reference``. Raises :class:`Unreachable`.
        """
        with np.errstate(all="ignore"):  # absurd targets end as Unreachable, not warnings
            q, dist = self._ik(target_in_world, q_start, q_reference)
            if not np.isfinite(dist) or dist > IK_ACCEPT:
                raise Unreachable(self.name, t, self._pose_gap(q_start, target_in_world))
        return self._wrap_into_limits(q)

    def _ik(self, target_in_world: pin.SE3, q_start: np.ndarray,
            q_reference: np.ndarray | None) -> tuple[np.ndarray, float]:
        target = self.base_to_world().actInv(target_in_world)
        q = np.array(q_start, dtype=float)
        m, d, fid = self.model, self.data, self.frame_id
        redundant = self.n > 6 and q_reference is not None
        err = np.full(6, np.inf)
        for _ in range(300):
            pin.framesForwardKinematics(m, d, q)
            err = pin.log6(d.oMf[fid].actInv(target)).vector
            if not np.isfinite(err).all():
                break
            err_norm = math.sqrt(err.dot(err))  # = np.linalg.norm(err), without its overhead
            if err_norm < IK_TOL and not redundant:
                break
            J = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL)
            lam = 1e-10 + 1e-3 * float(err @ err)
            try:
                step = J.T @ np.linalg.solve(J @ J.T + lam * _EYE6, err)
            except np.linalg.LinAlgError:
                break
            if redundant:
                Jp = np.linalg.pinv(J)
                null_step = (np.eye(self.n) - Jp @ J) @ (0.5 * (q_reference - q))
                step = step + null_step
                if err_norm < IK_TOL and np.linalg.norm(null_step) < 1e-10:
                    break
            q = pin.integrate(m, q, step)
        return q, float(np.linalg.norm(err))

    def _pose_gap(self, q_start: np.ndarray, target_in_world: pin.SE3) -> float:
        """How far an unreachable target is: ‖(Δp [m], Δθ [rad])‖ at the closest pose.

        The closest pose minimises ‖W log6‖², rotation weighted ×10 so the grasp
        orientation is kept where it can be and Δp is the position shortfall, by
        Levenberg–Marquardt with a descent test from ``q_start``. inf if undefined.
        """
        m, d, fid = self.model, self.data, self.frame_id
        target = self.base_to_world().actInv(target_in_world)
        w = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])

        def residual(q: np.ndarray) -> tuple[np.ndarray, float]:
            pin.framesForwardKinematics(m, d, q)
            e = w * pin.log6(d.oMf[fid].actInv(target)).vector
            return e, float(e @ e)

        q = np.array(q_start, dtype=float)
        e, cost = residual(q)
        lam = 1e-3
        for _ in range(500):
            if not np.isfinite(cost) or lam > 1e8:
                break
            J = w[:, None] * pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL)
            try:
                step = np.linalg.solve(J.T @ J + lam * np.eye(self.n), J.T @ e)
            except np.linalg.LinAlgError:
                break
            q_try = pin.integrate(m, q, step)
            e_try, cost_try = residual(q_try)
            if cost_try < cost:
                q, e, cost, lam = q_try, e_try, cost_try, max(lam / 3, 1e-12)
            else:
                lam *= 4
                residual(q)  # restore the frames at q for the Jacobian
        reached = self.grasp_pose_in_world(q)
        dp = float(np.linalg.norm(target_in_world.translation - reached.translation))
        dth = float(np.linalg.norm(pin.log3(reached.rotation.T @ target_in_world.rotation)))
        gap = float(np.hypot(dp, dth))
        return gap if np.isfinite(gap) else float("inf")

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

    def condition_number(self, q: np.ndarray, rows: tuple[int, ...]) -> float:
        """Condition number σ_max / σ_min of J(q)'s task rows; inf if rank deficient."""
        return _condition(self.jacobian_in_world(q)[list(rows)])

    def joint_rates(self, q: np.ndarray, twist_in_world: np.ndarray,
                    accel_in_world: np.ndarray, rows: tuple[int, ...], t: float = 0.0,
                    warn: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Exact q̇ and q̈ from the grasp frame's twist and classical acceleration.

        J q̇ = v and J q̈ = a − J̇ q̇, with J̇ q̇ Pinocchio's classical acceleration
        at q̈ = 0. Only the task ``rows`` (of the 6-D world-aligned twist) are
        solved; the rest must follow, or the arm leaves the task space.

        Raises :class:`SingularConfiguration` (with cond J) when cond J >
        ``SINGULAR_CONDITION`` or the arm has fewer joints than task rows; warns
        (:class:`ConditioningWarning`) above ``WARN_CONDITION`` if ``warn``.
        """
        dq, ddq, cond, _ = self._joint_rates(q, twist_in_world, accel_in_world, rows, t)
        if warn and cond > WARN_CONDITION:
            warnings.warn(f"arm '{self.name}' at t = {t:.4f} s: Jacobian condition number "
                          f"{cond:.3g}", ConditioningWarning, stacklevel=2)
        return dq, ddq

    def _joint_rates(self, q: np.ndarray, twist_in_world: np.ndarray,
                     accel_in_world: np.ndarray, rows: tuple[int, ...], t: float
                     ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """`joint_rates` without the warning: q̇, q̈, cond J and J's task rows (d, n)."""
        m, d, fid = self.model, self.data, self.frame_id
        idx = list(rows)
        J = self.jacobian_in_world(q)[idx]
        cond, pinv = _condition_and_pinv(J)
        if pinv is None or not cond <= SINGULAR_CONDITION:
            raise SingularConfiguration(self.name, t, cond)
        dq = pinv @ twist_in_world[idx]  # the least-squares, least-norm solution
        pin.forwardKinematics(m, d, q, dq, np.zeros(self.n))
        R = self.rotation_base_to_world
        drift_base = pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        drift = np.concatenate([R @ drift_base.linear, R @ drift_base.angular])
        ddq = pinv @ (accel_in_world - drift)[idx]
        return dq, ddq, cond, J

    # --- dynamics -------------------------------------------------------------------
    def bias_torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray,
                    gravity_in_world: np.ndarray) -> np.ndarray:
        """τ' = M q̈ + C q̇ + g + D q̇ [N·m], gravity taken in the base frame."""
        self.model.gravity.linear = self.rotation_base_to_world.T @ gravity_in_world
        tau = pin.rnea(self.model, self.data, q, dq, ddq)
        return tau + self.model.damping * dq

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), the joint-space inertia matrix [kg·m²], symmetric."""
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def nonlinear_effects(self, q: np.ndarray, dq: np.ndarray,
                          gravity_in_world: np.ndarray) -> np.ndarray:
        """C(q, q̇) q̇ + g(q) [N·m], gravity taken in the base frame (no damping)."""
        self.model.gravity.linear = self.rotation_base_to_world.T @ gravity_in_world
        return pin.nonLinearEffects(self.model, self.data, q, dq)


def _one_line(text: str) -> str:
    """Native messages on one line, without urdfdom's source locations and "Error:" prefixes."""
    lines = (line.strip().removeprefix("Error:").strip() for line in text.splitlines())
    return "; ".join(x for x in lines if x and not x.startswith("at line "))


@contextmanager
def _stderr_captured() -> Iterator[list[str]]:
    """Collect what native code writes to file descriptor 2 (urdfdom, tinyxml) while inside.

    The text is appended to the yielded list on exit. If fd 2 cannot be
    duplicated, nothing is captured.
    """
    out: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield out
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            out.append(sink.read().decode("utf-8", "replace"))


def _read_urdf(urdf: Path, massless_links: tuple[str, ...],
               fail_key: Callable[[str, str], ScenarioError]) -> tuple[pin.Model, UrdfText]:
    """The full Pinocchio model of a URDF, read strictly (see :mod:`allocator.arms.urdf`).

    The massless links' inertials are removed first. Anything the native parser
    says, an error or a mere warning, is a ScenarioError: a warning there means
    an element was skipped.
    """
    text = read_urdf_text(urdf, massless_links, fail_key)
    with _stderr_captured() as said:
        try:
            model = pin.buildModelFromXML(text.xml)
        except (ValueError, RuntimeError) as e:
            err: Exception | None = e
        else:
            err = None
    native = _one_line("".join(said))
    if err is not None:
        raise fail_key("urdf", f"Pinocchio cannot read {urdf}: "
                       f"{native or _one_line(str(err))}") from err
    if native:
        raise fail_key("urdf", f"Pinocchio reads {urdf} only in part: {native}")
    return model, text


def _condition(J: np.ndarray) -> float:
    """σ_max / σ_min of a d×n matrix; inf when n < d, when σ_min = 0 or J is not finite."""
    if J.shape[1] < J.shape[0] or not np.all(np.isfinite(J)):
        return float("inf")
    sv = np.linalg.svd(J, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def _condition_and_pinv(J: np.ndarray) -> tuple[float, np.ndarray | None]:
    """`_condition` of a d×n matrix J and its pseudo-inverse J⁺ = V Σ⁻¹ Uᵀ, from one SVD.

    J⁺ b is the least-norm least-squares solution of J x = b (``np.linalg.lstsq``'s,
    J of full row rank). J⁺ is None where the condition number is inf.
    """
    if J.shape[1] < J.shape[0] or not np.isfinite(J).all():
        return float("inf"), None
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    if not sv[-1] > 0:
        return float("inf"), None
    return float(sv[0] / sv[-1]), (Vt.T / sv) @ U.T


def scaled_limits(scenario: Scenario, s: float) -> Scenario:
    """The scenario with every arm's torque range multiplied by ``s`` > 0 about 0.

    The range is an arm's ``torque_range``, ``torque_limit``, or its URDF's efforts; the
    no-load speeds stay.
    """
    if s == 1.0:
        return scenario
    arms = []
    for k, arm in enumerate(scenario.arms):
        if arm.torque_range is not None:
            arm = dataclasses.replace(arm, torque_range=np.asarray(arm.torque_range, float) * s)
        elif arm.torque_limit is not None:
            arm = dataclasses.replace(arm, torque_limit=np.asarray(arm.torque_limit, float) * s)
        else:
            effort = ArmModel(arm, path=scenario.path, where=f"arms[{k}]").tau_max
            arm = dataclasses.replace(arm, torque_limit=effort * s)
        arms.append(arm)
    return dataclasses.replace(scenario, arms=tuple(arms))
