"""Posture design for redundant arms: the reference postures that maximise λ* (P4).

With 7-DoF arms the grasp pose does not fix q. Each arm follows the posture
rule of :mod:`allocator.posture` (q = argmin ‖q − q_ref,i‖² on the grasp pose),
so its reference posture q_ref,i, the scenario's ``ik_seed``, decides q, q̇, q̈
and with them τ'_i and J_i. Over a set 𝒮 of trajectory samples s::

    max   z − w Σ_{s, i} ‖q_{s+1,i} − q_{s,i}‖²
    over  q_ref,i, and per (s, i): q, μ, q̇, μ̇, q̈, μ̈, h; per s: λ_s; and z
    s.t.  fk_i(q_{s,i}) = grasp target_{s,i}                (IK as equality, symbolic fk)
          q_{s,i} − q_ref,i = J_i(q_{s,i})ᵀ μ_{s,i}, and the rule's velocity and
          acceleration equations (exact q̇, q̈; posture.PostureRule.residuals)
          Σ_i G_i h_{s,i} = λ_s h_o^d(s)                    (P4)
          |τ'_i(q, q̇, q̈) + J_i(q)ᵀ h_{s,i}| ≤ τ_max,i      (P4)
          z ≤ λ_s,  λ_s ≥ 0,  q_lower ≤ q_{s,i}, q_ref,i ≤ q_upper.

With one sample this is the instant design (max λ*, no smoothness term); over
several it maximises min_s λ*_s, the capability along the trajectory, and the
smoothness term keeps each arm on one branch between samples. It is a smooth
non-convex NLP, solved by IPOPT (CasADi, exact Hessian) from several starts.

Every start and the brute-force baseline come from the numeric pipeline: for a
q_ref, IK with the null-space pull (:meth:`ArmModel.inverse_kinematics`,
continued from sample to sample), the rule's exact rates, Pinocchio's τ' and J,
then P4 by `programs.build_p4` and HiGHS. The IPOPT postures are re-evaluated
by the same pipeline; the design reports that value.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from time import perf_counter
from typing import Sequence

import casadi as cs
import numpy as np

from .errors import AllocatorError, ScenarioError
from .posture import PostureRule, posture_rule
from .programs import build_p4
from .robot import ArmModel
from .sample import Sample
from .scenario import Scenario
from .solve import solve
from .states import grasp_targets, load_arms
from .symbolic import SymbolicArm, symbolic_arm
from .trajectory import ObjectMotion, object_motion
from .wrench import grasp_matrix, object_wrench

IPOPT_OPTIONS: dict[str, object] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-10,
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.acceptable_iter": 10,
    "ipopt.max_iter": 500,
    "ipopt.bound_relax_factor": 1e-10,  # keep the limits nearly hard (default 1e-8)
    "print_time": False,
    "error_on_fail": False,
}
ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
AGREE_TOL = 1e-6  # |λ_IPOPT − λ_numeric| accepted at a re-evaluated design
SMOOTH_WEIGHT = 0.1  # w of the smoothness term [1/rad²]
ROT_TRACE_MIN = 1.0  # trace(R_targetᵀ R) ≥ 1: grasp rotation error below 90°


@dataclass(frozen=True, eq=False)
class PostureCase:
    """The arms and the targets at the design samples (numbers only, no decision).

    Attributes:
        scenario: the study; must be spatial.
        arms: the numeric models. sym: their symbolic twins. rules: their posture rules.
        motion: the object's motion at the scenario's sample rate.
        indices: (S,) the design samples, indices into ``motion``.
        wrench_object: (S, 6) h_o^d [N, N·m]. grasp_offsets: (S, N, 3) r_i [m].
        targets: per sample, per arm: (pose, twist (6,), accel (6,)) of the grasp frame.
    """

    scenario: Scenario
    arms: tuple[ArmModel, ...]
    sym: tuple[SymbolicArm, ...]
    rules: tuple[PostureRule, ...]
    motion: ObjectMotion
    indices: np.ndarray
    wrench_object: np.ndarray
    grasp_offsets: np.ndarray
    targets: tuple[tuple[tuple, ...], ...]

    @property
    def times(self) -> np.ndarray:
        """(S,) [s]."""
        return self.motion.t[self.indices]


def posture_case(scenario: Scenario, times: Sequence[float],
                 arms: tuple[ArmModel, ...] | None = None, backend: str | None = None
                 ) -> PostureCase:
    """The targets of every arm at the samples nearest to ``times`` [s].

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
    R = motion.rotation[idx]
    inertia_world = R @ scenario.object.inertia @ R.transpose(0, 2, 1)
    wrench = object_wrench(scenario.object.mass, inertia_world, motion.accel[idx],
                           motion.omega[idx], motion.alpha[idx], scenario.gravity, 6)
    offsets = np.einsum("sij,nj->sni", R, np.array([a.spec.grasp_point for a in arms]))
    targets = tuple(tuple(grasp_targets(a, motion, int(k))[:3] for a in arms) for k in idx)
    return PostureCase(scenario, arms, sym, tuple(posture_rule(s) for s in sym), motion, idx,
                       wrench, offsets, targets)


