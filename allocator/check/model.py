"""A MuJoCo model of a scenario, built from the URDFs, for the independent physics check.

Only :mod:`allocator.check.validate` and this module import ``mujoco``. The model
holds:

- every arm, parsed from its URDF by MuJoCo's own importer, with its URDF
  viscous damping (zeroed if ``damping = false``), no armature, no friction
  loss, and its locked joints deleted after moving their child body to the
  locked value. That matches ``pinocchio.buildReducedModel`` in
  :mod:`allocator.arms.model`: a locked joint's links keep their mass, rigidly on
  the parent (the fingers on link 5). The base is placed at
  ``ArmModel.rotation_base_to_world`` / ``position_base_in_world``;
- the object, a free body whose frame is its CoM frame, with mass m_o and
  inertia I_o about the CoM in the object frame;
- one weld per arm between two sites: the arm's end-effector frame
  (``ArmSpec.ee_frame``) and the grasp frame on the object (``grasp_point``,
  ``grasp_rpy_deg``). Site welds hold the two frames coincident, so no
  ``relpose`` is needed, and static bodies are not fused, so every URDF link
  keeps its frame.

Geoms are deleted (contacts play no part), joint limits and contacts are
disabled: the plan does not use them. Weld softness is set by
:class:`MujocoSettings`. MuJoCo >= 3.7 is needed: older versions leave the
J̇ q̇ term out of weld constraints, which biases the accelerations of a moving
chain; ``diagexact`` needs >= 3.9 and is skipped before.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arms.model import ArmModel
from ..errors import AllocatorError, FrameNotFound, JointNotFound, ScenarioError
from ..scene.scenario import Scenario, rpy_matrix


@dataclass(frozen=True)
class MujocoSettings:
    """MuJoCo options of the check.

    The welds are soft: MuJoCo solves f = (A + R)⁻¹ (a_ref − a_u) with
    R_ii = (1 − d)/d · Â_ii, and the impedance d is capped at 0.9999
    (``mjMAXIMP``). One solve therefore misses the rigid answer by about
    R (A + R)⁻¹ (a_u − a_ref), which is large here because the light arms would
    accelerate hard under J_iᵀ h_i without the object. ``refine_passes`` > 1
    applies the proximal-point iteration F ← F + f: each pass re-solves with the
    constraint force of the previous passes applied as a generalised force, so
    A F → a_ref − a_u, the rigid (R → 0) limit, by MuJoCo's own J, M and bias.
    ``refine_passes = 1`` is MuJoCo's soft answer alone.
    """

    # Weld reference a_ref = −b J v − k r (+ J̇ v): the state is on the welds (r ~ 1e-11 m from
    # IK), so a slow spring (k ≈ 1/s²) keeps k r negligible; it does not soften the weld.
    solref: tuple[float, float] = (1.0, 1.0)  # weld time constant [s], damping ratio
    # d = dmin = dmax = 0.9999, the largest impedance MuJoCo allows, whatever the residual.
    solimp: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)
    diagexact: bool = True  # R from the exact diag(A) at the current state, not at qpos0
    solver: str = "NEWTON"
    tolerance: float = 1e-15
    iterations: int = 100
    integrator: str = "RK4"  # qacc of mj_forward does not depend on it; DISCRETE is refused
    refine_passes: int = 12
    refine_tol: float = 1e-13  # stop when a pass adds less than this share of the force

    def as_dict(self) -> dict[str, object]:
        """The settings by name, for reports."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class TeamModel:
    """A compiled MuJoCo model of a scenario and where each quantity lives in it.

    Attributes:
        model: the compiled ``mujoco.MjModel``.
        arm_names: per arm.
        qpos_adr, dof_adr: per arm, (n_i,) indices of its joints, in the order
            of ``ArmModel.joint_names``.
        object_qpos, object_dof: first qpos (7 entries: position, quaternion)
            and dof (6 entries: world linear, local angular) of the object.
        weld_ids: per arm, id of its weld equality.
        settings: the options used.
    """

    model: mujoco.MjModel
    arm_names: tuple[str, ...]
    qpos_adr: tuple[np.ndarray, ...]
    dof_adr: tuple[np.ndarray, ...]
    object_qpos: int
    object_dof: int
    weld_ids: tuple[int, ...]
    settings: MujocoSettings

    def arm_moving_mass(self, i: int) -> float:
        """Mass of arm i's links that move [kg] (welded to a joint, not to the world)."""
        m = self.model
        prefix = self.arm_names[i] + "/"
        return float(sum(m.body_mass[b] for b in range(m.nbody)
                         if m.body(b).name.startswith(prefix) and m.body_weldid[b] != 0))


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _matrix_from_quat(q: np.ndarray) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, float) / np.linalg.norm(q))
    return R.reshape(3, 3)


