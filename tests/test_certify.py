"""Certification, both ways, against torques and wrenches recomputed here.

A certified allocation really keeps every torque within its limit and balances the
object wrench (explicit G_i and loops); a method that claims ≥ 1 without a
certificate is shown as such.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator.errors import AllocatorError
from allocator.methods import nlp
from allocator.programs import certify
from allocator.programs.closed_form import capability_p0, capability_p1, rule_coefficients
from allocator.programs.joint import as_samples
from allocator.programs.load import build_p4, build_p5_lp
from allocator.sample import Sample, Samples
from allocator.solvers.dispatch import solve
from allocator.spatial import grasp_matrix

from .problems import random_unit_limit_sample

TOL = {  # one table
    "torque": 1e-6,  # |τ_ij| ≤ τ_max,ij (1 + this) for a certified allocation
    "wrench": 1e-6,  # ‖Σ G_i h_i − h_o^d‖ of a certified allocation [N, N·m]
    "identity": 1e-12,  # vectorised vs looped arithmetic
}
PAPER_SAMPLES = (0, 137, 250, 613)


def subset(samples: Samples, idx) -> Samples:
    idx = np.asarray(idx)
    return Samples(t=samples.t[idx], wrench_object=samples.wrench_object[idx],
                   grasp_offsets=samples.grasp_offsets[idx],
                   jacobians=tuple(J[idx] for J in samples.jacobians),
                   tau_bias=tuple(b[idx] for b in samples.tau_bias), tau_max=samples.tau_max,
                   arm_names=samples.arm_names)


def independent_check(smp: Sample, h: np.ndarray) -> tuple[float, float]:
    """(worst |τ_ij| / τ_max,ij, ‖Σ G_i h_i − h_o^d‖) with explicit grasp matrices."""
    worst = max(float(np.max(np.abs(b + J.T @ hi) / tm))
                for J, b, tm, hi in zip(smp.jacobians, smp.tau_bias, smp.tau_max, h, strict=True))
    net = sum(grasp_matrix(r, smp.d) @ hi for r, hi in zip(smp.grasp_offsets, h, strict=True))
    return worst, float(np.linalg.norm(net - smp.wrench_object))


def assert_honest(samples: Samples, cert: certify.Certification) -> None:
    """Certified ⇒ the independent check passes; claimed and it passes ⇒ certified."""
    for s in range(len(samples)):
        smp = samples[s]
        worst, residual = independent_check(smp, cert.wrenches[s])
        assert abs(worst - cert.worst_utilisation[s]) < 1e-9
        assert abs(residual - cert.residual[s]) < 1e-9
        scale = max(1.0, np.linalg.norm(smp.wrench_object))
        good = worst <= 1 + TOL["torque"] and residual <= TOL["wrench"] * scale
        if cert.certified[s]:
            assert good and cert.claimed[s]
        if cert.claimed[s] and good:
            assert cert.certified[s]


def test_net_wrench_and_torques_match_explicit_loops():
    rng = np.random.default_rng(7)
    for d in (3, 6):
        smp = [random_unit_limit_sample(int(rng.integers(1 << 30)), n_arms=3, d=d)
               for _ in range(4)]
        S = Samples(t=np.arange(4.0), wrench_object=np.array([s.wrench_object for s in smp]),
                    grasp_offsets=np.array([s.grasp_offsets for s in smp]),
                    jacobians=tuple(np.array([s.jacobians[i] for s in smp]) for i in range(3)),
                    tau_bias=tuple(np.array([s.tau_bias[i] for s in smp]) for i in range(3)),
                    tau_max=smp[0].tau_max, arm_names=("a", "b", "c"))
        h = rng.normal(size=(4, 3, d))
        net = certify.net_wrench(S, h)
        tau = certify.joint_torques(S, h)
        for s in range(4):
            pairs = zip(S.grasp_offsets[s], h[s], strict=True)
            ref = sum(grasp_matrix(r, d) @ hi for r, hi in pairs)
            assert np.allclose(net[s], ref, atol=TOL["identity"])
            for i in range(3):
                ref_tau = S.tau_bias[i][s] + S.jacobians[i][s].T @ h[s, i]
                assert np.allclose(tau[i][s], ref_tau, atol=TOL["identity"])


def test_coefficient_allocation_delivers_the_object_wrench_when_sum_alpha_is_one(paper_samples):
    """Σ G_i (β_i h_o + α_i h_Δ) = h_o + (0, t_Δ) − Σα (0, t_Δ): exact iff Σα = 1."""
    S = subset(paper_samples, np.arange(0, 1001, 50))
    k0 = capability_p0(S)
    alpha, beta = rule_coefficients("prop", k0)
    h = certify.allocation_from_coefficients(S, alpha, beta)
    assert np.abs(certify.net_wrench(S, h) - S.wrench_object).max() < 1e-12
    h0 = certify.allocation_from_coefficients(S, None, beta)  # K0: α = 0
    t_delta = np.cross(np.einsum("sn,sni->si", beta, S.grasp_offsets),
                       np.stack([S.wrench_object[:, 0], 0 * S.t, S.wrench_object[:, 1]], 1))
    gap = certify.net_wrench(S, h0) - S.wrench_object
    assert np.allclose(gap[:, :2], 0, atol=1e-12) and np.allclose(gap[:, 2], t_delta[:, 1])


def test_k0_claims_without_a_certificate_on_the_paper(paper_samples):
    """K0 ≥ 1, every torque within its limit, yet the object misses the disturbance moment."""
    cert = certify.certify_k0(paper_samples)
    assert_honest(paper_samples, cert)
    bad = cert.uncertified_claims
    assert bad.size > 0
    s = int(bad[np.argmax(cert.residual[bad])])
    c = cert[s]
    assert c.value >= 1 and not c.certified and c.worst_utilisation <= 1 + TOL["torque"]
    beta = capability_p0(paper_samples)[s] / c.value
    f = paper_samples.wrench_object[s]
    delta = beta @ paper_samples.grasp_offsets[s]
    t_delta_y = delta[2] * f[0] - delta[0] * f[1]  # (Δ × f)_y [N·m]
    assert c.residual == pytest.approx(abs(t_delta_y), rel=1e-9) and c.residual > 1e-3


def test_k1_with_p0_shares_claims_without_a_certificate_on_the_paper(paper_samples):
    """K1 (β ∝ k from P0, α = β) ≥ 1 with the wrench balanced, yet a torque is over.

    Some arm is asked β_i > k_i and exceeds a torque limit.
    """
    cert = certify.certify_k1(paper_samples, "prop")
    assert_honest(paper_samples, cert)
    assert cert.residual.max() < 1e-9  # Σα = 1: the net wrench is always exact
    bad = cert.uncertified_claims
    assert bad.size > 0
    s = int(bad[0])
    k0 = capability_p0(paper_samples)
    alpha, beta = rule_coefficients("prop", k0)
    k1 = capability_p1(paper_samples, alpha, beta)[s]
    over = np.flatnonzero(cert.utilisation[s] > 1 + TOL["torque"])
    assert cert.value[s] >= 1 and not cert.certified[s] and over.size > 0
    assert np.all(beta[s, over] > k1[over])  # the arms over their limit are asked β_i > k_i


def test_p3_consistent_is_certified_on_the_paper_when_it_claims(paper_samples):
    S = subset(paper_samples, PAPER_SAMPLES)
    runs = [nlp.solve_p3_consistent(S[s]) for s in range(len(S))]
    cert = certify.certify_coefficients(S, np.array([r.alpha for r in runs]),
                                        np.array([r.beta for r in runs]),
                                        np.array([r.value for r in runs]), "P3c")
    assert_honest(S, cert)
    assert cert.n_claimed == len(S)  # P3′ > 1 at these samples
    assert cert.n_certified == cert.n_claimed


def test_p3_joint_beta_is_not_a_certificate_on_the_paper(paper_samples):
    """P3's Σk ≥ 1, but its allocation loads arms with β_i > k_i: shown uncertified."""
    S = subset(paper_samples, PAPER_SAMPLES)
    runs = [nlp.solve_p3(S[s], True) for s in range(len(S))]
    cert = certify.certify_coefficients(S, np.array([r.alpha for r in runs]),
                                        np.array([r.beta for r in runs]),
                                        np.array([r.value for r in runs]), "P3")
    assert_honest(S, cert)
    betas, ks = np.array([r.beta for r in runs]), np.array([r.k for r in runs])
    assert np.all(cert.claimed)
    assert np.array_equal(~cert.certified, np.any(betas > ks + 1e-6, axis=1))


