"""Fuzzing the scenario loader: a valid `Scenario` or a `ScenarioError`, nothing else.

Mutated copies of problems/paper_omx4.toml either load into a valid scenario or
raise `ScenarioError`.

Mutations act at any depth: drop a key or list entry, put a value of another
type in its place (including another part of the same file), perturb a number
(to nan, ±inf, 0, negative, huge), add an unknown key, shorten or lengthen a
list.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime
import math
import tomllib
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from allocator.arms.states import build_samples
from allocator.errors import AllocatorError, ScenarioError
from allocator.scene.scenario import Scenario, parse_scenario

from .problems import PAPER

BASE = tomllib.loads(PAPER.read_text(encoding="utf-8"))
NUMBERS = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-300, 1e300, -1e300, 1.7e308,
           2**63 - 1, -(2**63), 10**400, 0, 3, True]
WEIRD = st.one_of(
    st.sampled_from(NUMBERS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.text(max_size=6),
    st.booleans(),
    st.none(),
    st.dates(),
    st.just(datetime.time(12, 0)),
    st.lists(st.one_of(st.floats(), st.sampled_from(NUMBERS), st.text(max_size=2)), max_size=5),
    st.lists(st.lists(st.floats(), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _slots(node, path=()):
    """Every (path to container, key) in the tree, containers included."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in items:
        yield path, k
        if isinstance(v, (dict, list)):
            yield from _slots(v, path + (k,))


def _get(tree, path):
    for k in path:
        tree = tree[k]
    return tree


ACTIONS = ("drop", "replace", "perturb", "swap", "add", "resize")
MILD = [0.5, 0.9, 1.1, 2.0, -1.0, 0.0, 0.05, math.nan, math.inf, 1e6]


def _mutate(tree: dict, data, actions: tuple[str, ...] = ACTIONS,
            factors: list = NUMBERS[:10]) -> None:
    slots = list(_slots(tree))
    if not slots:
        return
    path, key = data.draw(st.sampled_from(slots))
    parent = _get(tree, path)
    value = parent[key]
    action = data.draw(st.sampled_from(actions))
    if action == "drop":
        del parent[key]
    elif action == "replace":
        parent[key] = data.draw(WEIRD)
    elif action == "perturb" and isinstance(value, (int, float)) and not isinstance(value, bool):
        how = data.draw(st.sampled_from(["times", "plus", "becomes"]))
        x = data.draw(st.sampled_from(factors))
        parent[key] = value * x if how == "times" else value + x if how == "plus" else x
    elif action == "perturb" and isinstance(value, list) and value:
        i = data.draw(st.integers(0, len(value) - 1))
        x = value[i]
        value[i] = x * data.draw(st.sampled_from(factors)) if isinstance(x, float) else x
    elif action == "swap":
        other_path, other_key = data.draw(st.sampled_from(slots))
        parent[key] = copy.deepcopy(_get(tree, other_path)[other_key])
    elif action == "add" and isinstance(value, dict):
        value[data.draw(st.sampled_from(["extra", "mass", "name", "point", "joint"]))] = \
            data.draw(WEIRD)
    elif action == "resize" and isinstance(value, list):
        if value and data.draw(st.booleans()):
            value.pop()
        else:
            value.append(copy.deepcopy(value[-1]) if value else 0.0)


def _mutated(data, **kwargs) -> dict:
    tree = copy.deepcopy(BASE)
    for _ in range(data.draw(st.integers(1, 3))):
        _mutate(tree, data, **kwargs)
    return tree


def _assert_valid(s: Scenario) -> None:
    """What a loaded scenario promises its users."""
    assert s.task_space in ("planar", "spatial") and s.gravity.shape == (3,)
    assert math.isfinite(s.object.mass) and s.object.mass > 0
    assert np.all(np.isfinite(s.object.inertia)) and np.linalg.eigvalsh(s.object.inertia).min() > 0
    tr = s.trajectory
    assert 0 < tr.duration < math.inf and 0 < tr.sample_rate < math.inf
    assert all(np.all(np.isfinite(np.asarray(v, float))) for v in dataclasses.astuple(tr)[3:]
               if not isinstance(v, str) and v is not None)  # law is None without a table
    assert s.arms and len({a.name for a in s.arms}) == len(s.arms)
    for a in s.arms:
        assert a.urdf.is_file() and isinstance(a.ee_frame, str)
        for v in (a.position, a.base_rpy_deg, a.grasp_point, a.grasp_rpy_deg):
            assert v.shape == (3,) and np.all(np.isfinite(v))
        if a.torque_limit is not None:  # None: each joint's URDF effort (`ArmModel.torque_limits`)
            tl = np.asarray(a.torque_limit, float)
            assert tl.size and np.all(np.isfinite(tl)) and np.all(tl > 0)
        assert all(math.isfinite(v) for v in a.locked_joints.values())


FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.data())
def test_loader_returns_a_valid_scenario_or_raises_scenario_error(data):
    tree = _mutated(data)
    try:
        s = parse_scenario(tree, base_dir=PAPER.parent, path="fuzz.toml")
    except ScenarioError as e:
        assert str(e).startswith("fuzz.toml: ") and "\n" not in str(e)
        event("ScenarioError")
        return
    event("loaded")
    _assert_valid(s)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_arm_states_raise_only_allocator_errors(data):
    """What loads also builds, or fails with an AllocatorError.

    Numbers are scaled (×0.5 … ×1e6, nan, inf); 1 s of trajectory at 5 Hz.
    """
    tree = _mutated(data, actions=("perturb",), factors=MILD)
    try:
        s = parse_scenario(tree, base_dir=PAPER.parent, path="fuzz.toml")
    except ScenarioError:
        event("not loaded")
        return
    s = dataclasses.replace(s, trajectory=dataclasses.replace(
        s.trajectory, duration=min(s.trajectory.duration, 1.0)))
    try:
        samples = build_samples(s, rate=5.0)
    except AllocatorError as e:
        assert "\n" not in str(e)
        event(type(e).__name__)
        return
    event("built")
    assert np.all(np.isfinite(samples.wrench_object))
    assert all(np.all(np.isfinite(b)) for b in samples.tau_bias)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_corrupted_toml_text_raises_scenario_error(data):
    """Byte-level damage to the file: deleted, inserted or replaced characters."""
    import tempfile

    from allocator.scene.scenario import load_scenario

    text = PAPER.read_text(encoding="utf-8").replace(
        'urdf = "robots/', f'urdf = "{(PAPER.parent / "robots").as_posix()}/')
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(text) - 1))
        piece = data.draw(st.sampled_from(["", "[", "]", "=", '"', "\n", "nan", "#", "{", ",",
                                           "\x00", "é", "1e999"]))
        text = text[:i] + piece + text[i + data.draw(st.integers(0, 2)):]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "damaged.toml"
        path.write_bytes(text.encode("utf-8", "surrogatepass"))
        try:
            s = load_scenario(path)
        except ScenarioError as e:
            assert "\n" not in str(e)
            event("ScenarioError")
            return
    event("loaded")
    _assert_valid(s)
