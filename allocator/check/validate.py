"""Independent physics check: MuJoCo's forward dynamics against the plan.

At a trajectory sample the arms and the object are set to the planned state
(q_i, q̇_i from the rigid grasp; the object's pose and twist), the joints get
the torques of an allocation at the nominal load,

    τ_i = τ'_i + J_iᵀ h_i   with   Σ_i G_i h_i = h_o^d,

and MuJoCo (:mod:`allocator.check.model`, welds at the grasps) computes the
accelerations. The object's classical CoM acceleration and angular
acceleration must equal the trajectory's, and q̈_i must equal the plan's. The
accelerations are unique even where the welds over-constrain the chain; in the
task rows, so is each grasp wrench, since J_iᵀ is injective, so MuJoCo's weld
forces on the object must equal G_i h_i too.

Relative errors divide by the largest planned value over the checked samples
(with a floor of 10⁻³ of the gravity scale, for plans that barely move).
Angular quantities are weighted by the lever L = max_i ‖r_i‖, so the object's
error is that of (a, L α) [m/s²] and a wrench is compared as (f, t / L) [N].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..arms.model import ArmModel
from ..arms.states import build_samples
from ..errors import AllocatorError
from ..programs.certify import joint_torques as team_torques
from ..programs.joint import as_samples
from ..sample import PLANAR_ROWS, Sample
from ..scene.scenario import Scenario
from ..scene.trajectory import ObjectMotion, object_motion
from ..spatial import grasp_matrix
from .model import MujocoSettings, TeamModel, build_model, quat_from_matrix

TOLERANCE = 1e-6  # largest accepted relative error, refined welds (measured: ~1e-8)
FLOOR = 1e-3  # share of the gravity scale below which a plan counts as still

Allocation = Callable[[Sample], np.ndarray]  # sample -> h, shape (N, d) [N, N·m]


def least_squares_allocation(sample: Sample) -> np.ndarray:
    """Minimum-norm h = argmin Σ‖h_i‖² subject to Σ_i G_i h_i = h_o^d, shape (N, d)."""
    d, r = sample.d, sample.grasp_offsets
    G = np.hstack([grasp_matrix(ri, d) for ri in r])
    h = np.linalg.lstsq(G, sample.wrench_object, rcond=None)[0]
    return h.reshape(len(r), d)


def p5_qp_allocation(sample: Sample) -> np.ndarray:
    """The torque-minimal allocation at the nominal load (P5's QP), shape (N, d).

    Falls back to nothing: if the QP with limits is infeasible (u* > 1) it raises
    `SolverFailed`; use `p5_lp_allocation` to check a scenario beyond its limits.
    """
    from ..programs.load import build_p5_qp
    from ..solvers.dispatch import solve

    return solve(build_p5_qp(sample), "clarabel").part("h")


def p5_lp_allocation(sample: Sample) -> np.ndarray:
    """The minimum-utilisation allocation at the nominal load (P5's LP), shape (N, d)."""
    from ..programs.load import build_p5_lp
    from ..solvers.dispatch import solve

    return solve(build_p5_lp(sample), "highs").part("h")


ALLOCATIONS: dict[str, Allocation] = {
    "qp": p5_qp_allocation, "lp": p5_lp_allocation, "lstsq": least_squares_allocation}


def joint_torques(sample: Sample, wrenches: np.ndarray) -> tuple[np.ndarray, ...]:
    """τ_i = τ'_i + J_iᵀ h_i [N·m] for wrenches h of shape (N, d) (`certify.joint_torques`)."""
    return tuple(tau[0] for tau in team_torques(as_samples(sample), np.asarray(wrenches)[None]))


@dataclass(frozen=True)
class ForwardResult:
    """MuJoCo's answer at one state.

    Attributes:
        object_accel: classical CoM acceleration, world [m/s²].
        object_omega_dot: angular acceleration, world [rad/s²].
        ddq: per arm q̈_i [rad/s²].
        object_wrenches: (N, 6) wrench (f, t) each weld applies to the object
            about its CoM, world axes [N, N·m].
        passes: constraint solves used.
        last_share: ‖force added by the last pass‖ / ‖total constraint force‖.
    """

    object_accel: np.ndarray
    object_omega_dot: np.ndarray
    ddq: tuple[np.ndarray, ...]
    object_wrenches: np.ndarray
    passes: int
    last_share: float


def set_state(team: TeamModel, data: mujoco.MjData, q: tuple[np.ndarray, ...],
              dq: tuple[np.ndarray, ...], motion: ObjectMotion, k: int) -> None:
    """Arms at (q_i, q̇_i), the object at sample k of ``motion``."""
    o, v = team.object_qpos, team.object_dof
    R = motion.rotation[k]
    data.qpos[o:o + 3] = motion.position[k]  # [m]
    data.qpos[o + 3:o + 7] = quat_from_matrix(R)
    data.qvel[v:v + 3] = motion.velocity[k]  # [m/s], world
    data.qvel[v + 3:v + 6] = R.T @ motion.omega[k]  # [rad/s], object frame
    for qa, va, qi, dqi in zip(team.qpos_adr, team.dof_adr, q, dq, strict=True):
        data.qpos[qa] = qi
        data.qvel[va] = dqi


def forward(team: TeamModel, data: mujoco.MjData, torques: tuple[np.ndarray, ...],
            welds: bool = True, passes: int | None = None) -> ForwardResult:
    """Accelerations under joint torques τ_i from the state already in ``data``.

    Runs ``mj_forward`` up to ``passes`` times (default the settings'). Pass
    p > 1 applies the constraint force F of the passes before it as a
    generalised force, so MuJoCo solves only for the remainder; F converges to
    the rigid weld force (see :class:`MujocoSettings`). With ``welds=False`` the
    welds are switched off: each arm and the object move on their own.
    """
    m, s = team.model, team.settings
    passes = passes or s.refine_passes
    data.eq_active[:] = 1 if welds else 0
    applied = np.zeros(m.nv)
    for va, tau in zip(team.dof_adr, torques, strict=True):
        applied[va] = tau  # [N·m]
    weld_force = np.zeros((len(team.weld_ids), m.nv))  # accumulated J_eqᵀ f_eq per weld
    share, used = 0.0, 0
    for _ in range(passes):
        used += 1
        data.qfrc_applied[:] = applied + weld_force.sum(axis=0)
        mujoco.mj_forward(m, data)
        if not welds or data.nefc == 0:
            break
        J = data.efc_J.reshape(data.nefc, m.nv)
        step = np.zeros_like(weld_force)
        for i, eq in enumerate(team.weld_ids):
            rows = (data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (data.efc_id == eq)
            step[i] = J[rows].T @ data.efc_force[rows]
        weld_force += step
        share = float(np.linalg.norm(step)) / max(float(np.linalg.norm(weld_force)), 1e-300)
        if share < s.refine_tol:
            break
    o, v = team.object_qpos, team.object_dof
    flat = np.zeros(9)
    mujoco.mju_quat2Mat(flat, data.qpos[o + 3:o + 7])
    R = flat.reshape(3, 3)  # object frame to world
    wrenches = np.hstack([weld_force[:, v:v + 3], weld_force[:, v + 3:v + 6] @ R.T])
    return ForwardResult(object_accel=data.qacc[v:v + 3].copy(),
                         object_omega_dot=R @ data.qacc[v + 3:v + 6],
                         ddq=tuple(data.qacc[va].copy() for va in team.dof_adr),
                         object_wrenches=wrenches, passes=used, last_share=share)


@dataclass(frozen=True)
class ValidationReport:
    """How far MuJoCo's accelerations are from the plan, per checked sample.

    Attributes:
        scenario: its name.
        t: (K,) sample times [s].
        object_linear_error: (K,) ‖Δa‖, CoM [m/s²].
        object_angular_error: (K,) ‖Δα‖ [rad/s²].
        joint_error: (K,) ‖Δq̈‖ over all arms [rad/s²].
        wrench_error: (K,) max_i ‖Δ(G_i h_i)‖ weighted as (f, t/L) [N], MuJoCo's
            weld force on the object against the allocation's.
        soft_object_error, soft_joint_error: (K,) the same after one constraint
            solve, MuJoCo's soft welds alone [m/s², rad/s²].
        object_scale, joint_scale, wrench_scale: the divisors of the relative
            errors [m/s², rad/s², N].
        lever: L [m].
        passes: (K,) constraint solves used.
        tolerance: largest accepted relative error.
        settings: the MuJoCo options.
    """

    scenario: str
    t: np.ndarray
    object_linear_error: np.ndarray
    object_angular_error: np.ndarray
    joint_error: np.ndarray
    wrench_error: np.ndarray
    soft_object_error: np.ndarray
    soft_joint_error: np.ndarray
    object_scale: float
    joint_scale: float
    wrench_scale: float
    lever: float
    passes: np.ndarray
    tolerance: float
    settings: dict[str, object] = field(default_factory=dict)

    @property
    def object_error(self) -> np.ndarray:
        """(K,) ‖(Δa, L Δα)‖ [m/s²]."""
        return np.hypot(self.object_linear_error, self.lever * self.object_angular_error)

    @property
    def max_relative_object(self) -> float:
        """max_k ‖(Δa, L Δα)‖ / object_scale."""
        return float(self.object_error.max() / self.object_scale)

    @property
    def max_relative_joint(self) -> float:
        """max_k ‖Δq̈‖ / joint_scale."""
        return float(self.joint_error.max() / self.joint_scale)

    @property
    def max_relative_wrench(self) -> float:
        """max_k max_i ‖Δ(G_i h_i)‖ / wrench_scale."""
        return float(self.wrench_error.max() / self.wrench_scale)

    @property
    def max_relative_soft(self) -> float:
        """Largest relative error of one solve (object or joints)."""
        return float(max(self.soft_object_error.max() / self.object_scale,
                         self.soft_joint_error.max() / self.joint_scale))

    @property
    def max_relative(self) -> float:
        """The largest of the object, joint and wrench relative errors."""
        return max(self.max_relative_object, self.max_relative_joint, self.max_relative_wrench)

    @property
    def passed(self) -> bool:
        """Whether every relative error is within the tolerance."""
        return bool(self.max_relative <= self.tolerance)

    def summary(self) -> str:
        """One line: the largest errors and the verdict."""
        verdict = "agree" if self.passed else "DISAGREE"
        return (f"{self.scenario}: MuJoCo and the plan {verdict} at {self.t.size} samples: "
                f"largest relative error {self.max_relative:.2e} (tolerance {self.tolerance:.0e}); "
                f"object accel {self.max_relative_object:.2e} "
                f"(|Δa| ≤ {self.object_linear_error.max():.2e} m/s², "
                f"|Δα| ≤ {self.object_angular_error.max():.2e} rad/s²), joint accel "
                f"{self.max_relative_joint:.2e} (≤ {self.joint_error.max():.2e} rad/s²), grasp "
                f"wrench {self.max_relative_wrench:.2e}; one soft solve alone "
                f"{self.max_relative_soft:.2e}")


def validate(scenario: Scenario, samples: int = 5, rate: float | None = None,
             allocation: Allocation = p5_qp_allocation,
             settings: MujocoSettings | None = None,
             tolerance: float = TOLERANCE) -> ValidationReport:
    """Check ``samples`` evenly spaced samples of the trajectory in MuJoCo.

    Args:
        scenario: the study.
        samples: how many samples to check, spread over the whole trajectory.
        rate: sample rate of the plan [Hz]; default the scenario's.
        allocation: maps a :class:`Sample` to grasp wrenches h (N, d) with
            Σ G_i h_i = h_o^d: `ALLOCATIONS` has P5's QP (default), P5's LP and
            the minimum-norm least-squares allocation.
        settings: MuJoCo options.
        tolerance: largest accepted relative error.
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise AllocatorError(f"validate: samples must be a positive integer, got {samples!r}")
    arms = tuple(ArmModel(a) for a in scenario.arms)
    team = build_model(scenario, arms, settings)
    plan = build_samples(scenario, rate, arms)
    motion = object_motion(scenario.trajectory, rate)
    ks = np.unique(np.linspace(0, len(plan) - 1, min(samples, len(plan))).round().astype(int))
    rows = list(PLANAR_ROWS) if plan.d == 3 else list(range(6))
    lever = float(max(np.linalg.norm(plan.grasp_offsets, axis=-1).max(), 1e-3))  # [m]
    weight = np.where(np.array(rows) >= 3, 1.0 / lever, 1.0)
    data = mujoco.MjData(team.model)
    out: dict[str, list[float]] = {k: [] for k in ("lin", "ang", "jnt", "wr", "s_obj", "s_jnt",
                                                   "passes", "a", "q", "h")}
    for k in ks:
        sample = plan[int(k)]
        h = np.asarray(allocation(sample), float)
        if h.shape != (plan.n_arms, plan.d):
            raise AllocatorError(f"validate: the allocation returned shape {h.shape}, "
                                 f"expected (arms, d) = ({plan.n_arms}, {plan.d})")
        tau = joint_torques(sample, h)
        q = tuple(x[k] for x in plan.q)
        dq = tuple(x[k] for x in plan.dq)
        ddq_plan = np.concatenate([x[k] for x in plan.ddq])
        for p in (1, None):
            set_state(team, data, q, dq, motion, int(k))
            res = forward(team, data, tau, passes=p)
            da = np.linalg.norm(res.object_accel - motion.accel[k])
            dal = np.linalg.norm(res.object_omega_dot - motion.omega_dot[k])
            dj = np.linalg.norm(np.concatenate(res.ddq) - ddq_plan)
            if p == 1:
                out["s_obj"].append(float(np.hypot(da, lever * dal)))
                out["s_jnt"].append(float(dj))
        planned = np.array([grasp_matrix(r, plan.d) @ hi
                            for r, hi in zip(sample.grasp_offsets, h, strict=True)]) * weight
        got = res.object_wrenches[:, rows] * weight
        out["lin"].append(float(da))
        out["ang"].append(float(dal))
        out["jnt"].append(float(dj))
        out["wr"].append(float(np.linalg.norm(got - planned, axis=1).max()))
        out["passes"].append(res.passes)
        out["a"].append(float(np.hypot(np.linalg.norm(motion.accel[k]),
                                       lever * np.linalg.norm(motion.omega_dot[k]))))
        out["q"].append(float(np.linalg.norm(ddq_plan)))
        out["h"].append(float(np.linalg.norm(planned, axis=1).max()))
    g = max(float(np.linalg.norm(scenario.gravity)), 1.0)  # [m/s²]
    return ValidationReport(
        scenario=scenario.name, t=plan.t[ks], object_linear_error=np.array(out["lin"]),
        object_angular_error=np.array(out["ang"]), joint_error=np.array(out["jnt"]),
        wrench_error=np.array(out["wr"]), soft_object_error=np.array(out["s_obj"]),
        soft_joint_error=np.array(out["s_jnt"]),
        object_scale=max(max(out["a"]), FLOOR * g),
        joint_scale=max(max(out["q"]), FLOOR * g / lever),
        wrench_scale=max(max(out["h"]), FLOOR * scenario.object.mass * g),
        lever=lever, passes=np.array(out["passes"], dtype=int), tolerance=tolerance,
        settings=team.settings.as_dict())