def _lock(spec: mujoco.MjSpec, joint: mujoco.MjsJoint, value: float) -> None:
    """Move the joint's body to ``value`` [rad or m] and delete the joint."""
    body = joint.parent
    R = _matrix_from_quat(body.quat)
    axis = np.asarray(joint.axis, float) / np.linalg.norm(joint.axis)
    if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
        body.pos = np.asarray(body.pos) + R @ (axis * value)
    else:  # hinge about ``axis`` through the joint position p (body frame)
        dq = np.zeros(4)
        mujoco.mju_axisAngle2Quat(dq, axis, value)
        p = np.asarray(joint.pos, float)
        body.pos = np.asarray(body.pos) + R @ (p - _matrix_from_quat(dq) @ p)
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, np.asarray(body.quat, float), dq)
        body.quat = q
    spec.delete(joint)


def _arm_spec(arm: ArmModel, where: str) -> mujoco.MjSpec:
    a = arm.spec
    try:
        child = mujoco.MjSpec.from_file(str(a.urdf))
    except ValueError as e:
        raise ScenarioError("", f"{where}.urdf", f"MuJoCo cannot read {a.urdf}: {e}") from e
    child.compiler.fusestatic = False
    for element in [*child.geoms, *child.meshes]:
        child.delete(element)
    names = [j.name for j in child.joints]
    for link in a.massless_links:
        b = child.body(link)
        if b is None:
            raise FrameNotFound(a.urdf.name, link, [x.name for x in child.bodies])
        # its own inertia only, as ArmModel (allocator.arms.urdf)
        b.mass, b.inertia, b.ipos = 0.0, np.zeros(3), np.zeros(3)
        b.fullinertia = np.array([np.nan, 0, 0, 0, 0, 0])  # unset: use the zero diagonal
        b.explicitinertial = True
    for jname, value in a.locked_joints.items():
        j = child.joint(jname)
        if j is None:
            raise JointNotFound(a.urdf.name, jname, names)
        _lock(child, j, value)
    for j in child.joints:
        j.armature, j.frictionloss = 0.0, 0.0
        j.stiffness = np.zeros_like(j.stiffness)
        if not a.damping:
            j.damping = np.zeros_like(j.damping)
    free = [j.name for j in child.joints]
    if sorted(free) != sorted(arm.joint_names):
        raise ScenarioError("", f"{where}.urdf", f"MuJoCo reads free joints {free}, Pinocchio "
                            f"{list(arm.joint_names)}")
    ee = child.body(a.ee_frame)
    if ee is None and child.joint(a.ee_frame) is not None:
        ee = child.joint(a.ee_frame).parent  # a URDF joint frame is its child link's frame
    if ee is None:
        raise FrameNotFound(a.urdf.name, a.ee_frame, [x.name for x in child.bodies])
    ee.add_site(name="grasp")
    return child


def build_model(scenario: Scenario, arms: tuple[ArmModel, ...] | None = None,
                settings: MujocoSettings | None = None) -> TeamModel:
    """Build and compile the MuJoCo model of ``scenario`` (see the module docstring)."""
    settings = settings or MujocoSettings()
    arms = arms or tuple(ArmModel(a) for a in scenario.arms)
    spec = team_spec(scenario, arms, settings)
    return compile_team(scenario, spec, arms, settings)


