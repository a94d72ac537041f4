"""The whole-trajectory path gives the reference path's metrics (build_pX + solve, capability)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from allocator import programs as pr
from allocator.fast.batch import batch_metrics
from allocator.fast.monitor import CapabilityMonitor
from allocator.fast.stacked import Team, closed_forms, scale_limit_segments, stack
from allocator.programs.closed_form import (
    RULES,
    capability_k1,
    capability_p0,
    capability_p1,
    disturbance_moment,
    rule_coefficients,
    scale_limit,
)
from allocator.sample import Samples
from allocator.solvers.dispatch import solve

from .problems import random_trajectory

TOL = {  # one table: what is compared, and to what
    "closed_form": 1e-12,  # P0/P1 k_i against capability.py (same formula, other order)
    "lp": 1e-6,  # K_alpha, λ*, u* against the reference (HiGHS on programs.build_pX)
    "feasibility": 1e-7,  # the batch's own solutions
    "paths": 1e-8,  # batch against the monitor, or one chunking against another
}
STRIDE = 5
PROPERTY = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def reference(sample) -> dict[str, float]:
    """K_alpha, λ*, u* by the reference path: the programs as data, solved by HiGHS."""
    return {"K_alpha": solve(pr.build_p2(sample)).objective,
            "lambda_opt": solve(pr.build_p4(sample)).objective,
            "u_opt": solve(pr.build_p5_lp(sample)).objective}


@pytest.fixture(scope="module")
def paper_batch(paper_samples):
    return batch_metrics(paper_samples)


def test_closed_forms_equal_capability(paper_samples):
    team = Team.of(paper_samples.tau_max, paper_samples.d)
    st_ = stack(paper_samples)
    k0 = capability_p0(paper_samples)
    for rule in RULES:
        cf = closed_forms(st_, team, rule)
        np.testing.assert_allclose(cf.k0, k0, rtol=TOL["closed_form"], atol=0)
        np.testing.assert_allclose(cf.k1, capability_k1(paper_samples, rule, k0),
                                   rtol=TOL["closed_form"], atol=0)
        alpha, beta = rule_coefficients(rule, k0)
        # k0 above agrees to a few ulp (another summation order); the rules then map it
        # to α, β by the same arithmetic, exactly:
        a_own, b_own = rule_coefficients(rule, cf.k0)
        np.testing.assert_array_equal(cf.alpha, a_own)
        np.testing.assert_array_equal(cf.beta, b_own)
        np.testing.assert_allclose(cf.alpha, alpha, rtol=1e-12)
        np.testing.assert_allclose(cf.beta, beta, rtol=1e-12)
        np.testing.assert_allclose(cf.t_delta, disturbance_moment(paper_samples, beta),
                                   rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("d", [3, 6])
def test_closed_forms_in_space_and_with_zero_rates(d):
    """Spatial teams, and arms whose torque rate vanishes on some joints (idle joints)."""
    s = random_trajectory(7 + d, 3, d, 40)
    s.jacobians[1][:, :, 0] = 0.0  # joint 0 of arm 1 carries no task wrench: a_j = 0
    s.tau_bias[1][::3, 0] = 5.0  # … and at every 3rd sample it is over its limit alone: NaN
    team, st_ = Team.of(s.tau_max, d), stack(s)
    k0 = capability_p0(s)
    assert np.isnan(k0[::3, 1]).all()
    cf = closed_forms(st_, team)
    np.testing.assert_allclose(cf.k0, k0, rtol=TOL["closed_form"], atol=0)
    np.testing.assert_allclose(cf.k1, capability_k1(s, k0=k0), rtol=TOL["closed_form"], atol=0)


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.integers(1, 5))
def test_segment_scale_limit_equals_scale_limit(seed, n_arms):
    """Per-arm minima over stacked joints, including a_j = 0, unbounded and infeasible arms."""
    rng = np.random.default_rng(seed)
    n = rng.integers(1, 5, n_arms)
    tau_max = [rng.uniform(0.5, 2.0, k) for k in n]
    team = Team.of(tau_max, 3)
    S = 20
    bias = rng.normal(scale=1.2, size=(S, team.n_total))
    rate = rng.normal(size=(S, team.n_total)) * (rng.random((S, team.n_total)) > 0.3)
    got = scale_limit_segments(bias, rate, team)
    for i, (a, b) in enumerate(zip(team.starts, np.append(team.starts[1:], team.n_total),
                                   strict=True)):
        want = scale_limit(bias[:, a:b], rate[:, a:b], tau_max[i])
        np.testing.assert_array_equal(np.isnan(got[:, i]), np.isnan(want))
        np.testing.assert_allclose(got[:, i], want, rtol=TOL["closed_form"], atol=0)


def test_lps_equal_reference(paper_samples, paper_batch):
    for k in range(0, len(paper_samples), STRIDE):
        for name, value in reference(paper_samples[k]).items():
            got = getattr(paper_batch, name)[k]
            assert abs(got - value) <= TOL["lp"] * max(1.0, abs(value)), (k, name, got, value)


@pytest.mark.parametrize("backend", ["daqp", "highs"])
@pytest.mark.parametrize("seed,n_arms,d", [(1, 1, 3), (2, 3, 3), (3, 4, 6), (4, 2, 6)])
def test_random_trajectories_equal_reference(seed, n_arms, d, backend):
    s = random_trajectory(seed, n_arms, d, 30)
    b = batch_metrics(s, backend=backend)
    assert set(b.backends.values()) == {backend}
    for k in range(len(s)):
        for name, value in reference(s[k]).items():
            got = getattr(b, name)[k]
            assert abs(got - value) <= TOL["lp"] * max(1.0, abs(value)), (k, name, got, value)


def test_solutions_are_feasible_and_certified_honestly(paper_samples, paper_batch):
    b = paper_batch
    assert b.alpha_opt.min() >= -TOL["feasibility"]
    np.testing.assert_allclose(b.alpha_opt.sum(axis=1), 1.0, atol=TOL["feasibility"])
    # at P2's optimal α every k_i is as large as α allows: the P1 closed form at (α*, β)
    k_at_alpha = capability_p1(paper_samples, b.alpha_opt, b.beta)
    np.testing.assert_allclose(b.k_alpha, k_at_alpha, rtol=0, atol=TOL["lp"])
    assert np.all(b.K_alpha >= b.K1 - TOL["lp"])  # α free (≥ 0) does at least as well as α = β
    cu, cl = b.certification_u, b.certification_lambda
    np.testing.assert_allclose(cu.worst_utilisation, b.u_opt, rtol=TOL["feasibility"])
    assert cu.residual.max() <= TOL["feasibility"] * 30  # ‖h_o^d‖ ≈ 20 N on the paper task
    np.testing.assert_array_equal(cu.certified, b.u_opt <= 1.0)
    np.testing.assert_array_equal(cl.certified, b.lambda_opt >= 1.0)
    for k in range(0, len(paper_samples), STRIDE):  # recomputed here: Σ G_i h_i and τ
        s = paper_samples[k]
        for h, load, limit in ((b.wrenches_lambda[k], b.lambda_opt[k], 1.0),
                               (cl.wrenches[k], 1.0, cl.worst_utilisation[k]),
                               (b.wrenches_u[k], 1.0, b.u_opt[k])):
            net = sum(np.r_[hi[:2], hi[2] + r[2] * hi[0] - r[0] * hi[1]]
                      for r, hi in zip(s.grasp_offsets, h))  # (f, t_y + (r × f)_y)
            np.testing.assert_allclose(net, load * s.wrench_object, atol=1e-6)
            util = max(np.max(np.abs(bias + J.T @ hi) / tm) for J, bias, tm, hi in
                       zip(s.jacobians, s.tau_bias, s.tau_max, h))
            assert util == pytest.approx(limit, abs=1e-6)  # λ*, u*: some joint at its limit
        # h/λ* mixes the λ* allocation with h = 0, both within the limits when λ* ≥ 1
        assert cl.worst_utilisation[k] <= 1 + 1e-6 or b.lambda_opt[k] < 1
    assert set(b.columns()) >= {"K0", "K1", "K_alpha", "lambda_opt", "u_opt", "k0_arm1",
                                "k1_arm4"}


def test_chunking_does_not_change_results(paper_samples, paper_batch):
    part = Samples(paper_samples.t[:60], paper_samples.wrench_object[:60],
                   paper_samples.grasp_offsets[:60], tuple(J[:60] for J in paper_samples.jacobians),
                   tuple(b[:60] for b in paper_samples.tau_bias), paper_samples.tau_max,
                   paper_samples.arm_names)
    small = batch_metrics(part, chunk=7)
    for name in ("K_alpha", "lambda_opt", "u_opt"):
        np.testing.assert_allclose(getattr(small, name), getattr(paper_batch, name)[:60],
                                   rtol=TOL["paths"])


def test_engines_agree_on_a_large_team():
    """24 spatial arms: "auto" picks HiGHS for the large programs; DAQP gives the same values."""
    s = random_trajectory(5, 24, 6, 6)
    auto, dense = batch_metrics(s), batch_metrics(s, backend="daqp")
    assert auto.backends["P4"] == "highs" and dense.backends["P4"] == "daqp"
    for name in ("K_alpha", "lambda_opt", "u_opt"):
        np.testing.assert_allclose(getattr(auto, name), getattr(dense, name), rtol=TOL["lp"])
    k = 3
    for name, value in reference(s[k]).items():
        assert abs(getattr(auto, name)[k] - value) <= TOL["lp"] * max(1.0, abs(value))


def test_batch_equals_monitor(paper_samples, paper_batch):
    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d)
    for k in range(0, len(paper_samples), 50):
        m = mon.tick(paper_samples[k])
        for name in ("K0", "K1", "K_alpha", "lambda_opt", "u_opt"):
            np.testing.assert_allclose(getattr(m, name), getattr(paper_batch, name)[k],
                                       rtol=TOL["paths"])


@pytest.mark.parametrize("d", [3, 6])
def test_sample_fill_equals_stacked_fill(d):
    """P4's straight-from-Sample fill writes exactly what the stacked fill writes."""
    from allocator.fast.lp import P4Data
    from allocator.fast.stacked import stack_one

    s = random_trajectory(11, 3, d, 4)
    team = Team.of(s.tau_max, d)
    a, b = P4Data(team, 1), P4Data(team, 1)
    for k in range(len(s)):
        a.fill(stack_one(s[k]))
        b.fill_sample(s[k])
        for x, y in ((a.A, b.A), (a.bu, b.bu), (a.bl, b.bl)):
            np.testing.assert_array_equal(x, y)
        prog = pr.build_p4(s[k])  # and the rows mean what build_p4 means
        x = solve(prog).x
        Ax = a.A[0] @ x
        assert np.all(Ax <= a.bu[0, a.n:] + 1e-9) and np.all(Ax >= a.bl[0, a.n:] - 1e-9)
