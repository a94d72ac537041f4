"""The symbolic layer against Pinocchio's numeric model (ArmModel), on seeded random states.

Values: fk, J, M and τ' to 1e-10. Derivatives: CasADi's exact Jacobians of fk and
τ' against J, M and central differences of the numeric model. Every backend
that imports is checked; the others are skipped with their reason.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import casadi as cs
import numpy as np
import pytest

from allocator.arms.model import ArmModel
from allocator.arms.states import grasp_targets
from allocator.arms.symbolic import (
    PREFERENCE,
    available_backends,
    grasp_pose_function,
    missing_backends,
    symbolic_arm,
)
from allocator.errors import ScenarioError, SolverNotFound
from allocator.scene.models import example_robot_urdf
from allocator.scene.scenario import ArmSpec, load_scenario, rpy_matrix
from allocator.scene.trajectory import object_motion

from .problems import random_arm_states

ROOT = Path(__file__).resolve().parents[1]
GRAVITY_TILTED = np.array([0.3, -0.1, -9.81])  # [m/s²], not along any base axis

# Tolerances, per backend: "value" for fk, J, M, τ' against Pinocchio numeric and for
# CasADi derivatives against exact identities; "fd" relative to 1 + |reference| for
# CasADi derivatives against central differences with step FD_STEP.
TOL = {
    "pinocchio": {"value": 1e-10, "fd": 1e-8},
    "adam": {"value": 1e-10, "fd": 1e-8},
}
FD_STEP = 1e-5  # [rad] or [m]

BACKENDS = [
    pytest.param(b, marks=pytest.mark.skipif(b not in available_backends(),
                                             reason=missing_backends().get(b, "")))
    for b in PREFERENCE
]


def panda_spec(**changes) -> ArmSpec:
    """A Panda from example-robot-data, fingers locked open, base tilted and offset."""
    spec = ArmSpec(
        name="panda", urdf=example_robot_urdf("panda"),
        ee_frame="panda_hand_tcp",
        locked_joints={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.03},  # [m]
        placement_joint=None, position=np.array([0.1, -0.2, 0.3]),
        base_rpy_deg=np.array([10.0, -20.0, 30.0]), grasp_point=np.zeros(3),
        grasp_rpy_deg=np.zeros(3), torque_limit=np.array([87.0] * 4 + [12.0] * 3),
    )
    return dataclasses.replace(spec, **changes)


@pytest.fixture(scope="module")
def paper():
    """The paper's four-arm scenario."""
    return load_scenario(ROOT / "problems/paper_omx4.toml")


def _cases(paper) -> dict[str, tuple[ArmSpec, np.ndarray]]:
    g = paper.gravity
    omx = paper.arms[1]
    cases = {a.name: (a, g) for a in paper.arms}
    cases["omx_locked_nonzero"] = (dataclasses.replace(omx, locked_joints={
        "joint1": 0.4, "gripper_left_joint": 0.015, "gripper_right_joint": -0.007}), g)
    cases["omx_massless_link5"] = (dataclasses.replace(omx, massless_links=("link5",)), g)
    cases["omx_no_damping"] = (dataclasses.replace(omx, damping=False), g)
    cases["panda"] = (panda_spec(), GRAVITY_TILTED)
    # Pinocchio merges links welded by fixed joints into one body, and ArmModel zeroes that
    # body: panda_link8 takes panda_link7 and panda_hand with it.
    cases["panda_massless_link8"] = (panda_spec(massless_links=("panda_link8",)), GRAVITY_TILTED)
    cases["panda_joint3_locked"] = (panda_spec(locked_joints={
        "panda_joint3": 1.1, "panda_finger_joint1": 0.02, "panda_finger_joint2": 0.03},
        torque_limit=1.0), GRAVITY_TILTED)
    return cases


CASE_NAMES = ["arm1", "arm2", "arm3", "arm4", "omx_locked_nonzero", "omx_massless_link5",
              "omx_no_damping", "panda", "panda_massless_link8", "panda_joint3_locked"]


