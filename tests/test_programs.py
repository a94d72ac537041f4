"""The programs' meaning: structure, closed forms, identities and the FORMULATIONS orderings."""

from __future__ import annotations

import dataclasses
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from allocator import programs as pr
from allocator.errors import AllocatorError, SolverFailed
from allocator.methods.exact import p3_exact
from allocator.programs.closed_form import (
    capability_p0,
    capability_p1,
    disturbance_moment,
    scale_limit,
)
from allocator.sample import Sample
from allocator.solvers.dispatch import solve
from allocator.spatial import force_part, moment_wrench, net_wrench

from .problems import point_contact_sample, random_sample

TOL = 1e-7  # objective and feasibility tolerance of the checks below (HiGHS)
STRIDE = 4  # every 4th sample of the paper trajectory in the trajectory-wide checks
PROPERTY = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


instances = st.tuples(st.integers(0, 2**31 - 1), st.integers(1, 4), st.sampled_from([3, 6]))


def value(program: pr.Program) -> float:
    return solve(program, "highs").objective


def k1(sample: Sample, alpha: np.ndarray, beta: np.ndarray) -> float:
    """K1 = Σ k_i by capability.capability_p1 (NaN where k = 0 is infeasible)."""
    return float(capability_p1(pr.as_samples(sample), alpha[None], beta[None]).sum())


def torques(sample: Sample, h: np.ndarray) -> list[np.ndarray]:
    """τ_i = τ'_i + J_iᵀ h_i [N·m]."""
    return [b + J.T @ hi for b, J, hi in zip(sample.tau_bias, sample.jacobians, h, strict=True)]


def utilisation(sample: Sample, h: np.ndarray) -> float:
    return max(float(np.max(np.abs(t) / tm)) for t, tm in zip(torques(sample, h),
                                                              sample.tau_max, strict=True))