def test_lambda_and_u_allocations_are_certified(paper_samples):
    S = subset(paper_samples, PAPER_SAMPLES)
    lam_sol = [solve(build_p4(S[s])) for s in range(len(S))]
    lam = np.array([x.objective for x in lam_sol])
    h = certify.scale_to_nominal(np.array([x.part("h") for x in lam_sol]), lam)
    c_lam = certify.certify_wrenches(S, h, lam, "lambda_opt")
    u_sol = [solve(build_p5_lp(S[s])) for s in range(len(S))]
    u = np.array([x.objective for x in u_sol])
    c_u = certify.certify_wrenches(S, np.array([x.part("h") for x in u_sol]), u, "u_opt",
                                   claimed=u <= 1)
    for cert in (c_lam, c_u):
        assert_honest(S, cert)
        assert np.array_equal(cert.certified, cert.claimed) and np.all(cert.claimed)
    assert np.allclose(c_u.worst_utilisation, u, atol=1e-7)  # the LP's u is the worst joint


def test_a_task_beyond_lambda_is_not_claimed_by_u():
    smp = random_unit_limit_sample(3, n_arms=2)
    smp = Sample(smp.wrench_object * 50, smp.grasp_offsets, smp.jacobians, smp.tau_bias,
                 smp.tau_max)  # far too heavy
    one = as_samples(smp)
    sol = solve(build_p5_lp(smp))
    cert = certify.certify_wrenches(one, sol.part("h")[None], np.array([sol.objective]),
                                    claimed=np.array([sol.objective <= 1]))
    assert sol.objective > 1 and not cert.claimed[0] and not cert.certified[0]
    assert cert.worst_utilisation[0] == pytest.approx(sol.objective, rel=1e-6)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.05, 3.0))