@pytest.fixture(scope="module")
def built(paper):
    """(ArmModel, SymbolicArm, gravity) per (case, backend), built once."""
    cases, cache = _cases(paper), {}

    def get(case: str, backend: str):
        if (case, backend) not in cache:
            spec, g = cases[case]
            arm = ArmModel(spec)
            cache[case, backend] = arm, symbolic_arm(arm, g, backend), g
        return cache[case, backend]
    return get


def _np(x) -> np.ndarray:
    return np.array(x, dtype=float).squeeze()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", CASE_NAMES)
def test_values_match_pinocchio(built, case, backend):
    """fk, J, M and τ' equal ArmModel's; M is symmetric positive definite."""
    arm, sym, g = built(case, backend)
    assert sym.backend == backend and sym.joint_names == arm.joint_names
    err = dict.fromkeys(("p", "R", "J", "M", "tau"), 0.0)
    for q, dq, ddq in random_arm_states(arm, 10, seed=1):
        p, R = (_np(x) for x in sym.fk(q))
        pose = arm.grasp_pose_in_world(q)
        M = _np(sym.mass_matrix(q))
        for key, got, ref in (
                ("p", p, pose.translation), ("R", R, pose.rotation),
                ("J", _np(sym.jacobian(q)), arm.jacobian_in_world(q)),
                ("M", M, arm.mass_matrix(q)),
                ("tau", _np(sym.tau_bias(q, dq, ddq)), arm.bias_torque(q, dq, ddq, g))):
            err[key] = max(err[key], float(np.abs(got - ref).max()))
        assert np.allclose(M, M.T, rtol=0, atol=1e-14) and np.linalg.eigvalsh(M).min() > 0
    assert max(err.values()) < TOL[backend]["value"], err


def _central(f, x: np.ndarray, h: float = FD_STEP) -> np.ndarray:
    """∂f/∂x by central differences, columns per entry of x."""
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.ravel(f(x + e)) - np.ravel(f(x - e))) / (2 * h))
    return np.column_stack(cols)


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", ["arm1", "arm4", "omx_locked_nonzero", "panda"])
def test_derivatives(built, case, backend):
    """CasADi's Jacobians of fk and τ' against J, M and central differences."""
    arm, sym, g = built(case, backend)
    n, tol = arm.n, TOL[backend]
    q, dq, ddq = cs.SX.sym("q", n), cs.SX.sym("dq", n), cs.SX.sym("ddq", n)
    p, R = sym.fk(q)
    tau = sym.tau_bias(q, dq, ddq)
    d = cs.Function("d", [q, dq, ddq], [cs.jacobian(p, q), cs.jacobian(cs.vec(R), q),
                                        cs.jacobian(tau, q), cs.jacobian(tau, dq),
                                        cs.jacobian(tau, ddq)])

    def close(got, ref, scale_tol):
        return float(np.abs(got - ref).max() / (1 + np.abs(ref).max())) < scale_tol

    for qv, dqv, ddqv in random_arm_states(arm, 3, seed=2):
        dp, dR, dtau_q, dtau_dq, dtau_ddq = (np.array(x, dtype=float) for x in d(qv, dqv, ddqv))
        J = arm.jacobian_in_world(qv)
        R0 = arm.grasp_pose_in_world(qv).rotation
        # Exact identities: ∂p/∂q = J_lin; ∂R/∂q_k = [J_ang,k]× R; ∂τ'/∂q̈ = M.
        assert np.abs(dp - J[:3]).max() < tol["value"]
        dR_ref = np.column_stack([(_skew(J[3:, k]) @ R0).ravel(order="F") for k in range(n)])
        assert np.abs(dR - dR_ref).max() < tol["value"]
        assert np.abs(dtau_ddq - arm.mass_matrix(qv)).max() < tol["value"]
        # Central differences of Pinocchio numeric.
        assert close(dp, _central(lambda x: arm.grasp_pose_in_world(x).translation, qv),
                     tol["fd"])
        def tau(q_, dq_, ddq_):
            return arm.bias_torque(q_, dq_, ddq_, g)

        assert close(dtau_q, _central(lambda x, a=dqv, b=ddqv: tau(x, a, b), qv), tol["fd"])
        assert close(dtau_dq, _central(lambda x, a=qv, b=ddqv: tau(a, x, b), dqv), tol["fd"])
        assert close(dtau_ddq, _central(lambda x, a=qv, b=dqv: tau(a, b, x), ddqv), tol["fd"])


