"""IPOPT's P3 and P3′ against the exact LP of P3, the LP P2 and the closed-form K1.

Each program's own constraints are recomputed here; orderings are tested, and
their counterexamples shown.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from allocator.errors import AllocatorError, SolverFailed
from allocator.methods import nlp
from allocator.methods.exact import p3_exact
from allocator.programs.closed_form import capability_p0, capability_p1, rule_coefficients
from allocator.programs.joint import as_samples, build_p2, rule_beta
from allocator.sample import Sample
from allocator.solvers.dispatch import solve

from .problems import random_unit_limit_sample

TOL = {  # one table: what each comparison is allowed to miss by
    "ipopt_above_lp": 1e-6,  # IPOPT's Σk may exceed the exact LP by at most this
    "ipopt_reaches_lp": 1e-6,  # the best start is at most this below the LP
    "lp_vs_cvxpy": 1e-6,  # HiGHS LP vs the cvxpy/Clarabel reference, relative
    "ordering": 1e-7,  # slack of an ordering between optima
    "feasible": 1e-7,  # constraint rows (utilisation) and equalities
    "k_vs_p1": 1e-6,  # IPOPT's k_i vs the P1 closed form at its (α, β)
}
PAPER_SAMPLES = (0, 137, 250, 613)


def torque_rows_hold(smp: Sample, k, alpha, beta) -> float:
    """Worst utilisation of |τ'_i + k_i J_iᵀ h_o + α_i J_iᵀ (0, −t_Δ(β))|, recomputed."""
    f = smp.wrench_object[[0, 1]] if smp.d == 3 else smp.wrench_object[:3]
    f3 = np.array([f[0], 0.0, f[1]]) if smp.d == 3 else f
    t_delta = np.cross(beta @ smp.grasp_offsets, f3)
    h_delta = np.array([0.0, 0.0, -t_delta[1]]) if smp.d == 3 else np.r_[np.zeros(3), -t_delta]
    worst = 0.0
    for i, (J, b, tm) in enumerate(zip(smp.jacobians, smp.tau_bias, smp.tau_max, strict=True)):
        tau = b + k[i] * J.T @ smp.wrench_object + alpha[i] * J.T @ h_delta
        worst = max(worst, float(np.max(np.abs(tau) / tm)))
    return worst


def p3_lp_cvxpy(smp: Sample, alpha_nonneg: bool) -> float:
    """Independent reference of P3's LP (planar): m_i = α_i (−t_Δ(β)), Σ m = −t_Δ(β)."""
    N = smp.n_arms
    fx, fz = smp.wrench_object[0], smp.wrench_object[1]
    rxf = smp.grasp_offsets[:, 2] * fx - smp.grasp_offsets[:, 0] * fz  # (r_i × f)_y [N·m]
    best = -np.inf
    for sign in ((1, -1) if alpha_nonneg else (0,)):
        k, m, beta = cp.Variable(N), cp.Variable(N), cp.Variable(N)
        cons = [k >= 0, beta >= 0, cp.sum(beta) == 1, cp.sum(m) == -(rxf @ beta)]
        cons += [sign * m >= 0] if sign else []
        for i, (J, b, tm) in enumerate(zip(smp.jacobians, smp.tau_bias, smp.tau_max, strict=True)):
            cons.append(cp.abs(b + k[i] * (J.T @ smp.wrench_object) + m[i] * J[2]) <= tm)
        prob = cp.Problem(cp.Maximize(cp.sum(k)), cons)
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        assert prob.status == cp.OPTIMAL, prob.status
        best = max(best, prob.value)
    return best


