"""P3′ solved globally (methods/consistent.py) against a μ scan, IPOPT and its own certificate.

The reference is the fixed-μ LP of FORMULATIONS.md (P3′ global), built here from the
sample's own numbers and solved by Clarabel through `solvers.dispatch.solve`; the
global value must be at least every scanned value, attained at its own μ, and never
below IPOPT's multi-start.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.errors import AllocatorError
from allocator.methods import consistent as C
from allocator.methods.nlp import FEAS_TOL, solve_p3_consistent
from allocator.programs.certify import certify_coefficients
from allocator.programs.closed_form import capability_p0
from allocator.programs.form import Program, stacked_limits, torque_rows, variable_layout
from allocator.programs.joint import as_samples
from allocator.sample import Sample
from allocator.solvers.dispatch import solve
from allocator.solvers.warm import make_engine
from allocator.spatial import force_part

from .problems import random_unit_limit_sample as random_sample

TOL = {
    "scan": 1e-8,  # the global value may not be below a scanned fixed-μ LP value (Clarabel)
    "attained": 1e-7,  # the reference LP at the global μ reaches the global value
    "ipopt": 10 * FEAS_TOL,  # IPOPT's points may violate rows by FEAS_TOL, so exceed a little
    "feasible": 1e-8,  # rows of the reported point, recomputed
    "engines": 1e-8,  # DAQP+HiGHS engine against HiGHS only
}


def disturbance_moments(smp: Sample) -> np.ndarray:
    """c_i = −(r_i × f_o), (N, 3) [N·m], recomputed."""
    return -np.cross(smp.grasp_offsets, force_part(smp.wrench_object))


def fixed_mu_lp(smp: Sample, mu: np.ndarray) -> Program:
    """P3′ at fixed μ = T(β) (3-vector): max Σk over (k, α) with Σ(c_i − μ)k_i = 0, Σα = 1."""
    N = smp.n_arms
    layout, n = variable_layout(("k", (N,)), ("alpha", (N,)))
    bias, tmax, rows = stacked_limits(smp)
    mom = np.zeros(smp.d)
    if smp.d == 3:
        mom[2] = mu[1]
    else:
        mom[3:] = mu
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(smp.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ smp.wrench_object
        T[sl, N + i] = J.T @ mom
    A_ub, b_ub = torque_rows(T, bias, tmax)
    c = disturbance_moments(smp)
    D = (c - mu[None]).T  # (3, N)
    A_eq = np.zeros((4, n))
    A_eq[:3, :N] = D
    A_eq[3, N:] = 1.0
    keep = np.r_[np.abs(D).max(axis=1) > 0, True]
    return Program(name="P3c_fixed_mu", sense="max", c=np.r_[-np.ones(N), np.zeros(N)],
                   A_eq=A_eq[keep], b_eq=np.r_[np.zeros(3), 1.0][keep], A_ub=A_ub, b_ub=b_ub,
                   lb=np.zeros(n), ub=np.r_[np.full(N, np.inf), np.ones(N)], layout=layout)


def reference_value(smp: Sample, mu: np.ndarray) -> float:
    """The fixed-μ LP by Clarabel; −inf where it is infeasible."""
    from allocator.errors import SolverFailed

    try:
        return solve(fixed_mu_lp(smp, mu), "clarabel").value
    except SolverFailed:
        return -np.inf


def worst_row(smp: Sample, r: C.ConsistentResult) -> float:
    """Largest violation of the P3′ constraints at the reported point, recomputed."""
    f = force_part(smp.wrench_object)
    t_delta = np.cross(r.beta @ smp.grasp_offsets, f)  # t_Δ(β) from β
    mom = np.zeros(smp.d)
    if smp.d == 3:
        mom[2] = -t_delta[1]
    else:
        mom[3:] = -t_delta
    worst = 0.0
    for i, (J, b, tm) in enumerate(zip(smp.jacobians, smp.tau_bias, smp.tau_max, strict=True)):
        tau = b + r.k[i] * J.T @ smp.wrench_object + r.alpha[i] * J.T @ mom
        worst = max(worst, float(np.max(np.abs(tau) / tm)) - 1.0)
    worst = max(worst, abs(r.beta.sum() - 1), abs(r.alpha.sum() - 1),
                float(np.max(np.abs(r.beta * r.k.sum() - r.k))), -float(r.alpha.min()),
                -float(r.k.min()), float(np.max(np.abs(r.mu + t_delta))))
    return worst


@pytest.mark.parametrize("seed", [0, 3, 5])
def test_planar_global_beats_dense_mu_scan(seed):
    smp = random_sample(seed, n_arms=3, d=3)
    r = C.p3_consistent(smp)
    assert r.status == "optimal" and r.certified and r.gap <= C.GAP
    c = disturbance_moments(smp)[:, 1]
    scan = [reference_value(smp, np.array([0.0, mu, 0.0]))
            for mu in np.linspace(c.min(), c.max(), 301)]
    assert r.value >= max(scan) - TOL["scan"]
    assert reference_value(smp, r.mu) == pytest.approx(r.value, abs=TOL["attained"])
    assert worst_row(smp, r) <= TOL["feasible"]
    assert r.upper_bound >= r.value


def test_spatial_global_beats_dense_mu_grid():
    smp = random_sample(1, n_arms=3, d=6)
    r = C.p3_consistent(smp)
    assert r.status == "optimal" and r.certified and r.dim == 2
    c = disturbance_moments(smp)
    mu0, E, U = C.moment_hull(smp)
    np.testing.assert_allclose(mu0[None] + U @ E, c, atol=1e-12)  # the hull holds every c_i
    assert np.allclose(E @ force_part(smp.wrench_object), 0.0, atol=1e-9)  # the plane ⊥ f_o
    grid = [reference_value(smp, mu0 + E.T @ np.array([a, b]))
            for a in np.linspace(U[:, 0].min(), U[:, 0].max(), 15)
            for b in np.linspace(U[:, 1].min(), U[:, 1].max(), 15)]
    assert np.isfinite(max(grid))
    assert r.value >= max(grid) - TOL["scan"]
    assert reference_value(smp, r.mu) == pytest.approx(r.value, abs=TOL["attained"])
    assert worst_row(smp, r) <= TOL["feasible"]


@pytest.mark.parametrize("d,seed", [(3, 11), (3, 12), (6, 13), (6, 14)])
def test_global_never_below_ipopt(d, seed):
    smp = random_sample(seed, d=d)
    r = C.p3_consistent(smp)
    ipopt = solve_p3_consistent(smp)
    assert r.certified
    assert r.value >= ipopt.value - TOL["ipopt"]
    assert worst_row(smp, r) <= TOL["feasible"]


def test_engines_agree_and_series_equals_cold_solves():
    samples = [random_sample(s, n_arms=4, d=d) for s, d in ((21, 3), (22, 6), (23, 3))]
    for smp in samples:
        a, b = C.p3_consistent(smp), C.p3_consistent(smp, engine="highs")
        assert a.certified and b.certified
        assert a.value == pytest.approx(b.value, abs=TOL["engines"])
    with pytest.raises(AllocatorError, match="engine"):
        C.p3_consistent(samples[0], engine="glpk")
    with pytest.raises(AllocatorError, match="gap"):
        C.p3_consistent(samples[0], gap=0.0)


def test_safe_bound_holds_for_any_multipliers():
    """The bound of a cell is valid for any y, and tight at the solver's y."""
    smp = random_sample(4, n_arms=4, d=6)
    mu0, E, U = C.moment_hull(smp)
    lay = C._Layout(tuple(J.shape[1] for J in smp.jacobians), E.shape[0])
    cells = C._Cells(lay, smp)
    lo, hi = U.min(axis=0), U.max(axis=0)
    A, bl, bu = lay.A[0], lay.bl[0], lay.bu[0]
    for k_low in (0.0, 0.05):  # K̲ > 0: the rows of K ≥ K̲ and their slack
        cells.fill(lo, 0.5 * (lo + hi), 10.0, False, A, bl, bu, k_low)
        eng = make_engine(lay, "highs", **C.HIGHS_OPTIONS)
        assert eng.solve() == "optimal"
        value, y = eng.value, eng.y.copy()  # Σk − SLACK_COST·e
        assert cells.bound(y, A, bl, bu) == pytest.approx(value, abs=1e-9)
        rng = np.random.default_rng(0)
        for _ in range(50):
            assert cells.bound(y + rng.normal(0.0, 0.1, y.shape), A, bl, bu) >= value - 1e-12


