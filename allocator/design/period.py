"""Time scaling: the shortest cycle time at which the capability stays ≥ 1 throughout.

The path in SE(3) is kept and only the speed changes. With T_ref the scenario's
cycle time (the circle's period 2π/|ω|, or a line's duration) and T = T_ref/κ,
every velocity (v_o, ω) scales by κ and every acceleration (a_o, ω̇) by κ², at
the same points of the path (`time_scaled`). The program is::

    T* = min T  s.t.  c_k(T) ≥ 1 at every sample k,

with c = λ* (P4) or K1 (P1 under a named rule). Two methods:

- `shortest_period`: bisection on T over the numeric pipeline (``build_samples``,
  then λ* or K1 at each sample). It is exact, to its tolerance, when min_k c_k(T)
  is monotone in T; `PeriodResult.monotone` records a numerical check of that on
  a grid of T (a check at finitely many T, not a proof).
- `shortest_period_nlp`: CasADi/IPOPT over κ, the joint states at the samples
  (IK and exact-rate equalities) and, per sample, h_ik and λ_k ≥ 1 with
  Σ_i G_i h_ik = λ_k h_o^d(κ), |τ'_ik + J_iᵀ h_ik| ≤ τ_max,i (or k1_ik with
  Σ_i k1_ik ≥ 1 for K1); it minimises T_ref/κ. It must agree with the bisection.

h_o^d(κ) = h_g + κ² (h_o^d(1) − h_g), with h_g = (−m g, 0) the static wrench.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import casadi as cs
import numpy as np

from ..arms.cache import cached_arms
from ..arms.speed import joint_speed
from ..arms.states import build_samples
from ..errors import AllocatorError, Infeasible, SolverFailed
from ..methods.nlp import ACCEPTED, FEAS_TOL
from ..programs.closed_form import DEFAULT_RULE
from ..scene.scenario import Scenario, rpy_matrix
from ..scene.trajectory import object_motion
from ..spatial import object_wrench
from .nlp import (
    IPOPT_OPTIONS,
    arm_states,
    motion_parameters,
    object_wrenches,
    run_ipopt,
    sample_block,
    start_wrenches,
)
from .samples import capability_series, cycle_scenario, cycle_time, worst

MAX_STEPS = 40  # halvings / doublings allowed while bracketing T*
KAPPA_BOUNDS = (1e-3, 1e3)  # speed factors the NLP may take
QUASI_STATIC = 1e6  # T_ref × this is the cycle time tried first when c(T_ref) < 1


def time_scaled(scenario: Scenario, period: float) -> Scenario:
    """The same path run with cycle time ``period`` [s].

    Velocities scale by κ = T_ref / period and accelerations by κ²; the duration and
    the sample rate scale too, so the samples fall on the same points of the path
    (same count). A tabulated law scales its ṡ by κ and s̈ by κ²; waypoints and poses
    scale their times by 1/κ (and a smoothing λ [s³] by 1/κ³, the same fit in scaled time).
    """
    if not period > 0 or not math.isfinite(period):
        raise AllocatorError(f"period must be a finite number > 0 [s], got {period}")
    kappa = cycle_time(scenario) / period
    tr = scenario.trajectory
    if tr.time_law == "table":  # ṡ scales by κ and s̈ by κ²; the path (and ω′) stay
        law = np.asarray(tr.law, float) * np.array([1.0, kappa, kappa**2])
        return dataclasses.replace(scenario, trajectory=dataclasses.replace(
            tr, law=law, duration=tr.duration / kappa, sample_rate=tr.sample_rate * kappa))
    if tr.spline:  # the poses at the scaled times: the same path, κ times as fast
        assert tr.times is not None
        return dataclasses.replace(scenario, trajectory=dataclasses.replace(
            tr, times=tr.times / kappa, duration=tr.duration / kappa,
            sample_rate=tr.sample_rate * kappa, smoothing=tr.smoothing / kappa**3))
    tr = dataclasses.replace(tr, duration=tr.duration / kappa, sample_rate=tr.sample_rate * kappa,
                             angular_rate=tr.angular_rate * kappa,
                             angular_velocity=np.asarray(tr.angular_velocity) * kappa)
    return dataclasses.replace(scenario, trajectory=tr)


def min_capability(scenario: Scenario, period: float, metric: str = "lambda",
                   rule: str = DEFAULT_RULE, solver: str = "highs") -> float:
    """Min over the scenario's samples of λ* or K1 at cycle time ``period`` [s].

    −inf if a program is infeasible at some sample, or a joint is faster than its limit
    (`allocator.arms.speed`).
    """
    scaled = time_scaled(scenario, period)
    S = build_samples(scaled)
    if S.dq and joint_speed(cached_arms(scaled), S.t, S.dq).over.any():
        return -math.inf  # a joint faster than its limit: infeasible whatever the split
    return worst(capability_series(S, metric, rule, solver))


@dataclass(frozen=True)
class PeriodResult:
    """The shortest cycle time by bisection, and the monotonicity check.

    Attributes:
        metric, rule: the capability.
        period: T* [s], the feasible end of the final bracket.
        bracket: (T_lo, T_hi) [s] at the end: c < 1 at T_lo, c ≥ 1 at T_hi.
        value: min capability at T*.
        period_before: the scenario's cycle time [s]; value_before: min capability there.
        curve: (T [s], min capability) on the check grid, T ascending.
        monotone: True if the check grid's min capability never decreases with T.
        evaluations: calls of the numeric pipeline. per_cycle: samples per cycle.
        runtime: [s].
    """

    metric: str
    rule: str
    period: float
    bracket: tuple[float, float]
    value: float
    period_before: float
    value_before: float
    curve: tuple[np.ndarray, np.ndarray]
    monotone: bool
    evaluations: int
    per_cycle: int
    runtime: float


def own_per_cycle(scenario: Scenario) -> int:
    """The scenario's own samples per cycle (circle: period × rate; line: all of them)."""
    tr = scenario.trajectory
    if tr.kind == "circle":
        return max(2, int(round(cycle_time(scenario) * tr.sample_rate)))
    return int(round(tr.duration * tr.sample_rate)) + 1


