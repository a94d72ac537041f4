"""The scenario loader: valid files load into typed objects, bad ones raise ScenarioError
naming the key.
"""

from __future__ import annotations

import numpy as np
import pytest
import tomllib

from allocator.errors import ScenarioError
from allocator.scene.scenario import load_scenario, parse_scenario

from .problems import PAPER


def test_paper_scenario_loads(paper_scenario):
    s = paper_scenario
    assert s.task_space == "planar" and s.d == 3 and len(s.arms) == 4
    assert s.object.mass == 2.0
    assert np.allclose(np.diag(s.object.inertia)[1], 2.0 * (0.2**2 + 0.15**2) / 12)
    assert np.isclose(s.trajectory.angular_rate, 0.4 * np.pi)
    assert [a.name for a in s.arms] == ["arm1", "arm2", "arm3", "arm4"]
    assert all(a.urdf.is_file() for a in s.arms)


def _data():
    return tomllib.loads(PAPER.read_text())


def _mutated(edit):
    d = _data()
    edit(d)
    return d


CASES = [
    (lambda d: d.pop("task_space"), "task_space: missing"),
    (lambda d: d.__setitem__("task_space", "3d"), "task_space: must be one of"),
    (lambda d: d.__setitem__("colour", 1), "colour: unknown key"),
    (lambda d: d["object"].__setitem__("mass", -2.0), "object.mass: must be > 0"),
    (lambda d: d["object"].__setitem__("mass", "2"), "object.mass: must be a number"),
    (lambda d: d["object"].__setitem__("mass", float("nan")), "object.mass: must be finite"),
    (lambda d: d["trajectory"].__setitem__("sample_rate", 0.0),
     "trajectory.sample_rate: must be > 0"),
    (lambda d: d["trajectory"].__setitem__("radius", float("inf")), "trajectory.radius"),
    (lambda d: d["arms"][1].__setitem__("torque_limit", 0.0), "arms[1].torque_limit"),
    (lambda d: d["arms"][2].__setitem__("name", "arm1"), "arms[2].name: duplicate"),
    (lambda d: d["arms"][0].__setitem__("urdf", "robots/nope.urdf"), "arms[0].urdf: file not"),
    (lambda d: d["arms"][3]["grasp"].__setitem__("point", [0.0, 0.0, 0.3]),
     "arms[3].grasp.point: arm 'arm4' grasps"),
    (lambda d: d["arms"][0]["placement"].__setitem__("position", [0.7, 0.0]),
     "arms[0].placement.position: must have 3 entries"),
    (lambda d: d["arms"][0].__setitem__("dampingg", True), "did you mean 'damping'"),
]


@pytest.mark.parametrize("edit, message", CASES)
def test_bad_scenarios_raise_scenario_error(edit, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(_mutated(edit), base_dir=PAPER.parent, path="case.toml")


def test_malformed_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [1, 2\n")
    with pytest.raises(ScenarioError, match="malformed TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "absent.toml")