# --- the numeric pipeline ---------------------------------------------------------------


@dataclass(frozen=True)
class PostureEvaluation:
    """The numeric pipeline at the design samples for given reference postures.

    Attributes:
        lam: (S,) λ* by P4 and HiGHS.
        q, mu, dq, dmu, ddq, ddmu: per arm, (S, n) or (S, 6).
        h: (S, N, 6) the optimal grasp wrenches [N, N·m].
        samples: the P4 inputs, one `Sample` per design sample.
    """

    lam: np.ndarray
    q: tuple[np.ndarray, ...]
    mu: tuple[np.ndarray, ...]
    dq: tuple[np.ndarray, ...]
    dmu: tuple[np.ndarray, ...]
    ddq: tuple[np.ndarray, ...]
    ddmu: tuple[np.ndarray, ...]
    h: np.ndarray
    samples: tuple[Sample, ...] = field(repr=False)

    @property
    def worst(self) -> float:
        """min_s λ*_s."""
        return float(self.lam.min())


def evaluate(case: PostureCase, q_refs: Sequence[np.ndarray],
             q_starts: Sequence[np.ndarray] | None = None) -> PostureEvaluation:
    """λ* at every design sample when arm i follows the posture rule for ``q_refs[i]``.

    IK with the null-space pull toward q_ref,i starts from ``q_starts[i]`` (default
    q_ref,i) at the first sample and from the previous sample's q after.

    Raises:
        Unreachable, JointLimitViolated, SingularConfiguration: from the arms.
        SolverFailed: P4 did not solve (an arm cannot move itself).
    """
    N, S = len(case.arms), len(case.indices)
    cols: dict[str, list[list[np.ndarray]]] = {k: [[] for _ in range(N)] for k in
                                                ("q", "mu", "dq", "dmu", "ddq", "ddmu")}
    q_prev = [np.asarray(q, float) for q in (q_starts if q_starts is not None else q_refs)]
    lam, hs, samples = np.empty(S), np.empty((S, N, 6)), []
    for s, k in enumerate(case.indices):
        t = float(case.motion.t[k])
        jac, bias = [], []
        for i, (arm, rule) in enumerate(zip(case.arms, case.rules)):
            pose, twist, accel = case.targets[s][i]
            q_ref = np.asarray(q_refs[i], float)
            q = arm.inverse_kinematics(pose, q_prev[i], t=t, q_reference=q_ref)
            arm.check_limits(q, t)
            r = rule.rates(q, q_ref, twist, accel, t)
            for key, val in zip(("q", "mu", "dq", "dmu", "ddq", "ddmu"),
                                (q, r.mu, r.dq, r.dmu, r.ddq, r.ddmu)):
                cols[key][i].append(val)
            jac.append(arm.jacobian_in_world(q))
            bias.append(arm.bias_torque(q, r.dq, r.ddq, case.scenario.gravity))  # [N·m]
            q_prev[i] = q
        sample = Sample(case.wrench_object[s], case.grasp_offsets[s], tuple(jac), tuple(bias),
                        tuple(a.tau_max for a in case.arms), t)
        program = build_p4(sample)
        sol = solve(program, solver="highs")
        lam[s], hs[s] = sol.objective, program.part(sol.x, "h")
        samples.append(sample)
    stack = {k: tuple(np.array(v) for v in cols[k]) for k in cols}
    return PostureEvaluation(lam, stack["q"], stack["mu"], stack["dq"], stack["dmu"],
                             stack["ddq"], stack["ddmu"], hs, tuple(samples))


