"""Can the team follow the path at all: clearance from the URDFs' collision geometry.

- The bundled Panda teams are collision-free, their clearance printed before any capability.
- A box widened into the arms' links, or an arm placed into the other, is reported as a
  collision naming the bodies and the time, and no capability is certified there.
- The pruned search's clearance is the brute-force minimum over every checked pair.
- An arm without collision geometry is unchecked, never clear.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pinocchio as pin
import pytest

from allocator import load_scenario, run_study
from allocator.arms.collision import TeamGeometry, _distance, team_clearance
from allocator.arms.states import build_samples, load_arms
from allocator.cli import main
from allocator.errors import ScenarioError
from allocator.scene.keys import edit_scenario
from allocator.scene.scenario import parse_scenario
from allocator.scene.trajectory import object_motion

from .problems import PROBLEMS

DUAL = PROBLEMS / "dual_panda_box.toml"


@pytest.mark.parametrize("name", ["dual_panda_box", "dual_panda_waypoints", "tri_panda_tray"])
def test_the_bundled_panda_teams_are_collision_free(name, capsys):
    res = run_study(load_scenario(PROBLEMS / f"{name}.toml"), rate=10.0, metrics=["K0"])
    c = res.clearance
    assert c["collisions"] == 0 and not c["unchecked"] and c["pairs"] > 100
    assert c["min_m"] > 5e-3  # [m]
    assert np.all(res.columns["collision"] == 0) and np.all(res.columns["clearance"] > 5e-3)


def test_the_clearance_is_the_minimum_over_every_pair():
    sc = load_scenario(DUAL)
    arms = load_arms(sc)
    s = build_samples(sc, rate=5.0)
    got = team_clearance(sc, arms, s.t, s.q)
    team = TeamGeometry(sc, arms)


    m = object_motion(sc.trajectory, times=s.t)
    for k in (0, 3, 7):
        placed = [TeamGeometry._world(a, gm, gd, qi[k]) for a, gm, gd, qi in
                  zip(arms, team.models, team.datas, s.q, strict=True)]
        obj = pin.SE3(m.rotation[k], m.position[k])

        def pose(b, obj=obj, placed=placed):
            return obj if b.arm < 0 else placed[b.arm][b.index]

        brute = min(_distance(a, pose(a), b, pose(b)) for a, b in team.pairs)
        assert got.clearance[k] == pytest.approx(brute, rel=1e-12)


def _edited(*settings):
    return edit_scenario(DUAL, list(settings))


@pytest.mark.parametrize("setting, body", [
    ("object.box=[0.3, 0.9, 0.2]", "object"),  # the box reaches into the arms' wrists
])
def test_a_path_through_the_object_is_a_collision(setting, body, tmp_path, capsys):
    sc = _edited(setting)
    res = run_study(sc, rate=10.0, metrics=["lambda_opt"])
    c = res.clearance
    assert c["collisions"] > 0 and body in c["first_collision"]["pair"]
    hit = res.columns["collision"] == 1
    assert np.all(res.columns["clearance"][hit] == 0)
    assert np.all(res.columns["certified_lambda_opt"][hit] == 0)
    plain = run_study(load_scenario(DUAL), rate=10.0, metrics=["lambda_opt"])
    assert np.all(plain.columns["certified_lambda_opt"] == 1)  # certified without the clash
    assert main(["study", str(DUAL), "--rate", "10", "--metrics", "lambda_opt", "--set",
                 setting, "--out", str(tmp_path / "o")]) == 0
    line = capsys.readouterr().out.splitlines()[1]
    assert line.startswith("COLLISION: ") and "object at t = " in line


def test_the_pairs_checked():
    """Every body of one arm against every body of the other, the object against each arm's
    links but the hand's, and an arm's own pairs but those joined or touching by design.
    """
    sc = load_scenario(DUAL)
    team = TeamGeometry(sc, load_arms(sc))
    per_arm = [[b for b in team.bodies if b.arm == i] for i in (0, 1)]
    kinds = {"arms": 0, "object": 0, "self": 0}
    for a, b in team.pairs:
        kinds["object" if b.arm < 0 else "self" if a.arm == b.arm else "arms"] += 1
    assert kinds["arms"] == len(per_arm[0]) * len(per_arm[1])
    last = [load_arms(sc)[i].model.njoints - 1 for i in (0, 1)]
    assert kinds["object"] == sum(b.joint != last[b.arm] for b in team.bodies)
    n = len(per_arm[0])
    assert 0 < kinds["self"] < 2 * n * (n - 1) // 2
    assert all(abs(a.joint - b.joint) > 1 for a, b in team.pairs if a.arm == b.arm >= 0)


def test_an_arm_without_collision_geometry_is_unchecked(capsys):
    res = run_study(load_scenario(PROBLEMS / "paper_omx4.toml"), rate=5.0, metrics=["K0"])
    assert res.clearance["unchecked"] == ["arm1", "arm2", "arm3", "arm4"]
    assert "clearance" not in res.columns and "min_m" not in res.clearance
    assert main(["study", str(PROBLEMS / "paper_omx4.toml"), "--rate", "5", "--metrics", "K0",
                 "--out", "/tmp/allocator-test-unchecked"]) == 0
    assert "collisions not checked for arm1, arm2, arm3, arm4" in capsys.readouterr().out


def _wide_box(holding=None, arm=None):
    """dual_panda_box with its box reaching into the wrists, and ``holding_links`` set."""
    data = tomllib.loads(DUAL.read_text(encoding="utf-8"))
    data["object"]["box"] = [0.3, 0.9, 0.2]
    for a in data["arms"]:
        if holding is not None and (arm is None or a["name"] == arm):
            a["holding_links"] = holding
    return parse_scenario(data, PROBLEMS, str(DUAL))


def test_holding_links_name_the_links_left_out_of_the_object_pairs():
    by_default = run_study(_wide_box(), rate=10.0, metrics=["K0"]).clearance
    assert "panda_link6 – object" in by_default["first_collision"]["pair"]
    held = _wide_box(["panda_link6", "panda_link7", "panda_hand", "panda_leftfinger",
                      "panda_rightfinger"])
    c = run_study(held, rate=10.0, metrics=["K0"]).clearance
    assert "link6 – object" not in str(c.get("first_collision", ""))
    with pytest.raises(ScenarioError, match="'panda_link9' is not a link") as e:
        run_study(_wide_box(["panda_link9"], "left"), rate=5.0, metrics=["K0"])
    assert e.value.key == "arms[0].holding_links"


def test_the_status_names_the_bodies_at_each_colliding_sample():
    res = run_study(_edited("object.box=[0.3, 0.9, 0.2]"), rate=10.0, metrics=["K0"])
    hit = res.columns["collision"] == 1
    assert hit.any()
    assert all(s.startswith("collision: ") and " – " in s
               for s in res.columns["status_clearance"][hit])
    assert all(s == "ok" for s in res.columns["status_clearance"][~hit])


def test_a_sweep_point_names_its_collision(tmp_path):
    from allocator.sweep import load_sweep, read_table, run_sweep

    (tmp_path / "s.toml").write_text(
        f'scenario = "{DUAL.as_posix()}"\nmetrics = ["lambda_opt"]\nrate = 5.0\n'
        '[[axes]]\nkey = "object.box"\nvalues = [[0.3, 0.3, 0.2], [0.3, 0.9, 0.2]]\n')
    run_sweep(load_sweep(tmp_path / "s.toml"), tmp_path / "out", workers=0)
    rows = read_table(tmp_path / "out").to_pylist()
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert "collision" not in rows[0]["reason"]
    assert rows[1]["reason"].startswith("collision: ") and "– object at t = " in rows[1]["reason"]
