"""Posture design for redundant arms: the postures that maximise λ* (P4).

With 7-DoF arms the grasp pose does not fix q. Each arm follows the posture
rule of :mod:`allocator.posture` (q = argmin ‖q − q_ref,i‖² on the grasp pose,
q_ref,i the scenario's ``ik_seed``), which decides q, q̇, q̈ and with them τ'_i
and J_i. The design chooses each arm's posture at the first design sample s0,
and that posture becomes its reference: q_ref,i = q_{s0,i}. So the new
``ik_seed`` is a posture the arm really takes, and IK pulled toward it lands on
it exactly at s0. Along the path p = s0, …: the design samples 𝒮 and, between
two of them, bridge samples every BRIDGE_DT where only the rule is kept::

    max   z − w Σ_{p > 0, i} ‖q_{p,i} − q_{p−1,i}‖²
    over  per (p, i): q, μ, z_null; per (s ∈ 𝒮, i): q̇, μ̇, q̈, μ̈, h; per s: λ_s; z
    s.t.  fk_i(q_{p,i}) = grasp target_{p,i}                 (IK as equality, symbolic fk)
          q_{p,i} − q_{s0,i} = J_i(q_{p,i})ᵀ μ_{p,i}          (the rule's stationarity)
          z_nullᵀ (I − g_q) z_null ≥ c,  J_i z_null = 0,  ‖z_null‖ = 1
                                   (q_{p,i} a strict minimum of the rule, as IK finds)
          |q_{p,i} − q_{p−1,i}| ≤ v_max,i Δt_p               (URDF velocity limits)
          at s ∈ 𝒮: the rule's velocity and acceleration equations (exact q̇, q̈:
          posture.PostureRule.residuals), and P4:
          Σ_i G_i h_{s,i} = λ_s h_o^d(s),  |τ'_i(q, q̇, q̈) + J_i(q)ᵀ h_{s,i}| ≤ τ_max,i
          z ≤ λ_s,  λ_s ≥ 0,  q_lower ≤ q_{p,i} ≤ q_upper.

With one sample this is the instant design, max λ* at t; over several it
maximises min_s λ*_s, the capability along the trajectory. The bridges, the
velocity limits and the smoothness term keep each arm on the branch of the rule
that IK's continuation follows from sample to sample. It is a smooth non-convex
NLP, solved by IPOPT (CasADi, exact Hessian) from several starts: the
scenario's own posture and the best of a screen of random admissible postures.

Every start and the brute-force baseline come from the numeric pipeline: for
given q_ref, IK with the null-space pull (:meth:`ArmModel.inverse_kinematics`,
continued along the path), the rule's exact rates, Pinocchio's τ' and J, then
P4 by `programs.build_p4` and HiGHS. The IPOPT postures are re-evaluated by the
same pipeline, and a design is confirmed only where the two agree.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import casadi as cs
import numpy as np

from .errors import AllocatorError, ScenarioError
from .posture import PostureRule, RuleStates, follow_rule, posture_rule
from .programs import build_p4
from .robot import ArmModel
from .sample import Sample
from .scenario import Scenario
from .solve import solve
from .states import grasp_targets, load_arms
from .symbolic import SymbolicArm, symbolic_arm
from .trajectory import ObjectMotion, object_motion
from .wrench import grasp_matrix, object_wrench

IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-10,
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.acceptable_iter": 10,
    "ipopt.max_iter": 300,
    "ipopt.bound_relax_factor": 1e-10,  # keep the limits nearly hard (default 1e-8)
    "print_time": False,
    "error_on_fail": False,
    "expand": True,  # SX: builds slower than MX for long paths, but solves 3-10x faster
}
ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
AGREE_TOL = 1e-6  # |λ_IPOPT − λ_numeric| accepted at a re-evaluated design
SMOOTH_WEIGHT = 1e-3  # w of the smoothness term [1/rad²]
BRIDGE_DT = 0.1  # [s] between bridge samples of the design path
ROT_TRACE_MIN = 1.0  # trace(R_targetᵀ R) ≥ 1: grasp rotation error below 90°
DIVERSE_GAP = 0.3  # [rad] least anchor-posture difference between two IPOPT starts
POLISH_ROUNDS = 4  # IPOPT runs per start at most (see `_run`)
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
    inertia_world = R @ scenario.object.inertia @ R.transpose(0, 2, 1)
    wrench = object_wrench(scenario.object.mass, inertia_world, motion.accel[idx],
                           motion.omega[idx], motion.alpha[idx], scenario.gravity, 6)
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


def _arm_states(case: PostureCase, i: int, q_ref: np.ndarray,
                q_start: np.ndarray | None = None) -> RuleStates:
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
        states = [_arm_states(case, i, q_refs[i], None if q_starts is None else q_starts[i])
                  for i in range(len(case.arms))]
    S, N = len(case.indices), len(case.arms)
    lam, hs, samples = np.empty(S), np.empty((S, N, 6)), []
    for s, p in enumerate(case.design_at):
        sample = Sample(case.wrench_object[s], case.grasp_offsets[s],
                        tuple(a.jacobian[p] for a in states), tuple(a.tau_bias[p] for a in states),
                        tuple(a.tau_max for a in case.arms), float(case.times[s]))
        program = build_p4(sample)
        sol = solve(program, solver="highs")
        lam[s], hs[s] = sol.objective, program.part(np.asarray(sol.x), "h")
        samples.append(sample)
    return PostureEvaluation(lam, tuple(states), hs, tuple(samples))


def _admissible(case: PostureCase, states: Sequence[RuleStates]) -> PostureEvaluation | None:
    """`evaluate` of followed arms, or None outside the NLP's feasible set.

    Outside means: at some path sample a posture is not a strict minimum of the
    rule with curvature ≥ MIN_CURVATURE, or a joint moves faster than its
    velocity limit between two path samples, or P4 does not solve.
    """
    if not all(_arm_admissible(case, i, a) for i, a in enumerate(states)):
        return None
    try:
        return evaluate(case, [a.q[0] for a in states], states=states)
    except AllocatorError:
        return None


def _arm_admissible(case: PostureCase, i: int, states: RuleStates) -> bool:
    """Whether arm i's states are in the NLP's feasible set.

    That is curvature ≥ MIN_CURVATURE at every path sample and no joint faster than
    its limit, both to ADMISSIBLE_SLACK (IPOPT's feasibility at a solution).
    """
    dt = np.diff(case.path_times)[:, None]  # [s]
    return bool(states.curvature.min() >= MIN_CURVATURE - ADMISSIBLE_SLACK and np.all(
        np.abs(np.diff(states.q, axis=0)) <= case.velocity_limit[i] * dt + ADMISSIBLE_SLACK))


def _try_evaluate(case: PostureCase, q_refs: Sequence[np.ndarray]) -> PostureEvaluation | None:
    try:
        states = [_arm_states(case, i, q) for i, q in enumerate(q_refs)]
    except AllocatorError:
        return None
    return _admissible(case, states)


def postures_at_anchor(case: PostureCase, q_refs: Sequence[np.ndarray]) -> list[np.ndarray]:
    """q_{s0,i}: where the rule for ``q_refs`` puts each arm at the anchor (first design) sample.

    Raises:
        Unreachable: from the arms.
    """
    t = float(case.times[0])
    return [arm.inverse_kinematics(case.targets[0][i][0], q_ref, t=t, q_reference=q_ref)
            for i, (arm, q_ref) in enumerate(zip(case.arms, q_refs, strict=True))]


def posture_pool(case: PostureCase, count: int, rng: np.random.Generator,
                 tries: int = 50) -> list[list[RuleStates]]:
    """Per arm, ``count`` random admissible postures followed along the design samples.

    Each arm draws q uniformly within its joint limits, takes IK with the pull
    from it to the anchor pose, and keeps that self-motion posture (as its q_ref)
    if the rule from there stays within the joint position and velocity limits
    with curvature ≥ MIN_CURVATURE along the path; at most ``tries`` draws per
    kept posture.

    Raises:
        AllocatorError: an arm found no admissible posture in its draws.
    """
    pools: list[list[RuleStates]] = []
    t = float(case.times[0])
    for i, arm in enumerate(case.arms):
        kept: list[RuleStates] = []
        for _ in range(tries * count):
            if len(kept) == count:
                break
            q0 = rng.uniform(arm.lower, arm.upper)
            try:
                q = arm.inverse_kinematics(case.targets[0][i][0], q0, t=t, q_reference=q0)
                st = _arm_states(case, i, q)
            except AllocatorError:
                continue
            if _arm_admissible(case, i, st):
                kept.append(st)
        if not kept:
            raise AllocatorError(f"arm '{arm.name}': no admissible posture in {tries * count} "
                                 f"random draws")
        pools.append(kept)
    return pools


def random_postures(case: PostureCase, count: int, rng: np.random.Generator
                    ) -> list[list[RuleStates]]:
    """``count`` random admissible designs, each arm drawn independently (`posture_pool`)."""
    return [list(c) for c in zip(*posture_pool(case, count, rng), strict=False)]


def _screen(case: PostureCase, pool_size: int, combinations: int, rng: np.random.Generator,
            sweeps: int = 2) -> list[PostureEvaluation]:
    """Admissible designs from a pool of ``pool_size`` postures per arm, best min λ* first.

    The arms' pooled postures are combined at random (``combinations`` of them, or
    all if there are fewer); then, from the best combination, coordinate sweeps
    try every pooled posture of one arm with the others held (``sweeps`` passes),
    which finds the rare branch one arm needs while the others keep theirs.
    """
    pools = posture_pool(case, pool_size, rng)
    sizes = [len(p) for p in pools]
    total = int(np.prod(sizes))
    picks = [np.unravel_index(int(f), sizes) for f in
             (range(total) if total <= combinations else
              rng.choice(total, size=combinations, replace=False))]
    seen: dict[tuple[int, ...], PostureEvaluation | None] = {}

    def score(idx: tuple[int, ...]) -> float:
        if idx not in seen:
            seen[idx] = _admissible(case, [pools[i][k] for i, k in enumerate(idx)])
        ev = seen[idx]
        return -np.inf if ev is None else ev.worst

    best = max((tuple(int(k) for k in idx) for idx in picks), key=score)
    for _ in range(sweeps):
        for i in range(len(pools)):
            best = max((best[:i] + (k,) + best[i + 1:] for k in range(sizes[i])), key=score)
    return sorted((ev for ev in seen.values() if ev is not None), key=lambda ev: -ev.worst)


@dataclass(frozen=True)
class Baseline:
    """Brute force: the numeric pipeline at random self-motion postures.

    Attributes:
        best: the largest min_s λ*_s found. q_ref: the postures (ik_seed) that gave it.
        values: (M,) min_s λ*_s per drawn design, NaN where P4 failed.
        runtime: [s].
    """

    best: float
    q_ref: tuple[np.ndarray, ...]
    values: np.ndarray
    runtime: float


def brute_force(case: PostureCase, count: int, seed: int = 1) -> Baseline:
    """The best of ``count`` random admissible designs (`random_postures`), numerically.

    Raises:
        AllocatorError: no design could be evaluated.
    """
    t0 = perf_counter()
    designs = random_postures(case, count, np.random.default_rng(seed))
    values, best, best_ref = np.full(len(designs), np.nan), -np.inf, None
    for m, states in enumerate(designs):
        ev = _admissible(case, states)
        if ev is not None:
            values[m] = ev.worst
            if ev.worst > best:
                best, best_ref = ev.worst, tuple(a.q[0] for a in states)
    if best_ref is None:
        raise AllocatorError(f"no random design of {count} could be evaluated")
    return Baseline(float(best), best_ref, values, perf_counter() - t0)


# --- the NLP -----------------------------------------------------------------------------


class _Layout:
    """Named slices of one decision vector."""

    def __init__(self) -> None:
        self.slices: dict[str, slice] = {}
        self.n = 0

    def add(self, name: str, size: int) -> slice:
        self.slices[name] = slice(self.n, self.n + size)
        self.n += size
        return self.slices[name]


def _target_part(target: tuple, k: int) -> np.ndarray:
    """Of a target (pose, twist, accel): 0 position, 1 rotation, 2 twist, 3 accel."""
    pose, twist, accel = target
    return (pose.translation, pose.rotation, twist, accel)[k]


def _vee(S: cs.SX) -> cs.SX:
    return cs.vertcat(S[2, 1], S[0, 2], S[1, 0])


def _arm_block(sym: SymbolicArm, rule: PostureRule, tau_max: np.ndarray) -> cs.Function:
    """The rows of one arm at one sample, as a CasADi function.

    (q, q_ref, μ, q̇, μ̇, q̈, μ̈, h, z, p_t, R_t, v, a) -> (equalities,
    (τ' + Jᵀh)/τ_max, trace(R_tᵀ R), zᵀ(I − g_q)z).

    z is a unit vector of the null space of J (J z = 0, zᵀz = 1); zᵀ(I − g_q)z is
    the curvature of ½‖q − q_ref‖² along the self-motion. For n = 6 there is no
    self-motion: z is unused and the curvature output is 1.

    Raises:
        AllocatorError: n > 7 (more than one degree of redundancy).
    """
    n = sym.n
    if n > 7:
        raise AllocatorError(f"arm '{sym.name}' has {n} joints: posture design handles one "
                             f"degree of redundancy (n ≤ 7)")
    redundant = n == 7
    q, q_ref, dq, ddq, z = (cs.SX.sym(s, n) for s in ("q", "q_ref", "dq", "ddq", "z"))
    mu, dmu, ddmu, h = (cs.SX.sym(s, 6) for s in ("mu", "dmu", "ddmu", "h"))
    p_t, R_t = cs.SX.sym("p_target", 3), cs.SX.sym("R_target", 3, 3)
    v, a = cs.SX.sym("twist", 6), cs.SX.sym("accel", 6)
    p, R = sym.fk(q)
    J = sym.jacobian(q)
    E = cs.mtimes(R_t.T, R)
    A = rule.kkt(q, mu)[:n, :n]  # I − g_q
    eq = [p - p_t, 0.5 * _vee(E - E.T), rule.residuals(q, q_ref, mu, dq, dmu, ddq, ddmu, v, a)]
    if redundant:
        eq += [cs.mtimes(J, z), cs.sumsqr(z) - 1.0]
    tau = sym.tau_bias(q, dq, ddq) + cs.mtimes(J.T, h)  # [N·m]
    curvature = cs.mtimes([z.T, A, z]) if redundant else cs.SX(1.0)
    return cs.Function(f"{sym.name}_posture_block",
                       [q, q_ref, mu, dq, dmu, ddq, ddmu, h, z, p_t, R_t, v, a],
                       [cs.vertcat(*eq), tau / cs.DM(tau_max), cs.trace(E), curvature],
                       {"cse": True})


def _bridge_block(sym: SymbolicArm, rule: PostureRule) -> cs.Function:
    """The rows of one arm at a bridge sample: the rule without its rates.

    (q, q_ref, μ, z, p_t, R_t) -> (equalities: pose, q − q_ref − Jᵀμ, [J z, zᵀz − 1];
    trace(R_tᵀ R); zᵀ(I − g_q)z).
    """
    n = sym.n
    q, q_ref, z = cs.SX.sym("q", n), cs.SX.sym("q_ref", n), cs.SX.sym("z", n)
    mu = cs.SX.sym("mu", 6)
    p_t, R_t = cs.SX.sym("p_target", 3), cs.SX.sym("R_target", 3, 3)
    p, R = sym.fk(q)
    J = sym.jacobian(q)
    E = cs.mtimes(R_t.T, R)
    eq = [p - p_t, 0.5 * _vee(E - E.T), q - q_ref - cs.mtimes(J.T, mu)]
    redundant = n == 7
    if redundant:
        eq += [cs.mtimes(J, z), cs.sumsqr(z) - 1.0]
    A = rule.kkt(q, mu)[:n, :n]  # I − g_q
    curvature = cs.mtimes([z.T, A, z]) if redundant else cs.SX(1.0)
    return cs.Function(f"{sym.name}_posture_bridge", [q, q_ref, mu, z, p_t, R_t],
                       [cs.vertcat(*eq), cs.trace(E), curvature], {"cse": True})


@dataclass(frozen=True, eq=False)
class PostureNlp:
    """The built NLP: IPOPT over x, its bounds, and where each variable sits in x.

    Attributes:
        solver: the ``nlpsol``. constraints: x -> g, the same rows, for checks.
        layout: variable name (``q{s},{i}``, ``h{s},{i}``, ``lam{s}``, ``worst``, ...)
            -> slice of x.
        lbx, ubx, lbg, ubg: bounds. lam_rows: indices of λ_s in x.
        torque_rows: indices of the rows (τ' + Jᵀh)/τ_max in g.
        design_at: positions of the design samples in the path.
    """

    solver: cs.Function
    constraints: cs.Function
    layout: dict[str, slice]
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    lam_rows: np.ndarray
    torque_rows: np.ndarray
    design_at: np.ndarray


def build_posture_nlp(case: PostureCase, smooth_weight: float = SMOOTH_WEIGHT) -> PostureNlp:
    """The program of the module docstring, as a CasADi ``nlpsol`` (IPOPT).

    Variables are named by path sample p and arm i: ``q{p},{i}``, ``mu``, ``z`` at
    every path sample (not μ, z at the anchor p = 0), ``dq``, ``dmu``, ``ddq``,
    ``ddmu``, ``h`` at the design samples; ``lam{s}`` per design sample; ``worst``.
    Between consecutive path samples every joint moves at most v_max Δt (its URDF
    velocity limit): with the bridges this keeps each arm on the rule's branch.
    """
    P, design = len(case.path), {int(p): s for s, p in enumerate(case.design_at)}
    L = _Layout()
    for p in range(P):
        for i, arm in enumerate(case.arms):
            keys = ["q"] + ([] if p == 0 else ["mu"] + (["z"] if arm.n > 6 else []))
            keys += ["dq", "dmu", "ddq", "ddmu", "h"] if p in design else []
            for key in keys:
                L.add(f"{key}{p},{i}", 6 if key in ("mu", "dmu", "ddmu", "h") else arm.n)
        if p in design:
            L.add(f"lam{design[p]}", 1)
    worst = L.add("worst", 1)
    x = cs.MX.sym("x", L.n)
    part = {name: x[sl] for name, sl in L.slices.items()}
    where = [[p for p in range(P) if p in design], [p for p in range(P) if p not in design]]
    column = {p: k for group in where for k, p in enumerate(group)}
    calls: list[list[tuple | None]] = []  # per arm: (full outputs, bridge outputs), mapped
    for i, (sy, ru, arm) in enumerate(zip(case.sym, case.rules, case.arms, strict=True)):
        n = arm.n

        def stack(key: str, size: int, ps: list[int], i: int = i) -> cs.MX:
            return cs.horzcat(*(part.get(f"{key}{p},{i}", cs.DM.zeros(size)) for p in ps))

        def targets(ps: list[int], k: int, i: int = i) -> cs.DM:
            return cs.horzcat(*(cs.DM(_target_part(case.targets[p][i], k)) for p in ps))

        out: list[tuple | None] = [None, None]
        for g_i, (ps, block) in enumerate(((where[0], _arm_block(sy, ru, arm.tau_max)),
                                           (where[1], _bridge_block(sy, ru)))):
            if not ps:
                continue
            common = [stack("q", n, ps), cs.repmat(part[f"q0,{i}"], 1, len(ps)),
                      stack("mu", 6, ps)]
            args: list[Any] = list(common)
            if g_i == 0:
                args += [stack(k, 6 if k in ("dmu", "ddmu", "h") else n, ps)
                         for k in ("dq", "dmu", "ddq", "ddmu", "h")]
                args += [stack("z", n, ps)] + [targets(ps, k) for k in range(4)]
            else:
                args += [stack("z", n, ps), targets(ps, 0), targets(ps, 1)]
            out[g_i] = tuple(block.map(len(ps))(*args))
        calls.append(out)
    g: list[cs.MX] = []
    lbg: list[np.ndarray] = []
    ubg: list[np.ndarray] = []
    torque_rows: list[np.ndarray] = []

    def rows(expr: cs.MX, lo: float | np.ndarray, hi: float | np.ndarray) -> np.ndarray:
        start = sum(e.shape[0] for e in g)
        g.append(expr)
        lbg.append(np.broadcast_to(lo, (expr.shape[0],)))
        ubg.append(np.broadcast_to(hi, (expr.shape[0],)))
        return np.arange(start, start + expr.shape[0])

    smooth: cs.MX | float = 0.0
    dt = np.diff(case.path_times)  # [s]
    for p in range(P):
        s = design.get(p)
        net: Any = None if s is None else -part[f"lam{s}"] * cs.DM(case.wrench_object[s])
        for i, arm in enumerate(case.arms):
            n, k = arm.n, column[p]
            q = part[f"q{p},{i}"]
            if s is None:
                eq, trace, curvature = (o[:, k] for o in calls[i][1])  # type: ignore[union-attr]
            else:
                eq, tau, trace, curvature = (o[:, k] for o in calls[i][0])  # type: ignore[union-attr]
                torque_rows.append(rows(tau, -1.0, 1.0))
                net = net + cs.mtimes(cs.DM(grasp_matrix(case.grasp_offsets[s, i], 6)),
                                      part[f"h{p},{i}"])
            if p == 0:  # q_ref = q: μ = 0, stationarity holds identically (LICQ needs it out)
                eq = cs.vertcat(eq[:6], eq[6 + n:6 + n + 2 * (n + 6)])
            rows(eq, 0.0, 0.0)
            rows(trace, ROT_TRACE_MIN, np.inf)
            if f"z{p},{i}" in part:
                rows(curvature, MIN_CURVATURE, np.inf)
            if p:
                step = q - part[f"q{p - 1},{i}"]
                bound = case.velocity_limit[i] * dt[p - 1]  # [rad]
                rows(step, -bound, bound)
                smooth = smooth + cs.sumsqr(step)
        if s is not None:
            rows(net, 0.0, 0.0)
            rows(x[worst] - part[f"lam{s}"], -np.inf, 0.0)
    f = -x[worst] + (smooth_weight * smooth if len(design) > 1 else 0)
    lbx, ubx = np.full(L.n, -np.inf), np.full(L.n, np.inf)
    for i, arm in enumerate(case.arms):
        for p in range(P):
            lbx[L.slices[f"q{p},{i}"]], ubx[L.slices[f"q{p},{i}"]] = arm.lower, arm.upper
    lam_rows = np.array([L.slices[f"lam{s}"].start for s in range(len(design))])
    lbx[lam_rows] = 0.0
    g_all = cs.vertcat(*g)
    problem: dict[str, Any] = {"x": x, "f": f, "g": g_all}
    solver = cs.nlpsol("allocator_posture", "ipopt", problem, dict(IPOPT_OPTIONS))
    return PostureNlp(solver, cs.Function("allocator_posture_g", [x], [g_all]),
                      dict(L.slices), lbx, ubx, np.concatenate(lbg), np.concatenate(ubg),
                      lam_rows, np.concatenate(torque_rows), case.design_at.copy())


def initial_point(nlp: PostureNlp, ev: PostureEvaluation) -> np.ndarray:
    """The NLP's x from a numeric evaluation at anchored postures: a feasible start."""
    x = np.zeros(nlp.lbx.shape[0])
    sl = nlp.layout
    for i, st in enumerate(ev.arms):
        for p in range(st.q.shape[0]):
            for key in ("q", "mu", "dq", "dmu", "ddq", "ddmu", "z"):
                if f"{key}{p},{i}" in sl:
                    x[sl[f"{key}{p},{i}"]] = getattr(st, key)[p]
    for s, p in enumerate(nlp.design_at):
        for i in range(len(ev.arms)):
            x[sl[f"h{p},{i}"]] = ev.h[s, i]
        x[sl[f"lam{s}"]] = ev.lam[s]
    x[sl["worst"]] = ev.lam.min()
    return x


# --- the design --------------------------------------------------------------------------


@dataclass(frozen=True)
class StartResult:
    """One multi-start run (see `_run`).

    Attributes:
        name: the start. status: IPOPT's status at its last run.
        q_ref: the run's design (anchor postures). lam_numeric: λ*_s there by the
            numeric pipeline. lam_ipopt: IPOPT's λ_s at its last run.
        confirmed: IPOPT's optimum is ``q_ref`` and the pipeline agrees (`_agree`).
        start_value: min λ* of the start. rounds: IPOPT runs. runtime: [s].
    """

    name: str
    status: str
    q_ref: tuple[np.ndarray, ...]
    lam_ipopt: np.ndarray
    lam_numeric: np.ndarray
    confirmed: bool
    start_value: float
    rounds: int
    runtime: float

    @property
    def agrees(self) -> bool:
        """IPOPT converged and the pipeline confirms it (`_agree`)."""
        return self.confirmed


def _agree(lam_ipopt: np.ndarray, lam_numeric: np.ndarray) -> bool:
    """min_s λ agrees to AGREE_TOL, and λ*_s ≥ IPOPT's λ_s − AGREE_TOL at every sample.

    IPOPT maximises min_s λ_s only, so at a sample that does not bind its λ_s is a
    feasible value, not the maximum; the pipeline's λ*_s must be at least that.
    """
    return abs(float(lam_numeric.min() - lam_ipopt.min())) <= AGREE_TOL and \
        bool(np.all(lam_numeric >= lam_ipopt - AGREE_TOL))


@dataclass(frozen=True)
class PostureDesign:
    """Before/after of a posture design.

    Attributes:
        scenario: the input scenario.
        times: (S,) the design samples [s].
        q_ref_before, q_ref_after: per arm (n,) [rad]; ``after`` is the new ik_seed,
            the designed posture at ``times[0]``.
        lam_before, lam_after: (S,) λ* by the numeric pipeline at the two postures.
        lam_ipopt: (S,) λ_s at IPOPT's optimum: if ``confirmed``, their minimum agrees
            with min lam_after to AGREE_TOL (at a sample that does not bind, λ_s is
            only a feasible value).
        confirmed: the chosen design is an IPOPT optimum that the pipeline confirms;
            False only if no run was confirmed (then the best pipeline value is kept).
        starts: every IPOPT run, the chosen one is ``starts[best]``.
        baseline: the brute-force result, or None if not run.
        smooth_weight: w [1/rad²].
        runtime: [s] per phase: "build", "starts", "ipopt", "baseline".
        case, nlp: the targets and the built NLP, for checks.
    """

    scenario: Scenario
    times: np.ndarray
    q_ref_before: tuple[np.ndarray, ...]
    q_ref_after: tuple[np.ndarray, ...]
    lam_before: np.ndarray
    lam_after: np.ndarray
    lam_ipopt: np.ndarray
    confirmed: bool
    starts: tuple[StartResult, ...]
    best: int
    baseline: Baseline | None
    smooth_weight: float
    runtime: dict[str, float]
    case: PostureCase = field(repr=False, compare=False)
    nlp: PostureNlp = field(repr=False, compare=False)

    @property
    def before(self) -> float:
        """min_s λ*_s at the scenario's ik_seed."""
        return float(self.lam_before.min())

    @property
    def after(self) -> float:
        """min_s λ*_s at the designed ik_seed (numeric pipeline)."""
        return float(self.lam_after.min())

    def optimised_scenario(self, name: str | None = None) -> Scenario:
        """The scenario with every arm's ik_seed replaced by its designed q_ref."""
        arms = tuple(dataclasses.replace(a, ik_seed=np.array(q, float))
                     for a, q in zip(self.scenario.arms, self.q_ref_after, strict=True))
        return dataclasses.replace(self.scenario, arms=arms, path="",
                                   name=name or f"{self.scenario.name}_posture")

    def summary(self) -> dict[str, object]:
        """Plain numbers for a report: min λ* before/after, baseline, runtimes, seeds."""
        return {
            "times": self.times.tolist(),
            "lambda_before": self.before, "lambda_after": self.after,
            "lambda_ipopt": float(self.lam_ipopt.min()), "confirmed": self.confirmed,
            "baseline_best": None if self.baseline is None else self.baseline.best,
            "baseline_count": None if self.baseline is None else int(self.baseline.values.size),
            "starts": [{"name": r.name, "status": r.status, "rounds": r.rounds,
                        "confirmed": r.confirmed, "lambda_start": r.start_value,
                        "lambda_ipopt": float(r.lam_ipopt.min()),
                        "lambda_numeric": float(r.lam_numeric.min())} for r in self.starts],
            "ik_seed_after": {a.name: q.tolist() for a, q in
                              zip(self.scenario.arms, self.q_ref_after, strict=True)},
            "runtime_s": dict(self.runtime),
        }


def _diverse(ranked: list[PostureEvaluation], count: int) -> list[PostureEvaluation]:
    """The best ``count`` of ``ranked``, spread out.

    A design within DIVERSE_GAP (every joint of every arm, at the anchor) of one
    already taken is skipped; the rest refill the list if it is short.
    """
    taken: list[PostureEvaluation] = []
    for ev in ranked:
        if len(taken) == count:
            break
        if all(max(float(np.abs(a.q[0] - b.q[0]).max()) for a, b in
                   zip(ev.arms, t.arms, strict=True))
               > DIVERSE_GAP for t in taken):
            taken.append(ev)
    rest = [ev for ev in ranked if all(ev is not t for t in taken)]
    return taken + rest[:count - len(taken)]


def _seeds(scenario: Scenario) -> list[np.ndarray]:
    out = []
    for i, a in enumerate(scenario.arms):
        if a.ik_seed is None:
            raise ScenarioError(scenario.path, f"arms[{i}].ik_seed",
                                f"arm '{a.name}' needs an ik_seed: it is the reference "
                                f"posture q_ref that the posture design replaces")
        out.append(np.asarray(a.ik_seed, float))
    return out


def before_postures(case: PostureCase, seeds: Sequence[np.ndarray]) -> list[np.ndarray] | None:
    """The scenario's postures at the anchor sample (IK pulled toward its ik_seed), or None."""
    try:
        return postures_at_anchor(case, seeds)
    except AllocatorError:
        return None


def _anchored(case: PostureCase, q_from: Sequence[np.ndarray], q_to: Sequence[np.ndarray],
              alpha: float) -> PostureEvaluation | None:
    """The admissible design with anchors q_from + α (q_to − q_from), or None.

    The mixed anchors are put back on the anchor poses by IK with the pull.
    """
    mix = [a + alpha * (b - a) for a, b in zip(q_from, q_to, strict=True)]
    try:
        return _try_evaluate(case, postures_at_anchor(case, mix))
    except AllocatorError:
        return None


def _run(nlp: PostureNlp, case: PostureCase, name: str, ev: PostureEvaluation) -> StartResult:
    """IPOPT from ``ev``, checked and, where needed, repaired by the numeric pipeline.

    Each IPOPT run starts from the best design so far (its pipeline states). Its
    optimum is confirmed when the pipeline at its anchors gives the same min λ*
    (`_agree`) and the run ends. Otherwise IPOPT ended some sample on another
    minimum of the rule than IK's continuation from the sample before; then the
    anchors are moved from the best design toward IPOPT's by a backtracking step
    (α = 1, ½, ¼, ⅛), the first one that raises the pipeline's min λ* is taken,
    and IPOPT runs again (at most POLISH_ROUNDS runs). So the run's value never
    falls below its start.
    """
    t0 = perf_counter()
    start_value, best = ev.worst, ev
    status, lam_ipopt, confirmed, rounds = "", np.empty(0), False, 0
    while rounds < POLISH_ROUNDS:
        rounds += 1
        sol = nlp.solver(x0=initial_point(nlp, best), lbx=nlp.lbx, ubx=nlp.ubx,
                         lbg=nlp.lbg, ubg=nlp.ubg)
        status = str(nlp.solver.stats()["return_status"])
        x = np.asarray(sol["x"]).ravel()
        lam_ipopt = x[nlp.lam_rows]
        q_new = [x[nlp.layout[f"q0,{i}"]] for i in range(len(case.arms))]
        q_old = [st.q[0] for st in best.arms]
        step = _anchored(case, q_old, q_new, 1.0) if status in ACCEPTED else None
        if step is not None and _agree(lam_ipopt, step.lam) and \
                step.worst >= best.worst - AGREE_TOL:
            best, confirmed = step, True
            break
        for alpha in (1.0, 0.5, 0.25, 0.125):
            step = _anchored(case, q_old, q_new, alpha)
            if step is not None and step.worst > best.worst + AGREE_TOL:
                best = step
                break
        else:
            break  # no step improves the pipeline's value: keep the best design
    return StartResult(name, status, tuple(st.q[0] for st in best.arms), lam_ipopt, best.lam,
                       confirmed, start_value, rounds, perf_counter() - t0)


def design_posture(scenario: Scenario, t: float | Sequence[float] | None = None,
                   samples: int = 1, starts: int = 4, pool: int = 24, screen: int = 64,
                   baseline: int = 0, bridge_dt: float = BRIDGE_DT,
                   smooth_weight: float = SMOOTH_WEIGHT, seed: int = 0,
                   backend: str | None = None) -> PostureDesign:
    """Design every arm's reference posture (ik_seed) to maximise λ* (module docstring).

    Args:
        scenario: a spatial scenario whose arms all have an ik_seed.
        t: the instant(s) [s]; None with ``samples = 1`` is the sample where λ* is
            lowest at the current ik_seed among 11 evenly spaced ones, and None with
            ``samples > 1`` is ``samples`` evenly spaced instants over the trajectory.
        samples: number of design samples when ``t`` is None.
        bridge_dt: spacing of the bridge samples between design samples [s].
        starts: IPOPT runs from random postures, in addition to the scenario's own:
            the best ``starts`` of the screened designs by the numeric pipeline's
            min λ*, no two within DIVERSE_GAP of each other.
        pool: random admissible postures drawn per arm for the screen.
        screen: random combinations of the arms' pooled postures screened (all if
            there are fewer), before coordinate sweeps over the pool (`_screen`).
        baseline: number of random self-motion postures for the brute-force
            baseline (0: none).
        smooth_weight: w of Σ‖q_{s+1} − q_s‖² [1/rad²].
        seed: of the random starts (the baseline uses ``seed + 1``).
        backend: the symbolic backend (default: the first available).

    Raises:
        AllocatorError: no start could be evaluated, or the scenario's own ik_seed
            cannot be evaluated.
    """
    seeds = _seeds(scenario)
    t_all = object_motion(scenario.trajectory).t
    if t is not None:
        times = np.atleast_1d(np.asarray(t, float))
    elif samples > 1:
        times = np.linspace(t_all[0], t_all[-1], samples)
    else:
        probe = posture_case(scenario, np.linspace(t_all[0], t_all[-1], 11), backend=backend)
        times = probe.times[[int(np.argmin(evaluate(probe, seeds).lam))]]
    timer: dict[str, float] = {}
    t0 = perf_counter()
    case = posture_case(scenario, times, backend=backend, bridge_dt=bridge_dt)
    nlp = build_posture_nlp(case, smooth_weight)
    timer["build"] = perf_counter() - t0
    t0 = perf_counter()
    before = evaluate(case, seeds)
    candidates = []
    own = before_postures(case, seeds)
    if own is not None and (ev := _try_evaluate(case, own)) is not None:
        candidates.append(("ik_seed", ev))
    if starts:
        screened = _screen(case, pool, max(screen, starts), np.random.default_rng(seed))
        candidates += [(f"random{m + 1}", ev) for m, ev in
                       enumerate(_diverse(screened, starts))]
    timer["starts"] = perf_counter() - t0
    t0 = perf_counter()
    runs = tuple(_run(nlp, case, name, ev) for name, ev in candidates)
    timer["ipopt"] = perf_counter() - t0
    if not runs:
        raise AllocatorError("posture design: no start could be evaluated (the scenario's "
                             "posture and every screened one failed the numeric pipeline)")
    confirmed = [k for k, r in enumerate(runs) if r.confirmed]
    best = max(confirmed or range(len(runs)), key=lambda k: runs[k].lam_numeric.min())
    base = None
    if baseline:
        base = brute_force(case, baseline, seed + 1)
        timer["baseline"] = base.runtime
    win = runs[best]
    return PostureDesign(scenario, case.times, tuple(seeds), win.q_ref, before.lam,
                         win.lam_numeric, win.lam_ipopt, win.confirmed, runs, best, base,
                         smooth_weight, timer, case, nlp)
