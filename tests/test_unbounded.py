"""Where nothing limits the load (h_o^d = 0): every method +inf on both engines, certified alike.

With zero gravity and a trajectory that stands still, the object needs no wrench: P0's
k_i, P1, P2, P3, P3′ and λ* are unbounded. The reference engine (one program per sample)
and the fast engine (warm LPs) must report the same values and the same certificates,
and `allocator solve` the same table as the study. β of the ``prop`` rule is the limit
of k_i / Σk where some k_i are +inf: it still sums to 1.
"""

from __future__ import annotations

from importlib.metadata import version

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


# --- HiGHS' "infeasible or unbounded" (kUnboundedOrInfeasible) ------------------------------
#
# With its default options HiGHS (≥ 1.16) decides the two itself; with
# ``allow_unbounded_or_infeasible`` it may stop at "infeasible or unbounded", from presolve
# and from the dual simplex without presolve alike. The LP layer (`solvers.warm`) must not
# depend on which: where its arbiter (a cold HiGHS without presolve) answers so, the same
# rows with a zero cost decide (feasible: unbounded, ±inf; else infeasible, NaN).


def _either_lps(maximise: bool):
    """Two LPs with x ≥ 0, f = (−1, 0) (min −x0, or max x0), one row each:
    (0) x0 − x1 ≤ 1: the rows hold at x = 0 and along x = t (1, 1), on which −x0 → −inf;
    (1) x1 ≤ −1: no x ≥ 0 meets it (and the cost still falls along x0).
    """
    from allocator.solvers.warm import LPArrays

    d = LPArrays(2, 1, size=2, maximise=maximise)
    d.f[:] = [-1.0, 0.0]
    d.A[0, 0] = [1.0, -1.0]
    d.A[1, 0] = [0.0, 1.0]
    d.bl[:, :2] = 0.0
    d.bu[0, 2], d.bu[1, 2] = 1.0, -1.0
    return d


def _bare_highs_status(d, k: int, **options):
    """HiGHS' own model status on instance k of ``d`` (built here, not by the layer)."""
    import highspy

    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    for key, val in options.items():
        h.setOptionValue(key, val)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = d.n, d.m
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = d.f, d.bl[k, :d.n], d.bu[k, :d.n]
    lp.row_lower_, lp.row_upper_ = d.bl[k, d.n:], d.bu[k, d.n:]
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = d.n, d.m
    rows, cols = np.nonzero(d.A[k])
    lp.a_matrix_.start_ = np.searchsorted(rows, np.arange(d.m + 1))
    lp.a_matrix_.index_, lp.a_matrix_.value_ = cols, d.A[k][rows, cols]
    h.passModel(lp)
    h.run()
    return h.getModelStatus()


def _highs_may_answer_either(monkeypatch) -> list[tuple[bool, object]]:
    """Every HiGHS the LP layer makes from here on may answer "infeasible or unbounded";
    returns the list the arbiter's statuses go to, as (cost nonzero, status) pairs.
    """
    import allocator.solvers.engine as W  # where every HiGHS of the layer is made

    new, run = W._new_highs, W._ColdHighs._run
    seen: list[tuple[bool, object]] = []

    def spied(self, A, f, k):
        status = run(self, A, f, k)
        seen.append((bool(np.any(f)), status))
        return status

    monkeypatch.setattr(W, "_new_highs",
                        lambda options: new({**options, "allow_unbounded_or_infeasible": True}))
    monkeypatch.setattr(W._ColdHighs, "_run", spied)
    return seen


@pytest.mark.parametrize("maximise", [True, False])
def test_infeasible_or_unbounded_with_feasible_rows_is_unbounded(monkeypatch, maximise):
    """HiGHS answers "infeasible or unbounded" on both LPs of `_either_lps`, with presolve
    on (the warm HiGHS here) and off (the arbiter), checked on a HiGHS built here. The layer
    reports LP 0, whose rows hold, unbounded (+inf for a maximisation, −inf for a
    minimisation), and LP 1, whose rows cannot hold, infeasible (NaN): on the warm HiGHS
    with presolve, on DAQP, and in `solve_rows`.
    """
    import highspy

    from allocator.solvers.warm import (
        INFEASIBLE,
        UNBOUNDED,
        DaqpEngine,
        HighsEngine,
        solve_rows,
    )

    either = highspy.HighsModelStatus.kUnboundedOrInfeasible
    d = _either_lps(maximise)
    answers = {_bare_highs_status(d, k, presolve=presolve, allow_unbounded_or_infeasible=True)
               for k in (0, 1) for presolve in ("on", "off")}
    if answers != {either}:  # a precondition on HiGHS' path, not a property of the layer
        pytest.skip(f"HiGHS {version('highspy')} decides these LPs itself ({answers}): "
                    "the layer's answer to 'infeasible or unbounded' is not reached")
    x0 = np.zeros(2)  # LP 0's rows hold at 0 and along the ray (1, 1), where −x0 falls
    assert np.all(d.A[0] @ x0 <= d.bu[0, 2:]) and np.all(d.A[0] @ [1.0, 1.0] <= 0.0)
    assert d.f @ [1.0, 1.0] < 0.0
    assert d.bu[1, 2] < 0.0 and np.all(d.A[1, 0] >= 0.0)  # LP 1: A x ≥ 0 > bu for x ≥ 0
    inf = np.inf if maximise else -np.inf
    seen = _highs_may_answer_either(monkeypatch)
    for eng in (HighsEngine(d, presolve="on"), DaqpEngine(d)):
        seen.clear()
        assert eng.solve(0) == "unbounded" and eng.value == inf and np.isnan(eng.x).all()
        assert eng.status == "unbounded (rows feasible with a zero cost)"
        assert seen == [(True, either), (False, highspy.HighsModelStatus.kOptimal)]
        if isinstance(eng, HighsEngine):  # the warm HiGHS, with presolve, said so first
            assert eng._h.getModelStatus() == either
        seen.clear()
        assert eng.solve(1) == "infeasible" and np.isnan(eng.value) and np.isnan(eng.x).all()
        assert seen == [(True, either), (False, highspy.HighsModelStatus.kInfeasible)]
        x, value, code = solve_rows(eng)
        np.testing.assert_array_equal(code, [UNBOUNDED, INFEASIBLE])
        assert value[0] == inf and np.isnan(value[1]) and np.isnan(x).all()


