"""Shared fixtures: the paper scenario, its samples, and a Panda arm spec."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from allocator.arms.states import build_samples
from allocator.scene.scenario import ArmSpec, load_scenario

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "problems" / "paper_omx4.toml"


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
