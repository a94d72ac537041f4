"""The design path of the posture design, and the numeric pipeline on it.

The posture design (:mod:`allocator.design.posture.design`) works on a path p = s0, …
through the trajectory: the design samples 𝒮 and, between two of them, bridge
samples every BRIDGE_DT (`posture_case`). For given reference postures q_ref,i
the numeric pipeline follows each arm on the posture rule of
:mod:`allocator.arms.posture` along that path (IK with the null-space pull,
:meth:`ArmModel.inverse_kinematics`, continued from sample to sample; the
rule's exact rates; Pinocchio's τ' and J), then solves P4 by `programs.load.build_p4`
and HiGHS at every design sample s ∈ 𝒮::

    λ*_s = max λ  s.t.  Σ_i G_i h_{s,i} = λ h_o^d(s),  |τ'_i + J_iᵀ h_{s,i}| ≤ τ_max,i.

`admissible` also asks for what the NLP of :mod:`allocator.design.posture.nlp` keeps:
every posture a strict minimum of the rule (curvature ≥ MIN_CURVATURE) and no
joint faster than its URDF velocity limit between two path samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ...arms.model import ArmModel
from ...arms.posture import PostureRule, RuleStates, follow_rule, posture_rule
from ...arms.states import grasp_targets, load_arms
from ...arms.symbolic import SymbolicArm, symbolic_arm
from ...errors import AllocatorError, ScenarioError
from ...programs.load import build_p4
from ...sample import Sample
from ...scene.contact import refuse_contacts
from ...scene.scenario import Scenario
from ...scene.trajectory import ObjectMotion, object_motion
from ...solvers.dispatch import solve
from ..nlp import object_wrenches

BRIDGE_DT = 0.1  # [s] between bridge samples of the design path
ADMISSIBLE_SLACK = 1e-7  # [rad], [-]: slack of the admissibility checks at IPOPT's optimum
MIN_CURVATURE = 0.25  # least zᵀ(I − g_q)z along the self-motion: a strict minimum of the rule


@dataclass(frozen=True, eq=False)
class PostureCase:
    """The arms and their targets along the design path (numbers only, no decision).

    The path holds the design samples and, between two of them, bridge samples
    every BRIDGE_DT: at a bridge only the posture rule is kept (no P4), so that
    the design follows the rule's branch from sample to sample, as IK's
    continuation does.

    Attributes:
        scenario: the study; must be spatial.
        arms: the numeric models. sym: their symbolic twins. rules: their posture rules.
        motion: the object's motion at the scenario's sample rate.
        path: (P,) indices into ``motion`` of the design and bridge samples, in order.
        design_at: (S,) positions in ``path`` of the design samples (``design_at[0] = 0``).
        wrench_object: (S, 6) h_o^d [N, N·m]. grasp_offsets: (S, N, 3) r_i [m].
        targets: per path sample, per arm: (pose, twist (6,), accel (6,)) of the grasp frame.
        velocity_limit: per arm (n,) [rad/s], from the URDF.
    """

    scenario: Scenario
    arms: tuple[ArmModel, ...]
    sym: tuple[SymbolicArm, ...]
    rules: tuple[PostureRule, ...]
    motion: ObjectMotion
    path: np.ndarray
    design_at: np.ndarray
    wrench_object: np.ndarray
    grasp_offsets: np.ndarray
    targets: tuple[tuple[tuple, ...], ...]
    velocity_limit: tuple[np.ndarray, ...]

    @property
    def indices(self) -> np.ndarray:
        """(S,) the design samples, indices into ``motion``."""
        return self.path[self.design_at]

    @property
    def times(self) -> np.ndarray:
        """(S,) the design samples [s]."""
        return self.motion.t[self.indices]

    @property
    def path_times(self) -> np.ndarray:
        """(P,) [s]."""
        return self.motion.t[self.path]


def posture_case(scenario: Scenario, times: Sequence[float] | np.ndarray,
                 arms: tuple[ArmModel, ...] | None = None, backend: str | None = None,
                 bridge_dt: float | None = None) -> PostureCase:
    """The targets of every arm along the design path.

    The design samples are those nearest to ``times`` [s], in time order, with
    bridge samples every ``bridge_dt`` [s] (default BRIDGE_DT) between them.

    Raises:
        AllocatorError: the task is planar, or an arm has fewer than 6 joints.
    """
    if scenario.task_space != "spatial":
        raise AllocatorError(f"posture design needs a spatial task (d = 6); "
                             f"'{scenario.name}' is {scenario.task_space}")
    arms = arms or load_arms(scenario)
    refuse_contacts(scenario, "the posture design (design --goal posture)")
    for k, arm in enumerate(arms):
        if not arm.drive.speed_free:
            raise ScenarioError(scenario.path, f"arms[{k}].torque_speed",
                                f"arm '{arm.name}': the posture design does not take torque "
                                f"that falls with speed yet; remove torque_speed")
    for a in arms:
        if a.n < 6:
            raise AllocatorError(f"arm '{a.name}' has {a.n} free joints; posture design "
                                 f"needs at least 6")
    sym = tuple(symbolic_arm(a, scenario.gravity, backend) for a in arms)
    motion = object_motion(scenario.trajectory)
    t_all = motion.t
    times = np.atleast_1d(np.asarray(times, float))
    if times.size == 0 or np.any(times < t_all[0] - 1e-9) or np.any(times > t_all[-1] + 1e-9):
        raise AllocatorError(f"design times must lie in [{t_all[0]:g}, {t_all[-1]:g}] s, "
                             f"got {times.tolist()}")
    idx = np.unique(np.abs(t_all[None, :] - times[:, None]).argmin(axis=1))
    step = max(1, int(round((BRIDGE_DT if bridge_dt is None else bridge_dt)
                            * scenario.trajectory.sample_rate)))
    path = [int(idx[0])]
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        path += list(range(int(a) + step, int(b) - step // 2, step)) + [int(b)]
    path_a = np.array(path)
    R = motion.rotation[idx]
    wrench = object_wrenches(scenario, motion)[idx]  # (S, 6) h_o^d [N, N·m]
    offsets = np.einsum("sij,nj->sni", R, np.array([a.spec.grasp_point for a in arms]))
    targets = tuple(tuple(grasp_targets(a, motion, int(k))[:3] for a in arms) for k in path_a)
    return PostureCase(scenario, arms, sym, tuple(posture_rule(s) for s in sym), motion,
                       path_a, np.searchsorted(path_a, idx), wrench, offsets, targets,
                       tuple(np.asarray(a.model.velocityLimit, float) for a in arms))


# --- the numeric pipeline ---------------------------------------------------------------


@dataclass(frozen=True)
class PostureEvaluation:
    """The numeric pipeline at the design samples for given reference postures.

    Attributes:
        lam: (S,) λ* by P4 and HiGHS.
        arms: per arm, its `RuleStates` along the path (design and bridge samples).
        h: (S, N, 6) the optimal grasp wrenches [N, N·m].
        samples: the P4 inputs, one `Sample` per design sample.
    """

    lam: np.ndarray
    arms: tuple[RuleStates, ...]
    h: np.ndarray
    samples: tuple[Sample, ...] = field(repr=False)

    @property
    def worst(self) -> float:
        """min_s λ*_s."""
        return float(self.lam.min())

    @property
    def curvature(self) -> float:
        """The least self-motion curvature over arms and samples (inf without redundancy)."""
        return float(min(a.curvature.min() for a in self.arms))


def follow_arm(case: PostureCase, i: int, q_ref: np.ndarray,
               q_start: np.ndarray | None = None) -> RuleStates:
    """Arm i on the posture rule for ``q_ref`` along the whole path (`posture.follow_rule`).

    Raises:
        Unreachable, JointLimitViolated, SingularConfiguration: from the arm.
    """
    targets = [case.targets[p][i] for p in range(len(case.path))]
    return follow_rule(case.arms[i], case.rules[i], targets, case.path_times, q_ref,
                       case.scenario.gravity, q_start)


def evaluate(case: PostureCase, q_refs: Sequence[np.ndarray],
             q_starts: Sequence[np.ndarray] | None = None,
             states: Sequence[RuleStates] | None = None) -> PostureEvaluation:
    """λ* at every design sample when arm i follows the posture rule for ``q_refs[i]``.

    IK with the null-space pull toward q_ref,i starts from ``q_starts[i]`` (default
    q_ref,i) at the first sample and from the previous path sample's q after
    (`posture.follow_rule`, along the whole path). ``states`` skips that step for
    arms already followed.

    Raises:
        Unreachable, JointLimitViolated, SingularConfiguration: from the arms.
        SolverFailed: P4 did not solve (an arm cannot move itself).
    """
    if states is None:
        states = [follow_arm(case, i, q_refs[i], None if q_starts is None else q_starts[i])
                  for i in range(len(case.arms))]
    S, N = len(case.indices), len(case.arms)
    lam, hs, samples = np.empty(S), np.empty((S, N, 6)), []
    for s, p in enumerate(case.design_at):
        sample = Sample(case.wrench_object[s], case.grasp_offsets[s],
                        tuple(a.jacobian[p] for a in states),
                        tuple(a.tau_bias[p] - arm.drive.centre  # `allocator.drives`
                              for a, arm in zip(states, case.arms, strict=True)),
                        tuple(a.tau_max for a in case.arms), float(case.times[s]))
        program = build_p4(sample)
        sol = solve(program, solver="highs")
        lam[s], hs[s] = sol.objective, program.part(np.asarray(sol.x), "h")
        samples.append(sample)
    return PostureEvaluation(lam, tuple(states), hs, tuple(samples))


def admissible(case: PostureCase, states: Sequence[RuleStates]) -> PostureEvaluation | None:
    """`evaluate` of followed arms, or None outside the NLP's feasible set.

    Outside means: at some path sample a posture is not a strict minimum of the
    rule with curvature ≥ MIN_CURVATURE, or a joint moves faster than its
    velocity limit between two path samples, or P4 does not solve.
    """
    if not all(arm_admissible(case, i, a) for i, a in enumerate(states)):
        return None
    try:
        return evaluate(case, [a.q[0] for a in states], states=states)
    except AllocatorError:
        return None


def arm_admissible(case: PostureCase, i: int, states: RuleStates) -> bool:
    """Whether arm i's states are in the NLP's feasible set.

    That is curvature ≥ MIN_CURVATURE at every path sample and no joint faster than
    its limit, both to ADMISSIBLE_SLACK (IPOPT's feasibility at a solution).
    """
    dt = np.diff(case.path_times)[:, None]  # [s]
    return bool(states.curvature.min() >= MIN_CURVATURE - ADMISSIBLE_SLACK and np.all(
        np.abs(np.diff(states.q, axis=0)) <= case.velocity_limit[i] * dt + ADMISSIBLE_SLACK))


def try_evaluate(case: PostureCase, q_refs: Sequence[np.ndarray]) -> PostureEvaluation | None:
    """`admissible` of the arms followed for ``q_refs``, or None where an arm fails to follow."""
    try:
        states = [follow_arm(case, i, q) for i, q in enumerate(q_refs)]
    except AllocatorError:
        return None
    return admissible(case, states)


def postures_at_anchor(case: PostureCase, q_refs: Sequence[np.ndarray]) -> list[np.ndarray]:
    """q_{s0,i}: where the rule for ``q_refs`` puts each arm at the anchor (first design) sample.

    Raises:
        Unreachable: from the arms.
    """
    t = float(case.times[0])
    return [arm.inverse_kinematics(case.targets[0][i][0], q_ref, t=t, q_reference=q_ref)
            for i, (arm, q_ref) in enumerate(zip(case.arms, q_refs, strict=True))]


