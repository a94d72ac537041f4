"""Tracking the grasp: one arm's joint states along the object's motion, and their checks.

Each grasp frame follows the object pose composed with its grasp offset (`grasp_targets`).
`track` solves IK per sample, warm-started from the previous sample so the branch stays
continuous; q̇ and q̈ follow exactly from the object's twist and acceleration. The pieces
here are shared by the reference tracker (`allocator.arms.states`) and the batched engine
(`allocator.arms.stream`), which both build `Samples` from them.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..errors import AllocatorError, BranchJump, ConditioningWarning, ScenarioError
from ..sample import PLANAR_ROWS
from ..scene.scenario import Scenario, check_sample_grid, rpy_matrix
from ..scene.trajectory import ObjectMotion
from .model import WARN_CONDITION, ArmModel, JointState

BRANCH_JUMP = 0.5  # largest accepted change of any joint between samples [rad]


def task_rows(scenario: Scenario) -> tuple[int, ...]:
    """Rows of a 6-D world-aligned twist or wrench in the task space: (x, z, ω_y) if planar."""
    return PLANAR_ROWS if scenario.task_space == "planar" else (0, 1, 2, 3, 4, 5)


def load_arms(scenario: Scenario) -> tuple[ArmModel, ...]:
    """One :class:`ArmModel` per arm, each checked against the task space and its ik_seed."""
    return tuple(check_arm(scenario, i, ArmModel(spec, path=scenario.path, where=f"arms[{i}]"))
                 for i, spec in enumerate(scenario.arms))


def check_arm(scenario: Scenario, i: int, arm: ArmModel) -> ArmModel:
    """Arm i's model checked against the task space and its ik_seed (`ScenarioError`)."""
    spec, where = scenario.arms[i], f"arms[{i}]"
    if arm.n < scenario.d:
        raise ScenarioError(
            scenario.path, f"{where}.locked_joints",
            f"arm '{arm.name}' has {arm.n} free joints ({', '.join(arm.joint_names)}), "
            f"a {scenario.task_space} task needs at least {scenario.d}")
    if spec.ik_seed is not None and len(spec.ik_seed) != arm.n:
        raise ScenarioError(
            scenario.path, f"{where}.ik_seed",
            f"has {len(spec.ik_seed)} entries, arm '{arm.name}' has {arm.n} free joints "
            f"({', '.join(arm.joint_names)})")
    return arm


class GraspTargets(NamedTuple):
    """One arm's grasp frame targets at S samples, world axes.

    rotation (S, 3, 3) grasp frame to world; position (S, 3) [m]; twist (S, 6)
    (v [m/s], ω [rad/s]); accel (S, 6) classical (a [m/s²], α [rad/s²]); offset (S, 3)
    r_i, the grasp point minus the CoM [m].
    """

    rotation: np.ndarray
    position: np.ndarray
    twist: np.ndarray
    accel: np.ndarray
    offset: np.ndarray


def grasp_target_arrays(arm: ArmModel, motion: ObjectMotion) -> GraspTargets:
    """`grasp_targets` at every sample of ``motion`` at once (the same numbers)."""
    return _targets(arm, motion.rotation, motion.position, motion.velocity, motion.accel,
                    motion.omega, motion.omega_dot)


def grasp_targets(arm: ArmModel, motion: ObjectMotion, k: int
                  ) -> tuple[pin.SE3, np.ndarray, np.ndarray, np.ndarray]:
    """Grasp frame pose, 6-D twist, classical acceleration (world axes) and r_i at sample k.

    r_i is the grasp point minus the CoM [m], world axes.
    """
    g = _targets(arm, *(x[k][None] for x in (motion.rotation, motion.position, motion.velocity,
                                              motion.accel, motion.omega, motion.omega_dot)))
    return pin.SE3(g.rotation[0], g.position[0]), g.twist[0], g.accel[0], g.offset[0]


def _targets(arm: ArmModel, R_o: np.ndarray, p_o: np.ndarray, v_o: np.ndarray, a_o: np.ndarray,
             w: np.ndarray, al: np.ndarray) -> GraspTargets:
    """Grasp frame targets from the object's state at S samples, (S, 3, 3) and (S, 3) arrays.

    v = v_o + ω × r, a = a_o + α × r + ω × (ω × r): rigid-body kinematics of the
    grasp point, r = R_o r_grasp.
    """
    r = R_o @ arm.spec.grasp_point  # [m]
    rotation = R_o @ rpy_matrix(arm.spec.grasp_rpy_deg)
    twist = np.concatenate([v_o + np.cross(w, r), w], axis=1)
    accel = np.concatenate([a_o + np.cross(al, r) + np.cross(w, np.cross(w, r)), al], axis=1)
    return GraspTargets(rotation, p_o + r, twist, accel, r)


def track(arm: ArmModel, motion: ObjectMotion, rows: tuple[int, ...],
          tick: Callable[[int], object] | None = None) -> list[JointState]:
    """Joint states of one arm at every sample of ``motion``.

    Raises :class:`Unreachable` (or its :class:`BranchJump`),
    :class:`JointLimitViolated` or :class:`SingularConfiguration` at the first
    sample that fails; gives one :class:`ConditioningWarning` per arm with the
    worst condition number above ``WARN_CONDITION``. ``tick(1)`` is called after
    every sample (a progress bar's update).
    """
    return _track(arm, motion, rows, tick, stacklevel=3)[0]