def team_spec(scenario: Scenario, arms: tuple[ArmModel, ...], settings: MujocoSettings,
              welded: tuple[bool, ...] | None = None) -> mujoco.MjSpec:
    """The team's `mujoco.MjSpec`: the arms, the object, the grasp sites and the welds.

    ``welded``: per arm, whether its grasp is a weld (default: every arm's).
    """
    if _version(mujoco.__version__) < (3, 7):
        raise AllocatorError(f"MuJoCo {mujoco.__version__} omits the J̇ q̇ term of weld "
                             f"constraints, so its accelerations are biased; install mujoco>=3.7")
    if settings.integrator.upper() == "DISCRETE":
        raise ScenarioError("", "mujoco.integrator", "DISCRETE makes qacc a step map, not the "
                            "acceleration; use RK4, EULER, IMPLICIT or IMPLICITFAST")
    welded = welded or tuple(True for _ in arms)
    spec = mujoco.MjSpec()
    spec.option.gravity = np.asarray(scenario.gravity, float)  # [m/s²]
    for i, arm in enumerate(arms):
        child = _arm_spec(arm, f"arms[{i}]")
        frame = spec.worldbody.add_frame(pos=arm.position_base_in_world,
                                         quat=quat_from_matrix(arm.rotation_base_to_world))
        spec.attach(child, frame=frame, prefix=f"{arm.name}/")
    o = scenario.object
    inertia = np.asarray(o.inertia, float)  # [kg·m²] about the CoM, object frame
    full = [inertia[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]
    body = spec.worldbody.add_body(name="object", mass=o.mass, ipos=[0, 0, 0], iquat=[1, 0, 0, 0],
                                   fullinertia=full, explicitinertial=True)
    body.add_freejoint(name="object")
    for arm, weld in zip(arms, welded, strict=True):
        body.add_site(name=f"grasp/{arm.name}", pos=arm.spec.grasp_point,
                      quat=quat_from_matrix(rpy_matrix(arm.spec.grasp_rpy_deg)))
        if weld:
            spec.add_equality(name=f"weld/{arm.name}", type=mujoco.mjtEq.mjEQ_WELD,
                              objtype=mujoco.mjtObj.mjOBJ_SITE, name1=f"{arm.name}/grasp",
                              name2=f"grasp/{arm.name}", solref=list(settings.solref),
                              solimp=list(settings.solimp))
    return spec


def compile_team(scenario: Scenario, spec: mujoco.MjSpec, arms: tuple[ArmModel, ...],
                 settings: MujocoSettings) -> TeamModel:
    """Compile ``spec`` (`team_spec`) with the options of ``settings``; weld id −1: none."""
    try:
        model = spec.compile()
    except ValueError as e:
        raise ScenarioError(scenario.path, "", f"MuJoCo cannot compile the scenario: {e}") from e
    _set_options(model, settings)
    qadr = tuple(np.array([model.jnt_qposadr[model.joint(f"{a.name}/{n}").id]
                           for n in a.joint_names]) for a in arms)
    vadr = tuple(np.array([model.jnt_dofadr[model.joint(f"{a.name}/{n}").id]
                           for n in a.joint_names]) for a in arms)
    jo = model.joint("object").id
    welds = {model.equality(e).name: e for e in range(model.neq)}
    return TeamModel(model, tuple(a.name for a in arms), qadr, vadr, int(model.jnt_qposadr[jo]),
                     int(model.jnt_dofadr[jo]),
                     tuple(welds.get(f"weld/{a.name}", -1) for a in arms), settings)


def _version(v: str) -> tuple[int, ...]:
    return tuple(int(x) for x in v.split(".")[:2] if x.isdigit())


def _set_options(model: mujoco.MjModel, s: MujocoSettings) -> None:
    opt = model.opt
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(
        mujoco.mjtDisableBit.mjDSBL_LIMIT) | int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    diagexact = getattr(mujoco.mjtEnableBit, "mjENBL_DIAGEXACT", None)  # MuJoCo >= 3.9
    if s.diagexact and diagexact is not None:
        opt.enableflags |= int(diagexact)
    opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    try:
        opt.solver = mujoco.mjtSolver.__members__[f"mjSOL_{s.solver.upper()}"]
        opt.integrator = mujoco.mjtIntegrator.__members__[f"mjINT_{s.integrator.upper()}"]
    except KeyError as e:
        raise ScenarioError("", "mujoco", f"unknown solver or integrator: {e}") from e
    opt.tolerance, opt.iterations = s.tolerance, s.iterations
