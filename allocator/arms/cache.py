"""Arm models and arm states kept in a process, keyed by everything they depend on.

A sweep studies many scenarios that differ in a few numbers. Most of those numbers
leave the expensive parts alone:

- `cached_arms`: the `ArmModel` of each arm (the URDF read and checked, Pinocchio's
  reduced model; the symbolic functions hang on it, see `allocator.arms.batched`) is
  keyed by the URDF's *content* and every spec field the model reads (locked joints,
  damping, massless links, end-effector frame, base placement, ik_seed, and the file
  and key its errors name). The torque limit and the grasp are not in the key: a hit
  is the cached model with the point's spec and τ_max.
- `cached_samples`: the arm states along the trajectory (IK, q̇, q̈, J, τ') are keyed
  by the arms' keys with their grasps, the trajectory (a tabulated law by its
  numbers), the sample rate, gravity and the task space. The object's mass and inertia
  and the torque limits are not in the key: a hit recomputes h_o^d (closed form) and
  sets τ_max. The warnings the states gave are given again on every hit; a failure
  (unreachable, joint limit, …) is never kept, so it is raised again, the same way.

Both caches are bounded (least recently used first out), so a long sweep's memory
does not grow with its points. Equal keys give bit-identical samples: a cached study
equals an uncached one.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import os
import threading
import warnings
from collections import OrderedDict
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..drives import with_drives
from ..sample import Samples
from ..scene.contact import team_contacts
from ..scene.scenario import ArmSpec, Scenario

MAX_ARMS = 64  # arm models kept
MAX_STATES = 8  # trajectories of arm states kept
MAX_STATE_SAMPLES = 200_000  # a trajectory longer than this is not kept (memory)


class _Lru:
    """A small least-recently-used map with hit and miss counts."""

    def __init__(self, size: int) -> None:
        self.size, self.items = size, OrderedDict[Any, Any]()
        self.hits = self.misses = 0

    def get(self, key: Any) -> Any:
        if key in self.items:
            self.items.move_to_end(key)
            self.hits += 1
            return self.items[key]
        self.misses += 1
        return None

    def put(self, key: Any, value: Any) -> None:
        self.items[key] = value
        self.items.move_to_end(key)
        while len(self.items) > self.size:
            self.items.popitem(last=False)


_ARMS = _Lru(MAX_ARMS)
_STATES = _Lru(MAX_STATES)
_DIGESTS: dict[tuple[str, int, int, int], str] = {}  # (path, mtime, size, inode) -> sha256


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (kept while its modification time and size stay)."""
    name = os.fspath(path)
    st = os.stat(name)
    key = (name, st.st_mtime_ns, st.st_size, st.st_ino)
    if key not in _DIGESTS:
        if len(_DIGESTS) > 4096:
            _DIGESTS.clear()
        _DIGESTS[key] = hashlib.sha256(Path(name).read_bytes()).hexdigest()
    return _DIGESTS[key]


def _array(x: Any) -> Any:
    if x is None:
        return None
    a = np.asarray(x, dtype=float)
    return (a.shape, a.tobytes())


def arm_key(spec: ArmSpec, path: str, where: str) -> tuple:
    """What an `ArmModel` depends on, except its torque limit and grasp."""
    return (spec.name, str(spec.urdf), file_digest(spec.urdf), spec.ee_frame,
            tuple(sorted(spec.locked_joints.items())), spec.placement_joint,
            _array(spec.position), _array(spec.base_rpy_deg), bool(spec.damping),
            _array(spec.ik_seed), tuple(spec.massless_links), str(path), where)


def _with_spec(base: Any, spec: ArmSpec) -> Any:
    """The cached model with ``spec``'s torque limit and grasp (a shallow copy)."""
    arm = copy.copy(base)
    arm.spec = spec
    arm.set_limits(spec)
    return arm


_LAST = threading.local()  # the last scenario's arms, per thread (a study asks twice)