def k1_allocation(sample: Sample, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """h_i = β_i h_o^d + α_i h_Δ, the allocation K1 implies at the nominal load, (N, d)."""
    h_delta = moment_wrench(-pr.t_delta(sample, beta), sample.d)
    return beta[:, None] * sample.wrench_object + alpha[:, None] * h_delta


@pytest.fixture(scope="module")
def trajectory(paper_samples):
    """Every value along the paper trajectory (every STRIDE-th sample), by HiGHS."""
    rows = []
    for step in range(0, len(paper_samples), STRIDE):
        s = paper_samples[step]
        beta = pr.rule_beta(s)
        rows.append(dict(
            K0=float(np.nansum(capability_p0(pr.as_samples(s)))), K1=k1(s, beta, beta),
            P2=value(pr.build_p2(s, beta, True)), P2_free=value(pr.build_p2(s, beta, False)),
            P3=p3_exact(s, True).value, P3_free=p3_exact(s, False).value,
            lam=value(pr.build_p4(s)), u=value(pr.build_p5_lp(s)), t=s.t))
    return {key: np.array([r[key] for r in rows]) for key in rows[0]}


# --- structure -------------------------------------------------------------------------


def test_layout_names_and_parts(paper_samples):
    s = paper_samples[0]
    prog = pr.build_p4(s)
    assert prog.n == 4 * 3 + 1 and prog.kind == "LP" and prog.sense == "max"
    assert prog.names[:2] == ("h[0,0]", "h[0,1]") and prog.names[-1] == "lam"
    x = np.arange(prog.n, dtype=float)
    assert np.array_equal(prog.part(x, "h"), x[:12].reshape(4, 3))
    assert prog.value(x) == x[-1] and prog.minimised(x) == -x[-1]  # max λ stored as min −λ


@pytest.mark.parametrize("build", [
    lambda s: pr.build_p2(s, np.full(s.n_arms, 1 / s.n_arms), True),
    lambda s: pr.build_p3_lp(s, False), pr.build_p4, pr.build_p5_lp, pr.build_p5_qp,
    lambda s: pr.build_p4(s, friction=pr.Friction(np.eye(3)[[0, 2, 0]], 0.5)),
])
@pytest.mark.parametrize("d", [3, 6])
def test_pattern_does_not_depend_on_numbers(build, d):
    s = random_sample(1, 3, d)
    rng = np.random.default_rng(2)
    other = Sample(rng.normal(size=d), rng.normal(size=(3, 3)) * [1, d == 6, 1],
                   tuple(rng.normal(size=J.shape) for J in s.jacobians),
                   tuple(rng.normal(size=b.shape) for b in s.tau_bias), s.tau_max)
    a, b = build(s), build(other)  # same sizes, other numbers
    for key in ("A_eq", "A_ub", "P"):
        ma, mb = getattr(a, key), getattr(b, key)
        if ma is None:
            assert mb is None
            continue
        assert ma.shape == mb.shape and np.array_equal(ma != 0, mb != 0), key
    assert [c.tolist() for c in a.cones] == [c.tolist() for c in b.cones]


def test_residuals_at_a_constructed_point(paper_samples):
    s = paper_samples[0]
    over = 0.3  # [N·m] joint 0 of arm 0 beyond its limit at h = 0
    bias = s.tau_bias[0].copy()
    bias[0] = -(s.tau_max[0][0] + over)
    assert all(np.all(np.abs(b) <= tm) for b, tm in zip(s.tau_bias[1:], s.tau_max[1:], strict=True))
    prog = pr.build_p4(dataclasses.replace(s, tau_bias=(bias, *s.tau_bias[1:])))
    x = np.zeros(prog.n)
    x[-1] = -2.0  # λ = −2 breaks its bound λ ≥ 0 by 2 and the balance by 2‖h_o^d‖∞
    r = prog.residuals(x)
    assert r.ub == pytest.approx(over) and r.bounds == pytest.approx(2.0)
    assert r.eq == pytest.approx(2 * np.abs(s.wrench_object).max()) and r.cones == 0.0
    cone = pr.build_p4(random_sample(0, 1, 6), friction=pr.Friction([[0, 0, 1.0]], 0.5))
    z = np.zeros(cone.n)
    z[cone.cones[0]] = [0.0, 1.0, 0.0]  # ‖(1, 0)‖ − 0
    assert cone.residuals(z).cones == pytest.approx(1.0)


def test_builders_validate_their_input(paper_samples):
    s = paper_samples[0]
    with pytest.raises(AllocatorError, match="sum to 1"):
        pr.build_p2(s, np.full(4, 0.3))
    with pytest.raises(AllocatorError, match="non-negative"):
        pr.build_p2(s, np.array([1.5, -0.5, 0, 0]))
    with pytest.raises(AllocatorError, match="non-convex"):
        pr.build_p3_lp(random_sample(0, 2, 6), alpha_nonneg=True)
    with pytest.raises(AllocatorError, match="grasp box"):
        pr.build_p4(s, grasp_box=-np.ones(3))
    with pytest.raises(AllocatorError, match="friction"):
        pr.build_p4(s, friction=pr.Friction(np.eye(3)[[0, 2, 0, 2]], 0.0))


# --- closed forms and identities -------------------------------------------------------


@PROPERTY
@given(instances)
def test_p0_and_p1_closed_forms_equal_their_lps(inst):
    s = random_sample(*inst)
    k0 = capability_p0(pr.as_samples(s))[0]
    for i in range(s.n_arms):
        for solver in ("highs", "cvxpy"):
            assert solve(pr.build_p0(s, i), solver).objective == pytest.approx(k0[i], rel=TOL,
                                                                                abs=TOL)
    beta = pr.rule_beta(s)
    closed = k1(s, beta, beta)
    if np.isnan(closed):  # the closed form's NaN means no k ≥ 0 is feasible
        prog = pr.build_p1(s, beta, beta)
        assert prog.max_violation(np.zeros(prog.n)) > 0
    else:
        assert value(pr.build_p1(s, beta, beta)) == pytest.approx(closed, rel=TOL, abs=TOL)


def test_closed_form_where_only_positive_k_is_feasible():
    bias, rate, tau = np.array([1.5]), np.array([-1.0]), np.array([1.0])  # k ∈ [0.5, 2.5]
    s = Sample(np.array([1.0, 0, 0]), np.zeros((1, 3)), (np.array([[-1.0], [0], [0]]),),
               (bias,), (tau,))
    assert value(pr.build_p0(s, 0)) == pytest.approx(2.5)
    assert scale_limit(bias, rate, tau) == pytest.approx(2.5)


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.sampled_from([3, 6]),
       st.floats(0.2, 5.0))
def test_without_bias_u_star_is_one_over_lambda_star(seed, n_arms, d, load):
    s = random_sample(seed, n_arms, d, load=load, bias=0.0)
    assert value(pr.build_p5_lp(s)) * value(pr.build_p4(s)) == pytest.approx(1.0, rel=1e-6)


def test_p4_p5_solutions_balance_the_object_and_respect_limits(paper_samples):
    s = paper_samples[137]
    for prog, scale in ((pr.build_p4(s), "lam"), (pr.build_p5_lp(s), "u")):
        sol = solve(prog, "highs")
        h, v = sol.part("h"), float(sol.part(scale))
        load = v if scale == "lam" else 1.0
        limit = v if scale == "u" else 1.0
        assert np.allclose(net_wrench(s.grasp_offsets, h), load * s.wrench_object, atol=TOL)
        assert utilisation(s, h) <= limit + TOL
        assert utilisation(s, h) == pytest.approx(limit, abs=1e-6)  # some joint is at its limit