def _try_evaluate(case: PostureCase, q_refs: Sequence[np.ndarray],
                  q_starts: Sequence[np.ndarray] | None = None) -> PostureEvaluation | None:
    try:
        return evaluate(case, q_refs, q_starts)
    except AllocatorError:
        return None


def random_references(case: PostureCase, count: int, rng: np.random.Generator
                      ) -> list[list[np.ndarray]]:
    """``count`` sets of q_ref,i drawn uniformly within each arm's joint limits."""
    return [[rng.uniform(a.lower, a.upper) for a in case.arms] for _ in range(count)]


@dataclass(frozen=True)
class Baseline:
    """Brute force: the numeric pipeline at random reference postures.

    Attributes:
        best: the largest min_s λ*_s found. q_ref: the reference postures that gave it.
        values: (M,) min_s λ*_s per candidate, NaN where the pipeline failed.
        runtime: [s].
    """

    best: float
    q_ref: tuple[np.ndarray, ...]
    values: np.ndarray
    runtime: float


def brute_force(case: PostureCase, count: int, seed: int = 1) -> Baseline:
    """The best of ``count`` random reference postures, by the numeric pipeline.

    Raises:
        AllocatorError: no candidate could be evaluated.
    """
    t0 = perf_counter()
    rng = np.random.default_rng(seed)
    values, best, best_ref = np.full(count, np.nan), -np.inf, None
    for m, refs in enumerate(random_references(case, count, rng)):
        ev = _try_evaluate(case, refs)
        if ev is not None:
            values[m] = ev.worst
            if ev.worst > best:
                best, best_ref = ev.worst, refs
    if best_ref is None:
        raise AllocatorError(f"no random reference posture of {count} could be evaluated")
    return Baseline(float(best), tuple(best_ref), values, perf_counter() - t0)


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


def _vee(S: cs.SX) -> cs.SX:
    return cs.vertcat(S[2, 1], S[0, 2], S[1, 0])


def _arm_block(sym: SymbolicArm, rule: PostureRule, tau_max: np.ndarray) -> cs.Function:
    """One arm at one sample: (q, q_ref, μ, q̇, μ̇, q̈, μ̈, h, p_t, R_t, v, a) ->
    (equalities, (τ' + Jᵀh)/τ_max, trace(R_tᵀ R))."""
    n = sym.n
    q, q_ref, dq, ddq = (cs.SX.sym(s, n) for s in ("q", "q_ref", "dq", "ddq"))
    mu, dmu, ddmu, h = (cs.SX.sym(s, 6) for s in ("mu", "dmu", "ddmu", "h"))
    p_t, R_t = cs.SX.sym("p_target", 3), cs.SX.sym("R_target", 3, 3)
    v, a = cs.SX.sym("twist", 6), cs.SX.sym("accel", 6)
    p, R = sym.fk(q)
    E = cs.mtimes(R_t.T, R)
    eq = cs.vertcat(p - p_t, 0.5 * _vee(E - E.T),
                    rule.residuals(q, q_ref, mu, dq, dmu, ddq, ddmu, v, a))
    tau = sym.tau_bias(q, dq, ddq) + cs.mtimes(sym.jacobian(q).T, h)  # [N·m]
    return cs.Function(f"{sym.name}_posture_block",
                       [q, q_ref, mu, dq, dmu, ddq, ddmu, h, p_t, R_t, v, a],
                       [eq, tau / cs.DM(tau_max), cs.trace(E)], {"cse": True})


@dataclass(frozen=True, eq=False)
class PostureNlp:
    """The built NLP: IPOPT over x, its bounds, and where each variable sits in x."""

    solver: cs.Function
    layout: dict[str, slice]
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    lam_rows: np.ndarray  # indices of λ_s in x


