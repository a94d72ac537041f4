"""Kinematics along the trajectory: FK(IK) = target, exact q̇ and q̈ against finite
differences of q, and clear errors for unreachable targets and joint limits.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from allocator.arms.model import ArmModel
from allocator.arms.states import grasp_targets, load_arms, task_rows, track
from allocator.errors import JointLimitViolated, Unreachable
from allocator.scene.trajectory import object_motion


def test_fk_of_ik_is_the_target(paper_scenario):
    motion = object_motion(paper_scenario.trajectory, rate=20.0)
    for arm in load_arms(paper_scenario):
        states = track(arm, motion, task_rows(paper_scenario))
        for k, st in enumerate(states):
            target, _, _, _ = grasp_targets(arm, motion, k)
            reached = arm.grasp_pose_in_world(st.q)
            assert np.linalg.norm(pin.log6(reached.actInv(target)).vector) < 1e-9


def _short(scenario, duration, rate):
    traj = dataclasses.replace(scenario.trajectory, duration=duration, sample_rate=rate)
    return dataclasses.replace(scenario, trajectory=traj)


def test_joint_rates_match_finite_differences(paper_scenario):
    """q̇, q̈ from J and the drift term agree with central differences of IK's q."""
    h = 1e-3  # [s]
    s = _short(paper_scenario, 0.5, 1.0 / h)
    motion = object_motion(s.trajectory)
    for arm in load_arms(s):
        states = track(arm, motion, task_rows(s))
        q = np.array([st.q for st in states])
        dq = np.array([st.dq for st in states])
        ddq = np.array([st.ddq for st in states])
        dq_fd = (q[2:] - q[:-2]) / (2 * h)
        ddq_fd = (q[2:] - 2 * q[1:-1] + q[:-2]) / h**2
        assert np.max(np.abs(dq_fd - dq[1:-1])) < 1e-6 * max(1.0, np.abs(dq).max())
        assert np.max(np.abs(ddq_fd - ddq[1:-1])) < 1e-4 * max(1.0, np.abs(ddq).max())
        assert np.abs(dq).max() > 1e-2  # the arms do move, so the check has teeth


def test_panda_ik_and_rates(panda_spec):
    """A 7-DoF arm from example-robot-data loads the same way; FK(IK) and rates hold."""
    arm = ArmModel(panda_spec)
    q0 = panda_spec.ik_seed
    target = arm.grasp_pose_in_world(q0) * pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.05),
                                                    np.array([0.03, -0.02, 0.04]))
    q = arm.inverse_kinematics(target, q0, q_reference=q0)
    assert np.linalg.norm(pin.log6(arm.grasp_pose_in_world(q).actInv(target)).vector) < 1e-9
    rng = np.random.default_rng(0)
    twist, accel = rng.normal(size=6), rng.normal(size=6)
    dq, ddq = arm.joint_rates(q, twist, accel, rows=(0, 1, 2, 3, 4, 5))
    J = arm.jacobian_in_world(q)
    assert np.allclose(J @ dq, twist, atol=1e-10)
    # J q̈ + J̇ q̇ = a: check J̇ q̇ by differentiating J along q̇.
    eps = 1e-6
    Jdot = (arm.jacobian_in_world(pin.integrate(arm.model, q, eps * dq))
            - arm.jacobian_in_world(pin.integrate(arm.model, q, -eps * dq))) / (2 * eps)
    # classical acceleration: d/dt (J q̇) = J q̈ + J̇ q̇ in world-aligned axes
    assert np.allclose(J @ ddq + Jdot @ dq, accel, atol=1e-6)


def test_unreachable_target_is_reported(paper_scenario):
    s = paper_scenario
    far = dataclasses.replace(s.trajectory, centre=np.array([0.35, 0.0, 1.5]))
    bad = dataclasses.replace(s, trajectory=far)
    arm = load_arms(bad)[0]
    with pytest.raises(Unreachable) as e:
        track(arm, object_motion(bad.trajectory, rate=5.0), task_rows(bad))
    assert e.value.arm == "arm1" and e.value.t == 0.0 and e.value.distance > 0.1


def test_joint_limit_is_reported(paper_scenario):
    """The lower arm mounted upright drives joint2 past its −1.5 rad limit."""
    s = paper_scenario
    a2 = dataclasses.replace(s.arms[1], base_rpy_deg=np.zeros(3),
                             ik_seed=np.array([-1.096, 0.505, -0.979]))
    bad = dataclasses.replace(s, arms=(a2,))
    arm = load_arms(bad)[0]
    with pytest.raises(JointLimitViolated) as e:
        track(arm, object_motion(bad.trajectory, rate=20.0), task_rows(bad))
    assert e.value.joint == "joint2" and e.value.value < e.value.lower == -1.5
    assert "arm2" in str(e.value) and "joint2" in str(e.value)


def test_redundant_arm_rates_are_the_derivatives_of_its_ik(tmp_path):
    """Pandas (7 DoF): IK pulled toward ik_seed fixes q(t); the posture rule's q̇, q̈
    are its exact derivatives, not the minimum-norm rates.
    """
    pytest.importorskip("adam")
    from allocator.arms.states import build_samples
    from allocator.scene.scenario import load_scenario

    from .problems import ROOT

    s = _short(load_scenario(ROOT / "problems" / "dual_panda_box.toml"), 0.2, 1000.0)
    S = build_samples(s)
    h = 1e-3  # [s]
    for q, dq, ddq in zip(S.q, S.dq, S.ddq):
        dq_fd = (q[2:] - q[:-2]) / (2 * h)
        ddq_fd = (q[2:] - 2 * q[1:-1] + q[:-2]) / h**2
        assert np.max(np.abs(dq_fd - dq[1:-1])) < 1e-5
        assert np.max(np.abs(ddq_fd - ddq[1:-1])) < 1e-3 * max(1.0, np.abs(ddq).max())
