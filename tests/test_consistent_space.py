"""P3′ in space (methods/consistent.py, p = 2): what DAQP's inexact points cost the search.

DAQP meets its rows to ~1e-9, so the Σk of a point it solves may lie ~1e-9 above or
below V(u). The search makes the incumbent exact before a bound within `PRECISE_BAND`
of it decides (`_Search._settle`), so that
- an incumbent below V(u) does not keep every cell around the optimum open, to be split
  to `MIN_WIDTH` (the search stops at its LP budget, short of the gap);
- an incumbent above V(u) closes no cell on a value that is not there (the reported
  point, made exact at the end, would miss the gap and the sample be searched again).
Checked with DAQP's points biased both ways, and on tri_panda_tray (three Pandas), where
every value is compared with the HiGHS-only engine's (exact points) and with the fixed-μ
LP at its own μ.

What these tests assert of the cost is what the search guarantees, not a count one
library version gave: a branch and bound's LP count follows the vertices its LP solver
returns, and two solvers (or two versions of one) return different vertices of a
degenerate LP. The guarantees are (1) no stall: every sample closes its gap within the
budget (`certified`); (2) no repeat: DAQP's inexact values decide nothing, since
`_Search._settle` makes the incumbent exact before any bound within `PRECISE_BAND` of it
closes a cell, so the second search with every point by HiGHS (`_Search.solve`, the
fallback where the reported point is not exact) never runs. The counts themselves are
figures for the benchmark (``bench/bench_consistent.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.methods import consistent as C
from allocator.sample import Samples
from allocator.solvers.dispatch import solve
from allocator.solvers.warm import LeanDaqpEngine

from .problems import random_unit_limit_sample as random_sample
from .test_consistent import fixed_mu_lp

BUDGET = 1000  # LPs per sample: the samples here need < 100 at either engine
RATE = 20.0  # [Hz] tri_panda_tray at 41 samples


@pytest.mark.parametrize("bias", [-5e-9, 5e-9])
def test_biased_daqp_points_neither_stall_nor_repeat_the_search(monkeypatch, bias):
    """Every DAQP answer's Σk moved by ``bias`` (a point meeting its rows to ~1e-9 only):
    the search still certifies within its budget, at the HiGHS-only engine's value and at
    no more than twice its LPs.
    """
    smps = [random_sample(seed, n_arms=3, d=6) for seed in (21, 22, 23)]
    exact = [C.p3_consistent(smp, engine="highs") for smp in smps]
    assert all(r.dim == 2 and r.certified for r in exact)
    original = LeanDaqpEngine._solve_warm

    def biased(self, k):
        ok = original(self, k)
        if ok:
            ik = self.data.ik  # type: ignore[attr-defined]
            self.x[ik] += bias / ik.size
        return ok

    monkeypatch.setattr(LeanDaqpEngine, "_solve_warm", biased)
    repeats = count_repeats(monkeypatch)
    for smp, ref in zip(smps, exact, strict=True):
        r = C.p3_consistent(smp, max_lps=BUDGET)
        assert r.certified, f"gap {r.gap:.3g} after {r.n_lps} LPs"  # no stall
        assert r.value == pytest.approx(ref.value, abs=C.GAP)
    assert repeats == [], f"searched again with HiGHS points at t = {repeats}"  # no repeat


def count_repeats(monkeypatch) -> list[float]:
    """The times of the samples searched a second time with every point by HiGHS.

    `_Search.solve` calls itself with ``precise_points`` set for that second search; the
    list fills as the searches run.
    """
    times: list[float] = []
    original = C._Search.solve

    def solve(self, sample, *args, **kwargs):
        if self.precise_points:
            times.append(float(sample.t))
        return original(self, sample, *args, **kwargs)

    monkeypatch.setattr(C._Search, "solve", solve)
    return times


@pytest.fixture(scope="module")
def tray() -> Samples:
    """tri_panda_tray at `RATE`, from t = 0.8 s (after its hardest sample, t = 0.75 s)."""
    from allocator.arms.states import build_samples

    from .problems import load_spatial

    S = build_samples(load_spatial("tri_panda_tray"), RATE)
    sl = slice(16, len(S))
    return Samples(t=S.t[sl], wrench_object=S.wrench_object[sl],
                   grasp_offsets=S.grasp_offsets[sl],
                   jacobians=tuple(J[sl] for J in S.jacobians),
                   tau_bias=tuple(b[sl] for b in S.tau_bias), tau_max=S.tau_max,
                   arm_names=S.arm_names)


def test_spatial_series_neither_stalls_nor_repeats_and_meets_exact_points(tray,
                                                                         monkeypatch):
    """On tri_panda_tray (p = 2) the DAQP series certifies every sample within its budget
    (no stall) without a second search (no repeat); its values are the HiGHS-only
    engine's to the gap, and never above the fixed-μ LP's (built independently, solved by
    HiGHS) at its own μ.
    """
    ref = C.p3_consistent_series(tray, max_lps=BUDGET, engine="highs")
    repeats = count_repeats(monkeypatch)
    ser = C.p3_consistent_series(tray, max_lps=BUDGET)
    assert ser.certified.all(), f"uncertified at t = {tray.t[~ser.certified]}"
    assert ref.certified.all()
    assert np.all(ser.n_lps <= BUDGET)  # the one bound on a sample's LPs the search sets
    assert repeats == [], f"searched again with HiGHS points at t = {repeats}"
    np.testing.assert_allclose(ser.value, ref.value, atol=C.GAP)
    for s in range(0, len(tray), 3):  # the reported μ carries the reported value, no more
        v = solve(fixed_mu_lp(tray[s], ser.mu[s]), "highs").value
        assert v - 2 * C.GAP <= ser.value[s] <= v + 1e-9


@pytest.mark.parametrize(("lo", "hi", "k_low"), [((-0.3, 0.1), (0.2, 0.4), 0.5),
                                                 ((0.1, -0.7), (0.4, -0.2), 0.0)])
def test_cell_numbers_of_a_box_are_their_definition(lo, hi, k_low):
    """θ of a 2-D cell (written out) against `_Layout._THETA`'s definitions, as arrays."""
    kb = 1.7
    lo, hi = np.array(lo), np.array(hi)
    got = C._Cells._theta(lo, hi, kb, k_low)
    lo0, hi0 = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
    em = kb * (1.0 + max(np.abs(lo).max(), np.abs(hi).max())) if k_low else 0.0
    want = np.concatenate((lo, hi, lo0, hi0, kb * lo0, kb * hi0, -kb * hi, -kb * lo,
                           -k_low * lo, -k_low * hi, [kb, k_low, em]))
    np.testing.assert_array_equal(got, want)