def build_posture_nlp(case: PostureCase, smooth_weight: float = SMOOTH_WEIGHT) -> PostureNlp:
    """The program of the module docstring, as a CasADi ``nlpsol`` (IPOPT)."""
    N, S = len(case.arms), len(case.indices)
    L = _Layout()
    for i, arm in enumerate(case.arms):
        L.add(f"q_ref{i}", arm.n)
    for s in range(S):
        for i, arm in enumerate(case.arms):
            for key, size in (("q", arm.n), ("mu", 6), ("dq", arm.n), ("dmu", 6),
                              ("ddq", arm.n), ("ddmu", 6), ("h", 6)):
                L.add(f"{key}{s},{i}", size)
        L.add(f"lam{s}", 1)
    z = L.add("z", 1)
    x = cs.MX.sym("x", L.n)
    part = {name: x[sl] for name, sl in L.slices.items()}
    blocks = [_arm_block(sy, ru, a.tau_max) for sy, ru, a in zip(case.sym, case.rules, case.arms)]
    g, lbg, ubg = [], [], []

    def rows(expr: cs.MX, lo: float | np.ndarray, hi: float | np.ndarray) -> None:
        g.append(expr)
        lbg.append(np.broadcast_to(lo, (expr.shape[0],)))
        ubg.append(np.broadcast_to(hi, (expr.shape[0],)))

    smooth = 0
    for s in range(S):
        net = -part[f"lam{s}"] * cs.DM(case.wrench_object[s])
        for i in range(N):
            pose, twist, accel = case.targets[s][i]
            args = [part[f"{k}{s},{i}"] for k in ("q",)] + [part[f"q_ref{i}"]] + \
                [part[f"{k}{s},{i}"] for k in ("mu", "dq", "dmu", "ddq", "ddmu", "h")]
            eq, tau, trace = blocks[i](*args, cs.DM(pose.translation), cs.DM(pose.rotation),
                                       cs.DM(twist), cs.DM(accel))
            rows(eq, 0.0, 0.0)
            rows(tau, -1.0, 1.0)
            rows(trace, ROT_TRACE_MIN, np.inf)
            net = net + cs.mtimes(cs.DM(grasp_matrix(case.grasp_offsets[s, i], 6)),
                                  part[f"h{s},{i}"])
            if s:
                dq_s = part[f"q{s},{i}"] - part[f"q{s - 1},{i}"]
                smooth = smooth + cs.sumsqr(dq_s)
        rows(net, 0.0, 0.0)
        rows(x[z] - part[f"lam{s}"], -np.inf, 0.0)
    f = -x[z] + (smooth_weight * smooth if S > 1 else 0)
    lbx, ubx = np.full(L.n, -np.inf), np.full(L.n, np.inf)
    for i, arm in enumerate(case.arms):
        names = [f"q_ref{i}"] + [f"q{s},{i}" for s in range(S)]
        for name in names:
            lbx[L.slices[name]], ubx[L.slices[name]] = arm.lower, arm.upper
    lam_rows = np.array([L.slices[f"lam{s}"].start for s in range(S)])
    lbx[lam_rows] = 0.0
    solver = cs.nlpsol("allocator_posture", "ipopt",
                       {"x": x, "f": f, "g": cs.vertcat(*g)}, IPOPT_OPTIONS)
    return PostureNlp(solver, dict(L.slices), lbx, ubx, np.concatenate(lbg),
                      np.concatenate(ubg), lam_rows)


def initial_point(nlp: PostureNlp, q_refs: Sequence[np.ndarray], ev: PostureEvaluation
                  ) -> np.ndarray:
    """x from a numeric evaluation: a feasible start of the NLP."""
    x = np.zeros(nlp.lbx.shape[0])
    sl = nlp.layout
    for i, q_ref in enumerate(q_refs):
        x[sl[f"q_ref{i}"]] = q_ref
    for s in range(len(ev.lam)):
        for i in range(len(q_refs)):
            for key, arr in (("q", ev.q), ("mu", ev.mu), ("dq", ev.dq), ("dmu", ev.dmu),
                             ("ddq", ev.ddq), ("ddmu", ev.ddmu)):
                x[sl[f"{key}{s},{i}"]] = arr[i][s]
            x[sl[f"h{s},{i}"]] = ev.h[s, i]
        x[sl[f"lam{s}"]] = ev.lam[s]
    x[sl["z"]] = ev.lam.min()
    return x