def test_p5_qp_objective_is_the_sum_of_squared_utilisations(paper_samples):
    s = paper_samples[250]
    sol = solve(pr.build_p5_qp(s), "highs")
    h = sol.part("h")
    direct = sum(float(np.sum((t / tm) ** 2))
                 for t, tm in zip(torques(s, h), s.tau_max, strict=True))
    assert sol.objective == pytest.approx(direct, rel=1e-9)
    assert np.allclose(net_wrench(s.grasp_offsets, h), s.wrench_object, atol=TOL)
    assert utilisation(s, h) >= value(pr.build_p5_lp(s)) - TOL  # u* is the least worst case


@pytest.mark.parametrize("alpha_nonneg", [True, False])
def test_p3_solution_means_what_p3_says(paper_samples, alpha_nonneg):
    s = paper_samples[611]
    res = p3_exact(s, alpha_nonneg)
    assert res.exact and res.beta.min() >= -TOL and res.beta.sum() == pytest.approx(1.0)
    td = disturbance_moment(pr.as_samples(s), res.beta[None])[0]
    assert res.m.sum() == pytest.approx(-td[1], abs=TOL)  # Σ m_i = −t_Δ(β)
    tau = [b + k * J.T @ s.wrench_object + J.T @ moment_wrench(np.array([0, m, 0]), 3)
           for b, k, J, m in zip(s.tau_bias, res.k, s.jacobians, res.m, strict=True)]
    assert all(np.all(np.abs(t) <= tm + TOL) for t, tm in zip(tau, s.tau_max, strict=True))
    assert res.alpha is not None and res.alpha.sum() == pytest.approx(1.0)
    if alpha_nonneg:
        assert res.alpha.min() >= -TOL
    # the recovered (α, β) give back the same capability through P1
    assert value(pr.build_p1(s, res.alpha, res.beta)) == pytest.approx(res.value, rel=1e-6)


def test_p2_alpha_gives_back_its_value_through_p1(paper_samples):
    s = paper_samples[873]
    beta = pr.rule_beta(s)
    for nonneg in (True, False):
        sol = solve(pr.build_p2(s, beta, nonneg), "highs")
        alpha = pr.p2_alpha(sol.program, sol.x)
        assert value(pr.build_p1(s, alpha, beta)) == pytest.approx(sol.objective, rel=1e-6)


def test_p3_in_space_is_flagged_as_a_bound():
    res = p3_exact(random_sample(5, 3, 6), alpha_nonneg=True)
    assert not res.exact and res.m.shape == (3, 3)


# --- grasp limits ----------------------------------------------------------------------


def test_grasp_box_is_monotone(paper_samples):
    s = paper_samples[0]
    boxes = [0.0, 0.02, 0.1, np.inf]
    lams = [value(pr.build_p4(s, grasp_box=np.array([np.inf, np.inf, t]))) for t in boxes]
    assert all(a <= b + TOL for a, b in pairwise(lams))
    assert lams[-1] == pytest.approx(value(pr.build_p4(s)), rel=TOL)
    assert value(pr.build_p4(s, grasp_box=0.0)) == pytest.approx(0.0, abs=TOL)


@pytest.mark.parametrize("d", [3, 6])
def test_friction_model_holds_at_the_solution(d):
    s = random_sample(11, 3, d)
    normals, mu = np.random.default_rng(4).normal(size=(3, 3)), 0.4
    if d == 3:
        normals[:, 1] = 0.0
    sol = solve(pr.build_p4(s, friction=pr.Friction(normals, mu)),
                "highs" if d == 3 else "clarabel")
    f = force_part(sol.part("h"))
    n = normals / np.linalg.norm(normals, axis=1)[:, None]
    fn = np.einsum("ij,ij->i", f, n)
    ft = np.linalg.norm(f - fn[:, None] * n, axis=1)
    assert np.all(fn >= -TOL) and np.all(ft <= mu * fn + 1e-6)
    assert sol.objective <= value(pr.build_p4(s)) + TOL


