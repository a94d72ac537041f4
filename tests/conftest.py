"""Shared fixtures (the paper scenario, its samples, a Panda arm spec) and Hypothesis profiles.

Profiles: ``ci`` is derandomised (the same examples every run, no example database),
so a CI failure replays exactly; ``dev`` explores (random examples, failures kept in
the local database and replayed first). ``ci`` is chosen when the environment
variable CI is set (CI services set CI=true), ``dev`` otherwise; HYPOTHESIS_PROFILE
names one explicitly. A test's own ``@settings(max_examples=...)`` keeps its count in
both profiles.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

from allocator.arms.states import build_samples
from allocator.scene.scenario import ArmSpec, load_scenario

from .problems import PAPER

settings.register_profile("ci", derandomize=True, database=None, max_examples=50,
                          deadline=None, print_blob=True)
settings.register_profile("dev", derandomize=False, max_examples=100, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI")
                                                               else "dev"))


@pytest.fixture(scope="session")
def paper_scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="session")
def paper_samples(paper_scenario):
    return build_samples(paper_scenario)


@pytest.fixture(scope="session")
def panda_spec() -> ArmSpec:
    from allocator.scene.models import example_robot_urdf

    return ArmSpec(
        name="panda", urdf=example_robot_urdf("panda"), ee_frame="panda_hand",
        locked_joints={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
        placement_joint=None, position=np.array([0.0, 0.0, 0.0]),
        base_rpy_deg=np.array([0.0, 0.0, 30.0]), grasp_point=np.zeros(3),
        grasp_rpy_deg=np.zeros(3), torque_limit=np.array([87, 87, 87, 87, 12, 12, 12.0]),
        damping=True, ik_seed=np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8]),
    )
