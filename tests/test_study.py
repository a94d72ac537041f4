"""The study: engines agree, a streamed study equals the one-chunk study, summary counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import allocator.study as study
from allocator import build_samples, load_scenario, run_study

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper_omx4.toml"


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER)


def _assert_same_columns(a, b, tol):
    assert list(a.columns) == list(b.columns)
    for name, x in a.columns.items():
        y = b.columns[name]
        if x.dtype.kind == "f":
            np.testing.assert_allclose(x, y, rtol=tol, atol=tol, err_msg=name)
        else:
            assert list(x) == list(y), name


def test_streamed_study_equals_the_one_chunk_study(paper, monkeypatch):
    whole = run_study(paper, samples=build_samples(paper, rate=20.0))
    monkeypatch.setattr(study, "STREAM_CHUNK", 37)  # 201 samples → 6 chunks, uneven
    streamed = run_study(paper, rate=20.0)
    assert streamed.samples is None  # a streamed study keeps no samples
    np.testing.assert_array_equal(streamed.t, whole.t)
    # P3′ is global to a gap of 1e-9 whatever its warm start at a chunk border
    _assert_same_columns(streamed, whole, 1e-8)
    for name, stats in whole.summary().items():
        got = streamed.summary()[name]
        assert got.keys() == stats.keys()
        for key, v in stats.items():  # t_at_min may pick another of two equal minima
            if key != "t_at_min":
                assert got[key] == pytest.approx(v, rel=1e-8, abs=1e-8), (name, key)
    for mode, worst in whole.failure.items():
        got = streamed.failure[mode]
        assert (got["worst_arm"], got["survives"]) == (worst["worst_arm"], worst["survives"])
        assert got["min_lambda"] == pytest.approx(worst["min_lambda"], rel=1e-8)


def test_fast_and_reference_engines_give_the_same_study(paper):
    samples = build_samples(paper, rate=10.0)
    fast = run_study(paper, samples=samples, engine="fast")
    ref = run_study(paper, samples=samples, engine="reference")
    _assert_same_columns(fast, ref, 1e-7)


def test_unknown_engine_is_an_error(paper):
    from allocator.errors import AllocatorError

    with pytest.raises(AllocatorError, match="engines are fast, reference"):
        run_study(paper, rate=5.0, engine="turbo")


@pytest.fixture(scope="module")
def coarse(paper):
    samples = build_samples(paper, rate=5.0)
    return samples, run_study(paper, samples=samples)


def test_asked_metrics_give_the_full_study_columns_and_nothing_else(paper, coarse):
    samples, full = coarse
    part = run_study(paper, samples=samples, metrics=["K0", "lambda_opt"])
    arms = samples.arm_names
    want = {"K0", "lambda_opt", *(f"k0_{a}" for a in arms),
            *(f"{c}_{m}" for m in ("K0", "lambda_opt") for c in ("certified", "util", "residual"))}
    assert {c for c in part.columns if not c.startswith("status_")} == want
    assert part.metrics == ("K0", "lambda_opt")
    assert part.failure is None
    for name in want:
        np.testing.assert_array_equal(part.columns[name], full.columns[name], err_msg=name)


def test_a_method_brings_what_it_needs_and_failure_only_when_asked(paper, coarse):
    samples, full = coarse
    part = run_study(paper, samples=samples, metrics="K1_uniform,K_alpha,failure")
    assert set(part.metrics) == {"K0", "K1", "K_alpha"} | {m for m in full.metrics
                                                          if m.startswith("K1_")}
    assert "lambda_opt" not in part.columns and "K_beta_consistent" not in part.columns
    lam = [c for c in full.columns if c.startswith("lambda_release_")]
    assert lam and all(c in part.columns for c in lam)
    for name in part.columns:
        np.testing.assert_array_equal(part.columns[name], full.columns[name], err_msg=name)
    assert part.failure == full.failure


@pytest.mark.parametrize("metrics, match", [
    (["lambda"], "metrics: unknown metric 'lambda' \\(did you mean 'lambda_opt'\\?\\)"),
    (["K0", "bogus"], "unknown metric 'bogus'; metrics are: K0, K1"),
    ([], "unknown metric ''"),
])
def test_unknown_metric_is_an_error_with_a_suggestion(paper, metrics, match):
    from allocator.errors import UnknownMetric

    with pytest.raises(UnknownMetric, match=match):
        run_study(paper, rate=5.0, metrics=metrics)
