"""P0 and P1 closed forms against LPs solved by cvxpy with Clarabel, identities of the
rules, and infeasibility reported, never zero.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator.programs.closed_form import (
    RULES,
    capability_k1,
    capability_p0,
    capability_p1,
    rule_coefficients,
    scale_limit,
    self_support_report,
    self_supporting,
)
from allocator.sample import Samples

TOL = 1e-7


def lp_scale(bias, rate, tau_max):
    """Max k ≥ 0 s.t. |bias + k rate| ≤ tau_max, by cvxpy + Clarabel."""
    k = cp.Variable()
    prob = cp.Problem(cp.Maximize(k), [k >= 0, cp.abs(bias + k * rate) <= tau_max])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status == cp.OPTIMAL, prob.status
    return float(k.value)


def test_p0_closed_form_equals_lp_on_the_paper(paper_samples):
    k0 = capability_p0(paper_samples)
    for s in range(0, len(paper_samples), 97):
        smp = paper_samples[s]
        for i in range(smp.n_arms):
            rate = smp.jacobians[i].T @ smp.wrench_object
            assert abs(k0[s, i] - lp_scale(smp.tau_bias[i], rate, smp.tau_max[i])) < TOL


def test_p1_closed_form_equals_lp_on_the_paper(paper_samples):
    k0 = capability_p0(paper_samples)
    for rule in RULES:
        alpha, beta = rule_coefficients(rule, k0)
        k1 = capability_p1(paper_samples, alpha, beta)
        for s in range(3, len(paper_samples), 131):
            smp = paper_samples[s]
            r, f = smp.grasp_offsets, smp.wrench_object[:2]
            delta = beta[s] @ r
            t_delta = delta[2] * f[0] - delta[0] * f[1]  # (Δ × f)_y
            h_delta = np.array([0.0, 0.0, -t_delta])
            for i in range(smp.n_arms):
                JT = smp.jacobians[i].T
                bias = smp.tau_bias[i] + alpha[s, i] * JT @ h_delta
                assert abs(k1[s, i] - lp_scale(bias, JT @ smp.wrench_object,
                                               smp.tau_max[i])) < TOL


finite = st.floats(-2.0, 2.0, allow_nan=False)


def lp_scale_or_nan(bias, rate, tau_max):
    k = cp.Variable()
    prob = cp.Problem(cp.Maximize(k), [k >= 0, cp.abs(bias + k * rate) <= tau_max])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return float(k.value) if prob.status == cp.OPTIMAL else np.nan


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=6))
def test_scale_limit_equals_lp_on_random_rows(rows):
    bias = np.array([b for b, _ in rows])  # |bias| up to 2 τ_max: k = 0 may be infeasible
    rate = np.array([a if abs(a) > 1e-2 else 0.0 for _, a in rows])
    tau = np.ones(len(rows)) * 1.0
    k = float(scale_limit(bias, rate, tau))
    if np.all(np.abs(rate) <= 1e-12):
        assert k == np.inf if np.all(np.abs(bias) <= 1) else np.isnan(k)
        return
    lp = lp_scale_or_nan(bias, rate, tau)
    if np.isnan(lp):
        assert np.isnan(k)
    else:
        assert abs(k - lp) < TOL * max(1.0, k)


def test_arm_that_cannot_move_itself_is_infeasible_not_zero():
    bias = np.array([[1.2, 0.0]])
    k = scale_limit(bias, np.array([[0.5, 0.1]]), np.array([1.0, 1.0]))
    assert np.isnan(k[0])  # the task wrench only adds to the overloaded joint
    helped = scale_limit(bias, np.array([[-0.5, 0.1]]), np.array([1.0, 1.0]))
    assert helped[0] == pytest.approx(min(2.2 / 0.5, 1.0 / 0.1))  # k ∈ [0.4, 4.4] ∩ [−10, 10]
    S = Samples(t=np.array([0.25]), wrench_object=np.array([[0.0, 19.6, 0.0]]),
                grasp_offsets=np.zeros((1, 1, 3)), jacobians=(np.eye(3)[None, :, :2],),
                tau_bias=(bias,), tau_max=(np.ones(2),), arm_names=("weak",))
    # P0 is a per-arm program: an arm that cannot move itself makes it infeasible even
    # where the task wrench would prop the overloaded joint up (FORMULATIONS.md, P0)
    assert not self_supporting(S)[0, 0]
    assert np.isnan(capability_p0(S)[0, 0])
    (line,) = self_support_report(S)
    assert "arm 'weak'" in line and "joint 0" in line and "[0.2500, 0.2500] s" in line
    assert "1.2 N·m > τ_max = 1 N·m" in line


def test_k1_with_zero_alpha_is_k0(paper_samples):
    k0 = capability_p0(paper_samples)
    _, beta = rule_coefficients("prop", k0)
    assert np.allclose(capability_p1(paper_samples, 0 * beta, beta), k0, atol=1e-12)


def test_symmetric_grasp_and_uniform_beta_give_no_disturbance(paper_samples):
    """The paper's grasps are symmetric about the CoM, so uniform β makes Δ = 0 and K1 = K0."""
    k0 = capability_p0(paper_samples)
    assert np.allclose(capability_k1(paper_samples, "uniform", k0), k0, atol=1e-12)


def test_k1_can_fall_below_k0(paper_samples):
    """Counterexample to the paper's "no reduction" claim, on its own trajectory."""
    k0 = capability_p0(paper_samples).sum(axis=1)
    k1 = capability_k1(paper_samples, "prop").sum(axis=1)
    s = int(np.argmax(k0 - k1))
    assert k1[s] < k0[s] - 1e-3, f"K1 {k1[s]} vs K0 {k0[s]} at t = {paper_samples.t[s]}"


def test_rules_sum_to_one(paper_samples):
    k0 = capability_p0(paper_samples)
    for rule in RULES:
        alpha, beta = rule_coefficients(rule, k0)
        assert np.allclose(alpha.sum(axis=1), 1) and np.allclose(beta.sum(axis=1), 1)
        assert np.all(beta >= 0)