@pytest.mark.parametrize("d", [3, 6])
def test_p4_moment_arm_by_hand(d):
    """One bare wrench source (J = I) at r = (0.1, 0, 0) m lifting 1 N: λ* = 0.2 by hand.

    Σ G h = λ h_o^d needs f_z = λ and t_y + (r × f)_y = t_y − 0.1 f_z = 0, so t_y = 0.1 λ.
    τ' = 0.03 N·m on the moment, |f| ≤ 1 N and |τ'_t + t| ≤ 0.05 N·m give t_y ≤ 0.02:
    λ* = 0.2 (the force limit alone allows 1). With the lever's sign flipped,
    t_y = −0.1 λ ≥ −0.08 would allow 0.8.
    """
    if d == 3:  # (f_x, f_z, t_y)
        s = point_contact_sample(np.array([0.0, 1.0, 0.0]), [[0.1, 0.0, 0.0]])
        bias, moment_y, limit = np.array([0.0, 0.0, 0.03]), 2, np.array([1.0, 1.0, 0.05])
    else:  # (f, t)
        s = point_contact_sample(np.array([0.0, 0, 1, 0, 0, 0]), [[0.1, 0.0, 0.0]])
        bias, moment_y = np.array([0.0, 0, 0, 0, 0.03, 0]), 4
        limit = np.r_[np.ones(3), np.full(3, 0.05)]
    s = dataclasses.replace(s, tau_bias=(bias,), tau_max=(limit,))
    for solver in ("highs", "clarabel"):
        sol = solve(pr.build_p4(s), solver)
        assert sol.objective == pytest.approx(0.2, abs=1e-7), solver
        assert sol.part("h")[0, moment_y] == pytest.approx(0.02, abs=1e-7)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_grasp_box_by_hand(sign):
    """One source at the CoM (J = I, τ_max = 10) pushing ±1 N along z, |f_z| ≤ 0.3 N: λ* = 0.3.

    Both directions: the box bounds f_z from above and from below alike.
    """
    s = point_contact_sample(np.array([0.0, sign, 0.0]), [[0.0, 0.0, 0.0]], tau_max=10.0)
    lam = value(pr.build_p4(s, grasp_box=np.array([np.inf, 0.3, np.inf])))
    assert lam == pytest.approx(0.3, rel=1e-9)
    assert value(pr.build_p4(s)) == pytest.approx(10.0, rel=1e-9)  # the torque limit alone


def planar_direction(angle: float) -> np.ndarray:
    """World (x, y, z) unit vector at ``angle`` [rad] from +x towards +z, in the x-z plane."""
    return np.array([np.cos(angle), 0.0, np.sin(angle)])


@pytest.mark.parametrize("tilt_deg", [10.0, 35.0, -60.0, 120.0])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_planar_friction_cone_has_its_exact_half_angle(tilt_deg, side):
    """One arm, r = 0, h_o^d = (f, 0): λ* > 0 exactly when f lies inside the cone of n.

    The cone is the set of f at most atan μ from n, on both sides of n: a force just
    inside either edge is carried (λ* = 1/max|f_j|, the box), one just outside is not
    (λ* = 0). A cone too tight or too loose, or turned, fails one of the four.
    """
    mu, eps = 0.5, np.radians(0.5)
    tilt, half = np.radians(tilt_deg), np.arctan(mu)
    for offset, carried in ((half - eps, True), (half + eps, False)):
        f = planar_direction(tilt + side * offset)
        s = point_contact_sample(np.array([f[0], f[2], 0.0]), np.zeros(3))
        lam = value(pr.build_p4(s, friction=pr.Friction([planar_direction(tilt)], mu)))
        expected = 1.0 / max(abs(f[0]), abs(f[2])) if carried else 0.0
        assert lam == pytest.approx(expected, abs=1e-7), (offset, carried)