# --- the design --------------------------------------------------------------------------


@dataclass(frozen=True)
class StartResult:
    """One IPOPT run: its start, status, λ_s by IPOPT and by the numeric pipeline."""

    name: str
    status: str
    q_ref: tuple[np.ndarray, ...]
    lam_ipopt: np.ndarray
    lam_numeric: np.ndarray | None  # None: the pipeline failed at the IPOPT posture
    runtime: float  # [s]

    @property
    def agrees(self) -> bool:
        """IPOPT's λ_s and the pipeline's agree to AGREE_TOL at every sample."""
        return self.lam_numeric is not None and \
            float(np.abs(self.lam_numeric - self.lam_ipopt).max()) <= AGREE_TOL


@dataclass(frozen=True)
class PostureDesign:
    """Before/after of a posture design.

    Attributes:
        scenario: the input scenario.
        times: (S,) the design samples [s].
        q_ref_before, q_ref_after: per arm (n,) [rad]; ``after`` is the new ik_seed.
        lam_before, lam_after: (S,) λ* by the numeric pipeline at the two postures.
        lam_ipopt: (S,) λ_s at IPOPT's optimum (agrees with lam_after to AGREE_TOL).
        starts: every IPOPT run, the chosen one is ``starts[best]``.
        baseline: the brute-force result, or None if not run.
        smooth_weight: w [1/rad²].
        runtime: [s] per phase: "build", "starts", "ipopt", "baseline".
    """

    scenario: Scenario
    times: np.ndarray
    q_ref_before: tuple[np.ndarray, ...]
    q_ref_after: tuple[np.ndarray, ...]
    lam_before: np.ndarray
    lam_after: np.ndarray
    lam_ipopt: np.ndarray
    starts: tuple[StartResult, ...]
    best: int
    baseline: Baseline | None
    smooth_weight: float
    runtime: dict[str, float]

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
                     for a, q in zip(self.scenario.arms, self.q_ref_after))
        return dataclasses.replace(self.scenario, arms=arms, path="",
                                   name=name or f"{self.scenario.name}_posture")

    def summary(self) -> dict[str, object]:
        """Plain numbers for a report: min λ* before/after, baseline, runtimes, seeds."""
        return {
            "times": self.times.tolist(),
            "lambda_before": self.before, "lambda_after": self.after,
            "lambda_ipopt": float(self.lam_ipopt.min()),
            "baseline_best": None if self.baseline is None else self.baseline.best,
            "baseline_count": None if self.baseline is None else int(self.baseline.values.size),
            "starts": [{"name": r.name, "status": r.status,
                        "lambda_ipopt": float(r.lam_ipopt.min()),
                        "lambda_numeric": None if r.lam_numeric is None
                        else float(r.lam_numeric.min())} for r in self.starts],
            "ik_seed_after": {a.name: q.tolist() for a, q in
                              zip(self.scenario.arms, self.q_ref_after)},
            "runtime_s": dict(self.runtime),
        }


def _seeds(scenario: Scenario) -> list[np.ndarray]:
    out = []
    for i, a in enumerate(scenario.arms):
        if a.ik_seed is None:
            raise ScenarioError(scenario.path, f"arms[{i}].ik_seed",
                                f"arm '{a.name}' needs an ik_seed: it is the reference "
                                f"posture q_ref that the posture design replaces")
        out.append(np.asarray(a.ik_seed, float))
    return out