def _track(arm: ArmModel, motion: ObjectMotion, rows: tuple[int, ...],
           tick: Callable[[int], object] | None, stacklevel: int
           ) -> tuple[list[JointState], np.ndarray]:
    """`track`, and J_i's task rows at every sample, (S, d, n) (the warning at ``stacklevel``)."""
    out, jacobians, worst, t_worst = _track_from(arm, grasp_target_arrays(arm, motion),
                                                 motion.t, rows, None, 0.0, tick)
    if worst > WARN_CONDITION:
        _warn_conditioning(arm, worst, t_worst, stacklevel + 1)
    return out, jacobians


def _warn_conditioning(arm: ArmModel, worst: float, t_worst: float, stacklevel: int) -> None:
    warnings.warn(f"arm '{arm.name}' is ill-conditioned: Jacobian condition number up to "
                  f"{worst:.3g} (at t = {t_worst:.4f} s)", ConditioningWarning,
                  stacklevel=stacklevel)


def _track_from(arm: ArmModel, targets: GraspTargets, times: np.ndarray, rows: tuple[int, ...],
                q_prev: np.ndarray | None, t_prev: float,
                tick: Callable[[int], object] | None
                ) -> tuple[list[JointState], np.ndarray, float, float]:
    """The reference tracker: IK per sample warm-started from the last, rates, J's task rows.

    Starts from ``q_prev`` (the last joint angles of the previous chunk, at
    ``t_prev`` [s]), or from the arm's ik_seed (its neutral posture without one)
    if None. Returns the states, J (S, d, n), and the worst condition number
    with its time.
    """
    seed = arm.spec.ik_seed
    if seed is not None and len(seed) != arm.n:
        raise ScenarioError("", f"arm '{arm.name}' ik_seed",
                            f"has {len(seed)} entries, the arm has {arm.n} free joints")
    q_ref = None if seed is None else np.asarray(seed, float)
    if q_prev is not None:
        q = np.array(q_prev, dtype=float)
    else:
        q = pin.neutral(arm.model) if q_ref is None else q_ref.copy()
    out = []
    worst, t_worst = 0.0, 0.0
    jacobians = np.empty((times.size, len(rows), arm.n))
    rule = posture_rule_of(arm) if q_ref is not None and arm.n > len(rows) == 6 else None
    for k, t in enumerate(times):
        pose = pin.SE3(targets.rotation[k], targets.position[k])
        q_new = arm.inverse_kinematics(pose, q, t=float(t), q_reference=q_ref)
        if k or q_prev is not None:
            jump = np.abs(q_new - q)
            if jump.max() > BRANCH_JUMP:
                j = int(np.argmax(jump))
                raise BranchJump(arm.name, arm.joint_names[j],
                                 float(times[k - 1]) if k else t_prev, float(t),
                                 float(jump[j]), BRANCH_JUMP)
        q = q_new
        arm.check_limits(q, float(t))
        if rule is not None:
            J = arm.jacobian_in_world(q)[list(rows)]
            cond = arm.condition_number(q, rows)
            rates = rule.rates(q, q_ref, targets.twist[k], targets.accel[k], float(t))
            dq, ddq = rates.dq, rates.ddq
        else:
            dq, ddq, cond, J = arm._joint_rates(q, targets.twist[k], targets.accel[k], rows,
                                                float(t))
        jacobians[k] = J
        if cond > worst:
            worst, t_worst = cond, float(t)
        out.append(JointState(q, dq, ddq))
        if tick is not None:
            tick(1)
    return out, jacobians, worst, t_worst


def posture_rule_of(arm: ArmModel):  # -> posture.PostureRule | None
    """The posture rule of a redundant arm, built once (see `allocator.arms.posture`).

    A redundant arm's q(t) is IK pulled toward its ``ik_seed``; the rule gives the
    exact q̇, q̈ of that q(t). It needs the symbolic layer; without it the rates are
    the minimum-norm ones (J q̇ = v, J q̈ = a − J̇ q̇ hold, but they are not the
    derivatives of the IK's q(t)), with a warning.
    """
    if "posture_rule" not in arm.cache:
        from .posture import model_posture_rule

        try:
            arm.cache["posture_rule"] = model_posture_rule(arm)
        except AllocatorError as e:
            warnings.warn(f"arm '{arm.name}': no symbolic backend for the posture rule ({e}); "
                          "using minimum-norm joint rates", ConditioningWarning, stacklevel=3)
            arm.cache["posture_rule"] = None
    return arm.cache["posture_rule"]


def check_rate(rate: float | None) -> None:
    """A sample-rate override must be a finite number > 0 [Hz]."""
    if rate is None:
        return
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or \
            not math.isfinite(rate) or rate <= 0:
        raise ScenarioError("", "rate", f"must be a finite number > 0 [Hz], got {rate!r}")




def _sample_count(scenario: Scenario, rate: float | None) -> int:
    """How many samples the trajectory has at ``rate`` (at least 2, at most the cap)."""
    traj = scenario.trajectory
    return check_sample_grid(traj.duration, rate or traj.sample_rate, scenario.path,
                             "--rate" if rate is not None else "trajectory.sample_rate")



def _check_finite(scenario: Scenario, t: np.ndarray, what: str, values: np.ndarray) -> None:
    bad = ~np.all(np.isfinite(values.reshape(values.shape[0], -1)), axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise ScenarioError(scenario.path, "", f"{what} is not finite at t = {t[k]:.4f} s: the "
                            "inputs overflow (check the magnitudes of gravity, mass, inertia "
                            "and trajectory)")
