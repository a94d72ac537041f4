"""The arm caches: a cached study equals an uncached one, and keys hold what they depend on."""

from __future__ import annotations

import dataclasses
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from allocator.arms import cache
from allocator.arms.states import build_samples
from allocator.scene.keys import edit_scenario
from allocator.scene.scenario import ArmSpec, load_scenario

PAPER = Path(__file__).resolve().parent.parent / "problems" / "paper_omx4.toml"
SHORT = ["trajectory.duration=1.0"]
PANDA = PAPER.parent / "dual_panda_box.toml"
PANDA_SHORT, PANDA_RATE = ["trajectory.duration=0.5"], 4.0  # 3 samples


def same_samples(a, b) -> bool:
    return all(np.array_equal(x, y) for f in dataclasses.fields(a)
               for x, y in zip(np.atleast_1d(getattr(a, f.name)) if f.name != "arm_names"
                               else [getattr(a, f.name)],
                               np.atleast_1d(getattr(b, f.name)) if f.name != "arm_names"
                               else [getattr(b, f.name)]))


@pytest.fixture(autouse=True)
def empty():
    cache.clear()
    yield
    cache.clear()


@pytest.mark.parametrize("edit, hit", [
    ("object.mass=2.7", True), ("arms.*.torque_limit=1.3", True),
    ("trajectory.radius=0.045", False), ("arms.arm4.grasp.point[0]=0.01", False),
    ("gravity[2]=-9.0", False), ("arms.arm1.damping=false", False),
])
def test_a_cached_point_equals_an_uncached_one(edit, hit):
    base = edit_scenario(PAPER, SHORT)
    cache.cached_samples(base, 5.0)
    before = cache.cache_info()
    point = edit_scenario(PAPER, SHORT + [edit])
    got = cache.cached_samples(point, 5.0)
    info = cache.cache_info()
    assert info["states_hits"] - before["states_hits"] == int(hit)
    assert info["arms_misses"] - before["arms_misses"] == (1 if "damping" in edit else 0)
    assert same_samples(got, build_samples(point, 5.0))  # bit for bit
    assert not same_samples(got, build_samples(base, 5.0))


def test_a_changed_urdf_is_a_new_model(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_bytes((PAPER.parent / "robots" / "open_manipulator_x.urdf").read_bytes())
    sets = SHORT + [f'arms.*.urdf="{urdf}"']
    first = cache.cached_samples(edit_scenario(PAPER, sets), 5.0)
    text = urdf.read_text()
    assert text.count('<mass value="1.4327573e-01"/>') == 1  # link 5, held by every joint
    urdf.write_text(text.replace('<mass value="1.4327573e-01"/>', '<mass value="0.25"/>'))
    again = cache.cached_samples(edit_scenario(PAPER, sets), 5.0)
    assert not same_samples(first, again)
    assert same_samples(again, build_samples(edit_scenario(PAPER, sets), 5.0))


def test_warnings_are_given_again_on_a_hit(monkeypatch):
    import allocator.arms.states as states
    from allocator.errors import ConditioningWarning

    real = states.build_samples

    def warned(*args, **kw):
        warnings.warn("arm 'arm1' is ill-conditioned (a stand-in)", ConditioningWarning,
                      stacklevel=2)
        return real(*args, **kw)

    monkeypatch.setattr(states, "build_samples", warned)
    sc = edit_scenario(PAPER, SHORT)
    for n in range(3):  # a miss, then hits
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            cache.cached_samples(sc, 5.0)
        assert [str(w.message) for w in got] == ["arm 'arm1' is ill-conditioned (a stand-in)"]
        assert cache.cache_info()["states_hits"] == n


def test_failures_are_raised_again_not_kept():
    from allocator.errors import AllocatorError

    far = edit_scenario(PAPER, SHORT + ["trajectory.radius=0.5"])
    for _ in range(2):
        with pytest.raises(AllocatorError) as e:
            cache.cached_samples(far, 5.0)
        with pytest.raises(type(e.value)) as want:
            build_samples(far, 5.0)
        assert str(e.value) == str(want.value)


@pytest.fixture(scope="module")
def panda(tmp_path_factory) -> Path:
    """dual_panda_box, its URDFs by absolute path, with a ``massless_links`` key to edit.

    Every field of an arm's model changes its states here: the Pandas are redundant
    (``ik_seed`` is their posture's q_ref) and spatial (a finger's lock moves its mass
    off every joint axis); in the planar paper team ik_seed picks the one IK branch to
    a rounding and the fingers move along the joints' axes.
    """
    data = tomllib.loads(PANDA.read_text())
    for arm, spec in zip(data["arms"], load_scenario(PANDA).arms, strict=True):
        arm["urdf"] = str(spec.urdf)
        arm["massless_links"] = ["panda_link0"]  # the base: it loads no joint
    path = tmp_path_factory.mktemp("panda") / "panda.toml"
    path.write_text(tomli_w.dumps(data))
    return path


# An edit of each spec field the arm model depends on, to the left arm only.
MODEL_EDITS = {
    "position": "arms.left.placement.position[2]=0.01",
    "base_rpy_deg": "arms.left.placement.rpy_deg[2]=3.0",
    "ik_seed": "arms.left.ik_seed[0]=0.2",
    "locked_joints": "arms.left.locked_joints.panda_finger_joint1=0.03",
    "massless_links": 'arms.left.massless_links=["panda_hand"]',
}


def changed_fields(a: ArmSpec, b: ArmSpec) -> list[str]:
    def same(x, y) -> bool:
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            return x is not None and y is not None and np.array_equal(x, y)
        return x == y

    return [f.name for f in dataclasses.fields(ArmSpec)
            if not same(getattr(a, f.name), getattr(b, f.name))]


@pytest.mark.parametrize("field", list(MODEL_EDITS))
def test_an_edit_of_any_model_field_misses_and_equals_the_uncached_states(field, panda):
    base = edit_scenario(panda, PANDA_SHORT)
    point = edit_scenario(panda, PANDA_SHORT + [MODEL_EDITS[field]])
    assert changed_fields(base.arms[0], point.arms[0]) == [field]  # that field only
    assert changed_fields(base.arms[1], point.arms[1]) == []
    was = cache.cached_samples(base, PANDA_RATE)
    before = cache.cache_info()
    got = cache.cached_samples(point, PANDA_RATE)
    info = cache.cache_info()
    assert info["arms_misses"] - before["arms_misses"] == 1  # the left arm: a new model
    assert info["arms_hits"] - before["arms_hits"] == 1  # the right arm: the cached one
    assert info["states_misses"] - before["states_misses"] == 1
    uncached = build_samples(point, PANDA_RATE)  # models made afresh, no cache
    assert same_samples(got, uncached)  # bit for bit
    assert not same_samples(uncached, was)  # the field changes the arm's states
    assert same_samples(cache.cached_samples(base, PANDA_RATE), was)  # base entry kept
    assert cache.cache_info()["states_hits"] - info["states_hits"] == 1
