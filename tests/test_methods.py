"""The study's optimised methods: agree with their programs solved directly, certify
what they claim, and the CLI's solve and compare commands report them.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from allocator.cli import main
from allocator.methods import registry as methods
from allocator.methods.nlp import solve_p3_consistent
from allocator.programs.closed_form import capability_k1
from allocator.programs.joint import as_samples
from allocator.programs.load import build_p4, build_p5_lp
from allocator.solvers.dispatch import solve
from allocator.spatial import grasp_matrix

from .problems import PAPER


@pytest.fixture(scope="module")
def few(paper_samples):
    idx = [0, 137, 565, 730]
    return idx, [paper_samples[i] for i in idx]


def test_each_method_allocation_balances_or_is_flagged(few):
    _, samples = few
    for smp in samples:
        for m in methods.METHODS:
            r = methods.evaluate(smp, m)
            c = methods.certify_method(smp, m, r)[0]
            net = sum(grasp_matrix(rr, 3) @ h for rr, h in zip(smp.grasp_offsets, r.wrenches))
            assert np.isclose(c.residual, np.linalg.norm(net - smp.wrench_object), atol=1e-12)
            torques = [b + J.T @ h for b, J, h in zip(smp.tau_bias, smp.jacobians, r.wrenches)]
            worst = max(np.max(np.abs(t) / tm) for t, tm in zip(torques, smp.tau_max))
            assert np.isclose(c.worst_utilisation, worst, atol=1e-12)
            if c.certified:
                assert worst <= 1 + 1e-6 and c.residual <= 1e-5


def test_lambda_and_u_match_their_programs(few):
    _, samples = few
    for smp in samples:
        lam = solve(build_p4(smp), "clarabel").objective
        u = solve(build_p5_lp(smp), "daqp").objective
        assert methods.evaluate(smp, "lambda_opt").value == pytest.approx(lam, rel=1e-6)
        assert methods.evaluate(smp, "u_opt").value == pytest.approx(u, rel=1e-6)


def test_continued_p3_consistent_equals_full_multistart(paper_samples):
    sub = paper_samples.t[::50].size
    idx = np.arange(0, len(paper_samples), 50)
    from allocator.sample import Samples

    S = Samples(paper_samples.t[idx], paper_samples.wrench_object[idx],
                paper_samples.grasp_offsets[idx], tuple(J[idx] for J in paper_samples.jacobians),
                tuple(b[idx] for b in paper_samples.tau_bias), paper_samples.tau_max,
                paper_samples.arm_names)
    cont = methods.series(S, methods=("K_beta_consistent",))["K_beta_consistent"].value
    full = np.array([solve_p3_consistent(S[s]).value for s in range(sub)])
    assert np.allclose(cont, full, atol=1e-7)


def test_cli_solve_prints_allocation_and_certificate(capsys, paper_samples):
    """The printed K1, its per-arm utilisations and its verdict, against values computed here.

    At t = 5.65 s K1 < 1 and arm 4 is over its limit: the row must say claims "no",
    certified "no" (a substring "certified" would also match "uncertified").
    """
    assert main(["solve", str(PAPER), "--t", "5.65", "--method", "K1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = lines.index(next(x for x in lines if x.split()[:2] == ["method", "value"]))
    assert lines[header].split() == ["method", "value", "worst", "util", "residual", "claims",
                                     "certified"]
    method, value, util, residual, claims, certified = lines[header + 1].split()
    k = int(np.argmin(np.abs(paper_samples.t - 5.65)))
    s = paper_samples[k]
    k1 = float(capability_k1(as_samples(s), "prop").sum())
    assert method == "K1" and float(value) == pytest.approx(k1, abs=5e-7)
    assert (claims, certified) == ("no" if k1 < 1 else "yes", "no")
    arm_rows = {x.split()[0]: x.split() for x in lines
                if x.split()[:1] and x.split()[0] in paper_samples.arm_names}
    assert sorted(arm_rows) == sorted(paper_samples.arm_names)
    utils = []
    for i, name in enumerate(paper_samples.arm_names):
        row = arm_rows[name]
        h, tau, u = np.array(row[1:4], float), np.array(row[4:-1], float), float(row[-1])
        np.testing.assert_allclose(tau, s.tau_bias[i] + s.jacobians[i].T @ h, atol=2e-4)
        assert u == pytest.approx(np.max(np.abs(tau) / s.tau_max[i]), abs=2e-4)
        utils.append(u)
    assert float(util) == pytest.approx(max(utils), abs=1e-4) and max(utils) > 1
    assert float(residual) < 1e-9


def test_cli_solve_rejects_time_outside_trajectory(capsys):
    assert main(["solve", str(PAPER), "--t", "11"]) == 2
    assert "--t" in capsys.readouterr().err


def test_cli_compare_writes_json_and_csv(tmp_path, capsys):
    assert main(["compare", str(PAPER), "--rate", "2", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "compare.json").read_text())
    for m in ("K0", "lambda_opt", "u_opt", "K_alpha_beta_ipopt"):
        assert m in data["methods"]
    for m, s in data["methods"].items():
        assert s["max_disagreement"] < 1e-6, m
    assert "lambda_opt__highs" in (tmp_path / "compare.csv").read_text().splitlines()[0]
