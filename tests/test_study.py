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
        for key, v in stats.items():
            if key != "t_at_min":
                assert got[key] == pytest.approx(v, rel=1e-8, abs=1e-8), (name, key)
        # the columns agree to 1e-8, so the first sample within 1e-9 of the minimum may be
        # another of two minima that close: the whole study's value there is at its minimum
        at = np.flatnonzero(whole.t == got["t_at_min"])
        assert at.size == 1
        assert whole.columns[name][at[0]] == pytest.approx(stats["min"], rel=2e-8, abs=2e-8)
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
    ([], "metrics: an empty metric name; metrics are: K0"),
    ("K0,,K1", "an empty metric name"),
])
def test_unknown_metric_is_an_error_with_a_suggestion(paper, metrics, match):
    from allocator.errors import UnknownMetric

    with pytest.raises(UnknownMetric, match=match):
        run_study(paper, rate=5.0, metrics=metrics)


def test_cli_study_metrics_writes_only_those_columns(tmp_path, capsys):
    import csv

    from allocator.cli import main

    out = tmp_path / "s"
    assert main(["study", str(PAPER), "--rate", "5", "--metrics", "K0,lambda_opt",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "worst single failure" not in printed
    with open(out / "timeseries.csv", encoding="utf-8") as f:
        header = next(csv.reader(f))
    assert {"K0", "lambda_opt", "certified_lambda_opt"} <= set(header)
    assert not {"K1", "u_opt", "K_beta_consistent"} & set(header)
    assert not any(h.startswith("lambda_release_") for h in header)
    bad = tmp_path / "bad"
    assert main(["study", str(PAPER), "--metrics", "K0,lamda_opt", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("allocator: error: --metrics: unknown metric "
                                               "'lamda_opt' (did you mean 'lambda_opt'?)")
    assert not bad.exists()  # checked before any work


# -- the time at a minimum: one definition ------------------------------------------------

def _first_within(v, tol=1e-9):
    """The definition written out: the first non-NaN sample within tol·max(1, |low|) of the
    smallest non-NaN value; an infinite smallest value ties only with itself.
    """
    seen = [i for i, x in enumerate(v) if not np.isnan(x)]
    if not seen:
        return None
    low = min(v[i] for i in seen)
    for i in seen:
        if (v[i] == low) if np.isinf(low) else (v[i] <= low + tol * max(1.0, abs(low))):
            return i
    raise AssertionError("unreachable")


@pytest.mark.parametrize("seed", range(40))
def test_first_minimum_is_the_first_sample_within_the_tie_tolerance(seed):
    from allocator.sample import TIE_TOL, first_maximum, first_minimum

    rng = np.random.default_rng(seed)
    cycle = rng.uniform(-2.0, 2.0, rng.integers(1, 12))
    scale = 10.0 ** rng.integers(-3, 4)
    # two cycles, the second a rounding (or a little more than the tolerance) away
    step = rng.choice([0.0, np.spacing(1.0), -np.spacing(1.0), 0.5 * TIE_TOL, -0.5 * TIE_TOL,
                       -3.0 * TIE_TOL, 3.0 * TIE_TOL])
    v = np.concatenate((cycle, cycle * (1.0 + step))) * scale
    v[rng.random(v.size) < 0.15] = np.nan
    if rng.random() < 0.2:
        v[rng.integers(v.size)] = rng.choice([np.inf, -np.inf])
    assert first_minimum(v) == _first_within(v, TIE_TOL)
    assert first_maximum(v) == _first_within(-v, TIE_TOL)


def test_first_minimum_edge_cases():
    from allocator.sample import first_minimum

    assert first_minimum(np.array([np.nan, np.nan])) is None
    assert first_minimum(np.array([1.0, -np.inf, 0.5, -np.inf])) == 1
    assert first_minimum(np.array([np.inf, np.inf])) == 0
    low = 0.9898544356774215  # a minimum one unit in the last place below the first cycle's
    assert first_minimum(np.array([1.2, np.nextafter(low, 2.0), 1.1, low])) == 1
    assert first_minimum(np.array([1.2, low + 1e-6, 1.1, low])) == 3  # no tie: the lowest


def test_every_time_at_a_minimum_is_the_first_cycles(monkeypatch, tmp_path):
    """A periodic column whose second cycle is one ulp lower: the summary, the printed
    table, a sweep's row, the failure summary and the figures' worst instant all name
    the first cycle's sample (argmin alone would name the second's).
    """
    from allocator.cli import summary_table
    from allocator.methods.failure import FailureStudy, failure_summary
    from allocator.report import draw
    from allocator.study import StudyResult

    t = np.arange(8) * 0.25
    low = 0.9898544356774215
    col = np.array([1.3, np.nextafter(low, 2.0), 1.2, 1.4, 1.3, low, 1.2, 1.4])
    assert int(np.argmin(col)) == 5  # the accident the definition removes
    res = StudyResult(scenario="s", t=t, columns={"K0": col}, metrics=("K0",))
    assert res.summary()["K0"]["t_at_min"] == t[1]
    table = summary_table(res.summary())
    assert f"{t[1]:.3f}" in table.splitlines()[1] and f"{t[5]:.3f}" not in table

    # a sweep's row, from the point's study
    from allocator.sweep import run as sweep_run
    from allocator.sweep.spec import Point

    monkeypatch.setattr(sweep_run, "study_point", lambda *a: res)
    monkeypatch.setattr("allocator.scene.scenario.parse_scenario", lambda *a, **k: None)
    monkeypatch.setattr(sweep_run, "point_scenario_data", lambda *a: {})
    spec = type("Spec", (), {"metrics": ("K0",), "rate": 1.0, "base_dir": tmp_path,
                             "scenario_path": None})()
    row = sweep_run.evaluate_point(spec, Point(index=0, id="0", values=()))
    assert row["status"] == "ok", row["error"]
    assert row["K0_t_at_min"] == t[1] and row["K0_min"] == low

    # the failure summary: the same column as λ of each mode and arm
    cols = {}
    for mode in ("release", "limp"):
        for arm, shift in (("a", 0.0), ("b", -1e-12)):  # arm b a rounding below arm a
            cols[f"lambda_{mode}_{arm}"] = col + shift
            cols[f"certified_{mode}_{arm}"] = np.ones(8)
    fs = FailureStudy(t=t, arm_names=("a", "b"), columns=cols, reasons={},
                      certifications={}, wrenches={})
    for mode, worst in failure_summary(fs).items():
        assert worst["t_at_min"] == t[1], mode
        assert worst["worst_arm"] == "a", mode  # the first arm of two within the tolerance

    # the figures' default instant (K1's worst)
    monkeypatch.setattr(draw, "closed_form_series", lambda samples: {"K1": col})
    assert draw.worst_instant(None) == 1  # type: ignore[arg-type]
    nan_first = col.copy()
    nan_first[6] = np.nan  # an infeasible sample is the worst
    monkeypatch.setattr(draw, "closed_form_series", lambda samples: {"K1": nan_first})
    assert draw.worst_instant(None) == 6  # type: ignore[arg-type]