def test_methods_stay_inf_where_highs_may_answer_infeasible_or_unbounded(still_samples,
                                                                         monkeypatch):
    """Where nothing limits the load the fast engine's LPs are unbounded, and the arbiter,
    allowed to, answers some of them "infeasible or unbounded": every method's value (and
    certificate) is still the one HiGHS' own decision gives, +inf where unbounded.
    """
    import highspy

    ref = series(still_samples, engine="fast")
    seen = _highs_may_answer_either(monkeypatch)
    got = series(still_samples, engine="fast")
    if (True, highspy.HighsModelStatus.kUnboundedOrInfeasible) not in seen:  # HiGHS' path
        pytest.skip(f"HiGHS {version('highspy')} never answers 'infeasible or unbounded' "
                    "here: the layer's answer to it is not reached")
    for m in METHODS:
        np.testing.assert_array_equal(got[m].value, ref[m].value, err_msg=m)
        np.testing.assert_array_equal(got[m].certified, ref[m].certified, err_msg=m)
    for m in ("K0", "K1", "K_alpha", "K_alpha_free", "K_alpha_beta", "lambda_opt"):
        assert np.all(np.isposinf(got[m].value)), m


def test_highs_backend_asks_the_simplex_where_presolve_answers_either():
    """The HiGHS backend (`solvers.highs_`, the reference engine's): where presolve says
    "infeasible or unbounded" and the simplex without it can tell, the outcome is the
    simplex's: max x0 + x1 s.t. x0 + x1 ≥ 1, x free, is unbounded (checked on a HiGHS
    built here: presolve on answers either, off answers unbounded).
    """
    import highspy

    from allocator.errors import SolverFailed
    from allocator.programs.form import Program, variable_layout
    from allocator.solvers import highs_
    from allocator.solvers.dispatch import solve
    from allocator.solvers.warm import LPArrays

    d = LPArrays(2, 1)
    d.f[:] = -1.0
    d.A[0, 0] = 1.0
    d.bl[0, 2] = 1.0
    either = highspy.HighsModelStatus.kUnboundedOrInfeasible
    if _bare_highs_status(d, 0, allow_unbounded_or_infeasible=True) != either or \
            _bare_highs_status(d, 0, presolve="off", allow_unbounded_or_infeasible=True) \
            != highspy.HighsModelStatus.kUnbounded:  # a precondition on HiGHS' path
        pytest.skip(f"HiGHS {version('highspy')} answers this LP otherwise: the backend's "
                    "re-run without presolve is not reached")
    layout, n = variable_layout(("x", (2,)))
    prog = Program(name="ray", sense="max", c=d.f.copy(), A_eq=np.zeros((0, 2)),
                   b_eq=np.zeros(0), A_ub=-d.A[0], b_ub=np.array([-1.0]),
                   lb=np.full(2, -np.inf), ub=np.full(2, np.inf), layout=layout)
    for opts in ({}, {"allow_unbounded_or_infeasible": True}):
        sol = highs_.solve(prog, **opts)
        assert not sol.found and sol.outcome == "unbounded", (opts, sol.status)
        with pytest.raises(SolverFailed) as err:
            solve(prog, "highs", **opts)
        assert err.value.outcome == "unbounded"


@pytest.mark.parametrize("presolve", [None, "on", "off"])
def test_highs_backend_tells_the_rows_apart_where_the_simplex_too_answers_either(presolve):
    """Allowed to answer "infeasible or unbounded", HiGHS does so even without presolve on
    `_either_lps`; the backend then asks the rows (a zero cost): LP 0, whose rows hold at
    x = 0, is unbounded, LP 1, whose rows no x ≥ 0 meets, is infeasible, whatever presolve
    the caller set.
    """
    from allocator.programs.form import Program, variable_layout
    from allocator.solvers import highs_

    d = _either_lps(maximise=False)
    layout, _ = variable_layout(("x", (2,)))
    opts = {"allow_unbounded_or_infeasible": True}
    if presolve is not None:
        opts["presolve"] = presolve
    for k, want in ((0, "unbounded"), (1, "infeasible")):
        prog = Program(name=f"either {k}", sense="min", c=d.f.copy(), A_eq=np.zeros((0, 2)),
                       b_eq=np.zeros(0), A_ub=d.A[k], b_ub=d.bu[k, 2:].copy(),
                       lb=np.zeros(2), ub=np.full(2, np.inf), layout=layout)
        sol = highs_.solve(prog, **opts)
        assert not sol.found and sol.outcome == want, (k, opts, sol.status)
        x_zero_holds = bool(np.all(d.A[k] @ np.zeros(2) <= d.bu[k, 2:]))
        assert x_zero_holds == (want == "unbounded")  # the rows themselves, read here