def _bracket(c, T_ref: float, c_ref: float, metric: str) -> tuple[float, float, float, float]:
    """(T_lo, T_hi, c_lo, c_hi) with c_lo < 1 ≤ c_hi, by halving or doubling from T_ref."""
    if c_ref >= 1:
        hi, c_hi = T_ref, c_ref
        for _ in range(MAX_STEPS):
            lo, c_lo = hi / 2, c(hi / 2)
            if c_lo < 1:
                return lo, hi, c_lo, c_hi
            hi, c_hi = lo, c_lo
        raise AllocatorError(f"{metric} stays ≥ 1 down to T = {hi:.3g} s; no shortest period")
    lo, c_lo = T_ref, c_ref
    if c(T_ref * QUASI_STATIC) < 1:
        raise Infeasible(f"{metric} < 1 even at T = {T_ref * QUASI_STATIC:.3g} s (quasi-static): "
                         f"the task is infeasible at any speed")
    for _ in range(MAX_STEPS):
        hi, c_hi = 2 * lo, c(2 * lo)
        if c_hi >= 1:
            return lo, hi, c_lo, c_hi
        lo, c_lo = hi, c_hi
    raise Infeasible(f"{metric} < 1 even at T = {lo:.3g} s: the task is infeasible at any speed")


def _narrow(c, lo: float, hi: float, c_lo: float, c_hi: float, rtol: float
            ) -> tuple[float, float, float, float]:
    """Shrink [lo, hi] (c_lo < 1 ≤ c_hi) until hi − lo ≤ rtol · hi.

    Illinois regula falsi on c(T) − 1, with a bisection step whenever c_lo is not
    finite and every third step, so the bracket always shrinks.
    """
    from ..progress import progress_bar

    f_lo, f_hi, side, step = c_lo - 1, c_hi - 1, 0, 0
    # counted in halvings of the bracket: done = log2(first width / width), of the number
    # a bisection needs (regula falsi's steps shrink it faster: the count jumps)
    width0 = hi - lo
    total = max(1, math.ceil(math.log2(max(width0 / (rtol * hi), 1.0))))
    done = 0
    with progress_bar(total, "period search (bracket halvings)", enabled=False) as tick:
        while hi - lo > rtol * hi:
            step += 1
            if np.isfinite(f_lo) and step % 3 and f_hi > f_lo:
                T = hi - f_hi * (hi - lo) / (f_hi - f_lo)
                T = min(max(T, lo + 1e-3 * (hi - lo)), hi - 1e-3 * (hi - lo))
            else:
                T = 0.5 * (lo + hi)
            f = c(T) - 1
            if f >= 0:
                hi, f_hi = T, f
                f_lo = f_lo / 2 if side == 1 else f_lo
                side = 1
            else:
                lo, f_lo = T, f
                f_hi = f_hi / 2 if side == -1 else f_hi
                side = -1
            now = min(total, int(math.log2(width0 / max(hi - lo, 1e-300))))
            tick(max(0, now - done))
            done = max(done, now)
    return lo, hi, f_lo + 1, f_hi + 1


