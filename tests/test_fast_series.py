"""Every method on the fast engine (fast.series) equals the reference path (methods.registry).

The reference builds one `Program` per method per sample and solves it with HiGHS;
the fast engine refills LP data in place and warm-starts DAQP or HiGHS from sample to
sample. Compared: each method's value and every certificate field, on the paper
scenario, on both spatial scenarios, on random teams, and around samples where the
LPs are infeasible or unbounded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from allocator.arms.states import build_samples
from allocator.errors import AllocatorError, SolverFailed
from allocator.fast.series import fast_series
from allocator.methods.registry import (
    CLOSED_FORMS,
    LP_METHODS,
    METHODS,
    evaluate,
    series,
)
from allocator.programs.certify import certify_wrenches
from allocator.sample import Samples
from allocator.scene.scenario import load_scenario
from allocator.study import method_columns, status_columns, study_plan

from .problems import random_trajectory as random_samples

ROOT = Path(__file__).resolve().parents[1]
RATE = 10.0  # [Hz], a coarse rate
TOL = 1e-7  # fast against reference: values, utilisations, residuals (relative to max(1, |ref|))
BACKENDS = ("auto", "highs")  # auto is DAQP on these teams
FAST = [METHODS[m] for m in CLOSED_FORMS + LP_METHODS]  # every method with a fast readout


def evaluate_series(samples, backend="auto", **kw):
    """The fast engine's certifications of `FAST`."""
    return fast_series(samples, FAST, backend, **kw).certifications


def subset(s: Samples, idx: np.ndarray) -> Samples:
    """The samples ``idx`` of ``s``."""
    return Samples(s.t[idx], s.wrench_object[idx], s.grasp_offsets[idx],
                   tuple(J[idx] for J in s.jacobians), tuple(b[idx] for b in s.tau_bias),
                   s.tau_max, s.arm_names)


def assert_same(got, want, where: str, keep: np.ndarray | None = None) -> None:
    """Two `Certification`s agree: value, claim, certificate, worst utilisation, residual.

    Per-arm utilisations are not compared: only the worst one is fixed by the
    optimum (u*'s other arms, for one, may take any value below it).
    """
    keep = np.ones(len(want), bool) if keep is None else keep
    for name in ("value", "worst_utilisation", "residual"):
        g, w = getattr(got, name)[keep], getattr(want, name)[keep]
        np.testing.assert_array_equal(np.isfinite(g), np.isfinite(w), err_msg=f"{where} {name}")
        ok = np.isfinite(w)
        err = np.abs(g[ok] - w[ok]) / np.maximum(1.0, np.abs(w[ok]))
        assert err.size == 0 or err.max() <= TOL, (where, name, float(err.max()))
    np.testing.assert_array_equal(got.claimed[keep], want.claimed[keep], err_msg=where)
    np.testing.assert_array_equal(got.certified[keep], want.certified[keep], err_msg=where)


def reference_by_sample(s: Samples, method: str, skip: tuple[int, ...] = ()):
    """The reference per sample, a failed LP read as NaN (infeasible) or +inf (unbounded).

    The samples ``skip`` are left NaN (not computed).
    """
    S, N, d = len(s), s.n_arms, s.d
    values, claims, h = np.full(S, np.nan), np.zeros(S, bool), np.full((S, N, d), np.nan)
    for k in range(S):
        if k in skip:
            continue
        try:
            r = evaluate(s[k], method)
        except SolverFailed as e:
            values[k] = np.inf if e.status.lower() == "unbounded" else np.nan
            continue
        values[k], claims[k], h[k] = r.value, r.claimed, r.wrenches
    return certify_wrenches(s, h, values, method, claimed=claims)


@pytest.fixture(scope="module")
def paper_coarse(paper_scenario):
    return build_samples(paper_scenario, RATE)


@pytest.fixture(scope="module")
def paper_reference(paper_coarse):
    return series(paper_coarse, methods=CLOSED_FORMS + LP_METHODS)


@pytest.mark.parametrize("backend", BACKENDS)
def test_paper_every_method_equals_reference(paper_coarse, paper_reference, backend):
    res = fast_series(paper_coarse, FAST, backend=backend)
    assert set(res.certifications) == set(paper_reference)
    for m, want in paper_reference.items():
        assert_same(res.certifications[m], want, m)
    assert all(len(f) == 0 for f in res.failures.values())
    # the sign LPs of P3 in the plane: both were solved, and the better one was taken
    assert {"P3_pos", "P3_neg"} <= set(res.backends)


@pytest.fixture(scope="module", params=["dual_panda_box", "tri_panda_tray"])
def spatial_samples(request):
    return build_samples(load_scenario(ROOT / "problems" / f"{request.param}.toml"), RATE)


