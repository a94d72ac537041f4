"""The arm caches: a cached study equals an uncached one, and keys hold what they depend on."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from allocator.arms import cache
from allocator.arms.states import build_samples
from allocator.scene.keys import edit_scenario

PAPER = Path(__file__).resolve().parent.parent / "problems" / "paper_omx4.toml"
SHORT = ["trajectory.duration=1.0"]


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