def test_planar_friction_squeeze_grasp_by_hand():
    """Two arms squeeze a plate from the sides, normals tilted up by θ: λ* by hand.

    Arm 1 at r = (−a, 0, 0) pushes along n_1 = (cos θ, sin θ) in (x, z), arm 2 at
    (a, 0, 0) along n_2 = (−cos θ, sin θ); the plate needs h_o^d = (0, W, 0) and
    |h_i| ≤ 1 componentwise. By symmetry f_1 = (x, z), f_2 = (−x, z), t_i = 0: the
    moments cancel and λ W = 2 z. The cone's upper edge is at ψ = θ + atan μ < 45°,
    so the best is x = 1 (the box), z = tan ψ: λ* = 2 tan ψ / W
    = 2 (tan θ + μ) / ((1 − μ tan θ) W).
    """
    theta, mu, a, W = np.radians(10.0), 0.5, 0.1, 1.0
    s = point_contact_sample(np.array([0.0, W, 0.0]), [[-a, 0, 0], [a, 0, 0]])
    normals = [planar_direction(theta), planar_direction(np.pi - theta)]
    lam = value(pr.build_p4(s, friction=pr.Friction(normals, mu)))
    by_hand = 2 * (np.tan(theta) + mu) / ((1 - mu * np.tan(theta)) * W)
    assert by_hand == pytest.approx(1.4834, abs=1e-4)  # 2 tan 36.565° = 2 · 0.7417
    assert lam == pytest.approx(by_hand, rel=1e-7)
    assert value(pr.build_p4(s)) == pytest.approx(2.0 / W, rel=1e-7)  # no friction: z = 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spatial_friction_cone_has_its_exact_half_angle(seed):
    """In space: f at atan μ ∓ ε from a random n, at a random azimuth, is carried or not."""
    rng = np.random.default_rng(seed)
    mu, eps = 0.6, np.radians(0.5)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    t1 = np.cross(n, rng.normal(size=3))
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    phi = rng.uniform(0, 2 * np.pi)
    for angle, carried in ((np.arctan(mu) - eps, True), (np.arctan(mu) + eps, False)):
        f = np.cos(angle) * n + np.sin(angle) * (np.cos(phi) * t1 + np.sin(phi) * t2)
        s = point_contact_sample(np.r_[f, 0.0, 0.0, 0.0], np.zeros(3))
        lam = solve(pr.build_p4(s, friction=pr.Friction([n], mu)), "clarabel").objective
        expected = 1.0 / np.max(np.abs(f)) if carried else 0.0
        assert lam == pytest.approx(expected, abs=1e-6), (angle, carried)


# --- orderings of FORMULATIONS.md ------------------------------------------------------


def check_orderings(s: Sample) -> None:
    beta = pr.rule_beta(s)
    try:
        p2, p2f = value(pr.build_p2(s, beta, True)), value(pr.build_p2(s, beta, False))
    except SolverFailed:
        assume(False)
    for alpha in (beta, np.full(s.n_arms, 1 / s.n_arms)):  # α = β and α uniform
        k1v = k1(s, alpha, beta)
        assert np.isnan(k1v) or p2 >= k1v - TOL
    assert p2f >= p2 - TOL
    p3f = p3_exact(s, False).value
    assert p3f >= p2f - TOL
    if s.d == 3:
        p3 = p3_exact(s, True).value
        assert p3 >= p2 - TOL and p3f >= p3 - TOL


@PROPERTY
@given(instances)
def test_orderings_on_random_instances(inst):
    check_orderings(random_sample(*inst))


def test_orderings_along_the_paper_trajectory(trajectory):
    T = trajectory
    assert np.all(T["P2"] >= T["K1"] - TOL)
    assert np.all(T["P2_free"] >= T["P2"] - TOL)
    assert np.all(T["P3"] >= T["P2"] - TOL) and np.all(T["P3_free"] >= T["P3"] - TOL)
    assert np.all((T["u"] <= 1) == (T["lam"] >= 1))


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.sampled_from([3, 6]),
       st.floats(0.1, 6.0))
def test_u_star_at_most_one_iff_lambda_star_at_least_one(seed, n_arms, d, load):
    s = random_sample(seed, n_arms, d, load=load)  # |τ'| ≤ 0.6 τ_max: every arm moves itself
    u, lam = value(pr.build_p5_lp(s)), value(pr.build_p4(s))
    assume(abs(u - 1) > 1e-6 and abs(lam - 1) > 1e-6)
    assert (u <= 1) == (lam >= 1)


@PROPERTY
@given(instances)
def test_no_k1_allocation_beats_the_optimal_distribution(inst):
    s = random_sample(*inst)
    beta = pr.rule_beta(s)
    for alpha in (beta, np.full(s.n_arms, 1 / s.n_arms)):
        h = k1_allocation(s, alpha, beta)
        assert np.allclose(net_wrench(s.grasp_offsets, h), s.wrench_object, atol=1e-9)
        u_rule = utilisation(s, h)
        assert value(pr.build_p5_lp(s)) <= u_rule + TOL
        if u_rule <= 1:
            assert value(pr.build_p4(s)) >= 1 - TOL


# --- expected orderings that fail: counterexamples -------------------------------------


def test_counterexample_capabilities_are_not_load_scales(trajectory):
    """Σ k_i is not a load the team can carry: P3 exceeds λ*, the exact maximum, on the path."""
    T = trajectory
    above = np.flatnonzero(T["P3_free"] > T["lam"] + 1e-6)
    assert above.size > 0
    i = above[0]
    print(f"t = {T['t'][i]:.2f} s: P3 (α free) = {T['P3_free'][i]:.6f} > λ* = {T['lam'][i]:.6f}")
