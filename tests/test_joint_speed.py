"""A path that needs a joint faster than its limit is infeasible whatever the split.

The limit is the arm's `velocity_limit`: a number or one per joint, or `"urdf"` for the
URDF's `velocity` (the Panda's 2.175–2.61 rad/s); without it, no joint speed is limited.
The samples flagged are recomputed here from the study's own joint rates; every method is
NaN with status `joint_speed` there and nothing is certified, while the other samples keep
the numbers of the same study without the limit. `design --goal min-time` keeps every
joint within its limit at every sample of the written law, and `--goal period` too.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib

import numpy as np
import pytest
import tomli_w

from allocator import load_scenario, run_study
from allocator.arms.states import build_samples, load_arms
from allocator.cli import main
from allocator.errors import ScenarioError
from allocator.scene.scenario import parse_scenario

from .problems import PROBLEMS

DUAL = PROBLEMS / "dual_panda_box.toml"
URDF_SPEED = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]  # [rad/s], panda.urdf


def _fast(velocity_limit="urdf") -> dict:
    data = tomllib.loads(DUAL.read_text(encoding="utf-8"))
    data["trajectory"]["period"] = data["trajectory"]["duration"] = 0.5  # [s]: 4× as fast
    for arm in data["arms"]:
        if velocity_limit is not None:
            arm["velocity_limit"] = velocity_limit
        else:
            arm.pop("velocity_limit", None)
    return data


def _scenario(data):
    return parse_scenario(data, PROBLEMS, str(DUAL))


def test_the_limits_are_the_keys_or_the_urdfs():
    for arm in load_arms(load_scenario(DUAL)):  # no key: no limit
        assert np.all(np.isinf(arm.velocity_max))
    for arm in load_arms(_scenario(_fast())):
        np.testing.assert_array_equal(arm.velocity_max, URDF_SPEED)
    for arm in load_arms(_scenario(_fast(5.0))):
        np.testing.assert_array_equal(arm.velocity_max, [5.0] * 7)
    with pytest.raises(ScenarioError, match="has 2 entries, arm 'left' has 7") as e:
        load_arms(_scenario(_fast([1.0, 2.0])))
    assert e.value.key == "arms[0].velocity_limit"


def test_a_joint_too_fast_makes_every_method_infeasible_there():
    sc = _scenario(_fast())
    samples = build_samples(sc, rate=40.0)
    over = np.zeros(len(samples), bool)
    for dq in samples.dq:
        over |= np.any(np.abs(dq) > np.array(URDF_SPEED) * (1 + 1e-9), axis=1)
    assert over.any() and not over.all()
    res = run_study(sc, rate=40.0)
    free = run_study(_scenario(_fast(None)), rate=40.0)  # the same path, no speed limit
    assert free.joint_speed is None and res.joint_speed["samples"] == int(over.sum())
    for m in res.metrics:
        assert np.all(np.isnan(res.columns[m][over])), m
        assert np.all(res.columns[f"status_{m}"][over] == "joint_speed"), m
        np.testing.assert_array_equal(res.columns[m][~over], free.columns[m][~over])
    for c in res.columns:
        if c.startswith("certified_"):
            assert np.all(res.columns[c][over] == 0), c
    assert res.summary()["lambda_opt"]["joint_speed"] == int(over.sum())
    joints = {(j["arm"], j["joint"]) for j in res.joint_speed["joints"]}
    assert ("left", "panda_joint2") in joints


def test_the_cli_names_the_joint_and_the_summary_holds_it(tmp_path, capsys):
    path = tmp_path / "fast.toml"
    path.write_text(tomli_w.dumps(_fast()))
    assert main(["study", str(path), "--rate", "20", "--metrics", "lambda_opt", "--out",
                 str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "joint speed: arm 'left' joint 'panda_joint2' needs |q̇| = " in out
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["joint_speed"]["samples"] > 0
    assert summary["metrics"]["lambda_opt"]["joint_speed"] == summary["joint_speed"]["samples"]


def _paper(velocity_limit):
    data = tomllib.loads((PROBLEMS / "paper_omx4.toml").read_text(encoding="utf-8"))
    for arm in data["arms"]:
        arm["velocity_limit"] = velocity_limit
    return parse_scenario(data, PROBLEMS, str(PROBLEMS / "paper_omx4.toml"))


def test_min_time_keeps_every_joint_within_its_limit():
    from allocator.design.min_time import min_time, speed_ratio

    free = min_time(_paper(1e3), intervals=60)
    urdf = dataclasses.replace(free.scenario, arms=tuple(
        dataclasses.replace(a, velocity_limit="urdf") for a in free.scenario.arms))
    assert speed_ratio(urdf) > 1.0  # the torque-only law is faster than 4.8 rad/s
    capped = min_time(_paper("urdf"), intervals=60)
    assert speed_ratio(capped.scenario) <= 1 + 1e-9
    assert capped.duration > free.duration
    res = run_study(capped.scenario, metrics=["lambda_opt"])
    assert res.joint_speed is None and np.nanmin(res.columns["lambda_opt"]) >= 1 - 1e-6


def test_period_keeps_every_joint_within_its_limit():
    from allocator.design.period import min_capability

    sc = _paper("urdf")
    assert min_capability(sc, 0.4) == -np.inf  # 0.4 s a cycle needs > 4.8 rad/s
    assert np.isfinite(min_capability(sc, 5.0))