def cached_arms(scenario: Scenario, keys: list[tuple] | None = None) -> tuple[Any, ...]:
    """`allocator.arms.tracking.load_arms` through the model cache (same models, same errors).

    ``keys``: the arms' `arm_key`, if already made. The same scenario object (frozen) asked
    again gets the same arms: a sweep point's states and its study ask once each.
    """
    from .model import ArmModel
    from .states import check_arm

    keys = keys or [arm_key(a, scenario.path, f"arms[{i}]") for i, a in enumerate(scenario.arms)]
    last = getattr(_LAST, "arms", None)
    if last is not None and last[0] is scenario and last[1] == keys:
        _ARMS.hits += len(keys)
        return last[2]
    out = []
    for i, spec in enumerate(scenario.arms):
        where = f"arms[{i}]"
        key = keys[i]
        base = _ARMS.get(key)
        if base is None:
            base = ArmModel(spec, path=scenario.path, where=where)
            _ARMS.put(key, base)
        out.append(check_arm(scenario, i, _with_spec(base, spec)))  # as load_arms checks
    _LAST.arms = (scenario, keys, tuple(out))
    return _LAST.arms[2]


def _trajectory_key(scenario: Scenario) -> tuple:
    out = []
    for f in dataclasses.fields(scenario.trajectory):
        v = getattr(scenario.trajectory, f.name)
        out.append((f.name, _array(v) if isinstance(v, np.ndarray) else v))
    return tuple(out)


def states_key(scenario: Scenario, rate: float | None, keys: list[tuple] | None = None
               ) -> tuple:
    """What the arm states depend on: everything but the object's mass, inertia and limits.

    ``keys``: the arms' `arm_key`, if already made.
    """
    keys = keys or [arm_key(a, scenario.path, f"arms[{i}]") for i, a in enumerate(scenario.arms)]
    arms = tuple(k + (_array(a.grasp_point), _array(a.grasp_rpy_deg))
                 for k, a in zip(keys, scenario.arms))
    hz = float(rate or scenario.trajectory.sample_rate)
    return (arms, _trajectory_key(scenario), hz, _array(scenario.gravity), scenario.task_space)


class _States(NamedTuple):
    samples: Samples
    motion: Any  # the object's motion at the samples (for h_o^d)
    caught: list[warnings.WarningMessage]


def cached_samples(scenario: Scenario, rate: float | None = None) -> Samples:
    """`allocator.arms.states.build_samples(scenario, rate)` through the caches.

    Same samples and errors as `build_samples`; the warnings it gave are given again.
    """
    from ..scene.trajectory import motion_at
    from .states import build_samples
    from .tracking import _check_finite, check_rate

    check_rate(rate)
    keys = [arm_key(a, scenario.path, f"arms[{i}]") for i, a in enumerate(scenario.arms)]
    key = states_key(scenario, rate, keys)
    hit: _States | None = _STATES.get(key)
    if hit is None:
        arms = cached_arms(scenario, keys)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            samples = build_samples(scenario, rate, arms=arms, drives=False)
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if len(samples) <= MAX_STATE_SAMPLES:
            with np.errstate(all="ignore"):
                motion = motion_at(scenario.trajectory, samples.t)  # as build_samples
            _STATES.put(key, _States(samples, motion, list(caught)))
        return with_drives(samples, [a.drive for a in arms])
    for w in hit.caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    m = hit.motion
    from ..spatial import object_wrench

    with np.errstate(over="ignore", invalid="ignore"):
        inertia_world = m.rotation @ scenario.object.inertia @ m.rotation.transpose(0, 2, 1)
        wrench = object_wrench(scenario.object.mass, inertia_world, m.accel, m.omega,
                               m.omega_dot, scenario.gravity, scenario.d)
    _check_finite(scenario, hit.samples.t, "object wrench h_o^d", wrench)
    arms = cached_arms(scenario, keys)  # the limits' checks, and τ_max
    contacts = team_contacts(scenario.arms, m.rotation)  # not in the key: made again
    return with_drives(dataclasses.replace(hit.samples, wrench_object=wrench, contacts=contacts),
                       [a.drive for a in arms])


def cache_info() -> dict[str, int]:
    """Hits and misses of both caches in this process."""
    return {"arms_hits": _ARMS.hits, "arms_misses": _ARMS.misses,
            "states_hits": _STATES.hits, "states_misses": _STATES.misses}


def clear() -> None:
    """Empty both caches (and the file digests); their counts start again at 0."""
    for c in (_ARMS, _STATES):
        c.items.clear()
        c.hits = c.misses = 0
    _DIGESTS.clear()
    _LAST.__dict__.clear()
    _LAST.__dict__.clear()