def test_certificates_agree_with_an_independent_check_on_random_allocations(seed, load):
    """Certified ⇔ the recomputed torques and net wrench pass, for every claim.

    Random α (free), β in the simplex, random loads.
    """
    rng = np.random.default_rng(seed)
    smp = random_unit_limit_sample(seed, n_arms=3)
    smp = Sample(smp.wrench_object * load, smp.grasp_offsets, smp.jacobians, smp.tau_bias,
                 smp.tau_max)
    one = as_samples(smp)
    beta = rng.dirichlet(np.ones(3))[None]
    alpha = rng.normal(size=(1, 3))
    alpha /= alpha.sum()
    for a in (alpha, beta, None):  # free α, α = β, and K0's α = 0
        cert = certify.certify_coefficients(one, a, beta, np.array([1.0]))
        assert_honest(one, cert)
        single = cert[0]
        assert single.claimed and single.certified == bool(cert.certified[0])


def test_certification_indexes_per_sample_and_counts(paper_samples):
    S = subset(paper_samples, np.arange(0, 1001, 100))
    cert = certify.certify_k1(S, "prop_alpha_uniform")
    for s in range(len(S)):
        c = cert[s]
        assert c.t == S.t[s] and c.value == cert.value[s]
        assert np.array_equal(c.wrenches, cert.wrenches[s]) and len(c.torques) == S.n_arms
        assert c.worst_utilisation == c.utilisation.max()
    assert cert.n_certified == int(np.sum(cert.claimed & cert.certified)) <= cert.n_claimed
    assert set(cert.uncertified_claims) == set(np.flatnonzero(cert.claimed & ~cert.certified))


def test_bad_shapes_raise(paper_samples):
    S = subset(paper_samples, [0, 1])
    with pytest.raises(AllocatorError):
        certify.certify_wrenches(S, np.zeros((2, 3, 3)), np.ones(2))
