"""An arm that cannot move itself alone: the per-arm programs are infeasible, the team is not.

FORMULATIONS.md (P0, P4): where |τ'_i| > τ_max,i, P0–P3′ have no feasible point at that
sample (NaN with ``status_<column> = infeasible``), while P4 and P5 are solved as usual
and their certificates decide whether the team carries the task.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from allocator.arms.states import build_samples
from allocator.cli import main
from allocator.errors import SelfSupportWarning
from allocator.methods.registry import METHODS, certify_method, evaluate
from allocator.programs.closed_form import capability_p0, self_supporting
from allocator.programs.joint import as_samples
from allocator.programs.load import build_p4, build_p5_lp
from allocator.sample import Sample
from allocator.scene.scenario import load_scenario, parse_scenario
from allocator.solvers.dispatch import solve
from allocator.study import run_study

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper_omx4.toml"
TEAM_CANNOT_HOLD = Path(__file__).resolve().parent / "data" / "team_cannot_hold.toml"
PER_ARM = [m.name for m in METHODS.values() if m.per_arm]


def _study(scenario, rate=None):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_study(scenario, rate=rate)
    return result, [w for w in caught if issubclass(w.category, SelfSupportWarning)]


def _fast_circle(period: float, rate: float):
    """The paper's team on its circle at one cycle per ``period`` [s], one cycle long."""
    data = tomllib.loads(PAPER.read_text())
    data["trajectory"].update(angular_rate=2 * np.pi / period, duration=period,
                              sample_rate=rate)
    return parse_scenario(data, base_dir=PAPER.parent, path=str(PAPER))


def test_all_arms_fine_gives_no_warning_and_no_infeasible_sample():
    result, caught = _study(load_scenario(PAPER), rate=5.0)
    assert caught == []
    for name in METHODS:
        assert np.isfinite(result.columns[name]).all(), name
        assert result.summary()[name]["infeasible"] == 0
    assert not any(c.startswith("status_") for c in result.columns)


def test_one_arm_cannot_move_itself_but_the_team_carries_the_task():
    # 0.57639 s per cycle is the shortest period with λ* ≥ 1 (design --goal period);
    # there arm 1 alone cannot move itself near the top of the circle
    result, caught = _study(_fast_circle(0.57639, 400.0))
    assert len(caught) == 1
    assert "arm 'arm1'" in str(caught[0].message) and "joint 'joint2'" in str(caught[0].message)
    samples = result.samples
    weak = ~self_supporting(samples).all(axis=1)
    assert 0 < weak.sum() < len(samples)
    lam = result.columns["lambda_opt"]
    assert np.isfinite(lam).all() and 1 - 1e-4 <= lam.min() <= 1 + 2e-3
    for name in PER_ARM:
        v = result.columns[name]
        assert np.isnan(v[weak]).all(), name
        assert set(result.columns[f"status_{name}"][weak]) == {"infeasible"}
        assert result.summary()[name]["infeasible"] >= weak.sum()
    # λ* ≥ 1 there is a certificate: the nominal allocation is within every limit
    certified = result.columns["certified_lambda_opt"].astype(bool)
    assert certified[weak & (lam >= 1)].all()
    assert (result.columns["util_lambda_opt"][certified] <= 1 + 1e-6).all()


def test_no_arm_can_move_itself_and_the_task_is_infeasible_exit_0(tmp_path, capfd):
    result, caught = _study(load_scenario(TEAM_CANNOT_HOLD), rate=5.0)
    assert len(caught) == 4  # one line per arm, not one per sample
    for name in PER_ARM + ["lambda_opt"]:
        assert np.isnan(result.columns[name]).all(), name
        assert set(result.columns[f"status_{name}"]) == {"infeasible"}
    assert (result.columns["u_opt"] > 1).all()  # P5 is feasible for some u, but u* > 1
    assert not result.columns["certified_u_opt"].any()
    code = main(["study", str(TEAM_CANNOT_HOLD), "--rate", "5", "--out", str(tmp_path / "o")])
    err = capfd.readouterr().err.splitlines()
    assert code == 0
    assert len(err) == 4 and all(line.startswith("allocator: warning: arm '") for line in err)
    assert (tmp_path / "o" / "timeseries.csv").is_file()


def _weak_and_strong() -> Sample:
    """Two planar arms with square Jacobians; arm 0 cannot hold itself (|τ'| > τ_max)."""
    J = np.eye(3)
    return Sample(wrench_object=np.array([0.0, 10.0, 0.0]),
                  grasp_offsets=np.array([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]]),
                  jacobians=(J, J), tau_bias=(np.array([0.0, 3.0, 0.0]), np.zeros(3)),
                  tau_max=(np.full(3, 2.0), np.full(3, 20.0)), t=0.0)


def test_p4_when_one_arm_cannot_hold_itself_and_the_team_can():
    s = _weak_and_strong()
    assert not self_supporting(as_samples(s))[0, 0]
    assert np.isnan(capability_p0(as_samples(s))[0, 0])
    # the set of feasible λ is an interval; here it contains 0 (arm 1 props arm 0 up)
    p4 = build_p4(s)
    lam = solve(p4).value
    lam_low = float(solve(dataclasses.replace(p4, c=-p4.c, name="P4_min")).part("lam"))
    assert lam_low <= 0 < 1 <= lam  # P4 keeps λ ≥ 0: λ = 0 is feasible here
    r = evaluate(s, "lambda_opt")
    c = certify_method(s, "lambda_opt", r)[0]
    assert r.value == pytest.approx(lam) and c.claimed and c.certified
    # P5 proves the same at the nominal load: u* ≤ 1
    assert solve(build_p5_lp(s)).value <= 1
    # the per-arm methods are infeasible, never 0
    for name in PER_ARM:
        v = evaluate(s, name)
        assert np.isnan(v.value) and v.outcome == "infeasible" and not v.claimed, name