def shortest_period(scenario: Scenario, metric: str = "lambda", per_cycle: int | None = None,
                    rule: str = DEFAULT_RULE, rtol: float = 1e-6, coarse: int | None = 48,
                    n_check: int = 8, solver: str = "highs") -> PeriodResult:
    """T* = min T with min_k c_k(T) ≥ 1, by a bracketing search over the numeric pipeline.

    The bracket is found (and narrowed to 1 %) on ``coarse`` samples per cycle,
    then checked, widened if needed, and narrowed to ``rtol`` on ``per_cycle``.

    Args:
        scenario: the study (circle or line).
        metric: ``"lambda"`` (λ*, P4) or ``"K1"``.
        per_cycle: samples per cycle (`cycle_scenario`); None: the scenario's own
            (`own_per_cycle`), i.e. its every sample.
        rule: K1's α/β rule.
        rtol: the search stops when T_hi − T_lo ≤ rtol · T_hi.
        coarse: samples per cycle of the first stage (None: no first stage).
        n_check: points of the monotonicity check, log-spaced from T*/2 to
            2 max(T*, T_ref), plus the final bracket.
        solver: LP backend of λ*.

    Raises:
        Infeasible: c < 1 at QUASI_STATIC (or 2^MAX_STEPS) times the scenario's cycle time.
        AllocatorError: c ≥ 1 even at 2^−MAX_STEPS times it.
    """
    t0 = perf_counter()
    K = own_per_cycle(scenario) if per_cycle is None else per_cycle
    sc = cycle_scenario(scenario, K)
    T_ref = cycle_time(sc)
    count = 0

    def on(target: Scenario):
        def c(T: float) -> float:
            nonlocal count
            count += 1
            return min_capability(target, T, metric, rule, solver)
        return c

    c = on(sc)
    c_ref = c(T_ref)
    if coarse and coarse < K:
        c_coarse = on(cycle_scenario(scenario, coarse))
        lo, hi, _, _ = _narrow(c_coarse, *_bracket(c_coarse, T_ref, c_coarse(T_ref), metric),
                               1e-2)
        lo, hi = lo * 0.99, hi * 1.01
        c_lo, c_hi = c(lo), c(hi)
        if c_hi < 1:
            lo, hi, c_lo, c_hi = _bracket(c, hi, c_hi, metric)
        elif c_lo >= 1:
            lo, hi, c_lo, c_hi = _bracket(c, lo, c_lo, metric)
    else:
        lo, hi, c_lo, c_hi = _bracket(c, T_ref, c_ref, metric)
    lo, hi, c_lo, c_hi = _narrow(c, lo, hi, c_lo, c_hi, rtol)
    Ts = np.unique(np.concatenate([np.geomspace(hi / 2, 2 * max(hi, T_ref), n_check), [lo, hi]]))
    from ..progress import progress_bar

    vals = np.empty(Ts.size)
    with progress_bar(len(Ts), "monotonicity check", enabled=False) as tick:
        for j, T in enumerate(Ts):
            vals[j] = c_lo if T == lo else c_hi if T == hi else c(T)
            tick(1)
    finite = np.where(np.isfinite(vals), vals, -1e300)
    monotone = bool(np.all(np.diff(finite) >= -1e-9 * np.maximum(1.0, np.abs(finite[1:]))))
    return PeriodResult(metric, rule, hi, (lo, hi), c_hi, T_ref, c_ref, (Ts, vals), monotone,
                        count, K, perf_counter() - t0)


@dataclass(frozen=True)
class PeriodNlpResult:
    """The shortest cycle time by CasADi/IPOPT.

    Attributes:
        period: T* [s]; kappa: T_ref / T*.
        value_numeric: min capability of the numeric pipeline at T* (same samples).
        status: IPOPT's return status; violation: its largest row/bound violation.
        runtime: [s].
    """

    metric: str
    period: float
    kappa: float
    value_numeric: float
    status: str
    violation: float
    runtime: float


