"""Arm states along the trajectory, fast and in chunks: :func:`iter_samples`.

The same samples as the reference tracker of :mod:`allocator.arms.states` (IK
per arm per sample, warm-started from the last sample; q̇, q̈ exact; τ' by RNEA),
computed a chunk of samples at a time with one call per quantity:

1. IK. Each arm is solved sequentially only at anchors, one every
   ``ANCHOR_SPACING`` seconds, each warm-started from the last (this fixes the
   branch, as the per-sample warm start does). Between anchors q is guessed by
   quintic Hermite interpolation of the anchors' q, q̇, q̈, and then every sample
   is refined at once by batched Newton to ‖e‖ ≤ 1e-14:
   - a non-redundant arm (n ≤ 6): Gauss–Newton on the grasp pose
     (:meth:`MappedArm.solve_ik`); anchors by the reference's LM;
   - a redundant arm with an ik_seed (its posture rule, :mod:`allocator.arms.posture`):
     Newton on the rule's KKT conditions q − q_ref = J(q)ᵀ μ, pose(q) = target,
     whose matrix is the rule's K(q, μ); the first anchor by the reference's LM
     with the null-space pull, the next ones by the same Newton from a Taylor
     step. The reference's LM stops when its null step is below 1e-10, so its q
     is within ~1e-10 of this one;
   - any other redundant arm keeps the reference's sequential IK.
2. Rates, from batched J: q̇ = J⁺ v and q̈ = J⁺ (a − J̇ q̇) on the task rows (J⁻¹
   for square J), or the posture rule's KKT systems for a redundant arm.
3. τ' = M q̈ + C q̇ + g + D q̇ by the arm's adam functions mapped over the chunk.

IK is warm-started across chunk borders. Whenever anything is off in a chunk
(an anchor or a sample not reached, a joint jump above ``BRANCH_JUMP``, a joint
limit, cond J above ``SINGULAR_CONDITION``, the symbolic arm not available or
not equal to the numeric one), that arm's chunk is redone by the reference
tracker from the same start, which returns its samples or raises its error: the
errors are the reference's, with the same arm, joint and time.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pinocchio as pin

from ..drives import with_drives
from ..errors import AllocatorError
from ..progress import progress_bar
from ..sample import Samples
from ..scene.contact import team_contacts
from ..scene.scenario import Scenario, sample_count
from ..scene.trajectory import motion_at
from ..spatial import object_wrench
from .batched import NEWTON_ACCEPT, NEWTON_ITERATIONS, NEWTON_TOL, MappedArm, log3, wrap_into_limits
from .model import LIMIT_SLACK, SINGULAR_CONDITION, WARN_CONDITION, ArmModel
from .posture import KKT_CONDITION
from .tracking import (
    BRANCH_JUMP,
    GraspTargets,
    _check_finite,
    _sample_count,
    _targets,
    _track_from,
    _warn_conditioning,
    check_rate,
    load_arms,
    posture_rule_of,
    task_rows,
)

ANCHOR_SPACING = 0.1  # time between the sequentially solved IK anchors [s]
GUESS_GAP = 0.1  # largest accepted |q − interpolated guess| of the batched IK [rad]
CHUNK = 10_000  # default samples per chunk (a streamed study's too)
RULE_NEWTON = True  # redundant arms: anchors, then Newton on the posture rule's KKT conditions


def iter_samples(scenario: Scenario, rate: float | None = None, chunk: int = CHUNK,
                 arms: tuple[ArmModel, ...] | None = None,
                 progress: bool = False) -> Iterator[Samples]:
    """`build_samples` in chunks of at most ``chunk`` samples, in time order.

    Concatenated, the chunks are ``build_samples(scenario, rate)`` (to 1e-12);
    memory is bounded by the chunk, not by the trajectory. The rate and the
    sample count are checked here, at the call; errors of the arms (unreachable,
    branch jump, joint limit, singular) are raised by the iteration, at the
    first chunk that holds a failing sample (within it, the first arm that
    fails), after the earlier chunks were yielded; `build_samples`, one chunk,
    reports the first failing arm's first failure, as the reference does. The
    ConditioningWarning of an arm is given after the last chunk.

    Args:
        scenario: the study.
        rate: sample rate [Hz] overriding the scenario's.
        chunk: samples per chunk, an integer ≥ 1.
        arms: the arms' models, if already built (default: `load_arms`).
        progress: show a progress bar over the samples on a terminal.

    Raises:
        ScenarioError: bad rate or chunk, or more samples than the loader's cap.
    """
    check_rate(rate)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise AllocatorError(f"iter_samples: chunk must be an integer >= 1, got {chunk!r}")
    S = _sample_count(scenario, rate)
    return stream_samples(scenario, rate, chunk, arms, progress, S)


def stream_samples(scenario: Scenario, rate: float | None, chunk: int,
                   arms: tuple[ArmModel, ...] | None = None, progress: bool = False,
                   total: int | None = None, drives: bool = True) -> Iterator[Samples]:
    """The generator behind :func:`iter_samples` (inputs already checked).

    ``drives``: each chunk written for the arms' torque ranges (`allocator.drives`).
    """
    traj = scenario.trajectory
    hz = rate or traj.sample_rate  # [Hz]
    S = total if total is not None else sample_count(traj.duration, hz)
    arms = arms or load_arms(scenario)
    rows = task_rows(scenario)
    streams = [ArmStream(arm, rows, scenario.gravity) for arm in arms]
    grasp_points = np.array([a.spec.grasp_point for a in arms])
    with progress_bar(len(arms) * S, "arm states", enabled=progress) as tick:
        for start in range(0, S, chunk):
            stop = min(start + chunk, S)
            t = np.arange(start, stop) / hz  # = sample_times(duration, hz)[start:stop]
            with np.errstate(all="ignore"):
                motion = motion_at(traj, t)
            for what, v in (("object position", motion.position),
                            ("object rotation", motion.rotation),
                            ("object velocity", motion.velocity),
                            ("object acceleration", motion.accel)):
                _check_finite(scenario, t, what, v)
            with np.errstate(over="ignore", invalid="ignore"):
                inertia_world = motion.rotation @ scenario.object.inertia @ \
                    motion.rotation.transpose(0, 2, 1)
                wrench = object_wrench(scenario.object.mass, inertia_world, motion.accel,
                                       motion.omega, motion.omega_dot, scenario.gravity, scenario.d)
            _check_finite(scenario, t, "object wrench h_o^d", wrench)
            offsets = np.einsum("sij,nj->sni", motion.rotation, grasp_points)
            columns = []
            for stream in streams:
                targets = _targets(stream.arm, motion.rotation, motion.position, motion.velocity,
                                   motion.accel, motion.omega, motion.omega_dot)
                q, dq, ddq, J, tau = stream.advance(targets, t)
                _check_finite(scenario, t, f"arm '{stream.arm.name}' torque τ'", tau)
                columns.append((q, dq, ddq, J, tau))
                tick(stop - start)
                if stop == S:
                    stream.warn()
            raw = Samples(t=t, wrench_object=wrench, grasp_offsets=offsets,
                          jacobians=tuple(c[3] for c in columns),
                          tau_bias=tuple(c[4] for c in columns),
                          tau_max=tuple(a.tau_max for a in arms),
                          arm_names=tuple(a.name for a in arms),
                          q=tuple(c[0] for c in columns), dq=tuple(c[1] for c in columns),
                          ddq=tuple(c[2] for c in columns),
                          contacts=team_contacts([a.spec for a in arms], motion.rotation))
            yield with_drives(raw, [a.drive for a in arms]) if drives else raw


class _Redo(Exception):
    """Something is off in a chunk: the reference tracker redoes it."""


class ArmStream:
    """One arm followed chunk by chunk, warm-started across chunks.

    Attributes:
        arm: the numeric model.
        q_prev, dq_prev, ddq_prev: (n,) q [rad], q̇ [rad/s], q̈ [rad/s²] at the last
            sample of the previous chunk (None before the first).
        t_prev: time of that sample [s].
        worst, t_worst: the largest cond J so far and its time [s].
        redone: how many chunks the reference tracker redid.
    """

    def __init__(self, arm: ArmModel, rows: tuple[int, ...], gravity_in_world: np.ndarray
                 ) -> None:
        self.arm, self.rows = arm, rows
        self.gravity = np.asarray(gravity_in_world, float)  # [m/s²]
        seed = arm.spec.ik_seed
        self.q_ref = None if seed is None or len(seed) != arm.n else np.asarray(seed, float)
        self.q_prev: np.ndarray | None = None
        self.dq_prev: np.ndarray | None = None
        self.ddq_prev: np.ndarray | None = None
        self.t_prev = 0.0
        self.worst, self.t_worst = 0.0, 0.0
        self.redone = 0
        self._mapped: MappedArm | None | bool = False  # False: not built yet
        self._rule = None
        self._rule_built = False

    # --- the pieces, built on first use -------------------------------------------
    def mapped(self) -> MappedArm | None:
        """The arm's mapped CasADi functions, or None (no symbolic backend, or it disagrees)."""
        if self._mapped is False:
            key = "mapped " + self.gravity.tobytes().hex() + " " + \
                ("" if self.q_ref is None else self.q_ref.tobytes().hex())
            if key in self.arm.cache:  # built and checked for this arm, gravity and seed
                self._mapped = self.arm.cache[key]  # type: ignore[assignment]
                return self._mapped  # type: ignore[return-value]
            try:
                m = MappedArm(self.arm, self.gravity)
                q = self.q_ref if self.q_ref is not None else pin.neutral(self.arm.model)
                self._mapped = m if m.agrees_with(self.arm, q, self.gravity) else None
            except Exception:  # no adam, or a model it cannot build: the reference tracker
                self._mapped = None
            self.arm.cache[key] = self._mapped
        return self._mapped  # type: ignore[return-value]

    def rule(self):  # -> posture.PostureRule | None
        """The posture rule if the reference tracker uses one for this arm."""
        if not self._rule_built:
            if self.q_ref is not None and self.arm.n > len(self.rows) == 6:
                self._rule = posture_rule_of(self.arm)
            self._rule_built = True
        return self._rule

    # --- one chunk ------------------------------------------------------------------
    def advance(self, targets: GraspTargets, t: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ (S, n), J's task rows (S, d, n) and τ' (S, n) [N·m] at the chunk's samples."""
        try:
            q, dq, ddq, J, cond, tau = self._fast(targets, t)
            k = int(np.argmax(cond))
            worst, t_worst = float(cond[k]), float(t[k])
        except _Redo:
            self.redone += 1
            q, dq, ddq, J, tau, worst, t_worst = self._reference(targets, t)
        if worst > self.worst:
            self.worst, self.t_worst = worst, t_worst
        self.q_prev, self.dq_prev, self.ddq_prev = q[-1].copy(), dq[-1].copy(), ddq[-1].copy()
        self.t_prev = float(t[-1])
        return q, dq, ddq, J, tau

    def warn(self) -> None:
        """The ConditioningWarning of the reference tracker, if cond J went above its bound."""
        if self.worst > WARN_CONDITION:
            _warn_conditioning(self.arm, self.worst, self.t_worst, stacklevel=4)

    def _reference(self, targets: GraspTargets, t: np.ndarray) -> tuple:
        """The chunk by the reference tracker: its arrays, τ', and its worst cond J with time."""
        states, J, worst, t_worst = _track_from(self.arm, targets, t, self.rows, self.q_prev,
                                                self.t_prev, None)
        q = np.array([s.q for s in states])
        dq = np.array([s.dq for s in states])
        ddq = np.array([s.ddq for s in states])
        tau = np.array([self.arm.bias_torque(a, b, c, self.gravity) for a, b, c in
                        zip(q, dq, ddq)])
        return q, dq, ddq, J, tau, worst, t_worst

    def _fast(self, targets: GraspTargets, t: np.ndarray) -> tuple[np.ndarray, ...]:
        seed = self.arm.spec.ik_seed
        mapped = self.mapped()
        if mapped is None or (seed is not None and len(seed) != self.arm.n):
            raise _Redo
        arm, rows = self.arm, list(self.rows)
        rule = self.rule()
        if arm.n <= 6 or (rule is not None and RULE_NEWTON):
            q, J6 = self._batched_ik(mapped, targets, t, rule)
        else:
            q = self._sequential_ik(targets, t)
            J6 = mapped.kinematics(q)[2]
        J = J6[:, rows]
        cond, pinv = _condition_and_pinv(J)
        if rule is not None:
            dq, ddq = self._rule_rates(mapped, rule, q, targets)
        else:
            if not np.all(cond <= SINGULAR_CONDITION):
                raise _Redo
            dq = (pinv @ targets.twist[:, rows, None])[..., 0]
            drift = mapped.drift(q, dq)
            ddq = (pinv @ (targets.accel - drift)[:, rows, None])[..., 0]
        tau = mapped.tau_bias(q, dq, ddq)
        return q, dq, ddq, J, cond, tau

    def _batched_ik(self, mapped: MappedArm, targets: GraspTargets, t: np.ndarray,
                    rule=None) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles q (S, n) and J (S, 6, n): anchors in turn, then all samples at once.

        With a posture ``rule`` (a redundant arm) the anchors' rates are the rule's
        and the samples are refined by Newton on the rule's KKT conditions.
        """
        arm, S = self.arm, t.size
        rows = list(self.rows)
        hz = 1.0 / (t[1] - t[0]) if S > 1 else 1.0
        stride = max(1, int(round(ANCHOR_SPACING * hz)))
        first = 0 if self.q_prev is None else stride - 1
        idx = list(range(first, S, stride))
        if not idx or idx[-1] != S - 1:
            idx.append(S - 1)
        if rule is not None:
            ta, qa, dqa, ddqa = self._rule_anchors(mapped, rule, targets, t, idx)
        else:
            solved = [] if self.q_prev is None else [(self.t_prev, self.q_prev)]
            anchors = []
            try:
                for k in idx:
                    if len(solved) >= 2:  # linear extrapolation of the last two anchors
                        (t0, q0), (t1, q1) = solved[-2:]
                        start = q1 + (q1 - q0) * ((t[k] - t1) / (t1 - t0))
                    elif solved:
                        start = solved[-1][1]
                    else:
                        start = pin.neutral(arm.model) if self.q_ref is None else self.q_ref
                    pose = pin.SE3(targets.rotation[k], targets.position[k])
                    q = arm.inverse_kinematics(pose, start, t=float(t[k]), q_reference=self.q_ref)
                    solved = [solved[-1], (float(t[k]), q)] if solved else [(float(t[k]), q)]
                    anchors.append(q)
            except AllocatorError:
                raise _Redo from None
            qa = np.array(anchors)
            ta = t[idx]
            with np.errstate(all="ignore"):  # q̇, q̈ at the anchors, for the interpolation
                pinv = _pinv(mapped.kinematics(qa)[2][:, rows])
                dqa = (pinv @ targets.twist[idx][:, rows, None])[..., 0]
                drift = mapped.drift(qa, dqa)
                ddqa = (pinv @ (targets.accel[idx] - drift)[:, rows, None])[..., 0]
            if self.q_prev is not None:
                qa = np.vstack([self.q_prev, qa])
                dqa = np.vstack([self.dq_prev, dqa])  # type: ignore[list-item]  # set together
                ddqa = np.vstack([self.ddq_prev, ddqa])  # type: ignore[list-item]
                ta = np.concatenate([[self.t_prev], ta])
            if not (np.isfinite(dqa).all() and np.isfinite(ddqa).all()):
                raise _Redo
        guess = _hermite(ta, qa, dqa, ddqa, t)
        if rule is not None:
            q, err, J6 = self._rule_newton(mapped, rule, targets, guess)
        else:
            q, err, J6 = mapped.solve_ik(targets.rotation, targets.position, guess)
        if not (np.all(err <= NEWTON_ACCEPT) and np.all(np.abs(q - guess) <= GUESS_GAP)):
            raise _Redo
        q = wrap_into_limits(q, arm.lower, arm.upper)
        previous = q[:-1] if self.q_prev is None else np.vstack([self.q_prev, q[:-1]])
        jumps = np.abs(q[1:] - previous) if self.q_prev is None else np.abs(q - previous)
        if jumps.size and jumps.max() > BRANCH_JUMP:
            raise _Redo
        if np.any(q < arm.lower - LIMIT_SLACK) or np.any(q > arm.upper + LIMIT_SLACK):
            raise _Redo
        return q, J6

    def _sequential_ik(self, targets: GraspTargets, t: np.ndarray) -> np.ndarray:
        """The reference's IK loop (null-space pull, jump and limit checks), nothing else."""
        arm = self.arm
        if self.q_prev is not None:
            q = self.q_prev
        else:
            q = pin.neutral(arm.model) if self.q_ref is None else self.q_ref.copy()
        out = np.empty((t.size, arm.n))
        try:
            for k in range(t.size):
                pose = pin.SE3(targets.rotation[k], targets.position[k])
                q_new = arm.inverse_kinematics(pose, q, t=float(t[k]), q_reference=self.q_ref)
                if (k or self.q_prev is not None) and np.abs(q_new - q).max() > BRANCH_JUMP:
                    raise _Redo
                q = q_new
                arm.check_limits(q, float(t[k]))
                out[k] = q
        except AllocatorError:
            raise _Redo from None
        return out

    def _rule_anchors(self, mapped: MappedArm, rule, targets: GraspTargets, t: np.ndarray,
                      idx: list[int]) -> tuple[np.ndarray, ...]:
        """Anchors of a redundant arm, in turn: (t, q, q̇, q̈) at each, the last chunk's first.

        The first anchor of the trajectory is the reference's IK from the ik_seed
        (LM with the null-space pull); each next one is Newton on the rule's KKT
        conditions from the Taylor step q + h q̇ + ½h² q̈ of the previous anchor, or,
        if that lands more than ``GUESS_GAP`` from the step, the reference's IK
        from the previous anchor.
        """
        arm = self.arm
        solved: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []

        def rates(k: int, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            one = GraspTargets(*(x[k:k + 1] for x in targets))
            dq, ddq = self._rule_rates(mapped, rule, q[None], one)
            return dq[0], ddq[0]

        todo = list(idx)
        if self.q_prev is None:
            k = todo.pop(0)
            pose = pin.SE3(targets.rotation[k], targets.position[k])
            try:
                q = arm.inverse_kinematics(pose, self.q_ref,  # type: ignore[arg-type]
                                           t=float(t[k]), q_reference=self.q_ref)
            except AllocatorError:
                raise _Redo from None
            solved.append((float(t[k]), q, *rates(k, q)))
        else:
            solved.append((self.t_prev, self.q_prev, self.dq_prev,  # type: ignore[arg-type]
                           self.ddq_prev))
        for k in todo:
            t0, q0, dq0, ddq0 = solved[-1]
            h = float(t[k]) - t0  # [s]
            guess = q0 + h * dq0 + 0.5 * h * h * ddq0
            one = GraspTargets(*(x[k:k + 1] for x in targets))
            q, err, _ = self._rule_newton(mapped, rule, one, guess[None])
            qk = q[0]
            if not (err[0] <= NEWTON_ACCEPT and np.all(np.abs(qk - guess) <= GUESS_GAP)):
                pose = pin.SE3(targets.rotation[k], targets.position[k])  # the reference's IK
                try:
                    qk = arm.inverse_kinematics(pose, q0, t=float(t[k]), q_reference=self.q_ref)
                except AllocatorError:
                    raise _Redo from None
            solved.append((float(t[k]), qk, *rates(k, qk)))
        return tuple(np.array(c) for c in zip(*solved))

    def _rule_newton(self, mapped: MappedArm, rule, targets: GraspTargets, guess: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The posture rule's q at every sample: Newton on its KKT conditions from ``guess``.

        Unknowns (q, μ); residuals r = q − q_ref − J(q)ᵀ μ (n) and the pose error e
        (world axes, as in `MappedArm.solve_ik`); the step solves
        K(q, μ) (Δq, Δμ) = (−r, e) with K the rule's KKT matrix. Returns q, the
        largest of ‖e‖ and ‖r‖ at each sample, and the world-aligned J (S, 6, n).
        """
        q = np.array(guess, dtype=float)
        n, q_ref = self.arm.n, self.q_ref
        with np.errstate(all="ignore"):
            Jr = mapped.evaluate(rule.jacobian, q)[0]
            mu = (np.linalg.pinv(Jr.transpose(0, 2, 1)) @ (q - q_ref)[..., None])[..., 0]
            for i in range(NEWTON_ITERATIONS + 1):
                p, R, J6 = mapped.kinematics(q)
                Jr = mapped.evaluate(rule.jacobian, q)[0]
                e = np.concatenate([targets.position - p,
                                    log3(targets.rotation @ R.transpose(0, 2, 1))], axis=1)
                r = q - q_ref - (Jr.transpose(0, 2, 1) @ mu[..., None])[..., 0]
                err = np.maximum(np.linalg.norm(e, axis=1), np.linalg.norm(r, axis=1))
                if i == NEWTON_ITERATIONS or not np.any(err > NEWTON_TOL):
                    break
                K = mapped.evaluate(rule.kkt, q, mu)[0]
                try:
                    step = np.linalg.solve(K, np.concatenate([-r, e], axis=1)[..., None])[..., 0]
                except np.linalg.LinAlgError:
                    break
                if not np.isfinite(step).all():
                    break
                q += step[:, :n]
                mu += step[:, n:]
        return q, err, J6

    def _rule_rates(self, mapped: MappedArm, rule, q: np.ndarray,
                    targets: GraspTargets) -> tuple[np.ndarray, np.ndarray]:
        """The posture rule's q̇, q̈ (`PostureRule.rates`) at every sample at once."""
        n = self.arm.n
        with np.errstate(all="ignore"):
            Jr = mapped.evaluate(rule.jacobian, q)[0]  # (S, 6, n), the rule's own J
            mu = (np.linalg.pinv(Jr.transpose(0, 2, 1)) @ (q - self.q_ref)[..., None])[..., 0]
            K = mapped.evaluate(rule.kkt, q, mu)[0]
            if not np.all(np.linalg.cond(K) <= KKT_CONDITION):
                raise _Redo
            rhs = np.concatenate([np.zeros((q.shape[0], n)), targets.twist], axis=1)
            x = np.linalg.solve(K, rhs[..., None])[..., 0]
            dq, dmu = x[:, :n], x[:, n:]
            top, drift = (o[..., 0] for o in mapped.evaluate(rule.velocity_rhs, q, mu, dq, dmu))
            y = np.linalg.solve(K, np.concatenate([top, targets.accel - drift], axis=1)[..., None])
        return dq, y[:, :n, 0]


def _hermite(ta: np.ndarray, qa: np.ndarray, dqa: np.ndarray, ddqa: np.ndarray,
             t: np.ndarray) -> np.ndarray:
    """Quintic Hermite interpolation of q, q̇, q̈ given at the anchors ta, evaluated at t.

    On each interval [t_0, t_1] (h = t_1 − t_0, s = (t − t_0)/h) it is the quintic
    with the anchors' q, q̇, q̈ at both ends; exact for polynomials up to degree 5.
    """
    if ta.size == 1:
        return np.repeat(qa, t.size, axis=0)
    seg = np.clip(np.searchsorted(ta, t, side="left") - 1, 0, ta.size - 2)
    h = (ta[seg + 1] - ta[seg])[:, None]
    s = (t[:, None] - ta[seg][:, None]) / h
    s2 = s * s
    s3 = s2 * s
    s4, s5 = s3 * s, s3 * s2
    a, b = seg, seg + 1
    return ((1 - 10 * s3 + 15 * s4 - 6 * s5) * qa[a]
            + (s - 6 * s3 + 8 * s4 - 3 * s5) * h * dqa[a]
            + (0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5) * h * h * ddqa[a]
            + (0.5 * s3 - s4 + 0.5 * s5) * h * h * ddqa[b]
            + (-4 * s3 + 7 * s4 - 3 * s5) * h * dqa[b]
            + (10 * s3 - 15 * s4 + 6 * s5) * qa[b])


def _pinv(J: np.ndarray) -> np.ndarray:
    """J⁺ of every J (S, d, n), n ≥ d, full row rank assumed (not finite otherwise)."""
    if J.shape[1] == J.shape[2]:
        try:
            return np.linalg.inv(J)
        except np.linalg.LinAlgError:
            return np.full(J.shape, np.nan)
    return np.linalg.pinv(J)


def _condition_and_pinv(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``model._condition_and_pinv`` of every J (S, d, n): cond (S,) and J⁺ (S, n, d).

    cond is σ_max / σ_min from the singular values, inf (and J⁺ not finite) where
    n < d, J is not finite or σ_min = 0. J⁺ = J⁻¹ if J is square (d = n), and
    then cond is computed only where it can exceed ``WARN_CONDITION``: elsewhere
    ‖J‖_F ‖J⁻¹‖_F ≥ cond is returned instead, a bound at most √n·√n × cond and
    itself ≤ ``WARN_CONDITION``, so the warning, the singularity test and the worst
    condition number (when above the warning's bound) are those of the SVD.
    """
    S, d, n = J.shape
    if n < d or not np.isfinite(J).all():
        return np.full(S, math.inf), np.full((S, n, d), np.nan)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if n == d:
            inv = _pinv(J)
            cond = np.sqrt(np.einsum("sij,sij->s", J, J) * np.einsum("sij,sij->s", inv, inv))
            exact = ~(cond <= WARN_CONDITION)  # nan, inf and the large ones
            if exact.any():
                sv = np.linalg.svd(J[exact], compute_uv=False)
                cond[exact] = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], math.inf)
            return cond, inv
        U, sv, Vt = np.linalg.svd(J, full_matrices=False)
        cond = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], math.inf)
        pinv = (Vt.transpose(0, 2, 1) / sv[:, None, :]) @ U.transpose(0, 2, 1)
    return cond, pinv
