"""Scenarios written back to TOML load into equal scenarios (load -> write -> load)."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator.errors import ScenarioError
from allocator.scene.scenario import ObjectSpec, Scenario, TrajectorySpec, load_scenario
from allocator.scene.write import scenario_dict, scenario_toml, write_scenario

from .problems import SPATIAL, load_spatial


def assert_same(a, b, where="scenario"):
    """Field-by-field equality of specs; arrays exactly; the file path is not compared."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            if f.name == "path":
                continue
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, (tuple, list)) and a and dataclasses.is_dataclass(a[0]):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert np.array_equal(np.asarray(a, float), np.asarray(b, float)), where
        assert np.shape(a) == np.shape(b), where
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def round_trip(s: Scenario, folder: Path) -> Scenario:
    return load_scenario(write_scenario(s, folder / "sub" / f"{s.name}.toml"))


def test_paper_round_trip(paper_scenario, tmp_path):
    again = round_trip(paper_scenario, tmp_path)
    assert_same(paper_scenario, again)
    assert again.path.endswith("paper_omx4.toml") and again.path != paper_scenario.path


def test_written_urdf_paths_are_relative(paper_scenario, tmp_path):
    path = write_scenario(paper_scenario, tmp_path / "a" / "b.toml")
    data = tomllib.loads(path.read_text())
    urdf = data["arms"][0]["urdf"]
    assert not Path(urdf).is_absolute()
    assert (path.parent / urdf).resolve() == paper_scenario.arms[0].urdf


def test_round_trip_of_every_optional_key(paper_scenario, tmp_path):
    """Line trajectory, inertia object, per-joint limits, no placement joint, no seed."""
    s = paper_scenario
    tr = TrajectorySpec(kind="line", duration=2.0, sample_rate=7.0,
                        start=np.array([0.3, 0.0, 0.3]), end=np.array([0.4, 0.0, 0.35]),
                        time_law="cubic", rpy_deg=np.array([0.0, 5.0, 0.0]),
                        angular_velocity=np.array([0.0, 0.1, 0.0]))
    obj = ObjectSpec(mass=1.25, inertia=np.array([[0.02, 0.001, 0.0], [0.001, 0.03, 0.0],
                                                  [0.0, 0.0, 0.04]]))
    arms = list(s.arms)
    arms[0] = dataclasses.replace(arms[0], torque_limit=np.array([1.0, 1.5, 0.75]),
                                  ik_seed=None, damping=False, massless_links=("link5",))
    arms[1] = dataclasses.replace(arms[1], placement_joint=None, locked_joints={},
                                  position=np.array([0.35, 0.0, -0.077]))
    s2 = dataclasses.replace(s, name="every_key", object=obj, trajectory=tr, arms=tuple(arms),
                             gravity=np.array([0.0, 0.0, -9.81]))
    assert_same(s2, round_trip(s2, tmp_path))


def test_header_is_a_comment_and_dict_matches_toml(paper_scenario):
    text = scenario_toml(paper_scenario, header="first line\n\nthird")
    assert text.splitlines()[:3] == ["# first line", "#", "# third"]
    assert tomllib.loads(text) == scenario_dict(paper_scenario)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=True), min_size=4,
                max_size=4),
       st.floats(1e-3, 1e3, allow_nan=False))
def test_numbers_round_trip_exactly(paper_scenario, gravity_and_phase, mass):
    g = np.array(gravity_and_phase[:3])
    s = dataclasses.replace(paper_scenario, gravity=g,
                            object=dataclasses.replace(paper_scenario.object, mass=mass),
                            trajectory=dataclasses.replace(paper_scenario.trajectory,
                                                           phase=gravity_and_phase[3]))
    data = tomllib.loads(scenario_toml(s))
    assert data["gravity"] == g.tolist()
    assert data["object"]["mass"] == mass
    assert data["trajectory"]["phase"] == gravity_and_phase[3]


def test_unwritable_path_raises_scenario_error(paper_scenario, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ScenarioError, match="cannot write"):
        write_scenario(paper_scenario, blocker / "s.toml")


def test_packaged_urdf_is_written_as_a_package_url(paper_scenario, panda_spec):
    s = dataclasses.replace(paper_scenario, arms=(panda_spec,), task_space="spatial")
    urdf = scenario_dict(s, "/tmp")["arms"][0]["urdf"]
    assert urdf == "package://example-robot-data/robots/panda_description/urdf/panda.urdf"


@pytest.mark.parametrize("name", sorted(SPATIAL))
def test_spatial_scenario_round_trip(name, tmp_path):
    """The spatial files load (package:// URDFs) and survive write-back; a failure fails."""
    s = load_spatial(name)
    assert s.task_space == "spatial" and len(s.arms) == SPATIAL[name]
    assert_same(s, round_trip(s, tmp_path))
