"""The posture rule of redundant arms, and the posture design, on dual_panda_box.

allocator.arms.posture gives the rule, allocator.design.posture.design the design.

The rule's rates are checked against central differences of the IK's own q(t)
(ArmModel.inverse_kinematics with the pull, run to convergence), and against the
rigid-grasp identities with J̇ q̇ from Pinocchio's Jacobian. The design is checked
against the numeric pipeline (IK, Pinocchio τ', P4 by HiGHS) and against a
brute-force baseline of random self-motion postures.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from allocator.arms.model import ArmModel
from allocator.arms.posture import follow_rule, posture_rates, posture_rule, self_motion_curvature
from allocator.arms.states import grasp_targets, load_arms
from allocator.arms.symbolic import symbolic_arm
from allocator.design.posture import design as dp
from allocator.errors import AllocatorError
from allocator.scene.trajectory import object_motion

from .problems import load_spatial

# Tolerances, one table.
TOL = {
    "fd": 1e-6,  # rule rates against central differences of IK's q(t) [rad/s, rad/s²]
    "identity": 1e-9,  # J q̇ = v, J q̈ + J̇ q̇ = a, residuals of the rule [m/s, m/s², ...]
    "jdot_fd": 1e-6,  # the same with J̇ q̇ by central differences of J
    "stationary": 1e-9,  # ‖(I − J⁺J)(q − q_ref)‖ at the converged IK [rad]
    "agree": 1e-6,  # IPOPT's min λ against the numeric pipeline's (written here, not imported)
    "beat": 1e-6,  # IPOPT's design against the brute-force best
}
T_STEP = 1e-3  # [s], 4th-order central differences in time
Q_STEP = 1e-6  # [rad], central differences of J along q̇
INSTANTS = (0.05, 0.37, 1.21)  # [s], > T_STEP


@pytest.fixture(scope="module")
def scenario():
    return load_spatial("dual_panda_box")


@pytest.fixture(scope="module")
def left(scenario):
    arm = load_arms(scenario)[0]
    return arm, posture_rule(symbolic_arm(arm, scenario.gravity))


def _target(scenario, arm, t):
    """Grasp pose, twist and acceleration of ``arm`` at time t > 0 [s].

    They are the last sample of a one-interval motion of duration t.
    """
    motion = object_motion(dataclasses.replace(scenario.trajectory, duration=t,
                                               sample_rate=1.0 / t))
    return grasp_targets(arm, motion, motion.t.size - 1)[:3]


def _ik(scenario, arm, q_ref, t, q_start):
    pose, twist, accel = _target(scenario, arm, t)
    return arm.inverse_kinematics(pose, q_start, t=t, q_reference=q_ref), twist, accel


def _derivative(f):
    """(−f₂ + 8 f₁ − 8 f₋₁ + f₋₂) / (12 h), from values at t + k h."""
    return (-f[2] + 8 * f[1] - 8 * f[-1] + f[-2]) / (12 * T_STEP)


def _null_projection(J):
    return np.eye(J.shape[1]) - np.linalg.pinv(J) @ J


@pytest.mark.parametrize("t", INSTANTS)
def test_rates_are_the_derivatives_of_the_ik(scenario, left, t):
    """q̇, q̈ of the rule = central differences of IK-with-pull's q(t) (and of the rule's q̇)."""
    arm, rule = left
    q_ref = np.asarray(arm.spec.ik_seed, float)
    q, twist, accel = _ik(scenario, arm, q_ref, t + 0.5, q_ref)  # away from the seed
    q, twist, accel = _ik(scenario, arm, q_ref, t, q)
    J = arm.jacobian_in_world(q)
    assert np.linalg.norm(_null_projection(J) @ (q - q_ref)) < TOL["stationary"]
    dq, ddq = posture_rates(rule, q, q_ref, twist, accel, t)
    # 4th-order central differences: q(t + k h) by IK from q, and the rule's q̇ there
    qs, dqs = {}, {}
    for k in (-2, -1, 1, 2):
        qs[k], tw, ac = _ik(scenario, arm, q_ref, t + k * T_STEP, q)
        dqs[k] = posture_rates(rule, qs[k], q_ref, tw, ac)[0]
    np.testing.assert_allclose(dq, _derivative(qs), rtol=0, atol=TOL["fd"])
    np.testing.assert_allclose(ddq, _derivative(dqs), rtol=0, atol=TOL["fd"])
    # the minimum-norm rates are not the IK's derivatives: the check can tell them apart
    dq_min, ddq_min = arm.joint_rates(q, twist, accel, tuple(range(6)))
    assert np.abs(dq_min - dq).max() > 1e3 * TOL["fd"]
    assert np.abs(ddq_min - ddq).max() > 1e3 * TOL["fd"]


@pytest.mark.parametrize("t", INSTANTS)
def test_rigid_grasp_identities(scenario, left, t):
    """J q̇ = v and J q̈ + J̇ q̇ = a, J and J̇ q̇ from Pinocchio; the rule's residuals vanish."""
    arm, rule = left
    q_ref = np.asarray(arm.spec.ik_seed, float)
    q, twist, accel = _ik(scenario, arm, q_ref, t, q_ref)
    r = rule.rates(q, q_ref, twist, accel, t)
    J = arm.jacobian_in_world(q)
    assert np.abs(J @ r.dq - twist).max() < TOL["identity"]
    Jdot_dq = (arm.jacobian_in_world(q + Q_STEP * r.dq)
               - arm.jacobian_in_world(q - Q_STEP * r.dq)) @ r.dq / (2 * Q_STEP)
    assert np.abs(J @ r.ddq + Jdot_dq - accel).max() < TOL["jdot_fd"]
    res = np.asarray(rule.residuals(q, q_ref, r.mu, r.dq, r.dmu, r.ddq, r.ddmu, twist,
                                    accel)).ravel()
    assert res.shape == (7 + 2 * 13,) and np.abs(res).max() < TOL["identity"]
    # μ = J⁺ᵀ (q − q_ref) solves the stationarity exactly
    assert np.abs(q - q_ref - J.T @ r.mu).max() < TOL["stationary"]


