"""The independent physics check in MuJoCo.

MuJoCo's model against Pinocchio's, and MuJoCo's forward dynamics against the plan,
including allocations that must fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from allocator.arms.model import ArmModel  # noqa: E402
from allocator.arms.states import build_samples  # noqa: E402
from allocator.check.model import MujocoSettings, build_model  # noqa: E402
from allocator.check.validate import (  # noqa: E402
    forward,
    joint_torques,
    least_squares_allocation,
    set_state,
    validate,
)
from allocator.errors import AllocatorError, ScenarioError  # noqa: E402
from allocator.scene.trajectory import object_motion  # noqa: E402
from allocator.spatial import grasp_matrix, net_wrench  # noqa: E402

RATE = 2.0  # [Hz] a coarse plan keeps these tests fast; IK stays on its branch

# Tolerances of this file, one table. "exact": the two engines evaluate the same
# rigid-body equations, so only rounding separates them.
TOL = {
    "exact": 1e-9,  # MuJoCo qacc vs Pinocchio RNEA [N·m], masses [kg]
    "free": 1e-9,  # welds off: planned q̈ vs MuJoCo's [rad/s²], object vs g [m/s²]
    "check": 1e-6,  # validate(): relative, refined welds (measured ~1e-8); written here,
    # never imported from check/validate.py, so loosening the code cannot loosen the test
    "slightly_wrong": 1e-3,  # an allocation scaled by 1 + this must fail validate()
    "wrong": 1.0,  # a wrong allocation must miss by more than this, relative
}

VARIANTS = {
    "paper": {},
    "locked_off_zero": {"locked_joints": {"joint1": 0.3, "gripper_left_joint": 0.015,
                                          "gripper_right_joint": -0.01}},
    "no_damping": {"damping": False},
    "massless_finger": {"massless_links": ("gripper_left_link",)},
}


def _variant(scenario, **changes):
    return dataclasses.replace(scenario, arms=tuple(dataclasses.replace(a, **changes)
                                                    for a in scenario.arms))


@pytest.fixture(scope="module")
def team_and_plan(paper_scenario):
    """Arms, MuJoCo model, a coarse plan and the object's motion for the paper scenario."""
    arms = tuple(ArmModel(a) for a in paper_scenario.arms)
    team = build_model(paper_scenario, arms)
    return arms, team, build_samples(paper_scenario, RATE, arms), object_motion(
        paper_scenario.trajectory, RATE)


@pytest.mark.parametrize("name", VARIANTS)
def test_model_matches_pinocchio_at_random_states(paper_scenario, name):
    """Welds off, random (q, q̇, τ): MuJoCo's q̈ satisfies Pinocchio's dynamics.

    τ = M q̈ + C q̇ + g + D q̇, and the moving masses agree, also for locked joints away
    from 0, no damping and a massless link.
    """
    scenario = _variant(paper_scenario, **VARIANTS[name])
    arms = tuple(ArmModel(a) for a in scenario.arms)
    team = build_model(scenario, arms)
    data = mujoco.MjData(team.model)
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = tuple(rng.uniform(a.lower, a.upper) for a in arms)
        dq = tuple(rng.normal(size=a.n) for a in arms)
        tau = tuple(rng.normal(size=a.n) for a in arms)  # [N·m]
        for qa, va, qi, dqi in zip(team.qpos_adr, team.dof_adr, q, dq, strict=True):
            data.qpos[qa], data.qvel[va] = qi, dqi
        data.qpos[team.object_qpos + 3] = 1.0
        res = forward(team, data, tau, welds=False)
        for arm, qi, dqi, ddq, t in zip(arms, q, dq, res.ddq, tau, strict=True):
            assert np.abs(arm.bias_torque(qi, dqi, ddq, scenario.gravity) - t).max() < TOL["exact"]
    for i, arm in enumerate(arms):
        pin_mass = sum(arm.model.inertias[j].mass for j in range(1, arm.model.njoints))
        assert abs(team.arm_moving_mass(i) - pin_mass) < TOL["exact"]


def test_total_mass_is_arms_plus_object(paper_scenario, team_and_plan):
    """Moving mass = Pinocchio's arms + m_o; the object's principal inertias are I_o's."""
    arms, team, _, _ = team_and_plan
    m = team.model
    moving = sum(m.body_mass[b] for b in range(m.nbody) if m.body_weldid[b] != 0)
    expected = paper_scenario.object.mass + sum(
        sum(a.model.inertias[j].mass for j in range(1, a.model.njoints)) for a in arms)
    assert abs(moving - expected) < TOL["exact"]
    ob = m.body("object").id
    assert np.allclose(np.sort(m.body_inertia[ob]),
                       np.sort(np.linalg.eigvalsh(paper_scenario.object.inertia)), atol=1e-12)


