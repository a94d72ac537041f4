"""P3′ along a trajectory (methods/consistent.py): the stacked numbers, the reused and stacked
certificates, the polished points, each against an independent computation.

- `stack` against one sample's `moment_hull` and cell LP, entry by entry;
- the stacked safe bounds against the one-cell bound, and against HiGHS' optimum of
  each cell for planted multipliers (too optimistic ones included): no multipliers can
  bound a cell below its optimum, so a reused certificate cannot close a cell wrongly;
- a search whose cells carry planted multipliers from the last sample against a cold
  search of the same sample;
- the warm series against cold per-sample searches on randomised trajectories;
- a fine μ grid of the fixed-μ LP (HiGHS, built here from the sample's own numbers)
  never above the certified value;
- `solvers.warm.polish` and `StackedDaqp` against HiGHS on random LPs.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.methods import consistent as C
from allocator.sample import Sample, Samples
from allocator.solvers.dispatch import solve
from allocator.solvers.warm import (
    LeanDaqpEngine,
    LPArrays,
    StackedDaqp,
    make_engine,
    points_of,
    polish,
)

from .problems import random_unit_limit_sample as random_sample
from .test_consistent import fixed_mu_lp

GAP2 = 2 * C.GAP  # two certified values of one sample agree to twice the gap


def trajectory(seed: int, n_arms: int, d: int, count: int) -> Samples:
    """A smooth random trajectory: two random instances blended by (1 − cos πs)/2."""
    a, b = random_sample(seed, n_arms, d), random_sample(seed + 100, n_arms, d)
    w = (1.0 - np.cos(np.pi * np.linspace(0.0, 1.0, count))) / 2.0

    def mix(x, y):
        return (1.0 - w)[:, None] * np.asarray(x).reshape(1, -1) \
            + w[:, None] * np.asarray(y).reshape(1, -1)

    return Samples(t=np.linspace(0.0, 1.0, count),
                   wrench_object=mix(a.wrench_object, b.wrench_object),
                   grasp_offsets=mix(a.grasp_offsets, b.grasp_offsets).reshape(count, -1, 3),
                   jacobians=tuple(mix(Ja, Jb).reshape((count,) + Ja.shape)
                                   for Ja, Jb in zip(a.jacobians, b.jacobians, strict=True)),
                   tau_bias=tuple(mix(ba, bb) for ba, bb in
                                  zip(a.tau_bias, b.tau_bias, strict=True)),
                   tau_max=a.tau_max, arm_names=tuple(f"arm{i}" for i in range(n_arms)))


def cell_lp_by_highs(lay: C._Layout, A: np.ndarray, bl: np.ndarray, bu: np.ndarray) -> float:
    """The optimum Σk − SLACK_COST·e of one filled cell LP, by HiGHS on a copy (−inf: none)."""
    data = LPArrays(lay.n, lay.m, maximise=True)
    data.f[:] = lay.f
    data.A[0], data.bl[0], data.bu[0] = A, bl, bu
    data.sense[:] = lay.sense
    eng = make_engine(data, "highs", **C.HIGHS_OPTIONS)
    out = eng.solve()
    assert out in ("optimal", "infeasible")
    return eng.value if out == "optimal" else -np.inf


@pytest.mark.parametrize(("seed", "n_arms", "d"), [(0, 3, 3), (1, 4, 3), (2, 2, 6), (3, 3, 6)])
def test_stack_equals_one_sample(seed, n_arms, d):
    """A series' stacked numbers are those of each sample alone (hull, A, bounds, K̄)."""
    S = trajectory(seed, n_arms, d, 7)
    st = C.stack(S.wrench_object, S.grasp_offsets, S.jacobians, S.tau_bias, S.tau_max, S.t)
    for s in range(len(S)):
        smp = S[s]
        mu0, E, U = C.moment_hull(smp)
        p = E.shape[0]
        assert st.p[s] == p
        np.testing.assert_allclose(st.mu0[s], mu0, atol=1e-14)
        # the moments recomputed: c_i = μ₀ + Eᵀ u_i, with np.cross
        f = np.zeros(3)
        if d == 3:
            f[[0, 2]] = smp.wrench_object[:2]
        else:
            f = smp.wrench_object[:3]
        c = -np.cross(smp.grasp_offsets, f)
        if d == 3:
            c[:, [0, 2]] = 0.0
        np.testing.assert_allclose(mu0[None] + U @ E, c, atol=1e-12)
        np.testing.assert_allclose(E @ E.T, np.eye(p), atol=1e-12)
        lay = C._Layout(tuple(J.shape[1] for J in smp.jacobians), p)
        one, many = C._Cells(lay, smp), C._Cells(lay, stacked=st, s=s)
        np.testing.assert_allclose(many.A, one.A, atol=1e-14)
        np.testing.assert_allclose(many.row_lo, one.row_lo, atol=1e-14)
        assert many.k_bar() == pytest.approx(one.k_bar(), rel=1e-12)
        # the torque rows of the cell LP against J, τ', τ_max directly
        k = np.arange(lay.nt)
        J = np.concatenate([Ji.T for Ji in smp.jacobians])
        tm = np.concatenate(smp.tau_max)
        np.testing.assert_allclose(one.A[k, lay.ik[lay.torque_rows]],
                                   J @ smp.wrench_object / tm, atol=1e-13)
        np.testing.assert_allclose(one.row_hi, 1.0 - np.concatenate(smp.tau_bias) / tm)
        # K̄ from its definition: each row alone, the moment term at every corner of the box
        corners = np.array(np.meshgrid(*zip(one.root_lo, one.root_hi, strict=True),
                                       indexing="ij")).reshape(p, -1)
        a = one.A[k, lay.ik[lay.torque_rows]]
        t = one.A[k, lay.ia[lay.torque_rows]][:, None] + (
            one.A[k[:, None], lay.iw[lay.torque_rows]] @ corners if p else 0.0)
        t_lo, t_hi = np.minimum(t.min(axis=1), 0.0), np.maximum(t.max(axis=1), 0.0)
        caps = [min(((one.row_hi[j] - t_lo[j]) / a[j] if a[j] > 1e-12 else
                     (one.row_lo[j] - t_hi[j]) / a[j] if a[j] < -1e-12 else np.inf)
                    for j in np.flatnonzero(lay.torque_rows == i)) for i in range(n_arms)]
        assert many.k_bar() == pytest.approx(sum(max(cp, 0.0) for cp in caps), rel=1e-12)