def test_at_the_reference_the_velocity_is_minimum_norm(scenario, left):
    """At q = q_ref, μ = 0 and the rule's q̇ is J⁺ v; the curvature along the self-motion is 1."""
    arm, rule = left
    q_ref = np.asarray(arm.spec.ik_seed, float)
    q, twist, accel = _ik(scenario, arm, q_ref, 0.8, q_ref)
    r = rule.rates(q, q, twist, accel)
    assert np.abs(r.mu).max() < 1e-12
    dq_min, _ = arm.joint_rates(q, twist, accel, tuple(range(6)))
    np.testing.assert_allclose(r.dq, dq_min, rtol=0, atol=TOL["identity"])
    z, c = self_motion_curvature(arm.jacobian_in_world(q), np.eye(7))
    assert abs(c - 1.0) < 1e-12 and abs(np.linalg.norm(z) - 1) < 1e-12
    assert np.abs(arm.jacobian_in_world(q) @ z).max() < 1e-12


def test_non_redundant_arm_gives_the_unique_rates(scenario):
    """With joint 7 locked (n = 6) the rule's rates are J⁻¹v and J⁻¹(a − J̇q̇), whatever q_ref."""
    spec = scenario.arms[0]
    spec6 = dataclasses.replace(spec, locked_joints={**spec.locked_joints, "panda_joint7": 0.8},
                                ik_seed=np.asarray(spec.ik_seed)[:6],
                                torque_limit=np.asarray(spec.torque_limit)[:6])
    arm = ArmModel(spec6)
    rule = posture_rule(symbolic_arm(arm, scenario.gravity))
    q, twist, accel = _ik(scenario, arm, None, 0.6, spec6.ik_seed)
    dq, ddq = posture_rates(rule, q, q + 0.3, twist, accel)
    dq_pin, ddq_pin = arm.joint_rates(q, twist, accel, tuple(range(6)))
    np.testing.assert_allclose(dq, dq_pin, rtol=0, atol=TOL["identity"])
    np.testing.assert_allclose(ddq, ddq_pin, rtol=0, atol=1e-8)


def test_wrong_lengths_raise(left):
    arm, rule = left
    with pytest.raises(AllocatorError, match="7 entries"):
        posture_rates(rule, np.zeros(6), np.zeros(7), np.zeros(6), np.zeros(6))


def test_follow_rule_matches_the_rates(scenario, left):
    """follow_rule: IK with the pull, then the rule's rates and Pinocchio's τ', per instant."""
    arm, rule = left
    motion = object_motion(scenario.trajectory)
    ks = [0, 40, 80]
    targets = [grasp_targets(arm, motion, k)[:3] for k in ks]
    q_ref = np.asarray(arm.spec.ik_seed, float)
    st = follow_rule(arm, rule, targets, motion.t[ks], q_ref, scenario.gravity)
    for s, (_, twist, accel) in enumerate(targets):
        dq, ddq = posture_rates(rule, st.q[s], q_ref, twist, accel)
        np.testing.assert_allclose(st.dq[s], dq, atol=1e-12)
        np.testing.assert_allclose(st.tau_bias[s], arm.bias_torque(st.q[s], dq, ddq,
                                                                   scenario.gravity), atol=1e-12)
        assert st.curvature[s] > 0


# --- posture design ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def instant(scenario):
    """The instant design at t = 0.7 s: 2 random starts, a 12-posture baseline."""
    return dp.design_posture(scenario, t=0.7, starts=2, baseline=12, seed=0)


@pytest.fixture(scope="module")
def trajectory(scenario):
    """The trajectory design at two samples (t = 0 and 0.6 s, a bridge every 0.2 s)."""
    return dp.design_posture(scenario, t=[0.0, 0.6], bridge_dt=0.2, starts=1, pool=8,
                             screen=16, baseline=8, seed=0)


@pytest.mark.parametrize("which", ["instant", "trajectory"])
def test_design_matches_or_beats_brute_force(which, request):
    d = request.getfixturevalue(which)
    assert d.baseline is not None and np.isfinite(d.baseline.values).any()
    assert d.after >= d.baseline.best - TOL["beat"]
    assert d.after >= d.before - TOL["beat"]