def _run(nlp: PostureNlp, case: PostureCase, name: str, q_refs: Sequence[np.ndarray],
         ev: PostureEvaluation) -> StartResult:
    t0 = perf_counter()
    sol = nlp.solver(x0=initial_point(nlp, q_refs, ev), lbx=nlp.lbx, ubx=nlp.ubx,
                     lbg=nlp.lbg, ubg=nlp.ubg)
    status = str(nlp.solver.stats()["return_status"])
    x = np.asarray(sol["x"]).ravel()
    elapsed = perf_counter() - t0
    q_ref = tuple(x[nlp.layout[f"q_ref{i}"]] for i in range(len(case.arms)))
    ev_after = _try_evaluate(case, q_ref) if status in ACCEPTED else None
    return StartResult(name, status, q_ref, x[nlp.lam_rows],
                       None if ev_after is None else ev_after.lam, elapsed)


def design_posture(scenario: Scenario, t: float | Sequence[float] | None = None,
                   samples: int = 1, starts: int = 3, baseline: int = 0,
                   smooth_weight: float = SMOOTH_WEIGHT, seed: int = 0,
                   backend: str | None = None) -> PostureDesign:
    """Design every arm's reference posture (ik_seed) to maximise λ* (module docstring).

    Args:
        scenario: a spatial scenario whose arms all have an ik_seed.
        t: the instant(s) [s]; None with ``samples = 1`` is the sample where λ* is
            lowest at the current ik_seed among 11 evenly spaced ones, and None with
            ``samples > 1`` is ``samples`` evenly spaced instants over the trajectory.
        samples: number of design samples when ``t`` is None.
        starts: random IPOPT starts in addition to the scenario's ik_seed.
        baseline: number of random reference postures for the brute-force
            baseline (0: none).
        smooth_weight: w of Σ‖q_{s+1} − q_s‖² [1/rad²].
        seed: of the random starts (the baseline uses ``seed + 1``).
        backend: the symbolic backend (default: the first available).

    Raises:
        AllocatorError: no IPOPT run gave a posture that the numeric pipeline
            confirms, or the scenario's own ik_seed cannot be evaluated.
    """
    seeds = _seeds(scenario)
    t_all = object_motion(scenario.trajectory).t
    if t is None:
        grid = np.linspace(t_all[0], t_all[-1], 11 if samples == 1 else samples)
        if samples == 1:
            probe = posture_case(scenario, grid, backend=backend)
            t = [float(probe.times[int(np.argmin(evaluate(probe, seeds).lam))])]
        else:
            t = grid
    timer: dict[str, float] = {}
    t0 = perf_counter()
    case = posture_case(scenario, np.atleast_1d(t), backend=backend)
    nlp = build_posture_nlp(case, smooth_weight)
    timer["build"] = perf_counter() - t0
    t0 = perf_counter()
    before = evaluate(case, seeds)
    candidates: list[tuple[str, list[np.ndarray], PostureEvaluation]] = [
        ("ik_seed", seeds, before)]
    rng = np.random.default_rng(seed)
    tries = 0
    while len(candidates) < starts + 1 and tries < 20 * (starts + 1):
        tries += 1
        refs = random_references(case, 1, rng)[0]
        ev = _try_evaluate(case, refs)
        if ev is not None:
            candidates.append((f"random{len(candidates)}", refs, ev))
    timer["starts"] = perf_counter() - t0
    t0 = perf_counter()
    runs = tuple(_run(nlp, case, name, refs, ev) for name, refs, ev in candidates)
    timer["ipopt"] = perf_counter() - t0
    good = [k for k, r in enumerate(runs) if r.agrees]
    if not good:
        raise AllocatorError("posture design: no IPOPT run converged to a posture that the "
                             "numeric pipeline confirms; statuses: " +
                             ", ".join(f"{r.name} {r.status}" for r in runs))
    best = max(good, key=lambda k: float(runs[k].lam_numeric.min()))  # type: ignore[union-attr]
    base = None
    if baseline:
        base = brute_force(case, baseline, seed + 1)
        timer["baseline"] = base.runtime
    win = runs[best]
    return PostureDesign(scenario, case.times, tuple(seeds), win.q_ref, before.lam,
                         win.lam_numeric, win.lam_ipopt, runs, best, base,  # type: ignore[arg-type]
                         smooth_weight, timer)