def test_stacked_bounds_are_the_one_cell_bound_and_safe_for_planted_multipliers():
    """`_Cells.bounds` = `_Cells.bound` cell by cell; no y, however optimistic, bounds a cell
    below its LP optimum (HiGHS); the solver's y is tight.
    """
    smp = random_sample(4, n_arms=3, d=3)
    mu0, E, U = C.moment_hull(smp)
    lay = C._Layout(tuple(J.shape[1] for J in smp.jacobians), E.shape[0])
    cells = C._Cells(lay, smp)
    edges = np.linspace(cells.root_lo[0], cells.root_hi[0], 6)
    lo, hi = edges[:-1, None], edges[1:, None]
    k_bar = cells.k_bar()
    A, bl, bu = cells.fill_many(lo, hi, k_bar, 0.3)
    rng = np.random.default_rng(0)
    truth = np.array([cell_lp_by_highs(lay, A[j], bl[j], bu[j]) for j in range(5)])
    daqp = StackedDaqp(lay)
    _, Y, ok = daqp.solve(A, bl, bu)
    assert ok.all()
    tight = cells.bounds(Y, A, bl, bu)
    np.testing.assert_allclose(tight, truth, atol=1e-7)  # DAQP's y: tight to its accuracy
    plants = [Y, np.zeros_like(Y), Y[::-1].copy(), 0.5 * Y, 2.0 * Y,
              *(Y + rng.normal(0.0, s, Y.shape) for s in (1e-6, 1e-3, 0.1, 1.0)),
              np.where(rng.random(Y.shape) < 0.5, -Y, Y)]  # wrong signs
    for y in plants:
        b = cells.bounds(y, A, bl, bu)
        one = np.array([cells.bound(y[j], A[j], bl[j], bu[j]) for j in range(5)])
        np.testing.assert_allclose(b, one, rtol=1e-12, atol=1e-12)
        assert np.all(b >= truth - 1e-9), "a planted y bounded a cell below its optimum"


