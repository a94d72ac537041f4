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

CasADi builds it from :mod:`allocator.arms.symbolic` (the rows of one sample are
:mod:`allocator.design.nlp`'s, z is :mod:`allocator.design.grasp.variables`'), IPOPT
solves it from several starts, and every start is a point the numeric pipeline
(``build_samples``, then P4 or K1) evaluated, so the NLP starts feasible.
`grid_search` is the brute-force baseline over the same z; `evaluate_grasp`
re-evaluates any z with the numeric pipeline. Arms that are not free enter as
numbers.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import casadi as cs
import numpy as np

from ...arms.states import build_samples, load_arms
from ...errors import AllocatorError, SolverFailed
from ...methods.nlp import ACCEPTED, FEAS_TOL
from ...programs.closed_form import DEFAULT_RULE
from ...progress import progress_bar
from ...sample import Samples
from ...scene.scenario import Scenario
from ...scene.trajectory import object_motion
from ..nlp import (
    IPOPT_OPTIONS,
    LIMIT_MARGIN,
    MAX_CONDITION,
    arm_states,
    condition_frobenius,
    fixed_parameters,
    motion_parameters,
    object_wrenches,
    run_ipopt,
    sample_block,
    start_wrenches,
)
from ..samples import METRICS, capability_series, cycle_scenario, distinct_samples, worst
from .variables import GraspDesign, grasp_design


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
    evals = []
    with progress_bar(len(grid), "grasp grid", enabled=False) as tick:  # the CLI reports it
        for z in grid:
            evals.append(evaluate_grasp(scenario, design, z, rule=rule, metrics=metrics,
                                        solver=solver, limit_margin=limit_margin,
                                        max_condition=max_condition))
            tick(1)
    return GridResult(grid, np.array([e.value("lambda") if "lambda" in metrics else np.nan
                                      for e in evals]),
                      np.array([e.value("K1") if "K1" in metrics else np.nan for e in evals]),
                      perf_counter() - t0)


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
        rule: K1's α/β rule (`closed_form.RULES`).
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
        backend: symbolic backend (allocator.arms.symbolic).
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
    with progress_bar(3, "final checks", enabled=False, phases=True) as tick:
        check = evaluate_grasp(sc, design, z, seeds, rule=rule, solver=solver)
        tick(1)
        before = evaluate_grasp(sc, design, z_before, rule=rule, solver=solver).value(metric)
        tick(1)
        grid_at = -math.inf
        if grid is not None:
            grid_at = (grid.best(metric)[1] if K == per_cycle else
                       evaluate_grasp(sc, design, grid.best(metric)[0], **opts).value(metric))
        tick(1)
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
    with progress_bar(1, "building the grasp NLP's samples", enabled=False) as tick:
        block = sample_block(sc, free, metric, rule, backend, opts["limit_margin"],
                             opts["max_condition"])
        tick(1)
    motion = object_motion(sc.trajectory)
    K = motion.t.size
    nx = block.lbx.size
    z_s, X, lam = cs.MX.sym("z", design.n), cs.MX.sym("X", nx, K), cs.MX.sym("lam")
    evals = []
    with progress_bar(len(candidates), "grasp starts checked", enabled=False) as tick:
        for _, z0 in candidates:
            evals.append(evaluate_grasp(sc, design, z0, **opts))
            tick(1)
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
    with progress_bar(1, "building the grasp NLP", enabled=False) as tick:
        G = block.fn.map(K)(X, cs.repmat(lam, 1, K),
                            cs.repmat(design.symbolic_grasps(sc, z_s), 1, K),
                            motion_parameters(motion), object_wrenches(sc, motion).T,
                            fixed_parameters(first, fixed))
        nlp: dict[str, Any] = {"x": cs.vertcat(z_s, cs.vec(X), lam), "f": -lam,
                               "g": cs.vec(G)}
        ipopt = cs.nlpsol("grasp", "ipopt", nlp, IPOPT_OPTIONS)
        tick(1)
    lbx = np.concatenate([lo, np.tile(block.lbx, K), [0.0 if metric == "lambda" else -np.inf]])
    ubx = np.concatenate([hi, np.tile(block.ubx, K), [np.inf]])
    lbg, ubg = np.tile(block.lbg, K), np.tile(block.ubg, K)
    records, best = [], None
    with progress_bar(len(candidates), "IPOPT starts", enabled=False) as tick:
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
            tick(1)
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
    w, c = start_wrenches(S, metric, rule, solver)
    t = float(c.min())
    if metric == "lambda":
        w = w * (t / c)  # each sample's h scaled to λ = min_k λ*_k
    return np.concatenate([z0, np.vstack([arm_states(S, free), w]).T.ravel(), [t]])
