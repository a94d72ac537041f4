"""Grasp placement: where on the object's boundary should each arm hold it?

Each free arm i slides its grasp point along the face of the object's box it
holds (an edge in the plane), and optionally turns its grasp frame about the
object's y axis by θ_i (planar only). With z the grasp variables (positions
s_i along the edges [m], angles θ_i [rad]) the program is, at the samples
t_1 … t_K of one cycle::

    max_{z, q, q̇, q̈, h, λ}  λ
    s.t. fk_i(q_ik) = the grasp pose of arm i at t_k     (IK as equalities)
         J_i(q_ik) q̇_ik = v_ik,  J_i q̈_ik + J̇_i q̇_ik = a_ik   (exact rates)
         τ'_ik = M_i q̈_ik + C_i q̇_ik + g_i + D_i q̇_ik
         Σ_i G_i(r_i(z)) h_ik = λ h_o^d(t_k),  |τ'_ik + J_iᵀ h_ik| ≤ τ_max,i
         q_lower + m ≤ q_ik ≤ q_upper − m,  κ_F(J_i(q_ik)) ≤ c_max,
         z within the edges (and ±θ_max)

so λ = min_k λ*_k(z) (P4) at the optimum. The joint-limit margin m
(`LIMIT_MARGIN`) and the bound on κ_F(J) = ‖J‖_F / σ_min(J) (`MAX_CONDITION`)
keep the motion between the design samples within the limits and the reach;
the grid applies the same two tests. With ``metric="K1"`` the wrench rows
are replaced by the paper's K1 (P1 with a named α/β rule, k0 of P0 in its
closed form, piecewise smooth): max t s.t. Σ_i k1_ik ≥ t, with
|τ'_ik + α_i J_iᵀ h_Δ + k1_ik J_iᵀ h_o^d| ≤ τ_max,i, k1 ≥ 0.

CasADi builds it from :mod:`allocator.symbolic`, IPOPT solves it from several
starts, and every start is a point the numeric pipeline (``build_samples``, then
P4 or K1) evaluated, so the NLP starts feasible. `grid_search` is the
brute-force baseline over the same z; `evaluate_grasp` re-evaluates any z
with the numeric pipeline. Arms that are not free enter as numbers.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import casadi as cs
import numpy as np

from .capability import DEFAULT_RULE, RULES, capability_k1
from .errors import AllocatorError, SolverFailed
from .programs import build_p4
from .sample import Samples
from .scenario import Scenario, rpy_matrix
from .solve import solve
from .states import build_samples, load_arms, task_rows
from .symbolic import SymbolicArm, rpy_matrix_sx, symbolic_arm
from .trajectory import ObjectMotion, object_motion
from .wrench import object_wrench

METRICS = ("lambda", "K1")
ON_FACE_TOL = 1e-6  # |r_j| ≥ (1 − tol) · half_j: the grasp point is on that face
RATE_EPS = 1e-12  # |a_j| below which a joint does not limit k0 [N·m]
IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
    "ipopt.tol": 1e-9, "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": 500,
    "ipopt.bound_relax_factor": 1e-10, "error_on_fail": False,
}
ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
FEAS_TOL = 1e-7  # largest accepted row or bound violation at an NLP solution
MAX_CONDITION = 100.0  # largest κ_F(J) = ‖J‖_F / σ_min(J) of a free arm's task Jacobian: keeps
# the arms off singular (stretched) postures, where the path between samples may leave reach
LIMIT_MARGIN = 0.01  # [rad] joint limits are tightened by this at the design samples, so
# that the motion between them stays within the URDF limits
N_MOTION = 24  # rows of one sample's motion parameters (see `motion_parameters`)


# --- sampling and the numeric pipeline ------------------------------------------------


def cycle_scenario(scenario: Scenario, per_cycle: int) -> Scenario:
    """The scenario sampled at ``per_cycle`` instants of one cycle.

    Circle: t_k = k T / K, k = 0 … K − 1, with T = 2π/|ω| the period. Line:
    K instants from start to end, both included.
    """
    if per_cycle < 2:
        raise AllocatorError(f"per_cycle must be at least 2, got {per_cycle}")
    tr = scenario.trajectory
    if tr.kind == "circle":
        if tr.angular_rate == 0:
            raise AllocatorError("a circle with angular_rate 0 has no cycle")
        period = 2 * math.pi / abs(tr.angular_rate)  # [s]
        tr = dataclasses.replace(tr, duration=period * (per_cycle - 1) / per_cycle,
                                 sample_rate=per_cycle / period)
    else:
        tr = dataclasses.replace(tr, sample_rate=(per_cycle - 1) / tr.duration)
    return dataclasses.replace(scenario, trajectory=tr)


def distinct_samples(scenario: Scenario) -> Scenario:
    """The scenario cut to the samples whose points of the path differ.

    A circle with a whole number K of samples per period repeats its sample
    points every cycle (t_k and t_k + T have the same phase); when it runs at
    least one cycle, its first K samples hold every point, and this returns
    `cycle_scenario` (scenario, K). Anything else is returned unchanged.
    """
    tr = scenario.trajectory
    if tr.kind != "circle" or tr.angular_rate == 0:
        return scenario
    per = 2 * math.pi / abs(tr.angular_rate) * tr.sample_rate
    K = int(round(per))
    if K < 2 or abs(per - K) > 1e-9 * per or round(tr.duration * tr.sample_rate) + 1 < K:
        return scenario
    return cycle_scenario(scenario, K)


def capability_series(samples: Samples, metric: str = "lambda", rule: str = DEFAULT_RULE,
                      solver: str = "highs") -> np.ndarray:
    """λ* (P4) or K1 (P1 under ``rule``) at every sample, shape (S,); NaN where infeasible."""
    if metric == "K1":
        return capability_k1(samples, rule).sum(axis=1)
    if metric != "lambda":
        raise AllocatorError(f"metric must be one of {', '.join(METRICS)}, got '{metric}'")
    out = np.full(len(samples), np.nan)
    for k in range(len(samples)):
        try:
            out[k] = solve(build_p4(samples[k]), solver=solver).objective
        except SolverFailed:
            pass
    return out


def worst(values: np.ndarray) -> float:
    """Min over samples, −inf if any sample is infeasible (NaN)."""
    v = np.asarray(values, float)
    return -math.inf if v.size == 0 or np.any(np.isnan(v)) else float(v.min())


# --- grasp variables ------------------------------------------------------------------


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


@dataclass(frozen=True)
class GraspEvaluation:
    """The numeric pipeline at one z: λ* and K1 per sample, or why it failed."""

    z: np.ndarray
    scenario: Scenario
    samples: Samples | None
    lam: np.ndarray  # (S,) λ*, NaN where infeasible
    k1: np.ndarray  # (S,) K1
    error: str = ""

    def value(self, metric: str) -> float:
        """Min over the samples (−inf if the grasp is unreachable or infeasible somewhere)."""
        if self.error:
            return -math.inf
        return worst(self.lam if metric == "lambda" else self.k1)


def evaluate_grasp(scenario: Scenario, design: GraspDesign, z: np.ndarray,
                   ik_seeds: dict[str, np.ndarray] | None = None, rule: str = DEFAULT_RULE,
                   metrics: tuple[str, ...] = METRICS, solver: str = "highs",
                   limit_margin: float = 0.0, max_condition: float | None = None
                   ) -> GraspEvaluation:
    """Apply z, then ``build_samples`` and λ* (P4) / K1 at the scenario's samples.

    An arm that cannot follow (unreachable, joint limit, singular, branch jump),
    or a free arm that comes within ``limit_margin`` [rad] of a joint limit or has
    κ_F(J) > ``max_condition``, makes the evaluation fail, recorded in ``error``.
    """
    sc = design.apply(scenario, z, ik_seeds)
    nan = np.full(0, np.nan)
    try:
        models = load_arms(sc)
        S = build_samples(sc, arms=models)
    except AllocatorError as err:
        return GraspEvaluation(np.asarray(z, float), sc, None, nan, nan,
                               f"{type(err).__name__}: {err}")
    for e in design.edges:
        m, q, J = models[e.arm], S.q[e.arm], S.jacobians[e.arm]
        why = ""
        if np.any(q < m.lower + limit_margin) or np.any(q > m.upper - limit_margin):
            why = f"arm '{m.name}' comes within {limit_margin} rad of a joint limit"
        elif max_condition is not None and condition_frobenius(J).max() > max_condition:
            why = (f"arm '{m.name}' has κ_F(J) = {condition_frobenius(J).max():.4g} > "
                   f"{max_condition:g}")
        if why:
            return GraspEvaluation(np.asarray(z, float), sc, S, nan, nan, why)
    lam = capability_series(S, "lambda", solver=solver) if "lambda" in metrics else nan
    k1 = capability_series(S, "K1", rule) if "K1" in metrics else nan
    return GraspEvaluation(np.asarray(z, float), sc, S, lam, k1)


@dataclass(frozen=True)
class GridResult:
    """The brute-force baseline: every point of a grid over z, by the numeric pipeline."""

    z: np.ndarray  # (P, n_z)
    lam_min: np.ndarray  # (P,) −inf where the grasp fails
    k1_min: np.ndarray  # (P,)
    runtime: float  # [s]

    def best(self, metric: str) -> tuple[np.ndarray, float]:
        """The best z and its min capability."""
        v = self.lam_min if metric == "lambda" else self.k1_min
        j = int(np.argmax(v))
        return self.z[j], float(v[j])

    def feasible(self, metric: str) -> int:
        """How many grid points the numeric pipeline accepts (finite min capability)."""
        return int(np.isfinite(self.lam_min if metric == "lambda" else self.k1_min).sum())

    def ranked(self, metric: str, count: int) -> np.ndarray:
        """The ``count`` best feasible z, best first."""
        v = self.lam_min if metric == "lambda" else self.k1_min
        order = [j for j in np.argsort(-v) if np.isfinite(v[j])]
        return self.z[order[:count]]


def grid_search(scenario: Scenario, design: GraspDesign, points: int = 5,
                rule: str = DEFAULT_RULE, metrics: tuple[str, ...] = METRICS,
                solver: str = "highs", limit_margin: float = LIMIT_MARGIN,
                max_condition: float | None = MAX_CONDITION) -> GridResult:
    """Evaluate every z of a ``points``-per-variable grid over the design's bounds.

    Each point goes through `evaluate_grasp`, with the NLP's joint-limit margin and
    κ_F bound.
    """
    lo, hi = design.bounds()
    t0 = perf_counter()
    axes = [np.linspace(a, b, points) for a, b in zip(lo, hi, strict=True)]
    grid = np.array(list(itertools.product(*axes)))
    evals = [evaluate_grasp(scenario, design, z, rule=rule, metrics=metrics, solver=solver,
                            limit_margin=limit_margin, max_condition=max_condition)
             for z in grid]
    return GridResult(grid, np.array([e.value("lambda") if "lambda" in metrics else np.nan
                                      for e in evals]),
                      np.array([e.value("K1") if "K1" in metrics else np.nan for e in evals]),
                      perf_counter() - t0)


# --- the symbolic per-sample constraints (shared with design_period) -------------------


def motion_parameters(motion: ObjectMotion) -> np.ndarray:
    """(24, S): per sample p_o (3), R_o (9, column-major), v_o, a_o, ω, ω̇ (3 each)."""
    R = motion.rotation.transpose(0, 2, 1).reshape(-1, 9)  # column-major vec of each R_o
    return np.hstack([motion.position, R, motion.velocity, motion.accel, motion.omega,
                      motion.alpha]).T


def object_wrenches(scenario: Scenario, motion: ObjectMotion) -> np.ndarray:
    """h_o^d per sample, (S, d), as ``build_samples`` computes it."""
    Iw = motion.rotation @ scenario.object.inertia @ motion.rotation.transpose(0, 2, 1)
    return object_wrench(scenario.object.mass, Iw, motion.accel, motion.omega, motion.alpha,
                         scenario.gravity, scenario.d)


def _vee(E: cs.SX) -> cs.SX:
    return 0.5 * cs.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])


def arm_sample_function(sym: SymbolicArm, rows: tuple[int, ...]) -> cs.Function:
    """One arm at one sample: (x = (q, q̇, q̈), grasp (12), motion (24)) -> (e, τ', J, r).

    e stacks, on the task ``rows``, the pose error (position [m], then
    vee(R R_tᵀ − R_t Rᵀ)/2 [-]), J q̇ − v and J q̈ + J̇ q̇ − a; J is (d × n),
    column-major, and r = R_o r_i the grasp offset in world axes [m].
    """
    n = sym.n
    x = cs.SX.sym("x", 3 * n)
    q, dq, ddq = x[:n], x[n:2 * n], x[2 * n:]
    grasp, mo = cs.SX.sym("grasp", 12), cs.SX.sym("motion", N_MOTION)
    r_obj, R_go = grasp[:3], cs.reshape(grasp[3:], 3, 3)
    p_o, R_o = mo[:3], cs.reshape(mo[3:12], 3, 3)
    v_o, a_o, w, al = mo[12:15], mo[15:18], mo[18:21], mo[21:24]
    r = cs.mtimes(R_o, r_obj)
    p_t, R_t = p_o + r, cs.mtimes(R_o, R_go)
    twist = cs.vertcat(v_o + cs.cross(w, r), w)
    accel = cs.vertcat(a_o + cs.cross(al, r) + cs.cross(w, cs.cross(w, r)), al)
    p, R = sym.fk(q)
    J = sym.jacobian(q)
    drift = cs.jtimes(cs.mtimes(J, dq), q, dq)  # J̇ q̇ [m/s², rad/s²]
    pose = cs.vertcat(p - p_t, _vee(cs.mtimes(R, R_t.T)))
    rl = list(rows)
    e = cs.vertcat(pose[rl], cs.mtimes(J[rl, :], dq) - twist[rl],
                   cs.mtimes(J[rl, :], ddq) + drift[rl] - accel[rl])
    tau = sym.tau_bias(q, dq, ddq)
    return cs.Function(f"{sym.name}_sample", [x, grasp, mo], [e, tau, cs.vec(J[rl, :]), r],
                       ["x", "grasp", "motion"], ["e", "tau", "J", "r"])


def _grasp_matrix(r: cs.SX, d: int) -> cs.SX:
    if d == 3:
        return cs.vertcat(cs.horzcat(1, 0, 0), cs.horzcat(0, 1, 0), cs.horzcat(r[2], -r[0], 1))
    S = cs.vertcat(cs.horzcat(0, -r[2], r[1]), cs.horzcat(r[2], 0, -r[0]),
                   cs.horzcat(-r[1], r[0], 0))
    return cs.vertcat(cs.horzcat(cs.SX.eye(3), cs.SX.zeros(3, 3)), cs.horzcat(S, cs.SX.eye(3)))


@dataclass(frozen=True)
class SampleBlock:
    """The per-sample function of a design NLP and the bounds of its x and rows.

    ``fn(x, lam, grasp, motion, h_o, fixed) -> g``. x holds the free arms'
    (q, q̇, q̈) then ``h`` (N, d) for λ, or ``k1`` (N,) for K1; ``grasp`` holds 12
    numbers per free arm; ``fixed`` holds τ' (n), J (d n) and r (3) of each fixed arm.
    """

    fn: cs.Function
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    free: tuple[int, ...]  # arm indices with joint-state variables
    n_joints: tuple[int, ...]  # per arm
    n_fixed: int  # length of the ``fixed`` input


def sample_block(scenario: Scenario, free: tuple[int, ...], metric: str = "lambda",
                 rule: str = DEFAULT_RULE, backend: str | None = None,
                 limit_margin: float = LIMIT_MARGIN,
                 max_condition: float | None = MAX_CONDITION) -> SampleBlock:
    """The constraints of one sample for the free arms ``free`` (indices).

    Their joint angles are bounded by the URDF limits tightened by
    ``limit_margin`` [rad], and κ_F(J) ≤ ``max_condition`` (`conditioning_rows`).
    """
    if metric not in METRICS:
        raise AllocatorError(f"metric must be one of {', '.join(METRICS)}, got '{metric}'")
    models = load_arms(scenario)
    d, rows = scenario.d, task_rows(scenario)
    for i in free:
        if models[i].n != d:
            raise AllocatorError(
                f"arm '{models[i].name}' has {models[i].n} joints for a {d}-D task: its "
                f"posture is not fixed by the grasp (design the posture instead)")
    N = len(models)
    n_joints = tuple(m.n for m in models)
    x_arm = [cs.SX.sym(f"x_{models[i].name}", 3 * models[i].n) for i in free]
    w = cs.SX.sym("w", N * d if metric == "lambda" else N)
    lam = cs.SX.sym("lam")
    grasp, mo = cs.SX.sym("grasp", 12 * len(free)), cs.SX.sym("motion", N_MOTION)
    h_o = cs.SX.sym("h_o", d)
    fixed_arms = [i for i in range(N) if i not in free]
    n_fixed = sum(n_joints[i] * (1 + d) + 3 for i in fixed_arms)
    fixed = cs.SX.sym("fixed", n_fixed)
    taus: list[Any] = [None] * N
    Js: list[Any] = [None] * N
    rs: list[Any] = [None] * N
    eq: list[Any] = []
    cond: list[Any] = []
    for j, i in enumerate(free):
        f = arm_sample_function(symbolic_arm(models[i], scenario.gravity, backend), rows)
        e, tau, J, r = f(x_arm[j], grasp[12 * j:12 * (j + 1)], mo)
        eq.append(e)
        taus[i], Js[i], rs[i] = tau, cs.reshape(J, d, n_joints[i]), r
        if max_condition is not None:
            cond.append(conditioning_rows(Js[i], max_condition))
    at = 0
    for i in fixed_arms:
        n = n_joints[i]
        taus[i] = fixed[at:at + n]
        Js[i] = cs.reshape(fixed[at + n:at + n + d * n], d, n)
        rs[i] = fixed[at + n + d * n:at + n + d * n + 3]
        at += n + d * n + 3
    tmax = [m.tau_max for m in models]
    lbx = [np.concatenate([np.concatenate([models[i].lower + limit_margin,
                                           np.full(2 * models[i].n, -np.inf)]) for i in free])]
    ubx = [np.concatenate([np.concatenate([models[i].upper - limit_margin,
                                           np.full(2 * models[i].n, np.inf)]) for i in free])]
    if metric == "lambda":
        h = cs.reshape(w, d, N)
        balance = sum(cs.mtimes(_grasp_matrix(rs[i], d), h[:, i]) for i in range(N)) - lam * h_o
        torque = [(taus[i] + cs.mtimes(Js[i].T, h[:, i])) / tmax[i] for i in range(N)]
        g = cs.vertcat(*eq, balance, *torque, *cond)
        n_eq, n_box, n_ge = sum(e.numel() for e in eq) + d, sum(n_joints), 0
        lbx.append(np.full(N * d, -np.inf))
        ubx.append(np.full(N * d, np.inf))
    else:
        g, n_eq, n_box, n_ge = _k1_rows(eq, taus, Js, rs, tmax, w, lam, h_o, d, rule)
        g = cs.vertcat(g, *cond)
        lbx.append(np.zeros(N))
        ubx.append(np.full(N, np.inf))
    fn = cs.Function("sample", [cs.vertcat(*x_arm, w), lam, grasp, mo, h_o, fixed], [g],
                     ["x", "lam", "grasp", "motion", "h_o", "fixed"], ["g"])
    n_ge += sum(c.numel() for c in cond)
    lbg = np.concatenate([np.zeros(n_eq), -np.ones(n_box), np.zeros(n_ge)])
    ubg = np.concatenate([np.zeros(n_eq), np.ones(n_box), np.full(n_ge, np.inf)])
    return SampleBlock(fn, np.concatenate(lbx), np.concatenate(ubx), lbg, ubg, tuple(free),
                       n_joints, n_fixed)


def condition_frobenius(J: np.ndarray) -> np.ndarray:
    """κ_F(J) = ‖J‖_F / σ_min(J) over the last two axes (inf where J is rank deficient)."""
    sv = np.linalg.svd(J, compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.linalg.norm(J, axis=(-2, -1)) / sv[..., -1]


def conditioning_rows(J: cs.SX, max_condition: float) -> cs.SX:
    """Rows ≥ 0 iff κ_F(J) ≤ c: the leading minors of (JᵀJ − ‖J‖_F²/c² I) / ‖J‖_F².

    κ_F ≤ c ⇔ λ_min(JᵀJ) ≥ ‖J‖_F²/c² ⇔ that matrix is PSD; Sylvester's leading
    minors (≥ 0, here at their positive-definite interior) state it smoothly.
    """
    A = cs.mtimes(J.T, J)
    s = cs.trace(A)
    M = (A - s / max_condition**2 * cs.SX.eye(A.shape[0])) / s
    return cs.vertcat(*[cs.det(M[:j, :j]) for j in range(1, A.shape[0] + 1)])


def _k1_rows(eq, taus, Js, rs, tmax, k1, t, h_o, d, rule):
    """K1 of one sample as rows: equalities, |·| ≤ 1 utilisation rows, Σ k1 − t ≥ 0."""
    N = len(taus)
    a = [cs.mtimes(Js[i].T, h_o) for i in range(N)]  # J_iᵀ h_o^d [N·m]
    k0 = []
    for i in range(N):
        active = cs.fabs(a[i]) > RATE_EPS
        ratio = cs.if_else(active, (tmax[i] - cs.sign(a[i]) * taus[i]) / cs.fabs(a[i]), 1e9)
        k0.append(cs.fmax(cs.mmin(ratio), 0))
    k0 = cs.vertcat(*k0)
    spec = RULES[rule]
    beta = k0 / cs.sum1(k0) if spec.beta == "prop" else cs.DM.ones(N) / N
    alpha = beta if spec.alpha == "beta" else cs.DM.ones(N) / N
    delta = sum(beta[i] * rs[i] for i in range(N))
    f_o = cs.vertcat(h_o[0], 0, h_o[1]) if d == 3 else h_o[:3]
    t_delta = cs.cross(delta, f_o)
    h_delta = cs.vertcat(0, 0, -t_delta[1]) if d == 3 else cs.vertcat(0, 0, 0, -t_delta)
    rows = []
    for i in range(N):
        bias = taus[i] + alpha[i] * cs.mtimes(Js[i].T, h_delta)
        rows += [taus[i] / tmax[i], bias / tmax[i], (bias + k1[i] * a[i]) / tmax[i]]
    g = cs.vertcat(*eq, *rows, cs.sum1(k1) - t)
    n_eq = sum(e.numel() for e in eq)
    return g, n_eq, 3 * sum(x.numel() for x in taus), 1


# --- the grasp NLP --------------------------------------------------------------------


def p4_wrenches(samples: Samples, solver: str = "highs") -> tuple[np.ndarray, np.ndarray]:
    """λ*_k (S,) and the optimal h (S, N, d) of P4 at every sample (NaN where infeasible)."""
    lam = np.full(len(samples), np.nan)
    h = np.zeros((len(samples), samples.n_arms, samples.d))
    for k in range(len(samples)):
        try:
            sol = solve(build_p4(samples[k]), solver=solver)
        except SolverFailed:
            continue
        lam[k], h[k] = sol.objective, sol.part("h")
    return lam, h


def fixed_parameters(samples: Samples, fixed: list[int]) -> np.ndarray:
    """(n_fixed, S): per fixed arm τ' (n), J (d n, column-major) and r (3) at every sample."""
    cols = []
    for k in range(len(samples)):
        cols.append(np.concatenate([np.concatenate([
            samples.tau_bias[i][k], samples.jacobians[i][k].ravel(order="F"),
            samples.grasp_offsets[k, i]]) for i in fixed]) if fixed else np.zeros(0))
    return np.array(cols).T.reshape(-1, len(samples))


def arm_states(samples: Samples, free: tuple[int, ...]) -> np.ndarray:
    """(Σ 3 n_i, S): (q, q̇, q̈) of every free arm at every sample."""
    return np.vstack([np.hstack([samples.q[i], samples.dq[i], samples.ddq[i]]).T for i in free])


def run_ipopt(solver: cs.Function, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lbg: np.ndarray, ubg: np.ndarray) -> tuple[np.ndarray, str, float]:
    """(x, IPOPT's return status, the largest row or bound violation at x)."""
    try:
        out = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    except RuntimeError as e:
        raise SolverFailed("ipopt", "runtime error", None, str(e)) from e
    x, g = np.array(out["x"]).ravel(), np.array(out["g"]).ravel()
    viol = float(max(np.max(lbg - g, initial=0), np.max(g - ubg, initial=0),
                     np.max(lbx - x, initial=0), np.max(x - ubx, initial=0)))
    return x, str(solver.stats().get("return_status", "unknown")), viol


@dataclass(frozen=True)
class StartRecord:
    """One IPOPT start: its z, the numeric value there, and what IPOPT reached."""

    name: str
    z0: np.ndarray
    value0: float  # numeric min capability at z0
    z: np.ndarray
    value: float  # NLP objective; NaN if IPOPT failed or the point is infeasible
    status: str
    seconds: float
    per_cycle: int = 0  # design samples per cycle of this run


@dataclass(frozen=True)
class GraspResult:
    """The grasp design, checked by the numeric pipeline.

    Attributes:
        metric: ``"lambda"`` (min λ*) or ``"K1"``. rule: K1's α/β rule.
        design: the grasp variables. labels: one per entry of z.
        z_before, z: the scenario's grasps and the best found.
        value: the NLP objective at z (min over the design samples).
        value_numeric: the numeric pipeline at z, same samples (ik seeds from the NLP).
        value_before: the numeric pipeline at z_before, same samples.
        full_before, full_after: min λ* and min K1 over the scenario's full trajectory
            (its distinct sample points, `distinct_samples`).
        full_error: why the arms cannot follow the full trajectory at z ("" if they can).
        grid: the brute-force baseline (None if not run), at its own samples.
        grid_best: the grid's best z evaluated at the final design samples (−inf: none).
        starts: every IPOPT start.
        scenario: the optimised scenario (full trajectory, ik seeds on the NLP's branch).
        q: per free arm name, its joint angles at the design samples (K, n) [rad].
        per_cycle: design samples per cycle at the end. runtime: [s] of the whole design.
    """

    metric: str
    rule: str
    design: GraspDesign
    labels: tuple[str, ...]
    z_before: np.ndarray
    z: np.ndarray
    value: float
    value_numeric: float
    value_before: float
    full_before: dict[str, float]
    full_after: dict[str, float]
    full_error: str
    grid: GridResult | None
    grid_best: float
    starts: tuple[StartRecord, ...]
    scenario: Scenario
    q: dict[str, np.ndarray]
    per_cycle: int
    runtime: float


def optimise_grasps(scenario: Scenario, arms: tuple[str, ...] | None = None,
                    metric: str = "lambda", per_cycle: int = 24, rule: str = DEFAULT_RULE,
                    angle_max_deg: float | None = None, margin: float = 0.0,
                    grid_points: int | None = 5, grid: GridResult | None = None,
                    n_grid_starts: int = 2, n_random: int = 2, seed: int = 0,
                    limit_margin: float = LIMIT_MARGIN,
                    max_condition: float | None = MAX_CONDITION, refine: int = 2,
                    backend: str | None = None, solver: str = "highs") -> GraspResult:
    """Grasp placement maximising min over the trajectory of λ* (or K1); see the module.

    The optimum is then checked on the scenario's full trajectory. If the arms
    cannot follow it there (a joint limit or the reach crossed between design
    samples), the NLP is solved again on twice as many samples per cycle, from
    its last optimum, up to ``refine`` times.

    Args:
        scenario: the study (a box object).
        arms: names of the arms whose grasps move (default: all).
        metric: ``"lambda"`` or ``"K1"``.
        per_cycle: design samples per cycle (`cycle_scenario`).
        rule: K1's α/β rule (capability.RULES).
        angle_max_deg: see `grasp_design`.
        margin: see `grasp_design`.
        grid_points: points per variable of the brute-force grid (None: no grid).
        grid: a `grid_search` already run on the same design samples (then
            ``grid_points`` is not used).
        n_grid_starts: IPOPT starts from the best grid points.
        n_random: further starts at seeded random z.
        seed: of the random starts.
        limit_margin: joint limits are tightened by this at the design samples [rad],
            in the NLP and in the grid alike.
        max_condition: bound on κ_F(J) of the free arms (None: no bound), both alike.
        refine: largest number of sample doublings after a failed full-trajectory check.
        backend: symbolic backend (allocator.symbolic).
        solver: LP backend of the numeric λ*.

    Raises:
        SolverFailed: no start gave a feasible point.
    """
    t_begin = perf_counter()
    design = grasp_design(scenario, arms, angle_max_deg, margin)
    opts: dict[str, Any] = dict(rule=rule, solver=solver, limit_margin=limit_margin,
                                max_condition=max_condition)
    if grid is None and grid_points:
        grid = grid_search(cycle_scenario(scenario, per_cycle), design, grid_points, **opts)
    z_before = design.of(scenario)
    lo, hi = design.bounds()
    rng = np.random.default_rng(seed)
    candidates = [("scenario", z_before)]
    if grid is not None:
        candidates += [(f"grid#{j + 1}", z) for j, z in
                       enumerate(grid.ranked(metric, n_grid_starts))]
    candidates += [(f"random#{j + 1}", lo + (hi - lo) * rng.random(design.n))
                   for j in range(n_random)]
    records: list[StartRecord] = []
    K = per_cycle
    whole = distinct_samples(scenario)  # the full trajectory's distinct points
    full_b = evaluate_grasp(whole, design, z_before, rule=rule, solver=solver)
    for attempt in range(refine + 1):
        sc = cycle_scenario(scenario, K)
        runs, value, z, q = _solve_round(sc, design, candidates, metric, backend, opts)
        records += runs
        seeds = {name: qi[0] for name, qi in q.items()}
        full_a = evaluate_grasp(whole, design, z, seeds, rule=rule, solver=solver)
        if not full_a.error or attempt == refine:
            break
        K *= 2
        candidates = [(f"refined@{K}", z), ("scenario", z_before)]
    check = evaluate_grasp(sc, design, z, seeds, rule=rule, solver=solver)
    before = evaluate_grasp(sc, design, z_before, rule=rule, solver=solver).value(metric)
    grid_at = -math.inf
    if grid is not None:
        grid_at = (grid.best(metric)[1] if K == per_cycle else
                   evaluate_grasp(sc, design, grid.best(metric)[0], **opts).value(metric))
    return GraspResult(
        metric, rule, design, design.labels(), z_before, z, value, check.value(metric), before,
        {m: full_b.value(m) for m in METRICS}, {m: full_a.value(m) for m in METRICS},
        full_a.error, grid, grid_at, tuple(records), design.apply(scenario, z, seeds), q, K,
        perf_counter() - t_begin)


def _solve_round(sc: Scenario, design: GraspDesign, candidates: list[tuple[str, np.ndarray]],
                 metric: str, backend: str | None, opts: dict
                 ) -> tuple[list[StartRecord], float, np.ndarray, dict[str, np.ndarray]]:
    """IPOPT from every candidate at the samples of ``sc``.

    Returns (records, best value, best z, q per free arm (K, n)).
    """
    rule, solver = opts["rule"], opts["solver"]
    lo, hi = design.bounds()
    free = tuple(e.arm for e in design.edges)
    fixed = [i for i in range(len(sc.arms)) if i not in free]
    block = sample_block(sc, free, metric, rule, backend, opts["limit_margin"],
                         opts["max_condition"])
    motion = object_motion(sc.trajectory)
    K = motion.t.size
    nx = block.lbx.size
    z_s, X, lam = cs.MX.sym("z", design.n), cs.MX.sym("X", nx, K), cs.MX.sym("lam")
    evals = [evaluate_grasp(sc, design, z0, **opts) for _, z0 in candidates]
    ok = [e for e in evals if not e.error]
    if not ok:  # no start the numeric pipeline accepts: try without the margins
        ok = [e for e in (evaluate_grasp(sc, design, z0, rule=rule, solver=solver)
                          for _, z0 in candidates) if not e.error]
    if not ok:
        raise SolverFailed("ipopt", "no start", None, "every start grasp fails the numeric "
                           "pipeline: " + "; ".join(e.error for e in evals))
    first = ok[0].samples
    if first is None:
        raise AllocatorError("internal: an accepted evaluation without samples")
    G = block.fn.map(K)(X, cs.repmat(lam, 1, K), cs.repmat(design.symbolic_grasps(sc, z_s), 1, K),
                        motion_parameters(motion), object_wrenches(sc, motion).T,
                        fixed_parameters(first, fixed))
    nlp: dict[str, Any] = {"x": cs.vertcat(z_s, cs.vec(X), lam), "f": -lam, "g": cs.vec(G)}
    ipopt = cs.nlpsol("grasp", "ipopt", nlp, IPOPT_OPTIONS)
    lbx = np.concatenate([lo, np.tile(block.lbx, K), [0.0 if metric == "lambda" else -np.inf]])
    ubx = np.concatenate([hi, np.tile(block.ubx, K), [np.inf]])
    lbg, ubg = np.tile(block.lbg, K), np.tile(block.ubg, K)
    records, best = [], None
    for (name, z0), ev in zip(candidates, evals, strict=True):
        v0 = ev.value(metric)
        # a start the numeric pipeline cannot follow starts IPOPT infeasible, from the
        # joint states of the first start that it can follow
        x0 = _start_point(ev if np.isfinite(v0) else ok[0], free, metric, rule, solver, z0)
        t0 = perf_counter()
        x, status, viol = run_ipopt(ipopt, x0, lbx, ubx, lbg, ubg)
        value = float(x[-1]) if status in ACCEPTED and viol <= FEAS_TOL else math.nan
        records.append(StartRecord(name, z0, v0, x[:design.n], value, status,
                                   perf_counter() - t0, K))
        if np.isfinite(value) and (best is None or value > best[0]):
            best = (value, x)
    if best is None:
        raise SolverFailed("ipopt", records[0].status, nlp, "grasp design: no start reached "
                           "a feasible optimum (" + ", ".join(r.status for r in records) + ")")
    value, x = best
    Xs = x[design.n:-1].reshape(K, nx).T
    q, at = {}, 0
    for i in free:
        n = block.n_joints[i]
        q[sc.arms[i].name] = Xs[at:at + n].T.copy()
        at += 3 * n
    return records, value, x[:design.n], q


def _start_point(ev: GraspEvaluation, free: tuple[int, ...], metric: str, rule: str,
                 solver: str, z0: np.ndarray) -> np.ndarray:
    """A feasible NLP point at z0 from the numeric pipeline's evaluation ``ev``.

    The joint states are the pipeline's, h is P4's scaled to min λ* (or k1 is K1's
    closed form).
    """
    S = ev.samples
    if S is None:
        raise AllocatorError(f"no samples to start from: {ev.error}")
    states = arm_states(S, free)
    if metric == "lambda":
        lam_k, h = p4_wrenches(S, solver)
        t = float(lam_k.min())
        w = (h * (t / lam_k)[:, None, None]).reshape(len(S), -1).T  # column-major (d, N)
    else:
        k1 = capability_k1(S, rule)
        t = float(k1.sum(axis=1).min())
        w = k1.T
    return np.concatenate([z0, np.vstack([states, w]).T.ravel(), [t]])