def test_paper_trajectory_coarse(paper_samples):
    """Every 100th paper sample: certified, ≥ IPOPT, and the allocation is certified."""
    index = range(0, len(paper_samples), 100)
    smps = [paper_samples[s] for s in index]
    mu = None
    for smp in smps:
        r = C.p3_consistent(smp, mu_start=mu)
        mu = r.mu
        assert r.certified and r.gap <= C.GAP
        assert r.value >= solve_p3_consistent(smp).value - TOL["ipopt"]
        cert = certify_coefficients(as_samples(smp), r.alpha[None], r.beta[None],
                                    np.array([r.value]), "K_beta_consistent")
        if r.value >= 1:
            assert cert.certified[0], f"t = {smp.t}"


def test_series_warm_start_matches_cold(paper_samples):
    from allocator.sample import Samples

    sl = slice(600, 640, 4)
    S = paper_samples
    sub = Samples(t=S.t[sl], wrench_object=S.wrench_object[sl],
                  grasp_offsets=S.grasp_offsets[sl],
                  jacobians=tuple(J[sl] for J in S.jacobians),
                  tau_bias=tuple(b[sl] for b in S.tau_bias), tau_max=S.tau_max,
                  arm_names=S.arm_names)
    ser = C.p3_consistent_series(sub)
    assert ser.certified.all()
    cold = np.array([C.p3_consistent(sub[s]).value for s in range(len(sub))])
    np.testing.assert_allclose(ser.value, cold, atol=2 * C.GAP)