@pytest.mark.slow  # building the Panda samples takes 3–8 s here (the LPs take < 0.1 s)
def test_spatial_every_method_equals_reference(spatial_samples):
    want = series(spatial_samples, methods=CLOSED_FORMS + LP_METHODS)
    for backend in BACKENDS:
        got = evaluate_series(spatial_samples, backend=backend)
        for m in want:
            assert_same(got[m], want[m], f"{backend} {m}")


@pytest.mark.parametrize("seed,n_arms,d", [(11, 2, 3), (12, 4, 3), (13, 3, 6), (14, 1, 6)])
def test_random_teams_equal_reference(seed, n_arms, d):
    """Random J, τ', r, h_o^d: some samples infeasible for some programs."""
    s = random_samples(seed, n_arms, d, 12)
    got = evaluate_series(s)
    for m in LP_METHODS:
        assert_same(got[m], reference_by_sample(s, m), m)


def test_infeasible_and_unbounded_samples_among_feasible_ones(paper_coarse):
    """A joint that carries no wrench and is over its limit alone makes every program but
    P5 infeasible (NaN); a zero task wrench makes the capabilities and λ* unbounded (+inf).
    Neither aborts the trajectory, and the other samples equal the reference (which
    cannot compute the zero-wrench sample: its β = k/K0 is inf/inf there).
    """
    idx = np.arange(20, 32)
    s = subset(paper_coarse, idx)
    bad, idle = 3, 7
    s.jacobians[1][bad, :, 0] = 0.0
    s.tau_bias[1][bad, 0] = 2.0 * s.tau_max[1][0]
    s.wrench_object[idle] = 0.0
    res = fast_series(s, FAST)
    keep = np.arange(len(s)) != idle
    for m in LP_METHODS:
        got, want = res.certifications[m], reference_by_sample(s, m, skip=(idle,))
        if m == "u_opt":  # P5 is always feasible: the idle joint alone needs u ≥ 2
            assert got.value[bad] >= 2.0 - 1e-9 and not got.claimed[bad]
        else:
            assert np.isnan(got.value[bad]), m
        assert not got.certified[bad]
        assert_same(got, want, m, keep)
    for m in ("K_alpha", "K_alpha_free", "K_alpha_beta", "lambda_opt"):
        assert res.certifications[m].value[idle] == np.inf, m
    assert np.isfinite(res.certifications["u_opt"].value[idle])
    status = status_columns({m: res.certifications[m].value for m in LP_METHODS})
    assert status["status_lambda_opt"][bad] == "infeasible"
    assert status["status_lambda_opt"][idle] == "unbounded"
    assert sum(res.fallbacks.values()) > 0
    assert all(len(f) == 0 for f in res.failures.values())


def test_study_columns_are_the_same_on_both_engines(paper_coarse):
    """Every method's study columns, in the same order, P3′ by its own series on both."""
    s = subset(paper_coarse, np.array([0, 45, 90]))
    plan = study_plan()
    want = method_columns(s, plan, "reference")
    got = method_columns(s, plan, "fast")
    got.pop("failure", None), want.pop("failure", None)
    assert list(got) == list(want)
    for name, w in want.items():
        np.testing.assert_allclose(got[name], w, rtol=TOL, atol=TOL, err_msg=name)
    assert METHODS["K_beta_consistent"].fast is None and "K_beta_consistent" in got


def test_methods_and_engines_are_checked(paper_coarse):
    s = subset(paper_coarse, np.arange(3))
    with pytest.raises(AllocatorError, match="unknown method 'K9'"):
        series(s, methods=("K9",), engine="fast")
    with pytest.raises(AllocatorError, match="engines are fast, reference"):
        series(s, methods=("K0",), engine="turbo")
    only = series(s, methods=("lambda_opt",), engine="fast")
    assert set(only) == {"lambda_opt"}
    res = fast_series(s, [METHODS["lambda_opt"]])
    assert set(res.backends) == {"P4"}  # P5 only where an arm cannot move itself


def test_chunks_and_warm_starts_do_not_change_the_numbers(paper_coarse):
    """Chunked fills and a warm start from another sample give the same numbers."""
    one = evaluate_series(paper_coarse, chunk=len(paper_coarse))
    few = evaluate_series(paper_coarse, chunk=7)
    rev = evaluate_series(subset(paper_coarse, np.arange(len(paper_coarse))[::-1]))
    for m in LP_METHODS:
        np.testing.assert_allclose(few[m].value, one[m].value, rtol=1e-9, atol=0)
        np.testing.assert_allclose(rev[m].value[::-1], one[m].value, rtol=1e-8, atol=0)