def check_p3(smp: Sample, alpha_nonneg: bool, must_reach: bool = True) -> nlp.NlpResult:
    res = nlp.solve_p3(smp, alpha_nonneg)
    lp = p3_exact(smp, alpha_nonneg)
    assert np.nanmax(res.values) <= lp.value + TOL["ipopt_above_lp"]
    needs_box = lp.alpha is None or np.max(np.abs(lp.alpha)) > nlp.ALPHA_FREE_BOX
    if must_reach and (alpha_nonneg or not needs_box):
        assert res.value >= lp.value - TOL["ipopt_reaches_lp"]
    # the returned point is feasible, with Σα = Σβ = 1 and β ≥ 0 (α ≥ 0 if asked)
    assert torque_rows_hold(smp, res.k, res.alpha, res.beta) <= 1 + TOL["feasible"]
    assert abs(res.alpha.sum() - 1) < TOL["feasible"] and abs(res.beta.sum() - 1) < TOL["feasible"]
    assert res.beta.min() >= -TOL["feasible"] and res.k.min() >= -TOL["feasible"]
    if alpha_nonneg:
        assert res.alpha.min() >= -TOL["feasible"]
    return res


@pytest.mark.parametrize("alpha_nonneg", [True, False])
def test_ipopt_p3_never_exceeds_the_exact_lp_and_reaches_it_on_the_paper(paper_samples,
                                                                         alpha_nonneg):
    for s in PAPER_SAMPLES:
        check_p3(paper_samples[s], alpha_nonneg)


@pytest.mark.parametrize("alpha_nonneg", [True, False])
def test_exact_lp_equals_an_independent_cvxpy_formulation(paper_samples, alpha_nonneg):
    for s in PAPER_SAMPLES[:2]:
        smp = paper_samples[s]
        ref = p3_lp_cvxpy(smp, alpha_nonneg)
        assert abs(p3_exact(smp, alpha_nonneg).value - ref) <= TOL["lp_vs_cvxpy"] * max(1, ref)


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_ipopt_p3_never_exceeds_the_exact_lp_on_random_instances(seed):
    smp = random_unit_limit_sample(seed)
    check_p3(smp, True)
    check_p3(smp, False)  # reached unless the LP itself needs |α| beyond the box