def test_symmetric_grasps_and_zero_force_reduce_to_k0():
    """r_i ∥ f_o (t_Δ ≡ 0) or f_o = 0: μ is one point (p = 0) and P3′ = K0 = Σ P0."""
    base = random_sample(7, n_arms=3, d=3)
    r_vertical = np.zeros((3, 3))
    r_vertical[:, 2] = [0.1, -0.05, 0.2]  # [m] on the line of a vertical force
    h = np.array([0.0, 4.0, 0.1])  # f = (0, 4) [N], t_y = 0.1 [N·m]
    cases = [Sample(h, r_vertical, base.jacobians, base.tau_bias, base.tau_max),
             Sample(np.array([0.0, 0.0, 0.5]), base.grasp_offsets, base.jacobians,
                    base.tau_bias, base.tau_max)]
    for smp in cases:
        r = C.p3_consistent(smp)
        assert r.dim == 0 and r.certified
        k0 = capability_p0(as_samples(smp))[0]
        assert r.value == pytest.approx(float(k0.sum()), abs=1e-8)


def test_infeasible_arm_is_nan_not_zero():
    """An arm that cannot hold its own torque limit for any k, α: NaN, never 0."""
    base = random_sample(8, n_arms=3, d=3)
    J = list(base.jacobians)
    bias = list(base.tau_bias)
    J[1] = np.zeros_like(J[1])  # no rate: the task cannot relieve the joint
    bias[1] = bias[1].copy()
    bias[1][0] = 1.5  # |τ'| > τ_max = 1 [N·m]
    smp = Sample(base.wrench_object, base.grasp_offsets, tuple(J), tuple(bias), base.tau_max)
    r = C.p3_consistent(smp)
    assert r.status == "infeasible"
    assert np.isnan(r.value) and np.all(np.isnan(r.k))


def test_unbounded_is_inf():
    """h_o^d = 0: k has no limit, reported as inf."""
    base = random_sample(9, n_arms=2, d=3)
    smp = Sample(np.zeros(3), base.grasp_offsets, base.jacobians, base.tau_bias, base.tau_max)
    r = C.p3_consistent(smp)
    assert r.status == "unbounded" and r.value == np.inf


def _slice(S, sl: slice):
    from allocator.sample import Samples

    return Samples(t=S.t[sl], wrench_object=S.wrench_object[sl], grasp_offsets=S.grasp_offsets[sl],
                   jacobians=tuple(J[sl] for J in S.jacobians),
                   tau_bias=tuple(b[sl] for b in S.tau_bias), tau_max=S.tau_max,
                   arm_names=S.arm_names)