def test_without_welds_arms_follow_the_plan_under_their_own_torque(team_and_plan):
    """H = 0 and τ_i = τ'_i: each arm moves exactly as planned; the object falls at g."""
    arms, team, plan, motion = team_and_plan
    data = mujoco.MjData(team.model)
    for k in (0, len(plan) // 3, len(plan) - 1):
        set_state(team, data, tuple(x[k] for x in plan.q), tuple(x[k] for x in plan.dq),
                  motion, k)
        res = forward(team, data, tuple(b[k] for b in plan.tau_bias), welds=False)
        for ddq, planned in zip(res.ddq, plan.ddq, strict=True):
            assert np.abs(ddq - planned[k]).max() < TOL["free"]
        assert np.abs(res.object_accel - team.model.opt.gravity).max() < TOL["free"]
        assert np.abs(res.object_omega_dot).max() < TOL["free"]


def test_least_squares_allocation_carries_the_load_exactly(team_and_plan):
    """Σ G_i h_i = h_o^d at every sample."""
    _, _, plan, _ = team_and_plan
    for k in range(len(plan)):
        s = plan[k]
        h = least_squares_allocation(s)
        assert np.allclose(net_wrench(s.grasp_offsets, h), s.wrench_object, atol=1e-12)


def test_paper_scenario_agrees_with_mujoco(paper_scenario):
    """The paper's study at 5 samples: object, joint and weld errors within TOL["check"]."""
    r = validate(paper_scenario, samples=5)
    assert r.t.size == 5 and r.t[0] == 0.0 and r.t[-1] == pytest.approx(
        paper_scenario.trajectory.duration)
    assert r.passed, r.summary()
    assert r.max_relative_object < TOL["check"] and r.max_relative_joint < TOL["check"]
    assert r.max_relative_wrench < TOL["check"]
    # The welds' softness alone (one solve) is far from the rigid answer: refinement matters.
    assert r.max_relative_soft > 1e3 * r.max_relative


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_slightly_wrong_allocation_fails_the_default_tolerance(paper_scenario, sign):
    """An allocation scaled by 1 ± 1e-3 (a wrench 0.1 % off): validate() with its default must fail.

    The other direction of the check above: a loosened default tolerance passes
    physics errors far above the engines' agreement (~1e-8).
    """
    scale = 1.0 + sign * TOL["slightly_wrong"]
    r = validate(paper_scenario, samples=2, rate=RATE,
                 allocation=lambda s: scale * least_squares_allocation(s))
    assert not r.passed, r.summary()
    assert r.tolerance <= TOL["check"]
    assert r.max_relative > 10 * TOL["check"]


@pytest.mark.parametrize("scale", [1.1, -1.0])
def test_wrong_allocation_is_caught(paper_scenario, scale):
    """A scaled or sign-flipped allocation carries the wrong wrench: the check fails."""
    r = validate(paper_scenario, samples=3, rate=RATE,
                 allocation=lambda s: scale * least_squares_allocation(s))
    assert not r.passed
    assert r.max_relative_object > TOL["wrong"] and r.max_relative_joint > TOL["wrong"]


def test_a_force_moved_to_another_grasp_is_caught(paper_scenario):
    """Arm 2 takes arm 1's share too: MuJoCo turns the object, which the plan does not.

    The net force is right, the net moment is off by (r_2 − r_1) × f_1.
    """
    def moved(s):
        h = least_squares_allocation(s).copy()
        h[1] += h[0]
        h[0] = 0.0
        return h

    r = validate(paper_scenario, samples=3, rate=RATE, allocation=moved)
    assert not r.passed
    assert r.lever * r.object_angular_error.max() > TOL["wrong"] * r.object_scale


def test_internal_forces_change_no_acceleration_but_show_in_the_welds(paper_scenario):
    """Internal forces (null space of [G_1 … G_N]) change no acceleration.

    Same net wrench, different grasp wrenches: MuJoCo must move identically, and its weld
    forces must follow the new h, not the old one.
    """
    rng = np.random.default_rng(3)

    def squeeze(s):
        h = least_squares_allocation(s)
        G = np.hstack([grasp_matrix(r, s.d) for r in s.grasp_offsets])
        null = np.linalg.svd(G)[2][s.d:].T
        return h + 3.0 * (null @ rng.normal(size=null.shape[1])).reshape(h.shape)  # [N, N·m]

    r = validate(paper_scenario, samples=3, rate=RATE, allocation=squeeze)
    assert r.passed, r.summary()


def test_weld_forces_are_the_grasp_wrenches(team_and_plan):
    """MuJoCo's weld force on the object, per arm, equals G_i h_i; they sum to h_o^d."""
    _, team, plan, motion = team_and_plan
    data = mujoco.MjData(team.model)
    k = len(plan) // 2
    s = plan[k]
    h = least_squares_allocation(s)
    set_state(team, data, tuple(x[k] for x in plan.q), tuple(x[k] for x in plan.dq), motion, k)
    res = forward(team, data, joint_torques(s, h))
    got = res.object_wrenches[:, [0, 2, 4]]
    expected = np.array([grasp_matrix(r, 3) @ hi
                         for r, hi in zip(s.grasp_offsets, h, strict=True)])
    assert np.abs(got - expected).max() < 1e-6 * np.abs(expected).max()
    assert np.allclose(got.sum(axis=0), s.wrench_object, rtol=1e-6, atol=1e-9)


def test_refinement_converges_from_the_soft_answer(team_and_plan):
    """Error after p constraint solves falls with p (the proximal iteration contracts)."""
    _, team, plan, motion = team_and_plan
    data = mujoco.MjData(team.model)
    k = 5
    s = plan[k]
    tau = joint_torques(s, least_squares_allocation(s))
    errors = []
    for p in (1, 2, 3, 4):
        set_state(team, data, tuple(x[k] for x in plan.q), tuple(x[k] for x in plan.dq),
                  motion, k)
        res = forward(team, data, tau, passes=p)
        errors.append(np.linalg.norm(res.object_accel - motion.accel[k]))
    assert all(b < 0.1 * a for a, b in zip(errors[:-1], errors[1:], strict=True)), errors


def test_bad_arguments_raise_project_errors(paper_scenario):
    """Bad arguments raise the project's errors, naming what is wrong."""
    with pytest.raises(AllocatorError, match="samples"):
        validate(paper_scenario, samples=0)
    with pytest.raises(ScenarioError, match="DISCRETE"):
        build_model(paper_scenario, settings=MujocoSettings(integrator="discrete"))
    with pytest.raises(ScenarioError, match="solver or integrator"):
        build_model(paper_scenario, settings=MujocoSettings(solver="simplex"))


# --- a spatial team: two 6R arms (written here) hold a box that turns about all three axes ---

def _arm6_urdf() -> str:
    """A 6R arm with offset, tilted (rpy) inertias, URDF damping and a fixed tool frame."""
    links = [("base", 1.0, "0 0 0.05", "2e-3 2e-3 2e-3 0 0 0"),
             ("l1", 0.6, "0 0.01 0.1", "3e-3 3e-3 1e-3 1e-4 0 2e-4"),
             ("l2", 0.5, "0.12 0 0.01", "5e-4 4e-3 4e-3 0 1e-4 0"),
             ("l3", 0.4, "0.1 0.01 0", "4e-4 3e-3 3e-3 1e-4 0 0"),
             ("l4", 0.2, "0.02 0 0.01", "2e-4 3e-4 3e-4 0 0 2e-5"),
             ("l5", 0.2, "0.02 0.01 0", "2e-4 2e-4 3e-4 1e-5 0 0"),
             ("l6", 0.1, "0.02 0 0", "1e-4 1e-4 1e-4 0 0 0")]
    joints = [("j1", "base", "l1", "0 0 0.1", "0 0 1", 0.2),
              ("j2", "l1", "l2", "0 0 0.2", "0 1 0", 0.2),
              ("j3", "l2", "l3", "0.25 0 0", "0 1 0", 0.1),
              ("j4", "l3", "l4", "0.25 0 0", "1 0 0", 0.05),
              ("j5", "l4", "l5", "0.05 0 0", "0 1 0", 0.05),
              ("j6", "l5", "l6", "0.05 0 0", "1 0 0", 0.02)]
    out = ['<?xml version="1.0"?>', '<robot name="arm6">']
    for name, mass, com, inertia in links:
        ixx, iyy, izz, ixy, ixz, iyz = inertia.split()
        out.append(f'<link name="{name}"><inertial><origin xyz="{com}" rpy="0.1 -0.2 0.3"/>'
                   f'<mass value="{mass}"/><inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" '
                   f'ixy="{ixy}" ixz="{ixz}" iyz="{iyz}"/></inertial></link>')
    for name, parent, child, xyz, axis, damping in joints:
        out.append(f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
                   f'<child link="{child}"/><origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>'
                   f'<limit effort="100" lower="-3.1" upper="3.1" velocity="5"/>'
                   f'<dynamics damping="{damping}"/></joint>')
    out += ['<link name="tool"/>', '<joint name="tool_fixed" type="fixed"><parent link="l6"/>'
            '<child link="tool"/><origin xyz="0.05 0 0" rpy="0 0 0"/></joint>', '</robot>']
    return "\n".join(out)


@pytest.fixture(scope="module")
def spatial_scenario(tmp_path_factory):
    """Two 6R arms on either side of a 1 kg box moving on a circle and turning."""
    from allocator.scene.scenario import parse_scenario

    root = tmp_path_factory.mktemp("arm6")
    (root / "arm6.urdf").write_text(_arm6_urdf())
    seed = [0.0, -0.6, 1.2, 0.0, -0.6, 0.0]  # [rad] elbow up, wrist away from j5 = 0
    data = {
        "name": "spatial_pair", "task_space": "spatial", "gravity": [0.0, 0.0, -9.81],
        "object": {"mass": 1.0, "box": [0.2, 0.1, 0.1]},
        "trajectory": {"kind": "circle", "centre": [0.0, 0.0, 0.35], "radius": 0.03,
                       "angular_rate": 2.0, "plane": "xz", "duration": 1.0, "sample_rate": 20.0,
                       "rpy_deg": [5.0, -10.0, 8.0], "angular_velocity": [0.1, 0.2, 0.3]},
        "arms": [
            {"name": "a", "urdf": "arm6.urdf", "ee_frame": "tool",
             "placement": {"position": [-0.45, 0.0, 0.0]}, "grasp": {"point": [-0.1, 0.0, 0.0]},
             "torque_limit": 50.0, "ik_seed": seed},
            {"name": "b", "urdf": "arm6.urdf", "ee_frame": "tool",
             "placement": {"position": [0.45, 0.0, 0.0], "rpy_deg": [0.0, 0.0, 180.0]},
             "grasp": {"point": [0.1, 0.0, 0.0], "rpy_deg": [0.0, 0.0, 180.0]},
             "torque_limit": 50.0, "ik_seed": seed},
        ],
    }
    return parse_scenario(data, base_dir=root)


def test_spatial_team_agrees_with_mujoco(spatial_scenario):
    """Spatial (d = 6): the check passes for an exact allocation, fails for a scaled one."""
    r = validate(spatial_scenario, samples=5)
    assert r.passed, r.summary()
    wrong = validate(spatial_scenario, samples=3,
                     allocation=lambda s: 1.1 * least_squares_allocation(s))
    assert not wrong.passed and wrong.max_relative_object > TOL["wrong"]


def test_spatial_object_inertia_is_checked(spatial_scenario):
    """A MuJoCo object with 1.5 I_o, under torques planned for I_o, must not follow the plan.

    The turning box needs ω × I ω, so the angular dynamics are tested, not just the forces.
    """
    arms = tuple(ArmModel(a) for a in spatial_scenario.arms)
    plan = build_samples(spatial_scenario, None, arms)
    motion = object_motion(spatial_scenario.trajectory)
    heavy = dataclasses.replace(spatial_scenario, object=dataclasses.replace(
        spatial_scenario.object, inertia=1.5 * spatial_scenario.object.inertia))
    errors = []
    for scenario in (spatial_scenario, heavy):
        team = build_model(scenario, arms)
        data = mujoco.MjData(team.model)
        k = len(plan) // 2
        s = plan[k]
        set_state(team, data, tuple(x[k] for x in plan.q), tuple(x[k] for x in plan.dq),
                  motion, k)
        res = forward(team, data, joint_torques(s, least_squares_allocation(s)))
        errors.append(np.linalg.norm(res.object_omega_dot - motion.omega_dot[k]))  # [rad/s²]
    assert errors[0] < 1e-9 and errors[1] > 1e3 * max(errors[0], 1e-12)
