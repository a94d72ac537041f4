"""P0 and P1 closed forms against LPs solved by cvxpy with Clarabel, identities of the
rules, and infeasibility reported, never zero.
"""

from __future__ import annotations

from fractions import Fraction

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import assume, given, settings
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


def exact_scale_limit(bias, rate, tau_max) -> Fraction | None:
    """Max k ≥ 0 with |b_j + k a_j| ≤ τ_j for all j, in exact rational arithmetic.

    Each joint with a_j ≠ 0 allows k between (−τ_j − b_j)/a_j and (τ_j − b_j)/a_j (in
    either order); a joint with a_j = 0 allows every k or none. None: infeasible;
    ``inf``: unbounded.
    """
    lo, hi = Fraction(0), None
    for b, a, t in zip(map(Fraction, bias), map(Fraction, rate), map(Fraction, tau_max)):
        if a == 0:
            if abs(b) > t:
                return None
            continue
        ends = sorted(((-t - b) / a, (t - b) / a))
        lo, hi = max(lo, ends[0]), ends[1] if hi is None else min(hi, ends[1])
    if hi is None:
        return Fraction(10) ** 400  # unbounded: larger than any float
    return hi if hi >= lo else None


# a rate anywhere from 1e-10 to 10 (either sign), or exactly 0 (an idle joint)
rates = st.one_of(st.just(0.0), st.builds(lambda e, sgn: sgn * 10.0 ** e, st.floats(-10, 1),
                                          st.sampled_from([1.0, -1.0])))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-2.0, 2.0), rates, st.floats(0.1, 3.0)),
                min_size=1, max_size=6))
def test_scale_limit_is_exact_over_the_whole_range_of_rates(rows):
    """Rates from 1e-10 up to 10 all limit k (none is treated as idle), against exact arithmetic.

    Near-ties between the largest lower end and the smallest upper end are skipped
    (there float rounding decides feasibility).
    """
    bias, rate, tau = (np.array(c) for c in zip(*rows))
    k = float(scale_limit(bias, rate, tau))
    exact = exact_scale_limit(bias, rate, tau)
    if exact is None:
        lows = [max(0.0, min((-t - b) / a, (t - b) / a)) for b, a, t in rows if a != 0]
        highs = [max((-t - b) / a, (t - b) / a) for b, a, t in rows if a != 0]
        assume(not lows or not highs or max(lows) - min(highs) > 1e-9 * max(1.0, max(lows)))
        assert np.isnan(k)
    elif exact > Fraction(10) ** 300:
        assert k == np.inf
    else:
        assert k == pytest.approx(float(exact), rel=1e-12)


@pytest.mark.parametrize("rate", [1e-1, 1e-3, 1e-6, 1e-9])
def test_a_tiny_rate_still_limits_k(rate):
    """Bias 0.999, τ_max 1: k = (1 − 0.999)/a, finite however small the rate a is."""
    k = scale_limit(np.array([0.999]), np.array([rate]), np.array([1.0]))
    assert float(k) == pytest.approx(1e-3 / rate, rel=1e-9)
    assert float(scale_limit(np.array([0.999]), np.array([-rate]), np.array([1.0]))) == \
        pytest.approx(1.999 / rate, rel=1e-9)


@pytest.mark.parametrize("scale", [1.0, 1e-3, 1e-6])
def test_p0_and_p1_with_small_jacobians_equal_the_exact_1d_programs(scale):
    """K0 and K1 on a random team whose J_iᵀ h_o^d are of size ``scale``, against Fractions."""
    rng = np.random.default_rng(5)
    N, d, n = 3, 3, 3
    J = tuple(scale * rng.normal(size=(1, d, n)) for _ in range(N))
    tau_max = tuple(rng.uniform(0.5, 2.0, n) for _ in range(N))
    bias = tuple(t * rng.uniform(-0.999, 0.999, (1, n)) for t in tau_max)
    r = rng.uniform(-0.2, 0.2, (1, N, 3))
    r[..., 1] = 0.0
    S = Samples(t=np.zeros(1), wrench_object=np.array([[0.3, 19.6, 0.0]]), grasp_offsets=r,
                jacobians=J, tau_bias=bias, tau_max=tau_max, arm_names=("a", "b", "c"))
    k0 = capability_p0(S)[0]
    h_o = S.wrench_object[0]
    for i in range(N):
        exact = exact_scale_limit(bias[i][0], J[i][0].T @ h_o, tau_max[i])
        assert exact is not None and k0[i] == pytest.approx(float(exact), rel=1e-12)
    alpha, beta = rule_coefficients("prop", k0[None])
    k1 = capability_p1(S, alpha, beta)[0]
    delta = beta[0] @ r[0]
    h_delta = np.array([0.0, 0.0, -(delta[2] * h_o[0] - delta[0] * h_o[1])])  # (0, −(Δ × f)_y)
    for i in range(N):
        JT = J[i][0].T
        exact = exact_scale_limit(bias[i][0] + alpha[0, i] * JT @ h_delta, JT @ h_o, tau_max[i])
        assert exact is not None and k1[i] == pytest.approx(float(exact), rel=1e-12)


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


def test_prop_rule_is_k_over_its_sum_and_the_limit_at_inf():
    """β ∝ k: k / Σk row by row (uniform where Σk = 0), NaN read as 0, +inf arms share."""
    rng = np.random.default_rng(5)
    k0 = rng.uniform(0.0, 3.0, (40, 4))
    k0[3] = 0.0
    _, beta = rule_coefficients("prop", k0)
    total = k0.sum(axis=1, keepdims=True)
    want = k0 / np.where(total > 0, total, 1.0)
    want[3] = 0.25
    np.testing.assert_array_equal(beta, want)
    odd = k0.copy()
    odd[5, 1], odd[7, :2], odd[9, 2] = np.nan, np.inf, np.inf  # the masked path, row by row
    _, b = rule_coefficients("prop", odd)
    keep = np.setdiff1d(np.arange(40), [5, 7, 9])
    np.testing.assert_array_equal(b[keep], want[keep])
    r5 = odd[5].copy()
    r5[1] = 0.0
    np.testing.assert_allclose(b[5], r5 / r5.sum(), rtol=1e-15)
    np.testing.assert_array_equal(b[7], [0.5, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(b[9], [0.0, 0.0, 1.0, 0.0])
