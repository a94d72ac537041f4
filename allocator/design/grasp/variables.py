"""The grasp variables z: where on the box each free arm holds it.

Each free arm i slides its grasp point r_i along the face of the object's box it
holds (an edge in the plane), and optionally turns its grasp frame about the
object's y axis by θ_i (planar only). z stacks, per free arm, the slide
coordinates s_i [m] (object frame), then θ_i [rad]; its bounds keep every grasp
point on its face (an optional margin from the ends) and |θ_i| ≤ θ_max.
`grasp_design` reads the faces from the scenario; `GraspDesign.apply` writes a z
back into it, and `GraspDesign.symbolic_grasps` gives r_i(z) and the grasp
rotation as CasADi expressions for the NLP of :mod:`allocator.design.grasp.optimise`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import casadi as cs
import numpy as np

from ...arms.symbolic import rpy_matrix_sx
from ...errors import AllocatorError
from ...scene.contact import refuse_contacts
from ...scene.scenario import Scenario, rpy_matrix

ON_FACE_TOL = 1e-6  # |r_j| ≥ (1 − tol) · half_j: the grasp point is on that face


@dataclass(frozen=True)
class GraspEdge:
    """One free arm's grasp: on the face ``side`` · half-size along ``normal_axis``.

    Attributes:
        arm: index of the arm in the scenario. name: its name.
        normal_axis: object-frame axis normal to the face (0 x, 1 y, 2 z).
        side: +1 or −1.
        slide_axes: object-frame axes along which the grasp point moves.
        lower, upper: bounds of the slide coordinates [m], object frame.
    """

    arm: int
    name: str
    normal_axis: int
    side: float
    slide_axes: tuple[int, ...]
    lower: np.ndarray
    upper: np.ndarray


@dataclass(frozen=True)
class GraspDesign:
    """The grasp variables z: per free arm its slide coordinates [m], then θ_i [rad].

    θ_i is there only with ``angle_max`` (planar only: the grasp frame turns about
    the object's y axis).
    """

    edges: tuple[GraspEdge, ...]
    half_size: np.ndarray  # (3,) [m]
    angle_max: float | None = None  # [rad]

    @property
    def per_arm(self) -> int:
        """Variables per free arm."""
        return len(self.edges[0].slide_axes) + (1 if self.angle_max else 0)

    @property
    def n(self) -> int:
        """Number of variables, the length of z."""
        return self.per_arm * len(self.edges)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of z."""
        lo, hi = [], []
        for e in self.edges:
            lo += list(e.lower) + ([-self.angle_max] if self.angle_max else [])
            hi += list(e.upper) + ([self.angle_max] if self.angle_max else [])
        return np.array(lo), np.array(hi)

    def of(self, scenario: Scenario) -> np.ndarray:
        """Z of the scenario's own grasps (angles 0)."""
        z = []
        for e in self.edges:
            z += [float(scenario.arms[e.arm].grasp_point[a]) for a in e.slide_axes]
            z += [0.0] if self.angle_max else []
        return np.array(z)

    def labels(self) -> tuple[str, ...]:
        """One label per entry of z, e.g. ``arm1.z [m]``."""
        out = []
        for e in self.edges:
            out += [f"{e.name}.{'xyz'[a]} [m]" for a in e.slide_axes]
            out += [f"{e.name}.θ [rad]"] if self.angle_max else []
        return tuple(out)

    def apply(self, scenario: Scenario, z: np.ndarray,
              ik_seeds: dict[str, np.ndarray] | None = None) -> Scenario:
        """The scenario with the grasps z (and, optionally, new IK seeds per arm name)."""
        z = np.asarray(z, float).reshape(len(self.edges), self.per_arm)
        arms = list(scenario.arms)
        for e, zi in zip(self.edges, z, strict=True):
            a = arms[e.arm]
            point = a.grasp_point.copy()
            point[e.normal_axis] = e.side * self.half_size[e.normal_axis]
            point[list(e.slide_axes)] = zi[:len(e.slide_axes)]
            rpy = a.grasp_rpy_deg.copy()
            if self.angle_max:
                rpy[1] += math.degrees(zi[-1])
            arms[e.arm] = dataclasses.replace(a, grasp_point=point, grasp_rpy_deg=rpy)
        for i, a in enumerate(arms):
            if ik_seeds and a.name in ik_seeds:
                arms[i] = dataclasses.replace(a, ik_seed=np.asarray(ik_seeds[a.name], float))
        return dataclasses.replace(scenario, arms=tuple(arms))

    def symbolic_grasps(self, scenario: Scenario, z: cs.MX) -> cs.MX:
        """(12 · N_free,) per free arm r_i (3) and the grasp rotation in the object frame (9)."""
        out: list[Any] = []
        zz = cs.reshape(z, self.per_arm, len(self.edges))
        for j, e in enumerate(self.edges):
            a = scenario.arms[e.arm]
            r = [cs.MX(float(v)) for v in a.grasp_point]
            r[e.normal_axis] = cs.MX(e.side * self.half_size[e.normal_axis])
            for m, ax in enumerate(e.slide_axes):
                r[ax] = zz[m, j]
            rpy: Any = cs.MX(np.radians(a.grasp_rpy_deg))
            if self.angle_max:
                rpy = rpy + cs.vertcat(0, zz[self.per_arm - 1, j], 0)
            out += [cs.vertcat(*r), cs.vec(rpy_matrix_sx(rpy))]
        return cs.vertcat(*out)


def grasp_design(scenario: Scenario, arms: tuple[str, ...] | None = None,
                 angle_max_deg: float | None = None, margin: float = 0.0) -> GraspDesign:
    """The grasp variables of ``arms`` (default: all), each on the box face it holds now.

    A grasp on a corner belongs to the face its grasp frame's x axis (the
    approach direction) points into.

    Args:
        scenario: needs a box object; in the plane, grasps slide within the x–z plane.
        arms: names of the arms free to move; the others keep their grasps.
        angle_max_deg: if given, each free grasp frame may also turn by ±this [deg]
            about the object's y axis (planar, grasp rpy with roll = yaw = 0).
        margin: keep the grasp point this far from the ends of its edge [m].

    Raises:
        AllocatorError: no box, a grasp not on a face or on a corner, unknown arm.
    """
    refuse_contacts(scenario, "the grasp design (design --goal grasp)")
    if scenario.object.size is None:
        raise AllocatorError("grasp design needs the object as a box ([object] box = ...)")
    half = np.array(scenario.object.size) / 2  # [m]
    names = [a.name for a in scenario.arms]
    chosen = names if arms is None else list(arms)
    axes = (0, 2) if scenario.task_space == "planar" else (0, 1, 2)
    if angle_max_deg is not None and scenario.task_space != "planar":
        raise AllocatorError("grasp angles are designed in the plane only")
    edges = []
    for name in chosen:
        if name not in names:
            raise AllocatorError(f"unknown arm '{name}'; arms are {', '.join(names)}")
        i = names.index(name)
        a = scenario.arms[i]
        ratio = np.array([abs(a.grasp_point[j]) / half[j] for j in axes])
        on = [ax for ax, rho in zip(axes, ratio, strict=True) if rho >= 1 - ON_FACE_TOL]
        if len(on) > 1:  # a corner: the face the gripper approaches, against its normal
            approach = rpy_matrix(a.grasp_rpy_deg)[:, 0]  # grasp frame x axis, object frame
            dots = np.array([np.sign(a.grasp_point[ax]) * approach[ax] for ax in on])
            if np.sum(dots <= dots.min() + 1e-6) == 1:
                on = [on[int(np.argmin(dots))]]
        if len(on) != 1:
            raise AllocatorError(
                f"arm '{name}' grasps {a.grasp_point.tolist()} m, "
                + ("not on a face of the box" if not on else "on a corner of the box, and its "
                   "grasp frame's x axis does not point into one face")
                + f" (half-size {half.tolist()} m); move it onto one face")
        if angle_max_deg is not None and (a.grasp_rpy_deg[0] != 0 or a.grasp_rpy_deg[2] != 0):
            raise AllocatorError(f"arm '{name}': grasp angles need grasp rpy_deg = [0, p, 0]")
        slide = tuple(ax for ax in axes if ax != on[0])
        lo = np.array([-half[ax] + margin for ax in slide])
        hi = np.array([half[ax] - margin for ax in slide])
        if np.any(lo > hi):
            raise AllocatorError(f"margin {margin} m leaves no room on arm '{name}''s edge")
        edges.append(GraspEdge(i, name, on[0], float(np.sign(a.grasp_point[on[0]])), slide,
                               lo, hi))
    if not edges:
        raise AllocatorError("no arm is free to move")
    return GraspDesign(tuple(edges), half,
                       None if angle_max_deg is None else math.radians(angle_max_deg))
