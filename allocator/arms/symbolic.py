"""Symbolic arm kinematics and dynamics as CasADi functions, for the design programs.

For arm i with free joints q_i (n of them) and its base placed in the world by
(R_b, p_b) (``ArmModel.rotation_base_to_world``, ``position_base_in_world``):

- ``fk(q) -> (p, R)``: the grasp (end-effector) frame in the world,
  p = R_b p_base(q) + p_b [m], R = R_b R_base(q);
- ``jacobian(q) -> J``: the 6×n world-aligned Jacobian (linear rows first),
  J = diag(R_b, R_b) J_base(q) with J_base Pinocchio's LOCAL_WORLD_ALIGNED one;
- ``mass_matrix(q) -> M`` [kg·m², kg·m, kg];
- ``tau_bias(q, q̇, q̈) -> τ'`` [N·m], τ' = M q̈ + C q̇ + g + D q̇, gravity taken in the
  base frame as R_bᵀ g_world, exactly as :meth:`ArmModel.bias_torque`;
- :func:`grasp_pose_function`, the target pose of a grasp frame from the
  object's pose and the grasp offset, as in ``states.grasp_targets``.

Two backends build the raw base-frame expressions, and this module places them
in the world and adds D q̇:

- ``pinocchio``: ``pinocchio.casadi`` (used whenever it imports);
- ``adam``: ``adam.casadi.KinDynComputations`` from the same URDF.

The functions are SX functions; call them with SX, MX or numbers.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import casadi as cs
import numpy as np

from ..errors import SolverNotFound
from ..scene.scenario import ArmSpec
from .model import ArmModel


class RawDynamics(NamedTuple):
    """A backend's SX expressions in the arm's base frame (gravity already in it).

    Backends return these five in this order as a plain tuple, so that they
    need not import this module.
    """

    position_in_base: cs.SX  # (3,) [m], grasp frame origin
    rotation_to_base: cs.SX  # (3, 3)
    jacobian_in_base: cs.SX  # (6, n), LOCAL_WORLD_ALIGNED in base axes, linear rows first
    mass_matrix: cs.SX  # (n, n), symmetric
    tau_rnea: cs.SX  # (n,) [N·m], M q̈ + C q̇ + g without damping


RawBuilder = Callable[[ArmModel, np.ndarray, cs.SX, cs.SX, cs.SX], tuple]
"""(arm, gravity_in_base [m/s²], q, q̇, q̈) -> RawDynamics."""

_MODULES = {  # backend → (module, why it may not import)
    "pinocchio": (".pinocchio_", "pinocchio.casadi does not import ({e}); the PyPI 'pin' wheels "
                  "are built without it, conda-forge's pinocchio has it"),
    "adam": (".adam_", "adam.casadi does not import ({e}); install 'adam-robotics[casadi]'"),
}
_BUILDERS: dict[str, RawBuilder] = {}
_MISSING: dict[str, str] = {}


def _load_backends() -> None:
    """Import the symbolic backends on first use (adam-robotics alone takes ~1 s to import)."""
    if _BUILDERS or _MISSING:
        return
    for name, (module, why) in _MODULES.items():
        try:
            _BUILDERS[name] = importlib.import_module(module, __package__).build_raw
        except ImportError as e:
            _MISSING[name] = why.format(e=e)


PREFERENCE = ("pinocchio", "adam")


def available_backends() -> tuple[str, ...]:
    """The backends that import here, in order of preference."""
    _load_backends()
    return tuple(b for b in PREFERENCE if b in _BUILDERS)


def missing_backends() -> dict[str, str]:
    """Each backend that does not import, with the reason."""
    _load_backends()
    return dict(_MISSING)


@dataclass(frozen=True)
class SymbolicArm:
    """CasADi functions of one arm, in world axes with its base placement applied."""

    name: str
    backend: str
    joint_names: tuple[str, ...]
    fk: cs.Function  # q -> (position_in_world (3,) [m], rotation_to_world (3, 3))
    jacobian: cs.Function  # q -> J (6, n), world-aligned, linear rows first
    mass_matrix: cs.Function  # q -> M (n, n)
    tau_bias: cs.Function  # (q, dq, ddq) -> τ' (n,) [N·m]

    @property
    def n(self) -> int:
        """Number of free joints."""
        return len(self.joint_names)


def symbolic_arm(arm: ArmModel | ArmSpec, gravity_in_world: np.ndarray,
                 backend: str | None = None) -> SymbolicArm:
    """CasADi fk, J, M and τ' of one arm.

    Args:
        arm: the arm, as built by :class:`ArmModel` (or its spec).
        gravity_in_world: (3,) [m/s²].
        backend: ``"pinocchio"``, ``"adam"``, or None for the first available.

    Raises:
        SolverNotFound: the backend is unknown or does not import.
    """
    if not isinstance(arm, ArmModel):
        arm = ArmModel(arm)
    name = backend or next(iter(available_backends()), "")
    _load_backends()
    if name not in _BUILDERS:
        hint = "; ".join(f"{k}: {v}" for k, v in _MISSING.items())
        raise SolverNotFound(name or "any symbolic backend", available_backends(), hint)
    R_b = arm.rotation_base_to_world
    p_b = arm.position_base_in_world  # [m]
    g_base = R_b.T @ np.asarray(gravity_in_world, float)  # [m/s²]
    n = arm.n
    q, dq, ddq = cs.SX.sym("q", n), cs.SX.sym("dq", n), cs.SX.sym("ddq", n)
    raw = RawDynamics(*_BUILDERS[name](arm, g_base, q, dq, ddq))
    Rb = cs.DM(R_b)
    position = cs.mtimes(Rb, raw.position_in_base) + cs.DM(p_b)
    rotation = cs.mtimes(Rb, raw.rotation_to_base)
    J = cs.vertcat(cs.mtimes(Rb, raw.jacobian_in_base[:3, :]),
                   cs.mtimes(Rb, raw.jacobian_in_base[3:, :]))
    tau = raw.tau_rnea + cs.DM(arm.model.damping) * dq  # [N·m]
    opts = {"cse": True}
    return SymbolicArm(
        name=arm.name, backend=name, joint_names=tuple(arm.joint_names),
        fk=cs.Function(f"{arm.name}_fk", [q], [position, rotation], ["q"],
                       ["position_in_world", "rotation_to_world"], opts),
        jacobian=cs.Function(f"{arm.name}_J", [q], [J], ["q"], ["J"], opts),
        mass_matrix=cs.Function(f"{arm.name}_M", [q], [raw.mass_matrix], ["q"], ["M"], opts),
        tau_bias=cs.Function(f"{arm.name}_tau_bias", [q, dq, ddq], [tau],
                             ["q", "dq", "ddq"], ["tau_bias"], opts),
    )


def rpy_matrix_sx(rpy_rad: cs.SX) -> cs.SX:
    """R = Rz(yaw) Ry(pitch) Rx(roll), as ``scenario.rpy_matrix`` but in radians (SX or MX)."""
    r, p, y = rpy_rad[0], rpy_rad[1], rpy_rad[2]
    cr, sr, cp, sp, cy, sy = cs.cos(r), cs.sin(r), cs.cos(p), cs.sin(p), cs.cos(y), cs.sin(y)
    Rx = cs.vertcat(cs.horzcat(1, 0, 0), cs.horzcat(0, cr, -sr), cs.horzcat(0, sr, cr))
    Ry = cs.vertcat(cs.horzcat(cp, 0, sp), cs.horzcat(0, 1, 0), cs.horzcat(-sp, 0, cp))
    Rz = cs.vertcat(cs.horzcat(cy, -sy, 0), cs.horzcat(sy, cy, 0), cs.horzcat(0, 0, 1))
    return cs.mtimes([Rz, Ry, Rx])


def grasp_pose_function() -> cs.Function:
    """Target pose of a grasp frame: (p_o, R_o, r, rpy) -> (p_o + R_o r, R_o R(rpy)).

    Inputs: the object's CoM position [m] and rotation in the world, the grasp
    point r in the object frame [m], and the grasp frame's roll-pitch-yaw in
    the object frame [rad]. Outputs the grasp frame's position [m] and
    rotation in the world, as ``states.grasp_targets`` does.
    """
    p_o, R_o = cs.SX.sym("position_object_in_world", 3), cs.SX.sym("rotation_object_to_world", 3, 3)
    r, rpy = cs.SX.sym("grasp_point_in_object", 3), cs.SX.sym("grasp_rpy_rad", 3)
    return cs.Function("grasp_pose", [p_o, R_o, r, rpy],
                       [p_o + cs.mtimes(R_o, r), cs.mtimes(R_o, rpy_matrix_sx(rpy))],
                       ["position_object_in_world", "rotation_object_to_world",
                        "grasp_point_in_object", "grasp_rpy_rad"],
                       ["position_in_world", "rotation_to_world"])