@settings(max_examples=4, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_spatial_p3_stays_below_the_free_alpha_lp_bound(seed):
    smp = random_unit_limit_sample(seed, n_arms=3, d=6)
    bound = p3_exact(smp, alpha_nonneg=False)
    assert not bound.exact  # in space the free-α LP is an upper bound of P3
    for nonneg in (True, False):
        res = nlp.solve_p3(smp, nonneg)
        assert np.nanmax(res.values) <= bound.value + TOL["ipopt_above_lp"]
        assert torque_rows_hold(smp, res.k, res.alpha, res.beta) <= 1 + TOL["feasible"]


def test_orderings_p3_p2_k1_on_the_paper(paper_samples):
    """P3 ≥ P2 ≥ K1 (same β, α ≥ 0 rules); α free ≥ α ≥ 0 for P2 and P3."""
    tol = TOL["ordering"]
    for s in PAPER_SAMPLES:
        smp = paper_samples[s]
        beta = rule_beta(smp)
        p2 = solve(build_p2(smp, beta, True)).objective
        p2_free = solve(build_p2(smp, beta, False)).objective
        p3, p3_free = nlp.solve_p3(smp, True).value, nlp.solve_p3(smp, False).value
        one = as_samples(smp)
        k0 = capability_p0(one)
        for rule in ("prop", "prop_alpha_uniform"):  # the rules with β ∝ k from P0
            alpha, b = rule_coefficients(rule, k0)
            assert np.allclose(b[0], beta)
            assert p2 >= capability_p1(one, alpha, b).sum() - tol
        assert p3 >= p2 - tol and p2_free >= p2 - tol
        assert p3_free >= p3 - tol and p3_free >= p2_free - tol


def k_interval(bias, rate, tau_max) -> tuple[float, float]:
    """{k ≥ 0 : |bias + k rate| ≤ tau_max} = [lo, hi], recomputed row by row."""
    lo, hi = 0.0, np.inf
    for b, a, t in zip(bias, rate, tau_max, strict=True):
        if abs(a) < 1e-12:
            continue
        ends = sorted(((-t - b) / a, (t - b) / a))
        lo, hi = max(lo, ends[0]), min(hi, ends[1])
    return lo, hi


def test_ipopt_k_is_the_top_of_each_arms_interval(paper_samples):
    """At a local optimum of P3 each k_i is the largest k its rows allow for its (α, β).

    Where P1's closed form agrees that k = 0 is feasible, it gives the same k_i.
    """
    for s in PAPER_SAMPLES:
        smp = paper_samples[s]
        res = nlp.solve_p3(smp, True)
        h_delta = np.array([0.0, 0.0, -res.t_delta[1]])
        for i, (J, b, tm) in enumerate(zip(smp.jacobians, smp.tau_bias, smp.tau_max, strict=True)):
            lo, hi = k_interval(b + res.alpha[i] * J.T @ h_delta, J.T @ smp.wrench_object, tm)
            assert lo <= hi + TOL["k_vs_p1"] and abs(res.k[i] - hi) < TOL["k_vs_p1"]
        k1 = capability_p1(as_samples(smp), res.alpha[None], res.beta[None])[0]
        ok = np.isfinite(k1)
        assert np.allclose(res.k[ok], k1[ok], atol=TOL["k_vs_p1"])


def check_p3_consistent(smp: Sample) -> nlp.NlpResult:
    res = nlp.solve_p3_consistent(smp)
    assert np.allclose(res.beta, res.k / res.k.sum(), atol=TOL["feasible"])
    assert res.alpha.min() >= -TOL["feasible"] and abs(res.alpha.sum() - 1) < TOL["feasible"]
    assert torque_rows_hold(smp, res.k, res.alpha, res.beta) <= 1 + TOL["feasible"]
    # P3′ is P3 (α ≥ 0) with one more constraint: never above P3's exact LP
    assert res.value <= p3_exact(smp, True).value + TOL["ipopt_above_lp"]
    return res


def test_p3_consistent_on_the_paper_is_between_k1_and_p3(paper_samples):
    """Proven: P3′ ≤ P3. Observed on the paper: P3′ ≥ K1 (default rule) and P3′ ≥ K0.

    The latter two are not theorems: see the counterexample below.
    """
    for s in PAPER_SAMPLES:
        smp = paper_samples[s]
        res = check_p3_consistent(smp)
        one = as_samples(smp)
        k0 = capability_p0(one)
        alpha, beta = rule_coefficients("prop", k0)
        assert res.value >= capability_p1(one, alpha, beta).sum() - TOL["ordering"]
        assert res.value >= k0.sum() - TOL["ordering"]


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_p3_consistent_on_random_instances(seed):
    check_p3_consistent(random_unit_limit_sample(seed))


def p3_consistent_fixed_beta(smp: Sample, beta: np.ndarray) -> float:
    """P3′ with β fixed is an LP in (s, α): k = s β, |τ'_i + s β_i a_i − α_i t_Δ M_i| ≤ τ_max."""
    N = smp.n_arms
    fx, fz = smp.wrench_object[0], smp.wrench_object[1]
    t_delta = beta @ (smp.grasp_offsets[:, 2] * fx - smp.grasp_offsets[:, 0] * fz)
    A, b = [], []
    for i, (J, bias, tm) in enumerate(zip(smp.jacobians, smp.tau_bias, smp.tau_max, strict=True)):
        rows = np.zeros((len(bias), N + 1))
        rows[:, 0], rows[:, 1 + i] = beta[i] * (J.T @ smp.wrench_object), -t_delta * J[2]
        A += [rows, -rows]
        b += [tm - bias, tm + bias]
    res = linprog(np.r_[-1.0, np.zeros(N)], A_ub=np.vstack(A), b_ub=np.concatenate(b),
                  A_eq=np.r_[0.0, np.ones(N)][None], b_eq=[1.0], bounds=[(0, None)] * (N + 1),
                  method="highs")
    return -res.fun if res.status == 0 else -np.inf


def counterexample_sample() -> Sample:
    """Two arms where P3′ < K1 (β ∝ k from P0, α = β): found by a seeded search.

    The numbers are written out (repr of the floats, exact): numpy does not promise its
    generators' streams across versions, so the seed (``default_rng(293)``: N, then J, τ',
    τ_max, h and r by normal/uniform draws) that found them is not kept as their source.
    """
    J = (np.array([[-0.12026823696656584, 0.7086580677585164, -0.14998716115534733],
                   [-0.20964111873322394, -0.24967186181998388, -0.1776607523024376],
                   [0.13948053939262833, -0.17428002417495897, 0.7832670688918116]]),
         np.array([[0.5671817165648377, 0.26310836392044534, -0.18006752877566007],
                   [-0.44983929815842455, -0.6569800415300847, 0.31815996756785797],
                   [-0.3532305010652268, 0.2079684402026092, -0.22510197180624425]]))
    bias = (np.array([-0.5718514762805473, 0.67267357845799, -0.34088384880801964]),
            np.array([-0.582320355822724, -0.4409833271017203, 0.7563585331903382]))
    tau_max = (np.full(3, 0.8672992509215772), np.full(3, 1.1476972840441948))
    h = np.array([1.7594361580848443, 3.7059590204537827, -1.8251655106959326])
    r = np.array([[-0.4650150865345266, 0.0, 0.20797395171360578],
                  [0.4322617821930216, 0.0, -0.13790802484224474]])
    return Sample(h, r, J, bias, tau_max)


def test_counterexample_p3_consistent_below_k1():
    """P3′ ≥ K1 is not an ordering: IPOPT and a dense scan over β agree, both below K1."""
    smp = counterexample_sample()
    assert smp.n_arms == 2
    res = check_p3_consistent(smp)
    scan = max(p3_consistent_fixed_beta(smp, np.array([b, 1 - b]))
               for b in np.linspace(0, 1, 101))
    k1 = capability_p1(as_samples(smp), *rule_coefficients("prop", capability_p0(
        as_samples(smp)))).sum()
    assert abs(res.value - scan) < 2e-3  # the scan is a lower bound on a 0.01 grid
    assert max(res.value, scan) < k1 - 5e-3


def test_an_impossible_program_raises_solver_failed_with_ipopt_status():
    # one arm needs 3 τ_max to move itself, and t_Δ ≡ 0 (grasps at the CoM): no α can help
    J = tuple(np.eye(3) for _ in range(2))
    smp = Sample(np.array([0.0, 1.0, 0.0]), np.zeros((2, 3)), J,
                 (np.array([3.0, 0.0, 0.0]), np.zeros(3)), (np.ones(3), np.ones(3)))
    with pytest.raises(SolverFailed) as err:
        nlp.solve_p3(smp, True)
    assert err.value.solver == "ipopt"
    assert err.value.status not in nlp.ACCEPTED and err.value.status != "unknown"


def test_the_nlp_is_built_once_and_rejects_other_shapes(paper_samples):
    a, b = paper_samples[0], paper_samples[300]
    assert nlp.nlp_for(a) is nlp.nlp_for(b)
    assert nlp.nlp_for(a, "P3", False) is not nlp.nlp_for(a)
    prog = nlp.nlp_for(a)
    assert not np.allclose(nlp.nlp_parameters(prog, a), nlp.nlp_parameters(prog, b))
    with pytest.raises(AllocatorError):
        nlp.nlp_parameters(prog, random_unit_limit_sample(0, n_arms=2))
    with pytest.raises(AllocatorError):
        nlp.build_nlp((3, 3), 3, "P9")  # type: ignore[arg-type]


def test_starts_are_deterministic_and_include_the_named_rules(paper_samples):
    smp = paper_samples[137]
    s1, s2 = nlp.default_starts(smp, seed=4), nlp.default_starts(smp, seed=4)
    names = [s.name for s in s1]
    assert names[:3] == ["prop", "uniform", "prop_alpha_uniform"]
    assert all(np.array_equal(x.beta, y.beta) and np.array_equal(x.alpha, y.alpha)
               for x, y in zip(s1, s2, strict=True))
    prop = s1[0]
    assert np.allclose(prop.beta, rule_beta(smp)) and np.allclose(prop.alpha, prop.beta)
    res = nlp.solve_p3(smp, True)
    assert res.starts == tuple(names) and len(res.values) == len(names)
    assert res.value == np.nanmax(res.values) and res.status in nlp.ACCEPTED