def _global(smp: Sample) -> float:
    r = C.p3_consistent(smp)
    assert r.certified
    return r.value


@pytest.mark.parametrize("seed,d", [(3, 3), (13, 6)])
def test_budget_reports_its_gap_and_never_certifies_short(seed, d):
    """Stopped at an LP budget: value ≤ optimum ≤ upper_bound; certified only if the gap is met.

    The upper bound must account for every cell not yet closed (open or unexplored), or
    some budget reports a bound below the optimum the full search certifies.
    """
    smp = random_sample(seed, n_arms=4, d=d)
    best = _global(smp)
    short = 0
    for budget in range(1, 30):
        r = C.p3_consistent(smp, max_lps=budget)
        if r.status == "infeasible" or not np.isfinite(r.value):
            assert r.status == "gap_not_reached" or r.status == "infeasible"
            continue
        assert r.value <= best + 2 * C.GAP
        assert r.upper_bound >= best - C.GAP, f"budget {budget}"
        assert r.gap == pytest.approx(r.upper_bound - r.value, abs=1e-15)
        assert r.certified == (r.gap <= C.GAP)
        assert (r.status == "optimal") == r.certified
        short += r.status == "gap_not_reached"
    assert short > 0  # some budgets do stop short


class _Suboptimal:
    """An LP engine whose answer is feasible but not optimal, with perturbed multipliers.

    The primal value of such an answer is below the LP's optimum; a bound from it would
    close cells that hold better points. The safe bound from any multipliers may not.
    """

    def __init__(self, lay, exact, x_other):
        self.lay, self.exact, self.x_other = lay, exact, x_other
        self.backend, self.status = "test", "suboptimal"
        self.rng = np.random.default_rng(0)

    def solve(self, k=0):
        out = self.exact.solve(k)
        self.x = 0.5 * (self.exact.x + self.x_other)  # feasible by convexity
        self.y = self.exact.y + self.rng.normal(0.0, 0.05, self.exact.y.shape)
        self.value = float(self.x[self.lay.ik].sum())
        return out


def test_cell_bound_is_the_safe_dual_bound_not_the_primal_value():
    smp = random_sample(5, n_arms=3, d=3)
    search = C._Search("highs")
    search.solve(smp)  # sets up the layout and the sample's cells
    lay, eng = search._lps[search.key]
    c = search.cells
    lo, hi = c.root_lo, c.root_hi
    st, v_mid, _, x_mid = search._lp(0.5 * (lo + hi), 0.5 * (lo + hi), C.K_CAP, point=True)
    st, v_max, ub_exact, x_max = search._lp(lo, hi, C.K_CAP)
    assert st == "optimal" and v_mid < v_max - 1e-3  # a point strictly below the cell's max
    search._engine = lambda precise: _Suboptimal(lay, eng, x_mid)
    st, v_sub, ub, _ = search._lp(lo, hi, C.K_CAP)
    assert v_sub < v_max - 1e-4  # the answer really is suboptimal
    assert ub >= v_max - 1e-9  # and still its bound holds


def test_study_marks_samples_short_of_the_gap(paper_scenario, paper_samples, monkeypatch):
    """A search stopped at its budget reaches the study: gap_not_reached, not certified, counted."""
    import functools

    from allocator.methods import registry
    from allocator.study import run_study

    sub = _slice(paper_samples, slice(100, 106))
    monkeypatch.setattr(registry, "p3_consistent_series",
                        functools.partial(C.p3_consistent_series, max_lps=4))
    res = run_study(paper_scenario, samples=sub)
    status = res.columns["status_K_beta_consistent"]
    short = status == "gap_not_reached"
    assert short.any()
    assert np.all(res.columns["certified_K_beta_consistent"][short] == 0.0)
    assert res.summary()["K_beta_consistent"]["gap_not_reached"] == int(short.sum())
    full = C.p3_consistent_series(sub)
    assert np.all(res.columns["K_beta_consistent"][short] <= full.value[short] + 2 * C.GAP)