def test_reused_certificates_cannot_close_a_cell_wrongly(paper_samples):
    """The cells of the last sample carry planted multipliers (zero, scaled, another cell's,
    random): the sample's certified value is still the cold search's, to twice the gap.
    """
    base = 250
    cold = C.p3_consistent(paper_samples[base + 1])
    rng = np.random.default_rng(1)
    planted = {
        "zero": lambda y: np.zeros_like(y),
        "scaled": lambda y: 0.25 * y,
        "noise": lambda y: y + rng.normal(0.0, 0.5, y.shape),
        "flipped": lambda y: -y,
    }
    for name, plant in planted.items():
        search = C._Search()
        for s in range(base - 3, base + 1):
            search.solve(paper_samples[s])
        assert search.cover, "the last sample's cells are kept"
        ys = [cl.y for cl in search.cover if cl.y is not None]
        assert ys
        for j, cl in enumerate(search.cover):
            if cl.y is not None:
                cl.y = plant(ys[(j + 1) % len(ys)])  # another cell's, planted
        # a wrong prediction, far from the optimum: the optimum lies in a kept cell
        assert search.at is not None
        search.at_prev = search.at = np.where(search.at > 0.5, 0.05, 0.95)
        r = search.solve(paper_samples[base + 1])
        assert r.certified, name
        assert r.value == pytest.approx(cold.value, abs=GAP2), name
        assert r.upper_bound >= cold.value - C.GAP, name


@pytest.mark.parametrize(("seed", "n_arms", "d"), [(5, 3, 3), (6, 4, 3), (7, 2, 6)])
def test_warm_series_equals_cold_searches(seed, n_arms, d):
    """The warm series (stacked numbers, reused cells) against a cold search per sample."""
    S = trajectory(seed, n_arms, d, 25)
    ser = C.p3_consistent_series(S)
    cold = [C.p3_consistent(S[s]) for s in range(len(S))]
    assert [c.status for c in cold] == list(ser.status)
    finite = np.isfinite(ser.value)
    assert finite.any()
    np.testing.assert_allclose(ser.value[finite], np.array([c.value for c in cold])[finite],
                               atol=GAP2)
    assert np.all(ser.gap[ser.certified] <= C.GAP)
    assert np.all(ser.upper_bound[finite] >= ser.value[finite])


@pytest.mark.parametrize("which", ["paper", "random"])
def test_fine_mu_grid_never_beats_the_certified_value(which, paper_samples):
    """V(μ) on a fine grid over the hull (HiGHS, the fixed-μ LP built independently) is never
    above the certified value, and the best grid point comes within the grid's reach of it.
    """
    smp = paper_samples[112] if which == "paper" else random_sample(9, n_arms=3, d=3)
    r = C.p3_consistent(smp)
    assert r.certified
    f = np.zeros(3)
    f[[0, 2]] = smp.wrench_object[:2]
    cy = -np.cross(smp.grasp_offsets, f)[:, 1]
    grid = np.linspace(cy.min(), cy.max(), 801)
    values = []
    for my in grid:
        try:
            values.append(solve(fixed_mu_lp(smp, np.array([0.0, my, 0.0])), "highs").value)
        except Exception:  # noqa: BLE001 - an infeasible fixed-μ LP has no value
            values.append(-np.inf)
    best = float(np.max(values))
    assert best <= r.value + 1e-8
    assert best >= r.value - 1e-2  # the grid reaches near the optimum (no vacuous check)


def random_lp(seed: int, n: int = 8, m: int = 12) -> LPArrays:
    """A feasible, bounded random LP in `LPArrays` form: a box, m two-sided rows, 2 equalities."""
    rng = np.random.default_rng(seed)
    data = LPArrays(n, m)
    data.f[:] = rng.normal(size=n)
    A = rng.normal(size=(m, n))
    x0 = rng.uniform(-0.5, 0.5, n)
    r0 = A @ x0
    data.A[0] = A
    data.bl[0, :n], data.bu[0, :n] = -1.0, 1.0
    data.bl[0, n:], data.bu[0, n:] = r0 - rng.uniform(0.0, 1.0, m), r0 + rng.uniform(0.0, 1.0, m)
    data.bl[0, n:n + 2] = data.bu[0, n:n + 2] = r0[:2]
    data.equalities(slice(0, 2))
    return data


