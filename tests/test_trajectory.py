"""Rotating objects: the motion, the grasp kinematics and the object wrench.

The scenario schema turns the object at a constant angular velocity; a changing one is
tested on the array-level functions (`allocator.spatial.object_wrench` and the grasp
kinematics of `allocator.arms.states`). References are written here: finite
differences of the pose, scipy's rotations, and Newton–Euler as t = dL/dt with the
angular momentum L = R I_body Rᵀ ω.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from allocator.arms.states import build_samples
from allocator.arms.tracking import _targets
from allocator.scene.scenario import TrajectorySpec
from allocator.scene.trajectory import object_motion
from allocator.spatial import object_wrench

from .problems import load_spatial

H = 1e-5  # [s] central-difference step on the pose
H2 = 1e-3  # [s] step on quantities that are themselves differences (ω → α, L → dL/dt)
TOL = {
    "fd1": 1e-8,  # first derivative of the pose by central differences (h = 1e-5)
    "samples": 1e-6,  # the same between samples of the trajectory 1e-4 s apart
    "fd2": 2e-5,  # a difference of differences (h = 1e-3 on a 1e-5 difference)
    "exact": 1e-12,  # the same formula evaluated two ways
}
GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s²]


def vee(S: np.ndarray) -> np.ndarray:
    """The vector w of a skew matrix S = [w]×."""
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


def spin_rate(R, t: float) -> np.ndarray:
    """ω with [ω]× = Ṙ Rᵀ (world axes), Ṙ by central differences of R(t) [rad/s]."""
    return vee((R(t + H) - R(t - H)) / (2 * H) @ R(t).T)


def central(f, t: float, h: float) -> np.ndarray:
    return (f(t + h) - f(t - h)) / (2 * h)


# --- constant angular velocity, through the scenario's trajectory ---------------------


SPECS = {
    "circle": TrajectorySpec(kind="circle", duration=1.0, sample_rate=1.0, centre=np.array(
        [0.1, -0.2, 0.3]), radius=0.08, angular_rate=2.5, plane="xz", phase=0.7,
        rpy_deg=np.array([10.0, -25.0, 40.0]), angular_velocity=np.array([0.4, -0.7, 1.1])),
    "line": TrajectorySpec(kind="line", duration=1.5, sample_rate=1.0,  # T ≠ 1 s: T² ≠ T
                           start=np.array([0.0, 0.1, 0.2]), end=np.array([0.3, -0.1, 0.5]),
                           time_law="quintic", rpy_deg=np.array([-30.0, 15.0, 5.0]),
                           angular_velocity=np.array([-1.3, 0.2, 0.6])),
}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_constant_spin_matches_finite_differences_of_the_pose(name):
    """ω = vee(Ṙ Rᵀ), α = ω̇ = 0, v = ṗ and a = v̇, all by differences of neighbouring samples."""
    spec = SPECS[name]
    h = 1e-4  # [s]
    m = object_motion(spec, rate=1 / h)  # samples h apart
    for k in (1, m.t.size // 3, m.t.size // 2, m.t.size - 2):
        Rdot = (m.rotation[k + 1] - m.rotation[k - 1]) / (2 * h)
        tol = TOL["samples"]
        np.testing.assert_allclose(vee(Rdot @ m.rotation[k].T), m.omega[k], atol=tol)
        np.testing.assert_allclose((m.position[k + 1] - m.position[k - 1]) / (2 * h),
                                   m.velocity[k], atol=tol)
        np.testing.assert_allclose((m.velocity[k + 1] - m.velocity[k - 1]) / (2 * h),
                                   m.accel[k], atol=tol)
        np.testing.assert_allclose((m.omega[k + 1] - m.omega[k - 1]) / (2 * h), m.omega_dot[k],
                                   atol=tol)
        # R(t) = exp([ω t]×) R0, by scipy, and R stays a rotation
        want = (Rotation.from_rotvec(spec.angular_velocity * m.t[k])
                * Rotation.from_euler("xyz", spec.rpy_deg, degrees=True)).as_matrix()
        np.testing.assert_allclose(m.rotation[k], want, atol=TOL["exact"])
    assert np.any(np.abs(m.omega) > 0.1)  # it really turns


def test_rotating_box_wrench_and_offsets_in_a_scenario():
    """Two Pandas carry the box turning at a constant ω: h_o^d and r_i by the formulas here.

    f = m (a − g); t = dL/dt with L = R I_body Rᵀ ω, by central differences of L along
    exp([ω τ]×) R; r_i = R r_grasp,i. I_body is the box's (not isotropic) and R is not
    symmetric, so I_body rotated with Rᵀ instead of R, or ω × I ω dropped, fails.
    """
    base = load_spatial("dual_panda_box")
    w = np.array([0.05, -0.08, 0.1])  # [rad/s]
    trajectory = dataclasses.replace(base.trajectory, rpy_deg=np.array([4.0, -6.0, 10.0]),
                                     angular_velocity=w)
    scenario = dataclasses.replace(base, trajectory=trajectory)
    samples = build_samples(scenario, rate=2.0)
    motion = object_motion(trajectory, 2.0)
    I_body, mass = scenario.object.inertia, scenario.object.mass
    assert abs(I_body[0, 0] - I_body[2, 2]) > 1e-3  # the box is not isotropic
    for k in range(len(samples)):
        R = motion.rotation[k]

        def momentum(tau, R=R):
            Rt = Rotation.from_rotvec(w * tau).as_matrix() @ R
            return Rt @ I_body @ Rt.T @ w

        torque = central(momentum, 0.0, H2)  # constant ω: exact up to rounding
        f = mass * (motion.accel[k] - scenario.gravity)
        np.testing.assert_allclose(samples.wrench_object[k, :3], f, atol=1e-9)
        np.testing.assert_allclose(samples.wrench_object[k, 3:], torque, atol=1e-10)
        for i, arm in enumerate(scenario.arms):
            np.testing.assert_allclose(samples.grasp_offsets[k, i], R @ arm.grasp_point,
                                       atol=TOL["exact"])
    assert np.abs(samples.wrench_object[:, 3:]).max() > 1e-5  # the gyroscopic term is there


# --- changing angular velocity, on the array-level functions --------------------------


def tumbling(t: float) -> np.ndarray:
    """A rotation whose ω and α both change: exp of a curved rotation vector, then a tilt."""
    phi = np.array([0.8 * t**2, -0.5 * np.sin(2 * t), 0.3 * t + 0.4 * t**3])
    return Rotation.from_rotvec(phi).as_matrix() @ Rotation.from_euler(
        "xyz", [20.0, -35.0, 50.0], degrees=True).as_matrix()


def com(t: float) -> np.ndarray:
    return np.array([0.2 * np.cos(3 * t), 0.1 * t**2, 0.3 + 0.05 * np.sin(5 * t)])  # [m]


def omega_of(t: float) -> np.ndarray:
    return spin_rate(tumbling, t)


@pytest.mark.parametrize("t", [0.3, 0.9, 1.7])
def test_object_wrench_with_changing_spin_is_newton_euler(t):
    """T = I ω̇ + ω × I ω equals dL/dt of L = R I_body Rᵀ ω; f = m (a − g)."""
    I_body = np.array([[0.05, 0.004, -0.002], [0.004, 0.03, 0.001], [-0.002, 0.001, 0.07]])
    mass = 2.0  # [kg]
    R, w = tumbling(t), omega_of(t)
    alpha = central(omega_of, t, H2)
    accel = central(lambda s: central(com, s, H2), t, H2)
    assert np.linalg.norm(alpha) > 0.1 and np.linalg.norm(w) > 0.1

    def momentum(s):
        Rs = tumbling(s)
        return Rs @ I_body @ Rs.T @ omega_of(s)

    h = object_wrench(mass, R @ I_body @ R.T, accel, w, alpha, GRAVITY, 6)
    np.testing.assert_allclose(h[:3], mass * (accel - GRAVITY), atol=TOL["exact"])
    np.testing.assert_allclose(h[3:], central(momentum, t, H2), atol=TOL["fd2"])
    gyro = np.cross(w, R @ I_body @ R.T @ w)
    assert np.linalg.norm(gyro) > 100 * TOL["fd2"]  # dropping ω × I ω would show
    # the plane keeps (f_x, f_z, t_y)
    np.testing.assert_array_equal(
        object_wrench(mass, R @ I_body @ R.T, accel, w, alpha, GRAVITY, 3), h[[0, 2, 4]])


@pytest.mark.parametrize("t", [0.3, 0.9, 1.7])
def test_grasp_kinematics_with_changing_spin_match_finite_differences(t):
    """The grasp point p_o + R r_grasp: its velocity and acceleration by differences.

    Checks v = v_o + ω × r and a = a_o + α × r + ω × (ω × r) with ω and α changing,
    r = R r_grasp (not Rᵀ), and the grasp frame R R_grasp.
    """
    r_grasp = np.array([0.12, -0.05, 0.08])  # [m], object frame
    arm = SimpleNamespace(spec=SimpleNamespace(grasp_point=r_grasp,
                                               grasp_rpy_deg=np.array([90.0, 0.0, 30.0])))

    def point(s):
        return com(s) + tumbling(s) @ r_grasp

    w, alpha = omega_of(t), central(omega_of, t, H2)
    v_o, a_o = central(com, t, H), central(lambda s: central(com, s, H2), t, H2)
    g = _targets(arm, tumbling(t)[None], com(t)[None], v_o[None], a_o[None], w[None],
                 alpha[None])
    np.testing.assert_allclose(g.position[0], point(t), atol=TOL["exact"])
    np.testing.assert_allclose(g.offset[0], tumbling(t) @ r_grasp, atol=TOL["exact"])
    np.testing.assert_allclose(g.twist[0, :3], central(point, t, H), atol=TOL["fd1"])
    np.testing.assert_allclose(g.twist[0, 3:], w, atol=0)
    np.testing.assert_allclose(g.accel[0, :3], central(lambda s: central(point, s, H2), t, H2),
                               atol=TOL["fd2"])
    np.testing.assert_allclose(g.accel[0, 3:], alpha, atol=0)
    want = tumbling(t) @ Rotation.from_euler("xyz", [90.0, 0.0, 30.0], degrees=True).as_matrix()
    np.testing.assert_allclose(g.rotation[0], want, atol=TOL["exact"])
    # the centripetal part is large enough here to be seen
    r = tumbling(t) @ r_grasp
    assert np.linalg.norm(np.cross(w, np.cross(w, r))) > 100 * TOL["fd2"]
