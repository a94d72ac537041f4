"""Symbolic backend ``adam``: ``adam.casadi.KinDynComputations`` on the arm's URDF.

adam is a floating-base library. The arm's fixed base is its restriction to a
base at the identity, with zero base twist and acceleration: the joint block
M[6:, 6:] of the mass matrix and the joint rows of the bias force h[6:] are the
fixed-base M(q) and C(q, q̇) q̇ + g(q). With the base at the identity, adam's
MIXED representation (frame origin velocity and angular velocity, both in the
base axes) is Pinocchio's LOCAL_WORLD_ALIGNED, so J = J_adam[:, 6:].

adam has no reduced model, so the URDF is rewritten before adam reads it, to
give the model that :class:`ArmModel` gives:

- a locked joint at value v becomes two fixed joints: its own origin, then its
  motion at v (Rot(axis, v), or axis·v for a prismatic joint). adam would
  otherwise fix a joint missing from its joint list at 0.
- a massless link loses its own inertia only, as in :class:`ArmModel`, which
  removes the link's ``<inertial>`` before Pinocchio merges fixed-joint links.
- ``<mimic>`` needs nothing: Pinocchio (``mimic=False``, ArmModel's default)
  and adam both treat a mimic joint as an independent joint, and the
  scenarios lock the OpenMANIPULATOR-X and Panda fingers.

Damping is added by :mod:`allocator.arms.symbolic`; the armature (rotor inertia)
that Pinocchio's rnea and crba include is added here from the arm's model.
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING

import casadi as cs
import numpy as np
from adam.casadi import KinDynComputations
from adam.core.constants import Representations

from ..errors import FrameNotFound, ScenarioError
from ..scene.scenario import rpy_matrix

if TYPE_CHECKING:
    from .model import ArmModel

RPY_ROUND_TRIP = 1e-13  # largest accepted error of a rewritten joint rotation


def build_raw(arm: ArmModel, gravity_in_base: np.ndarray, q: cs.SX, dq: cs.SX,
              ddq: cs.SX) -> tuple[cs.SX, cs.SX, cs.SX, cs.SX, cs.SX]:
    """(position_in_base, rotation_to_base, jacobian_in_base, M, τ_rnea) as SX."""
    urdf = reduced_urdf(arm)
    gravity = np.concatenate([np.asarray(gravity_in_base, float), np.zeros(3)])  # [m/s²]
    kd = KinDynComputations(urdf, list(arm.joint_names), gravity=gravity)
    kd.set_frame_velocity_representation(Representations.MIXED_REPRESENTATION)
    model = kd.rbdalgos.model
    frame = arm.spec.ee_frame
    if frame not in model.links and frame not in model.frames:
        raise FrameNotFound(f"{arm.spec.urdf.name} (adam reads links only)", frame,
                            [*model.links, *model.frames])
    base = np.eye(4)  # the arm's base frame; symbolic.py places it in the world
    H = kd.forward_kinematics_fun(frame)(base, q)
    J = kd.jacobian_fun(frame)(base, q)[:, 6:]
    armature = cs.diag(cs.DM(arm.model.armature))
    M = kd.mass_matrix_fun()(base, q)[6:, 6:] + armature
    h = kd.bias_force_fun()(base, q, np.zeros(6), dq)[6:]  # C q̇ + g [N·m]
    return H[:3, 3], H[:3, :3], J, M, cs.mtimes(M, ddq) + h


def reduced_urdf(arm: ArmModel) -> str:
    """The arm's URDF with its locked joints fixed at their values and massless links zeroed."""
    spec = arm.spec
    root = ET.parse(spec.urdf).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for j in arm.joint_names:
        kind = joints[j].get("type")
        if kind != "revolute":
            raise ScenarioError(
                "", f"arm '{spec.name}' joint '{j}'",
                f"the adam backend handles free revolute joints only, not {kind}: adam-robotics "
                f"{importlib.metadata.version('adam-robotics')} builds a 12-row motion subspace "
                f"for prismatic joints in CasADi; lock the joint or use the pinocchio backend")
    for link in spec.massless_links:
        _zero_inertial(root.find(f"link[@name='{link}']"))
    for j, value in spec.locked_joints.items():
        _lock(root, joints[j], value)
    for dynamics in root.iter("dynamics"):  # e.g. the Panda's D, K, mu_*: unknown to URDF
        for key in set(dynamics.attrib) - {"damping", "friction"}:
            del dynamics.attrib[key]
    return ET.tostring(root, encoding="unicode")


def _zero_inertial(link: ET.Element | None) -> None:
    inertial = None if link is None else link.find("inertial")
    if inertial is None:
        return
    for tag in ("mass", "inertia"):
        el = inertial.find(tag)
        if el is not None:
            for key in el.attrib:
                el.set(key, "0")


def _lock(root: ET.Element, joint: ET.Element, value: float) -> None:
    """Turn ``joint`` into fixed joint(s) that put its child where the joint at ``value`` does."""
    kind, name = joint.get("type"), str(joint.get("name"))
    axis_el = joint.find("axis")
    axis = np.array([1.0, 0.0, 0.0]) if axis_el is None else _floats(axis_el.get("xyz"))
    axis = axis / np.linalg.norm(axis)
    if kind in ("revolute", "continuous"):
        xyz, rotation = np.zeros(3), _axis_angle(axis, value)
    elif kind == "prismatic":
        xyz, rotation = axis * value, np.eye(3)  # [m]
    else:
        raise ScenarioError("", f"locked joint '{name}'",
                            f"only revolute and prismatic joints can be locked, not {kind}")
    for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
        for el in joint.findall(tag):
            joint.remove(el)
    joint.set("type", "fixed")
    if value == 0.0:
        return
    child = joint.find("child")
    if child is None:
        raise ScenarioError("", f"locked joint '{name}'", "has no <child> link")
    moved = f"{name}__at_locked_value"
    ET.SubElement(root, "link", name=moved)
    motion = ET.SubElement(root, "joint", name=f"{name}__motion", type="fixed")
    ET.SubElement(motion, "origin", xyz=_text(xyz), rpy=_text(_rpy(rotation, name)))
    ET.SubElement(motion, "parent", link=moved)
    ET.SubElement(motion, "child", link=str(child.get("link")))
    child.set("link", moved)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _rpy(R: np.ndarray, joint: str) -> np.ndarray:
    """Roll-pitch-yaw [rad] with R = Rz(yaw) Ry(pitch) Rx(roll)."""
    c = np.hypot(R[0, 0], R[1, 0])
    pitch = np.arctan2(-R[2, 0], c)
    if c > 1e-9:
        roll, yaw = np.arctan2(R[2, 1], R[2, 2]), np.arctan2(R[1, 0], R[0, 0])
    else:  # pitch = ±90°: only roll ± yaw is defined; take yaw = 0
        roll, yaw = np.arctan2(-R[1, 2], R[1, 1]), 0.0
    rpy = np.array([roll, pitch, yaw])
    err = np.abs(rpy_matrix(np.degrees(rpy)) - R).max()
    if err > RPY_ROUND_TRIP:
        raise ScenarioError("", f"locked joint '{joint}'",
                            f"its rotation has no accurate roll-pitch-yaw (error {err:.2g}); "
                            f"use the pinocchio backend")
    return rpy


def _floats(text: str | None) -> np.ndarray:
    return np.array([float(x) for x in (text or "0 0 0").split()])


def _text(v: np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in v)
