"""Arm states along the object's trajectory, and the `Samples` the programs take.

Each grasp frame follows the object pose composed with its grasp offset. IK is
solved per arm and per sample, warm-started from the previous sample so the
branch stays continuous; q̇ and q̈ follow exactly from the object's twist and
acceleration. That is the reference tracker (``build_samples(..., engine="reference")``);
by default `build_samples` runs the batched engine of :mod:`allocator.arms.stream`,
which gives the same samples and errors, and `iter_samples` streams them in chunks.
"""

from __future__ import annotations

import numpy as np

from ..drives import with_drives
from ..errors import AllocatorError
from ..progress import progress_bar
from ..sample import Samples
from ..scene.contact import team_contacts
from ..scene.scenario import Scenario, check_sample_grid
from ..scene.trajectory import object_motion
from ..spatial import object_wrench
from .model import ArmModel
from .stream import stream_samples
from .tracking import (  # the tracker's pieces, also reached here
    BRANCH_JUMP,
    GraspTargets,
    _check_finite,
    _sample_count,
    _track,
    check_arm,
    check_rate,
    grasp_target_arrays,
    grasp_targets,
    load_arms,
    posture_rule_of,
    task_rows,
    track,
)

__all__ = ["BRANCH_JUMP", "GraspTargets", "build_samples", "check_arm", "check_rate",
           "grasp_target_arrays", "grasp_targets", "load_arms", "posture_rule_of",
           "task_rows", "track"]


def build_samples(scenario: Scenario, rate: float | None = None,
                  arms: tuple[ArmModel, ...] | None = None, progress: bool = False,
                  engine: str = "fast", times: np.ndarray | None = None,
                  drives: bool = True) -> Samples:
    """Everything the programs need, at every sample of the scenario's trajectory.

    Args:
        scenario: the study.
        rate: sample rate [Hz] overriding the scenario's.
        arms: the arms' models, if already built (default: :func:`load_arms`).
        progress: show a progress bar over the IK on a terminal (stderr a TTY,
            tqdm installed); nothing otherwise.
        times: sample at these instants [s] instead of the rate's (on the reference
            tracker).
        engine: ``"fast"`` (:mod:`allocator.arms.stream`: batched IK, rates and τ'
            over all samples at once) or ``"reference"`` (IK, rates and RNEA per
            arm per sample through Pinocchio). Both raise the same errors and
            give the same samples, to the reference IK's tolerance: its
            Levenberg–Marquardt stops at ‖log6‖ < ``IK_TOL`` = 1e-11, which leaves
            q up to ~1e-10 rad from the limit the fast IK reaches (‖e‖ ≤ 1e-14);
            run to convergence, the reference agrees to 1e-12.
        drives: write the samples for the arms' torque ranges (`allocator.drives`); False:
            τ' as the arms need it, τ_max the half-ranges (for the caches).

    Raises:
        ScenarioError: bad rate, too many samples, or values that overflow.
        Unreachable, BranchJump, JointLimitViolated, SingularConfiguration: from
            the arm, time (and joint) that fails first.
    """
    if engine == "fast" and times is None:
        check_rate(rate)
        S = _sample_count(scenario, rate)
        return next(iter(stream_samples(scenario, rate, max(S, 1), arms, progress,
                                        drives=drives)))
    if engine not in ("fast", "reference"):
        raise AllocatorError(f"build_samples: unknown engine {engine!r}; "
                             "use 'fast' or 'reference'")
    arms = arms or load_arms(scenario)
    raw = _build_samples_reference(scenario, rate, arms, progress, times)
    return with_drives(raw, [a.drive for a in arms]) if drives else raw



def _build_samples_reference(scenario: Scenario, rate: float | None = None,
                             arms: tuple[ArmModel, ...] | None = None,
                             progress: bool = False,
                             times: np.ndarray | None = None) -> Samples:
    """`build_samples` the reference way: Pinocchio per arm per sample."""
    check_rate(rate)
    if rate is not None:
        check_sample_grid(scenario.trajectory.duration, rate, scenario.path, "--rate")
    arms = arms or load_arms(scenario)
    with np.errstate(all="ignore"):
        motion = object_motion(scenario.trajectory, rate, times)
    for what, v in (("object position", motion.position), ("object rotation", motion.rotation),
                    ("object velocity", motion.velocity), ("object acceleration", motion.accel)):
        _check_finite(scenario, motion.t, what, v)
    rows, d = task_rows(scenario), scenario.d
    S = motion.t.size
    with np.errstate(over="ignore", invalid="ignore"):
        inertia_world = motion.rotation @ scenario.object.inertia @ \
            motion.rotation.transpose(0, 2, 1)
        wrench = object_wrench(scenario.object.mass, inertia_world, motion.accel, motion.omega,
                               motion.omega_dot, scenario.gravity, d)
    _check_finite(scenario, motion.t, "object wrench h_o^d", wrench)
    offsets = np.einsum("sij,nj->sni", motion.rotation,
                        np.array([a.spec.grasp_point for a in arms]))
    jac, bias, qs, dqs, ddqs = [], [], [], [], []
    with progress_bar(len(arms) * S, "arm states", enabled=progress) as tick:
        for arm in arms:
            states, J = _track(arm, motion, rows, tick, stacklevel=2)
            b = np.empty((S, arm.n))
            for k, st in enumerate(states):
                b[k] = arm.bias_torque(st.q, st.dq, st.ddq, scenario.gravity)
            _check_finite(scenario, motion.t, f"arm '{arm.name}' torque τ'", b)
            jac.append(J)
            bias.append(b)
            qs.append(np.array([s.q for s in states]))
            dqs.append(np.array([s.dq for s in states]))
            ddqs.append(np.array([s.ddq for s in states]))
    return Samples(t=motion.t, wrench_object=wrench, grasp_offsets=offsets, jacobians=tuple(jac),
                   tau_bias=tuple(bias), tau_max=tuple(a.tau_max for a in arms),
                   arm_names=tuple(a.name for a in arms), q=tuple(qs), dq=tuple(dqs),
                   ddq=tuple(ddqs),
                   contacts=team_contacts([a.spec for a in arms], motion.rotation))