@pytest.mark.parametrize("seed", range(8))
def test_polish_is_the_simplex_optimum(seed):
    """DAQP's answer polished: a point to rounding, at HiGHS' optimal value; a wrong working
    set is either pivoted to the optimum or refused.
    """
    data = random_lp(seed)
    eng = LeanDaqpEngine(data)
    assert eng.solve() == "optimal"
    ref = make_engine(data, "highs", primal_feasibility_tolerance=1e-10,
                      dual_feasibility_tolerance=1e-10)
    assert ref.solve() == "optimal"
    n = data.n
    for lam in (eng.lam.copy(), np.where(np.abs(eng.lam) > 0, eng.lam, 0.0)[::-1].copy()):
        sol = polish(data.A[0], data.bl[0], data.bu[0], data.f, eng.x.copy(), lam)
        if sol is None:
            continue
        x, y = sol
        r = np.concatenate([x, data.A[0] @ x])
        assert np.all(r >= data.bl[0] - 1e-12) and np.all(r <= data.bu[0] + 1e-12)
        assert data.f @ x == pytest.approx(ref.value, abs=1e-9)
        # y with its reduced costs certifies the value: the dual bound equals it
        g = data.f - data.A[0].T @ y
        dual = np.sum(np.minimum(g * data.bl[0, :n], g * data.bu[0, :n])) \
            + np.sum(np.where(y > 0, y * data.bl[0, n:], y * data.bu[0, n:]))
        assert dual == pytest.approx(data.f @ x, abs=1e-9)
    assert polish(data.A[0], data.bl[0], data.bu[0], data.f, eng.x, eng.lam) is not None


def test_lean_engine_check_and_stacked_solves_agree():
    """`LeanDaqpEngine.admits` is `points_of`; `StackedDaqp` solves each instance as alone."""
    datas = [random_lp(s) for s in range(5)]
    lay = datas[0]
    for d in datas[1:]:
        d.f[:] = lay.f  # the instances of one program share f
    A = np.stack([d.A[0] for d in datas])
    bl, bu = np.stack([d.bl[0] for d in datas]), np.stack([d.bu[0] for d in datas])
    x, _, ok = StackedDaqp(lay).solve(A, bl, bu)
    assert ok.all()
    rng = np.random.default_rng(2)
    for j, d in enumerate(datas):
        eng = LeanDaqpEngine(d)
        assert eng.solve() == "optimal"
        assert d.f @ x[j] == pytest.approx(d.f @ eng.x, abs=1e-7)
        for z in (eng.x, eng.x + rng.normal(0.0, 1e-3, d.n), np.full(d.n, np.nan)):
            assert eng.admits(z) == bool(points_of(z[None], d.A, d.bl, d.bu)[0])


def test_sample_type_is_unchanged():
    """One `Sample` still solves alone (the stack of one sample)."""
    smp: Sample = random_sample(11, n_arms=3, d=3)
    r = C.p3_consistent(smp)
    h = C.p3_consistent(smp, engine="highs")
    assert r.certified and h.certified
    assert r.value == pytest.approx(h.value, abs=GAP2)


@pytest.mark.parametrize("search", C.SEARCHES)
def test_a_false_daqp_point_is_never_reported(monkeypatch, search):
    """DAQP's answers are taken unchecked during the search; one that is not a point of its
    LP (here every third, Σk inflated) may mislead the search but is never reported: the
    incumbent is checked, polished or re-solved (the cells), or moved onto its working set
    and checked (the plane's envelope), and the search repeated by HiGHS.
    """
    from .test_consistent import worst_row

    smps = [random_sample(seed, n_arms=3, d=3) for seed in (12, 13)]
    clean = [C.p3_consistent(smp, engine="highs") for smp in smps]
    original = LeanDaqpEngine._solve_warm
    calls = {"n": 0}

    def lying(self, k):
        ok = original(self, k)
        calls["n"] += 1
        if ok and calls["n"] % 3 == 0:
            self.x[:3] += 1e-3  # k, the first columns of both LPs (3 arms)
        return ok

    monkeypatch.setattr(LeanDaqpEngine, "_solve_warm", lying)
    for smp, ref in zip(smps, clean, strict=True):
        r = C.p3_consistent(smp, search=search)
        assert r.certified
        assert r.value == pytest.approx(ref.value, abs=GAP2)
        assert worst_row(smp, r) <= 1e-8
    assert calls["n"] > 3


@pytest.mark.parametrize(("lo", "hi", "k_low"),
                         [(-0.3, 0.2, 0.5), (0.1, 0.4, 0.0), (-0.5, -0.2, 1.0)])
def test_cell_numbers_of_a_line_are_the_general_ones(lo, hi, k_low):
    """θ of a 1-D cell (written out) against the same numbers of a 2-D cell, coordinate 0."""
    kb = 1.7
    one = C._Cells._theta(np.array([lo]), np.array([hi]), kb, k_low)
    two = C._Cells._theta(np.array([lo, 0.0]), np.array([hi, 0.0]), kb, k_low)
    np.testing.assert_array_equal(one[:10], two[0:20:2])  # each name's first coordinate
    assert one[10:12].tolist() == [kb, k_low]
    assert one[12] == pytest.approx(kb * (1 + max(abs(lo), abs(hi))) if k_low else 0.0)
