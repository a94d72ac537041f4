"""The scenario loader: valid files load into typed objects, bad ones raise ScenarioError
naming the key.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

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


# -- --set: one scenario key set twice is refused, whatever the spelling -----------------

PANDA = PAPER.parent / "dual_panda_box.toml"  # torque limits are lists: [i] into them
PANDA_TL = "[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]"

# (scenario, first setting, second setting): two spellings reaching one scenario value
OVERLAPS = {
    "a list, then one of its entries": (PAPER, "gravity=[0.0, 0.0, -9.0]", "gravity[2]=-9.5"),
    "an entry, then its list": (PAPER, "gravity[2]=-9.5", "gravity=[0.0, 0.0, -9.0]"),
    "one key twice": (PAPER, "object.mass=2.5", "object.mass=3.0"),
    "every arm, then one": (PAPER, "arms.*.torque_limit=1.2", "arms.arm3.torque_limit=1.1"),
    "an arm by index, then by name": (PAPER, "arms[0].torque_limit=1.2",
                                      "arms.arm1.torque_limit=1.1"),
    "every arm's list, then an entry": (PANDA, f"arms.*.torque_limit={PANDA_TL}",
                                        "arms.left.torque_limit[0]=80.0"),
    "an entry, then every arm's list": (PANDA, "arms[1].torque_limit[6]=10.0",
                                        f"arms.*.torque_limit={PANDA_TL}"),
}


def _key(setting: str) -> str:
    return setting.partition("=")[0]


@pytest.mark.parametrize("case", list(OVERLAPS))
def test_set_refuses_a_key_set_twice_naming_both(case, tmp_path, capsys):
    from allocator.cli import main

    scenario, first, second = OVERLAPS[case]
    out = tmp_path / "out"
    assert main(["study", str(scenario), "--rate", "2", "--set", first, "--set", second,
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("allocator: error:"), err
    assert f"--set {_key(second)}: sets the same scenario key as --set {_key(first)}" \
        in err[0], err
    assert not out.exists()  # nothing written


@pytest.mark.parametrize("case", list(OVERLAPS))
def test_apply_settings_refuses_overlapping_keys_and_leaves_the_data(case):
    import copy

    from allocator.scene.keys import apply_settings

    scenario, first, second = OVERLAPS[case]
    data = tomllib.loads(scenario.read_text())
    before = copy.deepcopy(data)
    with pytest.raises(ScenarioError) as e:
        apply_settings(data, [first, second], path="s.toml")
    assert e.value.key == f"--set {_key(second)}"
    assert f"--set {_key(first)}" in str(e.value)
    assert data == before
    # each setting alone is accepted: it is the pair that is refused
    for one in (first, second):
        apply_settings(data, [one], path="s.toml")


def test_set_accepts_different_keys_side_by_side(tmp_path, capsys):
    from allocator.cli import main
    from allocator.scene.keys import apply_settings

    data = tomllib.loads(PAPER.read_text())
    got = apply_settings(data, ["gravity[0]=0.5", "gravity[2]=-9.5", "arms.arm1.torque_limit=1.1",
                                "arms[1].torque_limit=1.2", "arms.arm2.grasp.point[2]=-0.07",
                                "arms.arm2.grasp.rpy_deg=[0.0, -85.0, 0.0]"])
    want = tomllib.loads(PAPER.read_text())  # the same edits, by hand
    want["gravity"] = [0.5, 0.0, -9.5]
    want["arms"][0]["torque_limit"] = 1.1
    want["arms"][1]["torque_limit"] = 1.2
    want["arms"][1]["grasp"]["point"] = [0.0, 0.0, -0.07]
    want["arms"][1]["grasp"]["rpy_deg"] = [0.0, -85.0, 0.0]
    assert got == want
    panda = tomllib.loads(PANDA.read_text())
    got = apply_settings(panda, ["arms.left.torque_limit[0]=80.0",
                                 "arms.left.torque_limit[1]=81.0",
                                 "arms.right.torque_limit=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]"])
    assert [a["torque_limit"] for a in got["arms"]] == [
        [80.0, 81.0, 87.0, 87.0, 12.0, 12.0, 12.0], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]]
    out = tmp_path / "out"
    assert main(["study", str(PAPER), "--rate", "2", "--metrics", "K0",
                 "--set", "trajectory.duration=1.0", "--set", "gravity[0]=0.5",
                 "--set", "gravity[2]=-9.5", "--out", str(out)]) == 0
    assert "error" not in capsys.readouterr().err
    assert (out / "summary.json").is_file()


def test_a_number_fits_a_per_joint_list_and_nothing_else():
    """``--set 'arms.*.torque_limit=50.0'`` on a file holding per-joint lists: every joint
    of every arm takes 50 N·m, as one number in the file would say; a number does not fit
    a vector that is not per joint (a grasp point), nor a list of the wrong length.
    """
    from allocator.scene.keys import apply_settings

    data = tomllib.loads(PANDA.read_text())
    n = [len(a["torque_limit"]) for a in data["arms"]]
    assert all(k > 1 for k in n)
    out = apply_settings(data, ["arms.*.torque_limit=50.0"])
    assert [a["torque_limit"] for a in out["arms"]] == [[50.0] * k for k in n]
    assert [len(a["torque_limit"]) for a in data["arms"]] == n  # the input is left as it was
    s = parse_scenario(out, base_dir=PANDA.parent)
    assert all(np.all(np.asarray(a.torque_limit) == 50.0) for a in s.arms)
    one = apply_settings(data, ["arms.left.torque_limit=7"])
    assert one["arms"][0]["torque_limit"] == [7.0] * n[0]
    assert one["arms"][1]["torque_limit"] == data["arms"][1]["torque_limit"]
    for bad in ("arms.left.grasp.point=0.1", "arms.*.torque_limit=[1.0, 2.0]"):
        with pytest.raises(ScenarioError, match="does not fit"):
            apply_settings(data, [bad])


def test_a_sweep_axis_of_numbers_fits_a_per_joint_list(tmp_path):
    from allocator.sweep import load_sweep
    from allocator.sweep.spec import point_scenario_data

    f = tmp_path / "s.toml"
    f.write_text(f'scenario = "{PANDA}"\nmetrics = ["K0"]\nrate = 5.0\n[[axes]]\n'
                 'key = "arms.*.torque_limit"\nvalues = [40.0, 60.0]\n')
    spec = load_sweep(f)
    for point, tl in zip(spec.points, (40.0, 60.0), strict=True):
        data = point_scenario_data(spec, point)
        assert all(a["torque_limit"] == [tl] * 7 for a in data["arms"])


def test_a_torque_limit_above_the_urdf_effort_warns_naming_the_joints():
    """The Panda's URDF says 87 N·m for joints 1–4 and 12 N·m for 5–7: 50 N·m everywhere
    is above the effort of 5–7 only, and the warning names those; the URDF's own values
    give no warning.
    """
    import warnings

    from allocator.arms.states import load_arms
    from allocator.errors import LimitWarning
    from allocator.scene.keys import apply_settings

    data = tomllib.loads(PANDA.read_text())
    for setting, over in (("arms.*.torque_limit=50.0", {5, 6, 7}), (None, set())):
        d = apply_settings(data, [setting]) if setting else data
        s = parse_scenario(d, base_dir=PANDA.parent, path=str(PANDA))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            load_arms(s)
        said = [str(w.message) for w in caught if issubclass(w.category, LimitWarning)]
        assert len(said) == (len(s.arms) if over else 0), said
        for text in said:
            named = {j for j in range(1, 8) if f"'panda_joint{j}'" in text}
            assert named == over, text
            assert "arms[" in text and "torque_limit" in text
