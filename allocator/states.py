"""Arm states along the object's trajectory, and the `Samples` the programs take.

Each grasp frame follows the object pose composed with its grasp offset. IK is
solved per arm and per sample, warm-started from the previous sample so the
branch stays continuous; q̇ and q̈ follow exactly from the object's twist and
acceleration.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .robot import ArmModel, JointState
from .sample import PLANAR_ROWS, Samples
from .scenario import Scenario, rpy_matrix
from .trajectory import ObjectMotion, object_motion
from .wrench import object_wrench

BRANCH_JUMP = 0.5  # largest accepted change of any joint between samples [rad]


def task_rows(scenario: Scenario) -> tuple[int, ...]:
    return PLANAR_ROWS if scenario.task_space == "planar" else (0, 1, 2, 3, 4, 5)


def load_arms(scenario: Scenario) -> tuple[ArmModel, ...]:
    return tuple(ArmModel(a) for a in scenario.arms)


def grasp_targets(arm: ArmModel, motion: ObjectMotion, k: int
                  ) -> tuple[pin.SE3, np.ndarray, np.ndarray, np.ndarray]:
    """Grasp frame pose, 6-D twist and classical acceleration (world axes) at sample k,
    and r_i, the grasp point minus the CoM [m]."""
    R_o, p_o = motion.rotation[k], motion.position[k]
    r = R_o @ arm.spec.grasp_point
    pose = pin.SE3(R_o @ rpy_matrix(arm.spec.grasp_rpy_deg), p_o + r)
    w, al = motion.omega[k], motion.alpha[k]
    twist = np.concatenate([motion.velocity[k] + np.cross(w, r), w])
    accel = np.concatenate([motion.accel[k] + np.cross(al, r) + np.cross(w, np.cross(w, r)), al])
    return pose, twist, accel, r


def track(arm: ArmModel, motion: ObjectMotion, rows: tuple[int, ...]) -> list[JointState]:
    """Joint states of one arm at every sample of ``motion``."""
    seed = arm.spec.ik_seed
    if seed is not None and len(seed) != arm.n:
        from .errors import ScenarioError

        raise ScenarioError("", f"arm '{arm.name}' ik_seed",
                            f"has {len(seed)} entries, the arm has {arm.n} free joints")
    q_ref = None if seed is None else np.asarray(seed, float)
    q = pin.neutral(arm.model) if seed is None else q_ref.copy()
    out = []
    for k, t in enumerate(motion.t):
        pose, twist, accel, _ = grasp_targets(arm, motion, k)
        q_new = arm.inverse_kinematics(pose, q, t=float(t), q_reference=q_ref)
        if k and np.max(np.abs(q_new - q)) > BRANCH_JUMP:
            from .errors import Unreachable

            raise Unreachable(arm.name, float(t), float(np.max(np.abs(q_new - q))))
        q = q_new
        arm.check_limits(q, float(t))
        dq, ddq = arm.joint_rates(q, twist, accel, rows, t=float(t))
        out.append(JointState(q, dq, ddq))
    return out


def build_samples(scenario: Scenario, rate: float | None = None,
                  arms: tuple[ArmModel, ...] | None = None) -> Samples:
    """Everything the programs need, at every sample of the scenario's trajectory."""
    arms = arms or load_arms(scenario)
    motion = object_motion(scenario.trajectory, rate)
    rows, d = task_rows(scenario), scenario.d
    S = motion.t.size
    inertia_world = motion.rotation @ scenario.object.inertia @ motion.rotation.transpose(0, 2, 1)
    wrench = object_wrench(scenario.object.mass, inertia_world, motion.accel, motion.omega,
                           motion.alpha, scenario.gravity, d)
    offsets = np.einsum("sij,nj->sni", motion.rotation,
                        np.array([a.spec.grasp_point for a in arms]))
    jac, bias, qs, dqs, ddqs = [], [], [], [], []
    for arm in arms:
        states = track(arm, motion, rows)
        J = np.empty((S, d, arm.n))
        b = np.empty((S, arm.n))
        for k, st in enumerate(states):
            J[k] = arm.jacobian_in_world(st.q)[list(rows)]
            b[k] = arm.bias_torque(st.q, st.dq, st.ddq, scenario.gravity)
        jac.append(J)
        bias.append(b)
        qs.append(np.array([s.q for s in states]))
        dqs.append(np.array([s.dq for s in states]))
        ddqs.append(np.array([s.ddq for s in states]))
    return Samples(t=motion.t, wrench_object=wrench, grasp_offsets=offsets, jacobians=tuple(jac),
                   tau_bias=tuple(bias), tau_max=tuple(a.tau_max for a in arms),
                   arm_names=tuple(a.name for a in arms), q=tuple(qs), dq=tuple(dqs),
                   ddq=tuple(ddqs))