@pytest.mark.parametrize("which", ["instant", "trajectory"])
def test_ipopt_agrees_with_the_numeric_pipeline(which, request, scenario):
    """Re-evaluating the designed postures by IK, Pinocchio and HiGHS gives IPOPT's λ."""
    d = request.getfixturevalue(which)
    run = d.starts[d.best]
    assert d.confirmed and run.confirmed and run.status in dp.ACCEPTED
    assert abs(d.after - float(d.lam_ipopt.min())) < TOL["agree"]
    # the optimised scenario reproduces it from its own ik_seed
    case = dp.posture_case(d.optimised_scenario(), d.times)
    ev = dp.evaluate(case, [np.asarray(a.ik_seed) for a in d.optimised_scenario().arms])
    np.testing.assert_allclose(ev.lam, d.lam_after, rtol=0, atol=1e-9)
    # the new ik_seed is the posture the arm takes at the first design sample
    for arm, states in zip(case.arms, ev.arms, strict=True):
        np.testing.assert_allclose(states.q[0], arm.spec.ik_seed, atol=1e-9)


def test_nlp_rows_are_the_numeric_pipeline(scenario, trajectory):
    """At a start built from the numeric pipeline, every NLP row holds.

    So the symbolic FK, rule and τ' agree with IK, the rule's rates and RNEA.
    """
    case, nlp = trajectory.case, trajectory.nlp
    np.testing.assert_allclose(case.path_times, [0.0, 0.2, 0.4, 0.6], atol=1e-12)  # 2 bridges
    seeds = [np.asarray(a.ik_seed, float) for a in scenario.arms]
    ev = dp.evaluate(case, dp.postures_at_anchor(case, seeds))
    x0 = dp.initial_point(nlp, ev)
    g = np.asarray(nlp.constraints(x0)).ravel()
    eq = nlp.lbg == nlp.ubg
    assert np.abs(g[eq] - nlp.lbg[eq]).max() < 1e-8
    assert np.all(g[~eq] >= nlp.lbg[~eq] - 1e-8) and np.all(g[~eq] <= nlp.ubg[~eq] + 1e-8)
    # the torque rows are P4's at its optimum: at each sample some joint is at its limit
    tau = g[nlp.torque_rows].reshape(2, -1)  # (samples, rows of both arms)
    np.testing.assert_allclose(np.abs(tau).max(axis=1), 1.0, atol=1e-7)


def test_design_rejects_planar(paper_scenario):
    with pytest.raises(AllocatorError, match="spatial"):
        dp.design_posture(paper_scenario, t=0.0, starts=0)


def test_design_needs_an_ik_seed(scenario):
    arms = (dataclasses.replace(scenario.arms[0], ik_seed=None),) + scenario.arms[1:]
    with pytest.raises(AllocatorError, match="ik_seed"):
        dp.design_posture(dataclasses.replace(scenario, arms=arms), t=0.0, starts=0)


def test_the_rule_of_a_model_is_the_symbolic_rule_shared_by_arms_of_one_kind(scenario, left):
    """`model_posture_rule` (J of the batched functions, no CSE pass) equals the rule on the
    symbolic arm at random states; the two Pandas (one kind, one base rotation) share its
    functions under their own names, and a rotated base gets a rule of its own.
    """
    from allocator.arms.posture import model_posture_rule

    arms = load_arms(scenario)
    arm, ref = left
    r0, r1 = model_posture_rule(arms[0]), model_posture_rule(arms[1])
    assert (r0.name, r1.name) == (arms[0].name, arms[1].name)
    assert r0.kkt is r1.kkt and r0.velocity_rhs is r1.velocity_rhs
    rng = np.random.default_rng(3)
    n = arm.n
    for _ in range(3):
        q, dq, ddq = (rng.uniform(-1, 1, n) for _ in range(3))
        mu, dmu, ddmu, v, a = (rng.normal(size=6) for _ in range(5))
        pairs = [(r0.jacobian(q), ref.jacobian(q)), (r0.kkt(q, mu), ref.kkt(q, mu)),
                 *zip(r0.velocity_rhs(q, mu, dq, dmu), ref.velocity_rhs(q, mu, dq, dmu),
                      strict=True),
                 (r0.residuals(q, q, mu, dq, dmu, ddq, ddmu, v, a),
                  ref.residuals(q, q, mu, dq, dmu, ddq, ddmu, v, a))]
        for x, y in pairs:
            x, y = np.asarray(x), np.asarray(y)
            assert np.abs(x - y).max() <= 1e-10 * max(1.0, np.abs(y).max())
    turned = ArmModel(dataclasses.replace(arms[0].spec, base_rpy_deg=np.array([0.0, 0.0, 30.0])))
    r2 = model_posture_rule(turned)
    assert r2.kkt is not r0.kkt
    q = np.asarray(turned.spec.ik_seed, float)
    assert np.abs(np.asarray(r2.jacobian(q)) - turned.jacobian_in_world(q)).max() <= 1e-10
    assert np.abs(np.asarray(r2.jacobian(q)) - np.asarray(r0.jacobian(q))).max() > 0.1