def shortest_period_nlp(scenario: Scenario, metric: str = "lambda", per_cycle: int | None = 60,
                        start_period: float | None = None, rule: str = DEFAULT_RULE,
                        backend: str | None = None, solver: str = "highs") -> PeriodNlpResult:
    """T* = min T_ref/κ over κ, joint states, wrenches and λ_k ≥ 1 (see the module).

    Args:
        scenario: the study (circle or line).
        metric: ``"lambda"`` (λ*, P4) or ``"K1"``.
        per_cycle: samples per cycle (`cycle_scenario`); None: the scenario's own samples.
        start_period: a cycle time [s] where the capability is ≥ 1, where IPOPT
            starts from the numeric pipeline's states and P4's h (default: the
            scenario's own cycle time, doubled until the capability is ≥ 1).
        rule: K1's α/β rule.
        backend: symbolic backend (allocator.arms.symbolic).
        solver: LP backend of the numeric λ*.

    Raises:
        Infeasible: the capability is < 1 at ``start_period``.
        SolverFailed: IPOPT did not converge to a feasible point.
    """
    from ..progress import progress_bar

    with progress_bar(4, "CasADi period (start, NLP, IPOPT, check)", enabled=False,
                      phases=True) as tick:
        return _period_nlp(scenario, metric, per_cycle, rule, start_period, backend, solver,
                           tick)


def _period_nlp(scenario: Scenario, metric: str, per_cycle: int | None, rule: str,
                start_period: float | None, backend: str | None, solver: str,
                tick: Any) -> PeriodNlpResult:
    """`shortest_period_nlp`, ticking ``tick`` once per phase."""
    t0 = perf_counter()
    sc = scenario if per_cycle is None else cycle_scenario(scenario, per_cycle)
    T_ref = cycle_time(sc)
    T_start = start_period or T_ref
    free = tuple(range(len(sc.arms)))
    for step in range(MAX_STEPS):
        S = build_samples(time_scaled(sc, T_start))
        w0, c0 = start_wrenches(S, metric, rule, solver)
        if worst(c0) >= 1:
            break
        if start_period is not None or step == MAX_STEPS - 1:
            raise Infeasible(f"{metric} < 1 at the start period {T_start:.4g} s "
                             f"(min {worst(c0):.4g})")
        T_start *= 2
    tick(1)
    block = sample_block(sc, free, metric, rule, backend, limit_margin=0.0, max_condition=None)
    motion = object_motion(sc.trajectory)
    K = motion.t.size
    kappa = cs.MX.sym("kappa")
    X, L = cs.MX.sym("X", block.lbx.size, K), cs.MX.sym("lam", 1 if metric == "lambda" else 0, K)
    P = motion_parameters(motion)
    scale = np.concatenate([np.zeros(12), np.ones(3), 2 * np.ones(3), np.ones(3), 2 * np.ones(3)])
    P_kappa = cs.DM(P) * cs.repmat(cs.power(kappa, cs.DM(scale)), 1, K)
    h_nom = object_wrenches(sc, motion).T  # (d, K)
    h_g = object_wrench(sc.object.mass, sc.object.inertia, np.zeros(3), np.zeros(3),
                        np.zeros(3), sc.gravity, sc.d)[:, None]
    H = cs.DM(h_g) + kappa**2 * cs.DM(h_nom - h_g)
    lam_in = L if metric == "lambda" else cs.DM.ones(1, K)
    grasps = np.concatenate([np.concatenate([a.grasp_point, rpy_matrix(a.grasp_rpy_deg).ravel(
        order="F")]) for a in sc.arms])
    G = block.fn.map(K)(X, lam_in, cs.repmat(cs.DM(grasps), 1, K), P_kappa, H,
                        cs.DM.zeros(0, K))
    nlp: dict[str, Any] = {"x": cs.vertcat(kappa, cs.vec(X), cs.vec(L)), "f": T_ref / kappa,
                           "g": cs.vec(G)}
    ipopt = cs.nlpsol("period", "ipopt", nlp, IPOPT_OPTIONS)
    tick(1)
    n_lam = K if metric == "lambda" else 0
    x0 = np.concatenate([[T_ref / T_start], np.vstack([arm_states(S, free), w0]).T.ravel(),
                         c0[:n_lam]])
    lbx = np.concatenate([[KAPPA_BOUNDS[0]], np.tile(block.lbx, K), np.ones(n_lam)])
    ubx = np.concatenate([[KAPPA_BOUNDS[1]], np.tile(block.ubx, K), np.full(n_lam, np.inf)])
    x, status, viol = run_ipopt(ipopt, x0, lbx, ubx, np.tile(block.lbg, K), np.tile(block.ubg, K))
    tick(1)
    if status not in ACCEPTED or viol > FEAS_TOL:
        raise SolverFailed("ipopt", status, nlp, f"time scaling: violation {viol:.3g}")
    T = T_ref / float(x[0])
    return PeriodNlpResult(metric, T, float(x[0]), min_capability(sc, T, metric, rule, solver),
                           status, viol, perf_counter() - t0)
