"""P3′ solved globally (methods/consistent.py) against a μ scan, IPOPT and its own certificate.

The reference is the fixed-μ LP of FORMULATIONS.md (P3′ global), built here from the
sample's own numbers and solved by Clarabel through `solvers.dispatch.solve`; the
global value must be at least every scanned value, attained at its own μ, and never
below IPOPT's multi-start.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from allocator.errors import AllocatorError
from allocator.methods import consistent as C
from allocator.methods.nlp import FEAS_TOL, solve_p3_consistent
from allocator.programs.certify import certify_coefficients
from allocator.programs.closed_form import capability_p0
from allocator.programs.form import Program, variable_layout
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


def fixed_mu_lp(smp: Sample, mu: np.ndarray, c: np.ndarray | None = None) -> Program:
    """P3′ at fixed μ = T(β) (3-vector): max Σk over (k, α) with Σ(c_i − μ)k_i = 0, Σα = 1.

    ``c`` (N, 3): the disturbance moments to use instead of the sample's own (a
    hypothetical team, `test_p3_with_three_moment_components_beats_an_independent_search`).
    """
    N = smp.n_arms
    layout, n = variable_layout(("k", (N,)), ("alpha", (N,)))
    bias, tmax = np.concatenate(smp.tau_bias), np.concatenate(smp.tau_max)
    ends = np.cumsum([b.size for b in smp.tau_bias])
    rows = [slice(int(e - b.size), int(e)) for e, b in zip(ends, smp.tau_bias, strict=True)]
    mom = np.zeros(smp.d)
    if smp.d == 3:
        mom[2] = mu[1]
    else:
        mom[3:] = mu
    T = np.zeros((bias.size, n))
    for i, (J, sl) in enumerate(zip(smp.jacobians, rows, strict=True)):
        T[sl, i] = J.T @ smp.wrench_object
        T[sl, N + i] = J.T @ mom
    # |τ' + T x| ≤ τ_max
    A_ub, b_ub = np.vstack([T, -T]), np.concatenate([tmax - bias, tmax + bias])
    c = disturbance_moments(smp) if c is None else np.asarray(c, float)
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


# --- p ≥ 3: the general branch of the cell numbers and of the search ----------------------
#
# In a Sample p ≤ 2: every c_i = −(r_i × f_o) is ⊥ f_o, so the c_i − μ₀ span at most the
# plane ⊥ f_o (`moment_hulls` caps p at 2 and `stack` holds two columns). The cell numbers
# and the branch and bound are written for any p (`_Cells._theta`'s last branch, `fill_many`,
# `_Layout`, `_Search`); they are reached with p ≥ 3 only through a `_Stack` built by hand:
# a hypothetical team whose disturbance moments c_i span ℝ³ (the same parametric LP, with
# the c_i given instead of computed from r_i and f_o).


def test_spatial_moments_span_at_most_a_plane_and_p_is_their_rank():
    """The dimension p of the moment hull is the rank of the c_i − mean (SVD, recomputed):
    2 even where the grasp offsets of six arms span ℝ³, 1 for offsets on one line, 0 for
    offsets on the line of f_o; never 3.
    """
    base = random_sample(31, n_arms=6, d=6)
    rng = np.random.default_rng(31)
    f = force_part(base.wrench_object)
    spread = rng.uniform(-0.3, 0.3, (6, 3))
    assert np.linalg.matrix_rank(spread - spread.mean(axis=0)) == 3  # the offsets span ℝ³
    line = 0.1 + np.outer(rng.uniform(-1.0, 1.0, 6), [0.2, -0.1, 0.3])
    on_f = np.outer(rng.uniform(-1.0, 1.0, 6), f)
    for r, want in ((spread, 2), (line, 1), (on_f, 0)):
        smp = Sample(base.wrench_object, r, base.jacobians, base.tau_bias, base.tau_max)
        c = disturbance_moments(smp)
        D = c - c.mean(axis=0)
        sv = np.linalg.svd(D, compute_uv=False)
        rank = int(np.sum(sv > 1e-9 * np.abs(r).max() * np.linalg.norm(f)))  # |c_i| ≤ |r||f|
        assert rank == want
        mu0, E, U = C.moment_hull(smp)
        assert E.shape == (want, 3) and U.shape == (6, want)
        assert C._stack_of(smp).p[0] == want
        np.testing.assert_allclose(mu0, c.mean(axis=0), atol=1e-12)
        np.testing.assert_allclose(mu0[None] + U @ E, c, atol=1e-12)
        np.testing.assert_allclose(E @ E.T, np.eye(want), atol=1e-12)


def _general_stack(p: int, joints: tuple[int, ...], rng: np.random.Generator) -> C._Stack:
    """A `_Stack` (one sample) with p coordinates of u: random rows, hull and box."""
    N, nt = len(joints), sum(joints)
    U = rng.uniform(-0.5, 0.5, (1, N, p))
    return C._Stack(t=np.zeros(1), p=np.array([p]), mu0=rng.normal(size=(1, 3)),
                    E=np.zeros((1, p, 3)), U=U, colk=rng.normal(size=(1, nt)),
                    cola=rng.normal(size=(1, nt)), colw=rng.normal(size=(1, nt, p)),
                    row_lo=np.full((1, nt), -1.0), row_hi=np.full((1, nt), 1.0),
                    root_lo=U.min(axis=1), root_hi=U.max(axis=1),
                    k_arm=np.full((1, N), np.inf), k_bar=np.array([np.inf]), plane=False)


# cells with sides of both signs: lo > 0 (lo0 = 0) on some side, hi < 0 (hi0 = 0) on another
GENERAL_CELLS = {3: ((-0.3, 0.1, -0.9), (0.2, 0.4, -0.5)),
                 4: ((-0.3, 0.1, -0.9, -0.05), (0.2, 0.4, -0.5, 0.7))}


@pytest.mark.parametrize("k_low", [0.0, 0.4])
@pytest.mark.parametrize("p", [3, 4])
def test_cell_numbers_of_a_general_cell_are_their_definition(p, k_low):
    """θ of a p-D cell, p ≥ 3 (the general branch of `_Cells._theta`, and `fill_many`'s),
    written out side by side from `_Layout._THETA`'s definitions: lo, hi, lo0 = min(lo, 0),
    hi0 = max(hi, 0), K̄ lo0, K̄ hi0, −K̄ hi, −K̄ lo, −K̲ lo, −K̲ hi, then K̄, K̲ and the slack's
    cap e_max = K̄ (1 + max |lo|, |hi|) where K̲ > 0 (else 0).
    """
    kb = 1.7
    lo_t, hi_t = GENERAL_CELLS[p]
    want: list[float] = []
    for name in C._Layout._THETA:
        for lw, hg in zip(lo_t, hi_t, strict=True):
            want.append({"lo": lw, "hi": hg, "lo0": min(lw, 0.0), "hi0": max(hg, 0.0),
                         "kb_lo0": kb * min(lw, 0.0), "kb_hi0": kb * max(hg, 0.0),
                         "nkb_hi": -kb * hg, "nkb_lo": -kb * lw, "nkl_lo": -k_low * lw,
                         "nkl_hi": -k_low * hg}[name])
    span = max(abs(v) for v in lo_t + hi_t)
    want += [kb, k_low, kb * (1.0 + span) if k_low else 0.0]
    lo, hi = np.array(lo_t), np.array(hi_t)
    got = C._Cells._theta(lo, hi, kb, k_low)
    assert got.shape == (10 * p + 3,)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0.0)
    # fill_many (its own θ, for a stack of cells) writes each cell's LP as `fill` does
    joints = (3, 4, 3)
    lay = C._Layout(joints, p)
    cells = C._Cells(lay, stacked=_general_stack(p, joints, np.random.default_rng(p)))
    many = np.array([lo, 0.5 * (lo + hi)]), np.array([hi, hi])
    Am, blm, bum = cells.fill_many(*many, kb, k_low)
    A, bl, bu = lay.A[0], lay.bl[0], lay.bu[0]
    for j in range(2):
        cells.fill(many[0][j], many[1][j], kb, False, A, bl, bu, k_low)
        np.testing.assert_allclose(Am[j], A, rtol=1e-15, atol=0.0)
        np.testing.assert_allclose(blm[j], bl, rtol=1e-15, atol=0.0)
        np.testing.assert_allclose(bum[j], bu, rtol=1e-15, atol=0.0)


@pytest.mark.parametrize("p", [3, 4])
def test_general_cell_lp_holds_its_cell_and_each_mccormick_row_touches_its_corners(p):
    """The cell LP at p ≥ 3 is the McCormick relaxation of z = u K (K ∈ [K̲, K̄]) and
    w_i = α_i u (α_i ∈ [0, 1]) on the cell: every point of the bilinear set (z = u K,
    w = α u exactly, e = 0) meets every McCormick row, K + e ≥ K̲ and the boxes of u, w, z;
    and each McCormick row is tight at some corner of the set (a supporting plane, not a
    looser valid one). Rows in `_Layout`'s documented order: torque rows, Σα = 1, Σk = K,
    then p pairs (Σ u_i k_i = z, Σ w_i = u), then the McCormick rows, K + e ≥ K̲ last.
    """
    joints = (3, 4, 3)
    N, nt = len(joints), sum(joints)
    rng = np.random.default_rng(10 + p)
    lay = C._Layout(joints, p)
    cells = C._Cells(lay, stacked=_general_stack(p, joints, rng))
    lo, hi = np.array(GENERAL_CELLS[p][0]), np.array(GENERAL_CELLS[p][1])
    kb, kl = 2.0, 0.5
    A, bl, bu = lay.A[0], lay.bl[0], lay.bu[0]
    cells.fill(lo, hi, kb, False, A, bl, bu, kl)
    n = lay.n
    mc = np.arange(nt + 2 + 2 * p, lay.m - 1)
    assert mc.size == 4 * p * (N + 1)

    def point(u, K, alpha):
        x = np.zeros(n)
        x[lay.ik] = K / N
        x[lay.iK] = K
        x[lay.ia] = alpha
        x[lay.iu] = u
        x[lay.iz] = u * K
        x[lay.iw] = np.outer(alpha, u)
        return x

    def slack(x):  # per McCormick row: the distance to its nearer finite side (< 0: broken)
        r = A[mc] @ x
        return np.minimum(r - bl[n + mc], bu[n + mc] - r)

    cols = np.r_[lay.iu, lay.iz, lay.iw.reshape(-1), lay.iK, lay.ia]
    for _ in range(300):
        x = point(rng.uniform(lo, hi), rng.uniform(kl, kb), rng.uniform(0.0, 1.0, N))
        assert slack(x).min() >= -1e-12
        assert A[lay.r_low] @ x >= bl[n + lay.r_low] - 1e-12
        assert np.all(x[cols] >= bl[cols] - 1e-12) and np.all(x[cols] <= bu[cols] + 1e-12)
    corners = [point(np.where(np.array(side), hi, lo), K, np.array(a, float))
               for side in itertools.product((False, True), repeat=p) for K in (kl, kb)
               for a in itertools.product((0.0, 1.0), repeat=N)]
    S = np.array([slack(x) for x in corners])  # (corners, rows)
    assert S.min() >= -1e-12
    np.testing.assert_allclose(np.abs(S).min(axis=0), 0.0, atol=1e-12)


def _hypothetical(smp: Sample, c: np.ndarray) -> C._Stack:
    """The sample's `_Stack` with its disturbance moments replaced by ``c`` (N, 3), spanning ℝ³:
    p = 3, E = I, μ₀ the mean of the c_i, u_i = c_i − μ₀; the moment columns J_iᵀ(0, ·)/τ_max
    recomputed from the Jacobians. K̄ is left infinite (the search bounds K by `K_CAP`).
    """
    st = C._stack_of(smp)
    mu0, E = c.mean(axis=0), np.eye(3)
    U = c - mu0
    Mm = np.concatenate([J[3:].T / tm[:, None]
                         for J, tm in zip(smp.jacobians, smp.tau_max, strict=True)])
    return dataclasses.replace(st, p=np.array([3]), mu0=mu0[None], E=E[None], U=U[None],
                               cola=(Mm @ mu0)[None], colw=(Mm @ E.T)[None],
                               root_lo=U.min(axis=0)[None], root_hi=U.max(axis=0)[None],
                               k_arm=np.full((1, smp.n_arms), np.inf), k_bar=np.array([np.inf]))


TIGHT_HIGHS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
REF_TOL = 1e-8  # HiGHS' rows hold to 1e-10: its fixed-μ value may lie above V(μ) by ~|y|·1e-10


@pytest.mark.parametrize("seed", [5, 8])
def test_p3_with_three_moment_components_beats_an_independent_search(seed):
    """P3′ by the branch and bound with p = 3 (a hypothetical team of four arms whose
    moments c_i span ℝ³, `_hypothetical`), on both engines, against an independent search
    over μ: the fixed-μ LP (`fixed_mu_lp` with those c_i, built from the sample's Jacobians,
    solved by HiGHS) at random points of the hull of the c_i, refined by Nelder–Mead from
    the best three. The global value must be at least every value found (less the gap and
    HiGHS' tolerance), and its reported point must carry its value: the fixed-μ LP at the
    reported μ gives it back, and (k, α, β) meet every row of P3′, recomputed.
    """
    from scipy.optimize import minimize

    from allocator.errors import SolverFailed

    N = 4
    smp = random_sample(seed, n_arms=N, d=6)
    rng = np.random.default_rng(seed)
    c = rng.normal(0.0, 0.3, (N, 3))
    assert np.linalg.matrix_rank(c - c.mean(axis=0)) == 3

    def V(mu):
        try:
            return solve(fixed_mu_lp(smp, np.asarray(mu, float), c), "highs",
                         **TIGHT_HIGHS).value
        except SolverFailed:
            return -np.inf

    results = [C._Search(engine).solve(smp, C.GAP, C.MAX_LPS, None, _hypothetical(smp, c), 0)
               for engine in ("daqp", "highs")]
    mom = np.zeros(6)
    for r in results:
        assert r.status == "optimal" and r.certified and r.dim == 3 and r.gap <= C.GAP
        # the reported point: the fixed-μ LP gives its value back, and it is a point of P3′
        assert V(r.mu) == pytest.approx(r.value, abs=REF_TOL)
        np.testing.assert_allclose(r.mu, r.beta @ c, atol=1e-9)  # μ = T(β) = Σ β_i c_i
        np.testing.assert_allclose(r.beta * r.k.sum(), r.k, atol=1e-9)
        mom[3:] = r.mu
        for i, (J, b, tm) in enumerate(zip(smp.jacobians, smp.tau_bias, smp.tau_max,
                                           strict=True)):
            tau = b + r.k[i] * J.T @ smp.wrench_object + r.alpha[i] * J.T @ mom
            assert np.max(np.abs(tau) / tm) <= 1.0 + 1e-8
        assert r.alpha.min() >= -1e-12 and r.alpha.sum() == pytest.approx(1.0, abs=1e-12)
    # the independent search: random points of the hull, then refined from the best three
    pts = rng.dirichlet(np.full(N, 0.5), 100) @ c
    vals = np.array([V(m) for m in pts])
    assert np.isfinite(vals).any()
    best = float(vals.max())
    for j in np.argsort(vals)[::-1][:3]:
        res = minimize(lambda m: -v if np.isfinite(v := V(m)) else 1e3, pts[j],
                       method="Nelder-Mead",
                       options={"xatol": 1e-10, "fatol": 1e-13, "maxfev": 300})
        best = max(best, -float(res.fun))
    for r in results:
        assert r.value >= best - C.GAP - REF_TOL
