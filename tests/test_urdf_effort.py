"""Without `torque_limit`, each moving joint's limit is its URDF `effort`.

The Panda's URDF gives 87 N·m on joints 1–4 and 12 N·m on 5–7: a scenario without
`torque_limit` must give exactly the study of the one that lists those numbers, say so in
its header and summary, and a joint whose URDF has no effort is an error naming it.
"""

from __future__ import annotations

import json
import re
import tomllib

import numpy as np
import pytest
import tomli_w

from allocator import load_scenario, run_study
from allocator.arms.states import load_arms
from allocator.cli import main
from allocator.errors import ScenarioError
from allocator.scene.scenario import parse_scenario

from .problems import PROBLEMS

DUAL = PROBLEMS / "dual_panda_box.toml"


def _without_limits(arms=None):
    data = tomllib.loads(DUAL.read_text(encoding="utf-8"))
    for arm in data["arms"]:
        if arms is None or arm["name"] in arms:
            del arm["torque_limit"]
    return data


def test_the_urdf_effort_is_the_default_limit():
    listed = load_scenario(DUAL)
    default = parse_scenario(_without_limits(), PROBLEMS, str(DUAL))
    for a, b in zip(load_arms(listed), load_arms(default), strict=True):
        np.testing.assert_array_equal(b.tau_max, [87.0] * 4 + [12.0] * 3)
        np.testing.assert_array_equal(a.tau_max, b.tau_max)
    x = run_study(listed, rate=10.0, metrics=["K1", "lambda_opt"])
    y = run_study(default, rate=10.0, metrics=["K1", "lambda_opt"])
    for c in ("K1", "lambda_opt"):
        np.testing.assert_array_equal(x.columns[c], y.columns[c])


def test_the_header_and_summary_say_where_the_limits_come_from(tmp_path, capsys):
    path = tmp_path / "effort.toml"
    data = _without_limits(["left"])
    path.write_text(tomli_w.dumps(data))
    assert main(["study", str(path), "--rate", "5", "--metrics", "K0", "--out",
                 str(tmp_path / "o")]) == 0
    head = capsys.readouterr().out.splitlines()[0]
    assert head.endswith("2 arms; torque limits: URDF effort for left")
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["torque_limits"] == {"left": "URDF effort", "right": "torque_limit"}


def test_a_joint_without_effort_is_an_error_naming_it(tmp_path):
    urdf = (PROBLEMS / "robots" / "open_manipulator_x.urdf").read_text(encoding="utf-8")
    bare = re.sub(r'effort="[^"]*"', 'effort="0"', urdf)
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "open_manipulator_x.urdf").write_text(bare, encoding="utf-8")
    data = tomllib.loads((PROBLEMS / "paper_omx4.toml").read_text(encoding="utf-8"))
    del data["arms"][1]["torque_limit"]
    sc = parse_scenario(data, tmp_path, str(tmp_path / "x.toml"))
    with pytest.raises(ScenarioError, match="no effort limit for joints 'joint2', 'joint3', "
                                            "'joint4'; set torque_limit") as e:
        load_arms(sc)
    assert e.value.key == "arms[1].torque_limit"
