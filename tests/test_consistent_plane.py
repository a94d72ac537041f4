"""P3′ in the plane by its exact envelope (methods/consistent/plane.py), against others.

Each against an independent computation:

- `envelope` against a fine grid of the bounds it is given, lower bounds and bounds with
  no K at all included: never below the grid's maximum, and reached where it says;
- `along` on any pieces never below the grid, and on the envelope's own pieces equal to it;
- the cut of any multipliers never below V(s) of the fixed-μ LP in (k, α) (HiGHS, built
  from the sample's own numbers), and the LP in (k, m) equal to that LP;
- the search against the branch and bound (HiGHS only) on random planar samples and
  trajectories, where some moments have no point (the phase-1 cuts), on a budget, and
  where the LPs fail (every sample left to the branch and bound);
- every reported point meets every constraint of P3′, recomputed from (k, α, β).
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.errors import AllocatorError, SolverFailed
from allocator.methods import consistent as C
from allocator.methods.consistent import cuts as CU
from allocator.methods.consistent import envelope as E
from allocator.methods.consistent import plane as P
from allocator.solvers.dispatch import solve

from .problems import random_sample, random_trajectory
from .test_consistent import _slice, fixed_mu_lp, worst_row

GAP2 = 2 * C.GAP


def _grid_bound(a, b, c, d, s, lower=True):
    """The largest K the cuts allow at each s (−inf where none): min of the upper bounds, if
    the lower bounds (and K ≥ 0, and the cuts with no K term) leave room.
    """
    num = a[:, None] + b[:, None] * s[None]
    den = c[:, None] + d[:, None] * s[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = num / den
    U = np.where(den > 0, phi, np.inf).min(axis=0)
    if not lower:
        return U
    L = np.maximum(np.where(den < 0, phi, -np.inf).max(axis=0), 0.0)
    flat = np.any((den == 0) & (num < 0), axis=0)
    return np.where((L <= U) & ~flat, U, -np.inf)


def _random_cuts(rng, F, lower, steep=2.0):
    """F cuts, each through (s0, v) with a random slope; with ``lower`` some bound K from below."""
    s0 = rng.uniform(-1.0, 1.0, F)
    v = rng.uniform(0.5, 1.5, F)
    slope = rng.normal(0.0, steep, F)
    d = rng.normal(0.0, 0.3, F)
    c = 1.0 - d * s0  # c + d s0 = 1: the cut equals v at s0
    b = slope + v * d
    a = v - b * s0
    if lower:
        flip = rng.random(F) < 0.3
        c, d = np.where(flip, -c, c), np.where(flip, -d, d)
        a, b = np.where(flip, -0.2 * a, a), np.where(flip, -0.2 * b, b)
    return a, b, c, d


@pytest.mark.parametrize("lower", [False, True])
def test_envelope_is_never_below_a_fine_grid_and_is_reached(lower):
    rng = np.random.default_rng(3 + lower)
    grid = np.linspace(-1.0, 1.0, 40001)
    reached = finite = 0
    for _ in range(60):
        F = int(rng.integers(1, 7))
        cuts = [np.append(v, cap) for v, cap in zip(_random_cuts(rng, F, lower),
                                                      (3.0, 0.0, 1.0, 0.0), strict=True)]
        ub, at, order, active, into, _ = E.envelope(*(v[None] for v in cuts),
                                                     np.array([-1.0]), np.array([1.0]))
        best = np.max(_grid_bound(*cuts, grid))  # K ≥ 0 always holds
        assert ub[0] >= best - 1e-12
        assert -1.0 <= at[0] <= 1.0 and abs(into[0]) <= 1e-6 * 2.0 + 1e-15
        if np.isfinite(ub[0]):
            # at ``at`` (or just inside the piece it names) the bounds allow ub
            there = _grid_bound(*cuts, np.array([at[0], at[0] + into[0]]))
            reached += bool(abs(np.max(there) - ub[0]) <= 1e-6 * (1 + abs(ub[0])))
            finite += 1
            assert active[0].any()
        else:
            assert best == -np.inf
    assert finite >= 30 and reached == finite


POLE = 0.3125  # [N·m] a pole inside [−1, 1], exact in binary (5/16): c + d·POLE is 0.0 there


def _exact_bound(a, b, c, d, s, band: float = E.ENV_TOL) -> np.ndarray:
    """The pointwise bound of `envelope`'s docstring in exact rational arithmetic (the cuts'
    and the points' floats as fractions; near a pole a + b s and c + d s cancel, and floats
    would misread them): the least (a + b s)/(c + d s) over the cuts with c + d s > 0, if
    it is at least every such ratio with c + d s < 0 and 0 (to ``band`` of 1 + the bound:
    bounds this close leave a point, `ENV_TOL`); a cut with c + d s = 0 (to ``band`` of
    |c| + |d s|: the module's pole) bounds nothing if a + b s ≥ 0 (to ``band`` of
    1 + |a + b s|) and leaves no K otherwise. −inf: no K. ``band = 0``: exactly.
    """
    from fractions import Fraction

    cuts = [tuple(Fraction(float(v)) for v in cut) for cut in zip(a, b, c, d, strict=True)]
    tol = Fraction(band)
    out = []
    for x in map(Fraction, np.asarray(s, float).tolist()):
        U, L, ok = None, Fraction(0), True
        for ai, bi, ci, di in cuts:
            num, den = ai + bi * x, ci + di * x
            if den > tol * (abs(ci) + abs(di * x)):
                U = num / den if U is None else min(U, num / den)
            elif den < -tol * (abs(ci) + abs(di * x)):
                L = max(L, num / den)
            elif num < -tol * (1 + abs(num)):  # no K term at the pole: 0 ≤ a + b s fails
                ok = False
        out.append(-np.inf if not ok or (U is not None and L > U + tol * (1 + abs(U)))
                   else np.inf if U is None else float(U))
    return np.array(out)


@pytest.mark.parametrize("scaled", [False, True])
@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("at_pole", [0.5, 0.0, -0.5])
def test_envelope_with_a_pole_inside_the_range(at_pole, side, scaled):
    """A cut K (c + d s) ≤ a + b s whose pole −c/d = `POLE` lies inside [−1, 1]: an upper
    bound of K on one side (c + ds > 0, ``side`` picks which), a lower bound on the other,
    and at the pole itself no K term (0 ≤ a + b·POLE = ``at_pole``: it bounds nothing there
    if ≥ 0, leaves no K if < 0; with 0 the numerator shares the pole, a removable one, and
    the cut is the constant b/d on both sides). ``scaled``: the same cut times a random
    λ > 0, its numbers rounded, so that c + d·POLE and a + b·POLE are ~1e-17, not 0 (a cut
    from an LP's multipliers is never exact): the module's pole, to `ENV_TOL`. With random
    other cuts and a cap K ≤ 3, the envelope is checked against the pointwise bound
    (`_grid_bound` on a fine grid, `_exact_bound` on points dense at the pole on both sides, down to
    1e-12 from it, and at it): never below it and (for a true pole, ``at_pole`` ≠ 0)
    reached where it says, on the whole range, on the ranges that end at the pole from
    either side, and on the range [POLE, POLE]: at the pole itself the bound of the other
    cuts, or none (−inf). Next to a removable pole the envelope is valid but not always
    reached (`test_envelope_next_to_a_removable_pole_is_its_largest_k`).
    """
    from fractions import Fraction

    rng = np.random.default_rng(int(10 * at_pole + 5 * side + 7 * scaled) + 100)
    b0 = 0.75
    base = np.array((at_pole - b0 * POLE, b0, -side * POLE, side))  # exact at POLE
    assert base[2] + base[3] * POLE == 0.0 and base[0] + base[1] * POLE == at_pole
    grid = np.linspace(-1.0, 1.0, 20001)
    near = POLE + np.concatenate((-np.geomspace(1e-12, 0.1, 120), [0.0],
                                  np.geomspace(1e-12, 0.1, 120)))
    finite = rounded = 0
    for _ in range(12):
        pole_cut = base * (rng.uniform(0.2, 5.0) if scaled else 1.0)
        a0, b, c0, d = (Fraction(float(v)) for v in pole_cut)
        den = c0 + d * Fraction(POLE)
        assert abs(den) <= Fraction(E.ENV_TOL) * (abs(c0) + abs(d) * Fraction(POLE))
        rounded += den != 0  # where scaled, c + d·POLE is mostly not 0.0 any more
        F = int(rng.integers(0, 5))
        cuts = [np.r_[v, p0, cap] for v, p0, cap in zip(_random_cuts(rng, F, True), pole_cut,
                                                         (3.0, 0.0, 1.0, 0.0), strict=True)]
        # the definition at the pole: the pole's cut drops out (≥ 0) or leaves nothing (< 0)
        others = [np.delete(v, F) for v in cuts]
        at_the_pole = _exact_bound(*cuts, [POLE])[0]
        want = _exact_bound(*others, [POLE])[0] if at_pole >= 0.0 else -np.inf
        assert at_the_pole == want
        if not scaled:  # c + d·POLE is 0 exactly: no band needed
            assert _exact_bound(*cuts, [POLE], band=0.0)[0] == want
        on_grid = _grid_bound(*cuts, grid)
        on_near = np.maximum(_exact_bound(*cuts, near),  # the module's pole band
                             _exact_bound(*cuts, near, band=0.0))  # c + d s = 0 only
        for lo, hi in ((-1.0, 1.0), (-1.0, POLE), (POLE, 1.0), (POLE, POLE)):
            ub, at, _, active, into, _ = E.envelope(*(v[None] for v in cuts), np.array([lo]),
                                                    np.array([hi]))
            best = max(np.max(on_grid[(grid >= lo) & (grid <= hi)], initial=-np.inf),
                       np.max(on_near[(near >= lo) & (near <= hi)]))
            assert not np.isnan(ub[0])
            assert ub[0] >= best - 1e-12 * (1.0 + abs(best)), (lo, hi)
            if lo == hi:  # the pole itself: the envelope is the bound there
                assert ub[0] == pytest.approx(at_the_pole, abs=1e-12) or \
                    ub[0] == at_the_pole == -np.inf
                continue
            if np.isfinite(ub[0]):
                finite += 1
                assert lo <= at[0] <= hi and active[0].any()
                if at_pole == 0.0:  # a removable pole: an upper bound only (the xfail below)
                    continue
                there = _exact_bound(*cuts, [at[0], min(max(at[0] + into[0], lo), hi)])
                assert np.max(there) == pytest.approx(ub[0], abs=1e-6 * (1 + abs(ub[0])))
            else:
                assert best == -np.inf
    assert finite >= 12  # a third of the 36 ranges wider than a point
    assert rounded >= 6 if scaled else rounded == 0



@pytest.mark.xfail(strict=True, reason="envelope drops a cut whose pole is removable on the "
                   "pieces next to it: its bound there is valid but not the largest K")
def test_envelope_next_to_a_removable_pole_is_its_largest_k():
    """K (s − POLE) ≤ 0.75 (s − POLE) is K ≤ 0.75 right of POLE, K ≥ 0.75 left of it and
    nothing at POLE; with K ≤ 1 + 2s and K ≤ 3 the largest K of [POLE, 1] is 1 + 2·POLE,
    at POLE alone (0.75 everywhere right of it). The envelope's docstring promises that
    largest K; on the piece next to the pole it reads the cut's end value there as
    "no bound" (c + ds = 0) and bounds the piece by K ≤ 1 + 2s alone: 3 at s = 1, where
    the bounds allow 0.75. Valid (above every K), but Kelley's LP then goes to s = 1.
    """
    cuts = [np.array(v) for v in ((-0.75 * POLE, 1.0, 3.0), (0.75, 2.0, 0.0),
                                  (-POLE, 1.0, 1.0), (1.0, 0.0, 0.0))]
    pts = np.r_[POLE, POLE + np.geomspace(1e-12, 1.0 - POLE, 200)]
    best = np.max(_exact_bound(*cuts, pts, band=0.0))
    assert best == 1.0 + 2.0 * POLE
    ub, at, *_ = E.envelope(*(v[None] for v in cuts), np.array([POLE]), np.array([1.0]))
    assert ub[0] >= best  # valid, today too
    assert ub[0] == pytest.approx(best, abs=1e-9)


def test_along_bounds_from_any_cuts_and_is_the_envelope_from_its_own():
    rng = np.random.default_rng(7)
    grid = np.linspace(-1.0, 1.0, 20001)
    shaped = 0
    for _ in range(40):
        F = int(rng.integers(2, 7))
        cuts = [np.append(v, cap) for v, cap in zip(_random_cuts(rng, F, False, 0.4),
                                                      (3.0, 0.0, 1.0, 0.0), strict=True)]
        row = [v[None] for v in cuts]
        lo, hi = np.array([-1.0]), np.array([1.0])
        best = np.max(_grid_bound(*cuts, grid, lower=False))
        q = int(rng.integers(1, 5))  # any cuts
        made_of = np.unique(rng.integers(0, F + 1, q))
        ub, *_ = E.along(*row, lo, hi, np.where(made_of == F, -2, made_of))
        assert ub[0] >= best - 1e-12
        env = E.envelope(*row, lo, hi)
        shape = E.shape_of(env[5][0][0], env[5][1][0], F)
        if shape is None:  # a piece with no K ≥ 0: the bound is below 0 somewhere
            assert np.min(_grid_bound(*cuts, grid, lower=False)) < 1e-9
            continue
        shaped += 1
        ub2, at2, *_ = E.along(*row, lo, hi, shape)
        assert ub2[0] == pytest.approx(env[0][0], abs=1e-12)
        assert ub2[0] >= best - 1e-12
    assert shaped >= 20


def _plane(seed: int, n_arms: int, load: float = 1.0, bias: float = 0.6):
    smp = random_sample(seed, n_arms=n_arms, d=3, load=load, bias=bias)
    st = C._stack_of(smp)
    return smp, st, C._plane_data(st, np.array([0]))


def _v_alpha(smp, s: float) -> float:
    """V(s) by the fixed-μ LP in (k, α) (HiGHS); −inf where it has no point."""
    try:
        return solve(fixed_mu_lp(smp, np.array([0.0, s, 0.0])), "highs").value
    except SolverFailed:
        return -np.inf


@pytest.mark.parametrize("seed", [0, 4, 8])
def test_cuts_of_any_multipliers_bound_v_and_the_m_form_is_the_alpha_form(seed):
    smp, st, data = _plane(seed, 3, load=3.0, bias=0.9)
    if not C._plane_rows(st, "daqp", "auto")[0]:
        pytest.skip("not a plane sample with a bounded K")
    nb = CU._Numbers(data, C._row_arms(smp))
    rng = np.random.default_rng(seed)
    lo, hi = float(data.c.min()), float(data.c.max())
    ss = np.linspace(lo, hi, 41)
    V = np.array([_v_alpha(smp, s) for s in ss])
    search = P.PlaneSearch(C._row_arms(smp), smp.n_arms)
    checked = 0
    for h, half in search.halves.items():
        on = (ss * h > 0) | (ss == 0)
        for s in ss[on]:  # the LP in (k, m) at s against the LP in (k, α)
            n_lps, x = search._lp(nb, 0, h, float(s))
            ref = _v_alpha(smp, float(s))
            if half.w[-1] == 1.0 and x is not None:
                assert x[:smp.n_arms].sum() == pytest.approx(ref, abs=1e-8)
            elif half.w[-1] == 0.0:
                assert ref == -np.inf
        F = half.s0.size
        planted = half.Y + rng.normal(0.0, 0.5, half.Y.shape)  # any multipliers
        for Y in (half.Y, planted):
            a, b, c, d = nb.cuts(np.array([0]), h, Y[None], half.s0, half.w)
            for f in range(F):
                den = c[0, f] + d[0, f] * ss[on]
                with np.errstate(divide="ignore", invalid="ignore"):
                    phi = (a[0, f] + b[0, f] * ss[on]) / den
                ok = (den > 1e-9) & np.isfinite(V[on])
                assert np.all(phi[ok] >= V[on][ok] - 1e-9)
                zero = (np.abs(den) <= 1e-12) & np.isfinite(V[on])  # no K term: a + bs ≥ 0
                assert np.all(a[0, f] + b[0, f] * ss[on][zero] >= -1e-9)
                checked += int(ok.sum())
    assert checked > 50


def test_search_equals_the_branch_and_bound_on_random_plane_samples(monkeypatch):
    """Agreement to the gap, or the search's value is the true one where the branch and
    bound's point breaks a row (its points are taken at the LP layer's tolerance). Some
    samples use a phase-1 cut (counted as the cuts added with w = 0), some are infeasible.
    """
    agree = phase1 = infeasible = 0
    add = CU._Half.add

    def counted(self, y, s0, w, *args, **kwargs):
        nonlocal phase1
        phase1 += w == 0.0
        return add(self, y, s0, w, *args, **kwargs)

    monkeypatch.setattr(CU._Half, "add", counted)
    for seed in range(30):
        for n_arms in (2, 3, 4):
            for load, bias in ((1.0, 0.6), (3.0, 0.9), (0.3, 1.2)):
                smp = random_sample(seed, n_arms=n_arms, d=3, load=load, bias=bias)
                a = C.p3_consistent(smp)
                b = C.p3_consistent(smp, engine="highs")
                assert a.status == b.status
                if a.status != "optimal":
                    assert np.isnan(a.value) and a.certified and a.n_cells == 0
                    infeasible += 1
                    continue
                assert a.certified and a.dim == 1 and a.n_cells == 0
                assert worst_row(smp, a) <= 1e-9
                if abs(a.value - b.value) <= GAP2:
                    agree += 1
                else:  # the other's point gains by breaking a row (within its tolerance)
                    assert a.value < b.value and worst_row(smp, b) > worst_row(smp, a)
    assert agree > 0 and phase1 > 0 and infeasible > 0


@pytest.mark.parametrize(("seed", "n_arms"), [(1, 3), (2, 4), (5, 2)])
def test_series_equals_the_branch_and_bound_and_certifies_most_samples_without_an_lp(seed,
                                                                                    n_arms):
    S = random_trajectory(seed, n_arms=n_arms, d=3, S=80)
    a = C.p3_consistent_series(S)
    b = C.p3_consistent_series(S, engine="highs")
    assert a.status == b.status
    ok = np.isfinite(a.value)
    np.testing.assert_allclose(a.value[ok], b.value[ok], atol=GAP2)
    assert np.all(a.n_cells[ok] == 0)


def test_paper_trajectory_by_kept_cuts(paper_samples):
    """Along the paper's trajectory the kept cuts certify almost every sample without an LP,
    and the values are the branch and bound's.
    """
    sub = _slice(paper_samples, slice(None, None, 5))
    a = C.p3_consistent_series(sub)
    b = C.p3_consistent_series(sub, search="cells")
    assert np.all(a.certified)
    np.testing.assert_allclose(a.value, b.value, atol=GAP2)
    assert np.mean(a.n_lps == 0) > 0.8
    assert np.all(a.mu[:, [0, 2]] == 0.0)
    np.testing.assert_allclose(a.alpha.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(a.beta.sum(axis=1), 1.0, atol=1e-12)


def test_failed_lps_leave_every_sample_to_the_branch_and_bound(monkeypatch):
    S = random_trajectory(4, n_arms=3, d=3, S=12)
    ref = C.p3_consistent_series(S, search="cells")

    def fail(self, *args):
        raise SolverFailed("daqp", "planted", why="test")

    monkeypatch.setattr(P.PlaneSearch, "_lp", fail)
    got = C.p3_consistent_series(S)
    np.testing.assert_allclose(np.nan_to_num(got.value, nan=-1.0),
                               np.nan_to_num(ref.value, nan=-1.0), atol=GAP2)
    assert got.status == ref.status
    ok = np.isfinite(got.value)
    assert np.all(got.n_cells[ok] > 0)  # the cells did it


def test_unknown_search_is_refused():
    smp = random_sample(0, n_arms=3, d=3)
    with pytest.raises(AllocatorError, match="search"):
        C.p3_consistent(smp, search="grid")