def test_lambda_at_least_one_does_not_decide_the_task_when_an_arm_needs_the_load():
    # one arm, J = I, grasp at the CoM: τ = τ' + λ h_o with τ'_z = 5, h_o,z = −2, τ_max = 2
    # → |5 − 2λ| ≤ 2 ⇔ λ ∈ [1.5, 3.5]: λ* = 3.5 ≥ 1, yet the nominal load (λ = 1) is not
    # feasible. The certificate says so; u* (P5) = 1.5 > 1 agrees.
    s = Sample(wrench_object=np.array([0.0, -2.0, 0.0]), grasp_offsets=np.zeros((1, 3)),
               jacobians=(np.eye(3),), tau_bias=(np.array([0.0, 5.0, 0.0]),),
               tau_max=(np.full(3, 2.0),), t=0.0)
    p4 = build_p4(s)
    lam = solve(p4).value
    lam_low = float(solve(dataclasses.replace(p4, c=-p4.c, name="P4_min")).part("lam"))
    assert lam == pytest.approx(3.5) and lam_low == pytest.approx(1.5)
    r = evaluate(s, "lambda_opt")
    c = certify_method(s, "lambda_opt", r)[0]
    assert c.claimed and not c.certified
    assert c.worst_utilisation == pytest.approx(1.5)
    assert evaluate(s, "u_opt").value == pytest.approx(1.5)


# --- an arm just past its own weight: 1.00–1.05 × its limit ------------------------------
#
# The ratio is written out here: r_k = max_j |τ'_kj| / τ_max,j of one arm at sample k, with
# τ' the samples' tau_bias (which the torque limit does not change) and τ_max the limit the
# scenario gives. Arm 2's limit is set so that max_k r_k is exactly the target.

WEAK_ARM = 1  # arm2: its worst joint is joint3 (not its first free joint)
FREE_JOINTS = ("joint2", "joint3", "joint4")  # the URDF's joints less the locked ones
SELF_RATE = 5.0  # [Hz]: 51 samples of the paper's two cycles


@functools.cache
def _paper_bias() -> np.ndarray:
    """(S, n) |τ'| of the weak arm along the paper's circle, at its unscaled limits [N·m]."""
    samples = build_samples(load_scenario(PAPER), SELF_RATE)
    bias = np.abs(samples.tau_bias[WEAK_ARM])
    assert bias.shape[1] == len(FREE_JOINTS)
    return bias


def _with_self_ratio(target: float):
    """The paper scenario with the weak arm's scalar limit giving max_k r_k = ``target``."""
    scenario = load_scenario(PAPER)
    limit = float(_paper_bias().max()) / target  # [N·m]
    arms = list(scenario.arms)
    arms[WEAK_ARM] = dataclasses.replace(arms[WEAK_ARM], torque_limit=limit)
    return dataclasses.replace(scenario, arms=tuple(arms)), limit


@pytest.mark.parametrize("target", [1.001, 1.01, 1.03, 1.05])
def test_an_arm_just_past_its_limit_is_warned_and_infeasible_there(target):
    scenario, limit = _with_self_ratio(target)
    bias = _paper_bias()
    r = bias.max(axis=1) / limit  # (S,) the definition, from the unscaled run
    weak = r > 1
    assert 0 < weak.sum() < r.size
    assert np.max(r) == pytest.approx(target, rel=1e-12)
    assert np.min(np.abs(r - 1)) > 1e-6  # no sample on the edge: the split is unambiguous
    k = int(np.argmax(r))
    joint = FREE_JOINTS[int(np.argmax(bias[k]))]
    assert joint == "joint3"
    result, caught = _study(scenario, rate=SELF_RATE)
    assert len(caught) == 1  # one line for the arm, none for the other three
    message = str(caught[0].message)
    assert f"arm '{scenario.arms[WEAK_ARM].name}'" in message
    assert f"joint '{joint}'" in message
    assert f"at {int(weak.sum())} of {r.size} samples" in message
    need, tau_max = (float(x) for x in re.search(
        r"needs \|τ'\| = (\S+) N·m > τ_max = (\S+) N·m", message).groups())
    assert need == pytest.approx(bias.max(), rel=1e-3)
    assert tau_max == pytest.approx(limit, rel=1e-3)
    assert need / tau_max == pytest.approx(target, rel=2e-3)
    for name in PER_ARM:
        v = result.columns[name]
        assert np.isnan(v[weak]).all(), name
        assert set(result.columns[f"status_{name}"][weak]) == {"infeasible"}, name
        assert np.isfinite(v[~weak]).all(), name  # elsewhere every arm moves itself


def test_an_arm_just_within_its_limit_is_not_warned():
    scenario, limit = _with_self_ratio(0.99)
    assert np.max(_paper_bias().max(axis=1) / limit) == pytest.approx(0.99, rel=1e-12)
    result, caught = _study(scenario, rate=SELF_RATE)
    assert caught == []
    for name in PER_ARM:
        assert np.isfinite(result.columns[name]).all(), name
