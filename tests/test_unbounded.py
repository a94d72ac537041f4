"""Where nothing limits the load (h_o^d = 0): every method +inf on both engines, certified alike.

With zero gravity and a trajectory that stands still, the object needs no wrench: P0's
k_i, P1, P2, P3, P3′ and λ* are unbounded. The reference engine (one program per sample)
and the fast engine (warm LPs) must report the same values and the same certificates,
and `allocator solve` the same table as the study. β of the ``prop`` rule is the limit
of k_i / Σk where some k_i are +inf: it still sums to 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from allocator.arms.states import build_samples
from allocator.methods.registry import METHODS, certify_method, evaluate, series
from allocator.programs.closed_form import rule_coefficients
from allocator.scene.keys import edit_scenario

from .problems import PAPER

STILL = ["gravity=[0, 0, 0]", "trajectory.angular_rate=0"]


@pytest.fixture(scope="module")
def still_samples():
    return build_samples(edit_scenario(PAPER, STILL + ["trajectory.duration=2.0"]), 2.0)


def test_prop_beta_with_unlimited_arms_sums_to_one():
    k0 = np.array([[np.inf, np.inf, 1.0, 2.0],  # two unlimited arms share equally
                   [np.inf, 3.0, 1.0, 2.0],  # one takes the whole task
                   [np.nan, 1.0, 3.0, 0.0],  # NaN read as 0
                   [0.0, 0.0, 0.0, 0.0],  # uniform where Σk = 0
                   [1.0, 1.0, 2.0, 4.0]])
    alpha, beta = rule_coefficients("prop", k0)
    np.testing.assert_allclose(beta, [[0.5, 0.5, 0, 0], [1, 0, 0, 0], [0, 0.25, 0.75, 0],
                                      [0.25] * 4, [0.125, 0.125, 0.25, 0.5]])
    np.testing.assert_array_equal(alpha, beta)
    assert np.all(np.isfinite(beta))


def test_both_engines_agree_where_nothing_limits_the_load(still_samples):
    ref = series(still_samples, engine="reference")
    fast = series(still_samples, engine="fast")
    for m in METHODS:
        np.testing.assert_array_equal(ref[m].value, fast[m].value, err_msg=m)
        np.testing.assert_array_equal(ref[m].certified, fast[m].certified, err_msg=m)
    for m in ("K0", "K1", "K_alpha", "K_alpha_free", "K_alpha_beta", "lambda_opt"):
        assert np.all(np.isposinf(ref[m].value)), m
    # the allocation at the nominal load (zero wrench) is within the limits
    for m in ("K0", "K1", "K_alpha", "K_beta_consistent", "lambda_opt"):
        assert ref[m].certified.all(), m


def test_solve_at_an_instant_matches_the_series(still_samples):
    ref = series(still_samples, methods=["K0", "K_alpha", "lambda_opt", "u_opt"],
                 engine="reference")
    sample = still_samples[1]
    for m, cert in ref.items():
        r = evaluate(sample, m)
        c = certify_method(sample, m, r)[0]
        assert r.value == cert.value[1], m
        assert c.certified == cert.certified[1], m


def test_compare_reports_unbounded_on_every_solver(still_samples):
    from allocator.methods.compare import compare

    result = compare(still_samples)
    S = len(still_samples)
    for m, mc in result.items():
        s = mc.summary(S)
        assert s["outcome_mismatches"] == 0, m
        if m in ("u_opt", "P5_qp"):  # the minimum utilisation is 0: no wrench to carry
            assert all(v["unbounded"] == 0 and abs(v["min"]) < 1e-9
                       for v in s["solvers"].values()), m
        else:
            assert all(v["unbounded"] == S and v["min"] is None
                       for v in s["solvers"].values()), (m, s)


def test_compare_counts_an_outcome_mismatch():
    from allocator.methods.compare import MethodComparison

    mc = MethodComparison("K0", "LP", values={"a": np.array([1.0, np.inf, np.nan, 2.0]),
                                              "b": np.array([1.0 + 1e-3, np.inf, 3.0, 2.0])},
                          seconds={"a": 1.0, "b": 1.0})
    assert mc.outcome_mismatches() == 1  # NaN against 3.0
    mc.values["c"] = np.array([1.0, np.inf, np.nan, -np.inf])  # −inf against 2.0
    assert mc.outcome_mismatches() == 2
    del mc.values["c"]
    assert mc.disagreement() == pytest.approx(1e-3 / (1 + 1e-3))  # over the finite samples
    s = mc.summary(4)
    assert s["solvers"]["a"] == {"min": 1.0, "mean": 1.5, "infeasible": 1, "unbounded": 1,
                                 "ms_per_sample": 250.0}


def test_cli_compare_where_nothing_limits_the_load(tmp_path, capsys):
    import json

    from allocator.cli import main

    args = ["compare", str(PAPER), "--rate", "5", "--out", str(tmp_path / "out")]
    for s in STILL + ["trajectory.duration=0.4"]:
        args += ["--set", s]
    assert main(args) == 0
    data = json.loads((tmp_path / "out" / "compare.json").read_text())
    assert data["methods"]["lambda_opt"]["unbounded"] == data["n_samples"]
    assert "lambda_opt" in capsys.readouterr().out


def test_design_refuses_a_task_that_needs_no_wrench():
    from allocator.design.goals import GOALS, design
    from allocator.errors import AllocatorError

    still = edit_scenario(PAPER, STILL)
    for goal in GOALS:
        with pytest.raises(AllocatorError, match="nothing to design"):
            design(still, goal)


def test_a_circle_at_rest_is_sampled_over_its_duration():
    from allocator.design.samples import cycle_scenario
    from allocator.scene.trajectory import object_motion

    at_rest = edit_scenario(PAPER, ["trajectory.angular_rate=0", "trajectory.duration=2.0"])
    tr = cycle_scenario(at_rest, 5).trajectory
    m = object_motion(tr)
    assert len(m.position) == 5
    np.testing.assert_allclose(m.position, m.position[:1].repeat(5, axis=0))
    np.testing.assert_allclose(m.accel, 0.0, atol=1e-12)


def test_polytope_command_where_nothing_limits_the_load(tmp_path, capsys):
    import warnings

    from allocator.cli import main

    args = ["polytope", str(PAPER), "--t", "0.2", "--out", str(tmp_path / "p.png")]
    for s in STILL + ["trajectory.duration=0.4"]:
        args += ["--set", s]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no NaN drawn from inf · 0
        assert main(args) == 0
    out = capsys.readouterr()
    assert "nothing limits the load, λ* = inf" in out.out and "warning" not in out.err
    assert (tmp_path / "p.png").stat().st_size > 0


def test_compare_asks_the_backends_what_the_methods_ask_where_an_arm_cannot_move_itself():
    """Arm 2 at 0.2 N·m cannot hold itself: the per-arm methods are infeasible there
    (`Method.evaluate`), though their raw LPs may have optima; every backend column says
    the same as the fast engine, and λ*, u* are solved as usual.
    """
    from allocator.methods.compare import compare
    from allocator.methods.registry import METHODS

    weak = build_samples(edit_scenario(PAPER, ["arms.arm2.torque_limit=0.2",
                                               "trajectory.duration=1.0"]), 2.0)
    result = compare(weak, nlp=False)
    for m, mc in result.items():
        assert mc.outcome_mismatches() == 0, m
        if m in METHODS and METHODS[m].per_arm:
            assert all(np.isnan(v).all() for v in mc.values.values()), m
    assert np.isfinite(result["lambda_opt"].values["highs"]).all()
    assert np.isfinite(result["u_opt"].values["highs"]).all()
