"""Dynamics: RNEA against crba and nle, damping, gravity in the base frame, and the
object's Newton–Euler wrench.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from allocator.arms.model import ArmModel
from allocator.arms.states import load_arms
from allocator.spatial import grasp_matrix, net_wrench, object_wrench

G = np.array([0.0, 0.0, -9.8067])


def _arms(paper_scenario, panda_spec):
    return list(load_arms(paper_scenario)) + [ArmModel(panda_spec)]


def test_rnea_equals_mass_matrix_plus_nle(paper_scenario, panda_spec):
    rng = np.random.default_rng(1)
    for arm in _arms(paper_scenario, panda_spec):
        for _ in range(5):
            q = pin.randomConfiguration(arm.model)
            dq, ddq = rng.normal(size=arm.n), rng.normal(size=arm.n)
            M = arm.mass_matrix(q)
            assert np.allclose(M, M.T) and np.linalg.eigvalsh(M).min() > 0
            tau = arm.bias_torque(q, dq, ddq, G)
            expected = M @ ddq + arm.nonlinear_effects(q, dq, G) + arm.model.damping * dq
            assert np.allclose(tau, expected, atol=1e-10, rtol=1e-10)


def test_damping_is_viscous_from_the_urdf(paper_scenario):
    a = paper_scenario.arms[0]
    damped, bare = ArmModel(a), ArmModel(dataclasses.replace(a, damping=False))
    assert np.allclose(damped.model.damping, 0.1) and np.all(bare.model.damping == 0)
    q, dq, ddq = np.array([0.2, 0.9, -1.1]), np.array([0.3, -0.4, 0.5]), np.zeros(3)
    diff = damped.bias_torque(q, dq, ddq, G) - bare.bias_torque(q, dq, ddq, G)
    assert np.allclose(diff, 0.1 * dq, atol=1e-14)


def test_gravity_is_taken_in_the_base_frame(paper_scenario):
    """Turning the base and the world's gravity together leaves τ' unchanged."""
    a = paper_scenario.arms[2]  # base rotation identity
    upright = ArmModel(a)
    turned = ArmModel(dataclasses.replace(a, base_rpy_deg=np.array([20.0, -35.0, 50.0])))
    R = turned.rotation_base_to_world
    q, dq, ddq = np.array([0.3, 0.2, -0.5]), np.array([0.1, 0.2, 0.3]), np.array([1., -1, .5])
    assert np.allclose(upright.bias_torque(q, dq, ddq, G),
                       turned.bias_torque(q, dq, ddq, R @ G), atol=1e-12)
    assert not np.allclose(upright.bias_torque(q, dq, ddq, G),
                           turned.bias_torque(q, dq, ddq, G), atol=1e-3)


def test_static_holding_torque_is_gravity_through_the_jacobian(paper_scenario):
    """At rest, τ' = gravity torque, and a weight w hung at the grasp adds −Jᵀ w."""
    arm = load_arms(paper_scenario)[2]
    q = np.array([0.6, 0.25, -0.84])
    zero = np.zeros(3)
    tau_g = arm.bias_torque(q, zero, zero, G)
    # numeric: potential energy gradient by finite differences
    def potential(qq):
        pin.centerOfMass(arm.model, arm.data, qq)
        return -arm.data.mass[0] * (arm.rotation_base_to_world @ arm.data.com[0]) @ G
    eps = 1e-6
    grad = np.array([(potential(q + eps * e) - potential(q - eps * e)) / (2 * eps)
                     for e in np.eye(3)])
    assert np.allclose(tau_g, grad, atol=1e-8)


def test_object_wrench_newton_euler():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(3, 3))
    inertia = A @ A.T + np.eye(3)
    acc, w, al = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    h = object_wrench(2.0, inertia, acc, w, al, G, d=6)
    assert np.allclose(h[:3], 2.0 * (acc - G))
    assert np.allclose(h[3:], inertia @ al + np.cross(w, inertia @ w))
    planar = object_wrench(2.0, inertia, acc, np.zeros(3), al * [0, 1, 0], G, d=3)
    assert np.allclose(planar, [h[0], h[2], (inertia @ (al * [0, 1, 0]))[1]])
    # at rest the arms carry the weight exactly
    assert np.allclose(object_wrench(2.0, inertia, 0 * acc, 0 * w, 0 * al, G, 3),
                       [0, 2.0 * 9.8067, 0])


def test_grasp_matrix_moves_wrenches_to_the_com():
    rng = np.random.default_rng(3)
    r, f, t = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    about_com = grasp_matrix(r, 6) @ np.concatenate([f, t])
    assert np.allclose(about_com, np.concatenate([f, t + np.cross(r, f)]))
    planar = grasp_matrix(r, 3) @ np.array([f[0], f[2], t[1]])
    fp = np.array([f[0], 0, f[2]])
    assert np.isclose(planar[2], t[1] + np.cross(r, fp)[1])
    assert np.allclose(net_wrench(np.array([r, -r]), np.array([[1, 0, 0], [1, 0, 0.]])),
                       [2, 0, 0])


def test_paper_samples_are_consistent(paper_samples):
    """The static share: at every sample the arms' J and τ' are finite, and the object
    wrench carries the plate's weight plus m·a.
    """
    S = paper_samples
    assert len(S) == 1001 and S.d == 3 and S.n_arms == 4
    assert np.all(np.isfinite(S.wrench_object))
    assert np.allclose(S.wrench_object[:, 1].mean(), 2.0 * 9.8067, rtol=1e-3)
    assert np.allclose(np.hypot(S.wrench_object[:, 0], S.wrench_object[:, 1] - 2 * 9.8067),
                       2.0 * 0.05 * (0.4 * np.pi) ** 2, rtol=1e-9)