@pytest.mark.parametrize("backend", BACKENDS)
def test_fk_reaches_grasp_pose_along_paper_circle(paper, built, backend):
    """fk(q_IK) equals the grasp frame target, and grasp_pose_function equals grasp_targets."""
    motion = object_motion(paper.trajectory, 4.0)
    pose_fn = grasp_pose_function()
    for name in ("arm1", "arm2", "arm3", "arm4"):
        arm, sym, _ = built(name, backend)
        q = np.asarray(arm.spec.ik_seed, float)
        for k in range(0, motion.t.size, 8):
            target, *_ = grasp_targets(arm, motion, k)
            p, R = (_np(x) for x in pose_fn(motion.position[k], motion.rotation[k],
                                            arm.spec.grasp_point,
                                            np.radians(arm.spec.grasp_rpy_deg)))
            assert np.abs(p - target.translation).max() < 1e-14
            assert np.abs(R - target.rotation).max() < 1e-14
            q = arm.inverse_kinematics(target, q)
            p_fk, R_fk = (_np(x) for x in sym.fk(q))
            assert np.abs(p_fk - p).max() < 1e-9 and np.abs(R_fk - R).max() < 1e-9


def test_backend_is_reported_and_preferred(built):
    """Each backend is available or has a reason; the default is the preferred one."""
    assert available_backends(), missing_backends()
    for b in PREFERENCE:
        assert (b in available_backends()) != (b in missing_backends())
        assert b in available_backends() or missing_backends()[b]
    arm, _, g = built("arm1", available_backends()[0])
    assert symbolic_arm(arm, g).backend == available_backends()[0]
    if "pinocchio" in available_backends():
        assert symbolic_arm(arm, g).backend == "pinocchio"


def test_unknown_backend_lists_installed(built):
    """An unknown backend raises SolverNotFound with the installed ones."""
    arm, _, g = built("arm1", available_backends()[0])
    with pytest.raises(SolverNotFound) as e:
        symbolic_arm(arm, g, backend="sympy")
    assert e.value.installed == list(available_backends())


def test_damping_is_the_urdfs(paper):
    """ArmModel's D (used by both backends) is the URDF's <dynamics damping> of each free joint."""
    for spec in (paper.arms[0], panda_spec()):
        arm = ArmModel(spec)
        joints = {j.get("name"): j for j in ET.parse(spec.urdf).getroot().iter("joint")}
        urdf_d = [float(joints[j].find("dynamics").get("damping")) for j in arm.joint_names]
        assert np.array_equal(arm.model.damping, urdf_d)
        assert np.all(arm.model.armature == 0)


@pytest.mark.skipif("adam" not in available_backends(), reason=missing_backends().get("adam", ""))
def test_adam_refuses_free_prismatic_joint(paper, tmp_path):
    """Adam's CasADi prismatic motion subspace is 12×1: a free finger is refused clearly.

    The fingers are freed in a copy of the URDF without its <mimic> (ArmModel refuses
    a free mimic joint), so both are independent prismatic joints.
    """
    urdf = tmp_path / "omx_no_mimic.urdf"
    text = paper.arms[0].urdf.read_text(encoding="utf-8")
    urdf.write_text("\n".join(x for x in text.splitlines() if "<mimic" not in x),
                    encoding="utf-8")
    spec = dataclasses.replace(paper.arms[0], urdf=urdf, locked_joints={"joint1": 0.0})
    arm = ArmModel(spec)  # Pinocchio takes the free fingers
    assert arm.n == 5
    with pytest.raises(ScenarioError, match="prismatic"):
        symbolic_arm(arm, paper.gravity, "adam")


@pytest.mark.skipif("adam" not in available_backends(), reason=missing_backends().get("adam", ""))
def test_adam_lock_rotation_round_trip():
    """A locked joint's motion becomes an exact fixed-joint rpy, including at pitch ±90°."""
    from allocator.arms.adam_ import _axis_angle, _rpy

    for axis in np.eye(3):
        for angle in (0.3, np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-8, 2.9):
            R = _axis_angle(axis, angle)
            assert np.abs(rpy_matrix(np.degrees(_rpy(R, "j"))) - R).max() < 1e-15
