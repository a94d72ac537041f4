"""P6: the fastest rest-to-rest motion of the team along the scenario's path.

The path x(s) is the scenario's geometry (`allocator.scene.trajectory.path_points`);
each arm's q_i(s), q_i′, q_i″ come from the same IK and exact-rate machinery as the
study (`allocator.arms.tracking.track` on the path sampled with ṡ = 1, s̈ = 0, whose
q̇, q̈ are then q′, q″). The stage constraints are `allocator.programs.min_time`'s.

Three solvers of the same discretisation (K intervals, u_k = s̈ constant on each,
x_k = ṡ_k², every interval checked at both ends):

- `reachability`: TOPP-RA without damping. Backward, the controllable sets
  K_k = [x_min, x_max] (two LPs per interval: min and max x subject to interval k's
  rows and x + 2Δ_k u ∈ K_{k+1}, K_K = {0}); forward, the greedy pass from x_0 = 0
  (one LP per interval: max u). Exact for the discretisation; LPs on the warm
  layer's HiGHS engine over arrays built once.
- `transcription`: CasADi/IPOPT with ṡ_k per point (x_k = ṡ_k², so ṡ is exact in
  the damping term c_i ṡ), u_k per interval and h_a, h_b per interval; minimises
  Σ 2Δ_k / (ṡ_k + ṡ_{k+1}). Started from the damping-free reachability solution.
- `rule_reachability`: the paper's rule instead of λ* ≥ 1: K1 ≥ 1 at both ends of
  every interval, by the same backward/forward passes on a grid of (u, x) (K1 is a
  closed form but not linear in (u, x), so the LPs become grid searches).

`min_time` runs the right one for a scenario and metric, writes the time law as a
table (`time_law = "table"`) and checks the written scenario with the numeric
study (λ* ≥ 1 − 1e-6 at every sample; the torque limits get a margin, re-solved,
if the samples between the grid points need one).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from ..arms.speed import SPEED_SLACK, speed_ratio
from ..errors import AllocatorError, Infeasible, SolverFailed
from ..fast.loop import lambda_series as fast_lambda_series
from ..fast.loop import nominal_series
from ..programs.closed_form import DEFAULT_RULE
from ..programs.min_time import PathDynamics, StageArrays, stage_arrays
from ..sample import Samples
from ..scene.scenario import Scenario
from ..scene.time_law import law_times
from ..solvers.ipopt import MIN_TIME_OPTIONS
from ..solvers.warm import LPArrays, make_engine
from .path import path_dynamics, path_grid
from .speed_law import solve_drive_law

X_CAP = 1e8  # upper bound on ṡ² [per s²] where nothing limits the speed
STUDY_TOL = 1e-6  # the written scenario's study must have λ* ≥ 1 − this
MAX_MARGIN_STEPS = 6  # re-solves with tighter torque limits before giving up
MARGIN_TARGET = 2e-3  # a checked law is kept once its study min is within this above 1


# --- time laws ----------------------------------------------------------------------------


@dataclass(frozen=True)
class TimeLaw:
    """A rest-to-rest time law on the path grid.

    Attributes:
        s: (K + 1,) grid [rad or m]. x: (K + 1,) ṡ² [per s²]. u: (K,) s̈ per interval.
        t: (K + 1,) time at the grid points [s]; duration: t[-1] [s].
        method: ``"reachability"``, ``"transcription"`` or ``"rule_reachability"``.
        controllable: (K + 1, 2) the controllable sets [x_min, x_max] (reachability), or None.
        wrenches: (K, 2, N, d) h_i at each interval's start and end [N, N·m], or None.
        limit_scale: the torque limits were τ_max · limit_scale.
        floor: the metric was held ≥ floor at the grid points (K1's margin; 1 for λ*).
        status: the solver's word (IPOPT status for the transcription).
        runtime: [s].
    """

    s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    t: np.ndarray
    duration: float
    method: str
    controllable: np.ndarray | None = None
    wrenches: np.ndarray | None = None
    limit_scale: float = 1.0
    floor: float = 1.0
    status: str = "optimal"
    runtime: float = 0.0

    @property
    def sd(self) -> np.ndarray:
        """ṡ at the grid points (K + 1,) [per s]."""
        return np.sqrt(np.maximum(self.x, 0.0))

    def table(self) -> np.ndarray:
        """(K + 1, 3) rows s, ṡ, s̈ (s̈ of the interval that starts there; 0 at the end)."""
        return np.column_stack([self.s, self.sd, np.append(self.u, 0.0)])


def _law(s: np.ndarray, x: np.ndarray, u: np.ndarray, method: str, **kw: Any) -> TimeLaw:
    x = np.maximum(np.asarray(x, float), 0.0)  # the solver's u agrees with x to its tolerance;
    x[0] = x[-1] = 0.0  # u is recomputed so that x_{k+1} = x_k + 2 Δ_k u_k holds exactly
    u = np.diff(x) / (2 * np.diff(s))
    t = law_times(np.column_stack([s, np.sqrt(x), np.append(u, 0.0)]))
    return TimeLaw(s, x, u, t, float(t[-1]), method, **kw)


class _StageSolver:
    """Interval k's LP over the `StageArrays` rows, on the warm layer (`allocator.solvers.warm`).

    Rows: the `StageArrays` rows of interval k plus the transition x + 2Δ_k u, held for
    every interval at once (`LPArrays`, one instance per interval). Each solve starts
    from the previous optimal basis (HiGHS' hot start): neighbouring intervals differ
    little. The layer's policy settles what the warm solve does not (cold HiGHS).
    """

    def __init__(self, arr: StageArrays) -> None:
        K, m, n = arr.A.shape
        data = LPArrays(n, m + 1, K, maximise=True, name="P6 stage")
        data.A[:, :m] = arr.A
        data.A[:, m, 0], data.A[:, m, 1] = 2 * arr.step, 1.0
        data.bl[:, n:n + m], data.bu[:, n:n + m] = arr.lo, arr.hi
        self.data, self.n, self.m = data, n, m
        self.engine = make_engine(data, "highs")

    def solve(self, k: int, cost: np.ndarray, x_bounds: tuple[float, float],
              next_set: tuple[float, float], s: float = math.nan) -> np.ndarray | None:
        """Argmax cost·z over interval k with x ∈ x_bounds and x + 2Δu ∈ next_set; None if none.

        Raises:
            SolverFailed: the LP is neither solved nor proved infeasible (``s`` for the message).
        """
        dt, n, m = self.data, self.n, self.m
        np.negative(cost, out=dt.f)
        dt.bl[k, :n], dt.bu[k, :n] = -np.inf, np.inf
        dt.bl[k, 1], dt.bu[k, 1] = x_bounds
        dt.bl[k, n + m], dt.bu[k, n + m] = next_set
        outcome = self.engine.solve(k)
        if outcome == "optimal":
            return self.engine.x.copy()
        if outcome == "infeasible":
            return None
        raise SolverFailed("highs", self.engine.status,
                           why=f"P6 stage LP ({outcome}) on the interval at s = {s:.4g}")


def reachability(dyn: PathDynamics, limit_scale: float = 1.0) -> TimeLaw:
    """TOPP-RA for the damping-free team: controllable sets backward, greedy forward.

    Damping (c_i ṡ) is left out; see `transcription`.

    Raises:
        Infeasible: no rest-to-rest law exists on this grid (the path cannot be
            held even quasi-statically somewhere, or not started from rest).
    """
    t0 = perf_counter()
    arr = stage_arrays(dyn, limit_scale)
    lp = _StageSolver(arr)
    K, n, N, d = arr.A.shape[0], arr.n, dyn.n_arms, dyn.d
    ctrl = np.zeros((K + 1, 2))
    c_x = np.zeros(n)
    c_x[1] = 1.0
    cap = np.minimum(dyn.speed_cap, X_CAP)  # the joint speed limits on ṡ²
    for k in range(K - 1, -1, -1):
        nxt = (ctrl[k + 1, 0], ctrl[k + 1, 1])
        hi = lp.solve(k, c_x, (0.0, cap[k]), nxt, dyn.s[k])
        if hi is None:
            raise Infeasible(f"P6: no feasible state on the interval at s = {dyn.s[k]:.4g} that "
                             f"can still stop at the end (torque limits × {limit_scale:.6g})")
        lo = lp.solve(k, -c_x, (0.0, cap[k]), nxt, dyn.s[k])
        ctrl[k] = (max(0.0, lo[1]) if lo is not None else 0.0, hi[1])
    if ctrl[0, 0] > 1e-12:
        raise Infeasible(f"P6: the motion cannot start from rest (ṡ² ≥ {ctrl[0, 0]:.3g})")
    c_u = np.zeros(n)
    c_u[0] = 1.0
    x = np.zeros(K + 1)
    u = np.zeros(K)
    wrenches = np.zeros((K, 2, N, d))
    for k in range(K):
        nxt = (ctrl[k + 1, 0], ctrl[k + 1, 1])
        z = None
        for slack in (1e-10, 1e-7, 1e-5):
            z = lp.solve(k, c_u, (max(0.0, x[k] - slack * max(1.0, x[k])), x[k]), nxt,
                         dyn.s[k])
            if z is not None:
                break
        if z is None:
            raise SolverFailed("highs", "infeasible", why=f"P6 forward pass at s = {dyn.s[k]:.4g}")
        x[k], u[k] = z[1], z[0]
        x[k + 1] = min(max(z[1] + 2 * arr.step[k] * z[0], 0.0), ctrl[k + 1, 1])
        wrenches[k] = z[2:].reshape(2, N, d)
    return _law(dyn.s, x, u, "reachability", controllable=ctrl, wrenches=wrenches,
                limit_scale=limit_scale, runtime=perf_counter() - t0)


def transcription(dyn: PathDynamics, start: TimeLaw, damping: bool = True,
                  limit_scale: float = 1.0, options: dict[str, Any] | None = None) -> TimeLaw:
    """P6 by CasADi/IPOPT, with the damping term c_i ṡ exact (see the module).

    Variables: ṡ_k ≥ 0 (K + 1; ṡ_0 = ṡ_K = 0), u_k (K), h_a, h_b (K, N·d). Rows: the
    `stage_arrays` rows with x_k = ṡ_k², the damping c_i(s_p) ṡ_p added to the torque
    rows of point p, and x_{k+1} = x_k + 2Δ_k u_k. Objective Σ 2Δ_k / (ṡ_k + ṡ_{k+1}).

    Raises:
        SolverFailed: IPOPT did not reach a feasible optimum.
    """
    import casadi as cs

    t0 = perf_counter()
    arr = stage_arrays(dyn, limit_scale)
    K, m, n = arr.A.shape
    N, d = dyn.n_arms, dyn.d
    J = sum(t.size for t in dyn.tau_max)
    v = cs.SX.sym("sd", K + 1)
    u = cs.SX.sym("u", K)
    H = cs.SX.sym("h", 2 * N * d, K)
    damp = np.concatenate(dyn.tau_damping, axis=1) if damping else np.zeros((K + 1, J))
    g, lbg, ubg = [], [], []
    x = v**2
    for k in range(K):
        z = cs.vertcat(u[k], x[k], H[:, k])
        row = cs.mtimes(cs.DM(arr.A[k]), z)
        extra = cs.vertcat(cs.DM.zeros(2 * d, 1), cs.DM(damp[k]) * v[k],
                           cs.DM(damp[k + 1]) * v[k + 1],
                           cs.DM.zeros(m - 2 * d - 2 * J, 1))  # the contacts' rows
        g += [row + extra, x[k + 1] - x[k] - 2 * arr.step[k] * u[k]]
        lbg += [arr.lo[k], [0.0]]
        ubg += [arr.hi[k], [0.0]]
    time = cs.sum1(2 * cs.DM(arr.step) / (v[:-1] + v[1:] + 1e-12))
    nlp = {"x": cs.vertcat(v, u, cs.vec(H)), "f": time, "g": cs.vertcat(*g)}
    opts: dict[str, Any] = {**MIN_TIME_OPTIONS, **(options or {})}
    solver = cs.nlpsol("p6", "ipopt", nlp, opts)
    h0 = np.zeros((2 * N * d, K)) if start.wrenches is None else \
        start.wrenches.reshape(K, -1).T
    x0 = np.concatenate([start.sd, start.u, h0.T.ravel()])
    lbx = np.concatenate([[0.0], np.zeros(K - 1), [0.0], np.full(K, -np.inf),
                          np.full(h0.size, -np.inf)])
    ubx = np.concatenate([[0.0], np.sqrt(dyn.speed_cap[1:K]), [0.0], np.full(K, np.inf),
                          np.full(h0.size, np.inf)])  # ṡ within the joint speed limits
    res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    status = solver.stats()["return_status"]
    sol = np.asarray(res["x"]).ravel()
    gv = np.asarray(res["g"]).ravel()
    viol = float(max(np.max(np.concatenate(lbg) - gv), np.max(gv - np.concatenate(ubg)), 0.0))
    if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level") or viol > 1e-6:
        raise SolverFailed("ipopt", status, why=f"P6 transcription: violation {viol:.3g}")
    sd, uu = sol[:K + 1], sol[K + 1:2 * K + 1]
    w = sol[2 * K + 1:].reshape(K, 2, N, d)
    return _law(dyn.s, sd**2, uu, "transcription", wrenches=w, limit_scale=limit_scale,
                status=status, runtime=perf_counter() - t0)


# --- the paper's rule: K1 ≥ 1 ---------------------------------------------------------------

GRID_U, GRID_X, BISECTIONS = 48, 32, 24  # the rule's (u, x) search per interval


def _k1_feasible(dyn: PathDynamics, k: int, u: np.ndarray, x: np.ndarray, rule: str,
                 damping: bool, limit_scale: float, floor: float = 1.0) -> np.ndarray:
    """K1 ≥ floor at both ends of interval k for each pair (u, x) (NaN K1: not feasible)."""
    from ..programs.closed_form import capability_k1

    step = dyn.s[k + 1] - dyn.s[k]
    x1 = x + 2 * step * u
    P = u.size
    pts = np.concatenate([np.full(P, k), np.full(P, k + 1)])
    S = dyn.samples(np.sqrt(np.maximum(np.concatenate([x, x1]), 0.0)), np.concatenate([u, u]),
                    damping=damping, points=pts, limit_scale=limit_scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        k1 = np.nan_to_num(capability_k1(S, rule).sum(axis=1), nan=-1.0)
    return (x1 >= 0) & (k1[:P] >= floor) & (k1[P:] >= floor)


def _u_span(x: np.ndarray, step: float, x_next_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The accelerations keeping x + 2Δu in [0, x_next_max]."""
    return -x / (2 * step), (x_next_max - x) / (2 * step)


def _any_u(dyn: PathDynamics, k: int, x: np.ndarray, x_next_max: float, rule: str,
           damping: bool, limit_scale: float, floor: float = 1.0) -> np.ndarray:
    """For each x: is some u on a grid of `GRID_U` feasible on interval k."""
    step = dyn.s[k + 1] - dyn.s[k]
    lo, hi = _u_span(x, step, x_next_max)
    frac = np.linspace(0.0, 1.0, GRID_U)
    U = lo[:, None] + (hi - lo)[:, None] * frac[None, :]
    X = np.repeat(x[:, None], GRID_U, axis=1)
    ok = _k1_feasible(dyn, k, U.ravel(), X.ravel(), rule, damping, limit_scale, floor)
    return np.asarray(ok.reshape(x.size, GRID_U).any(axis=1))


def rule_reachability(dyn: PathDynamics, rule: str = DEFAULT_RULE, damping: bool = True,
                      limit_scale: float = 1.0, floor: float = 1.0) -> TimeLaw:
    """P6 with the paper's K1 ≥ 1 (rule ``rule``) instead of λ* ≥ 1, damping exact.

    ``floor`` > 1 holds K1 ≥ floor at the grid points instead (a margin for the
    samples between them).

    The same backward/forward passes as `reachability`, with the LPs replaced by
    searches: K1 is a closed form of (u, x) but not linear, so the controllable
    upper bound x_max,k is found on a grid of `GRID_X` x values (each feasible if
    one of `GRID_U` accelerations is), then refined by `BISECTIONS` bisections,
    and the forward pass takes the largest feasible u on a grid, refined the same
    way. Assumes, as the searches do, that the controllable set is [0, x_max,k].
    Every point of the result has K1 ≥ 1 at both ends of its interval; the time
    is an upper bound on this discretisation's optimum.
    """
    t0 = perf_counter()
    s = dyn.s
    K = s.size - 1
    xmax = np.zeros(K + 1)
    ok = lambda k, xs: _any_u(dyn, k, xs, xmax[k + 1], rule, damping,  # noqa: E731
                              limit_scale, floor)
    for k in range(K - 1, -1, -1):
        if not ok(k, np.zeros(1))[0]:
            raise Infeasible(f"P6 (K1 ≥ 1, rule {rule}): the path cannot be held at rest at "
                             f"s = {s[k]:.4g}, or stopped after it")
        top = max(4 * xmax[k + 1], 1.0)
        while True:
            xs = np.linspace(0.0, top, GRID_X)
            feas = ok(k, xs)
            if not feas[-1] or top >= X_CAP:
                break
            top *= 4
        j = int(np.flatnonzero(feas).max())
        if j == GRID_X - 1:
            xmax[k] = top
            continue
        a, b = xs[j], xs[j + 1]
        for _ in range(BISECTIONS):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if ok(k, np.array([mid]))[0] else (a, mid)
        xmax[k] = a
    xmax = np.minimum(xmax, dyn.speed_cap)  # the joint speed limits on ṡ²
    x, u = np.zeros(K + 1), np.zeros(K)

    def best_u(k: int, xk: float, n: int) -> float | None:
        """The largest feasible u at x_k on interval k (grid of n, then bisection)."""
        step = s[k + 1] - s[k]
        lo, hi = _u_span(np.array([xk]), step, xmax[k + 1])
        us = np.linspace(lo[0], hi[0], n)
        feas = _k1_feasible(dyn, k, us, np.full(us.size, xk), rule, damping, limit_scale, floor)
        if not feas.any():
            return None
        j = int(np.flatnonzero(feas).max())
        a = us[j]
        if j < us.size - 1:
            b = us[j + 1]
            for _ in range(BISECTIONS):
                mid = 0.5 * (a + b)
                good = _k1_feasible(dyn, k, np.array([mid]), np.array([xk]), rule, damping,
                                    limit_scale, floor)[0]
                a, b = (mid, b) if good else (a, mid)
        return float(a)

    k = 0
    while k < K:
        a = best_u(k, x[k], 4 * GRID_U)
        if a is None:
            a = best_u(k, x[k], 64 * GRID_U)
        if a is None and k > 0:  # x_k is controllable only through a narrow u: arrive slower
            step0 = s[k] - s[k - 1]
            lo_u, hi_u = -x[k - 1] / (2 * step0), u[k - 1]
            for _ in range(BISECTIONS):
                mid = 0.5 * (lo_u + hi_u)
                xk = max(x[k - 1] + 2 * step0 * mid, 0.0)
                if _k1_feasible(dyn, k - 1, np.array([mid]), np.array([x[k - 1]]), rule, damping,
                                limit_scale, floor)[0] and best_u(k, xk, 4 * GRID_U) is not None:
                    lo_u = mid
                else:
                    hi_u = mid
            u[k - 1] = lo_u
            x[k] = max(x[k - 1] + 2 * step0 * lo_u, 0.0)
            a = best_u(k, x[k], 4 * GRID_U)
        if a is None:
            raise SolverFailed("grid", "no feasible acceleration",
                               why=f"P6 (K1) forward pass at s = {s[k]:.4g}")
        u[k] = a
        x[k + 1] = min(max(x[k] + 2 * (s[k + 1] - s[k]) * a, 0.0), xmax[k + 1])
        k += 1
    ctrl = np.column_stack([np.zeros(K + 1), xmax])
    return _law(s, x, u, "rule_reachability", controllable=ctrl, limit_scale=limit_scale,
                floor=floor, status=f"K1[{rule}]", runtime=perf_counter() - t0)


# --- the front door -------------------------------------------------------------------------


def with_time_law(scenario: Scenario, law: TimeLaw) -> Scenario:
    """The scenario run by ``law`` (``time_law = "table"``), with as many samples as before."""
    tr = scenario.trajectory
    n = max(2, int(round(tr.duration * tr.sample_rate)))
    tr = dataclasses.replace(tr, time_law="table", law=law.table(), law_file="",
                             duration=law.duration, sample_rate=n / law.duration)
    return dataclasses.replace(scenario, trajectory=tr)


def study_values(scenario: Scenario, metric: str = "lambda", rule: str = DEFAULT_RULE,
                 backend: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """(t, λ* or K1) at every sample of the scenario's study (NaN where P4 is infeasible).

    λ* by the one loop over samples (`allocator.fast.loop.lambda_series`), K1 by its
    closed form.
    """
    from ..arms.states import build_samples
    from .samples import capability_series

    S = build_samples(scenario)
    if metric == "lambda":
        return S.t, lambda_series(S, backend)
    return S.t, capability_series(S, "K1", rule)


def lambda_series(samples: Samples, backend: str = "auto") -> np.ndarray:
    """λ* (P4) at every sample (`allocator.fast.loop.lambda_series`).

    +inf where P4 is unbounded, NaN where it is infeasible.
    """
    return fast_lambda_series(samples, backend).value


def lambda_allocation(samples: Samples, backend: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """λ* (S,) and its allocation at the nominal load (S, N, d) [N, N·m].

    By the one loop's policy (`allocator.fast.loop`): h_i / λ* of P4, P5's allocation
    where an arm cannot move itself (|τ'_i| > τ_max,i) or P4 is unbounded; +inf where
    P4 is unbounded, NaN where it is infeasible. It runs P4 (and P5 where needed) only,
    so it works where the coefficient programs are infeasible.
    """
    run = fast_lambda_series(samples, backend)
    return run.value, run.allocation


def nominal_allocation(samples: Samples, backend: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """u* (S,) and P5's allocation at the nominal load (S, N, d) [N, N·m].

    u* = min u s.t. Σ G_i h_i = h_o^d, |τ'_i + J_iᵀ h_i| ≤ u τ_max,i: the smallest
    worst-joint utilisation, ≤ 1 exactly where the task is feasible, also where an arm
    cannot move itself (where h_i / λ* of P4 need not be within the limits). On the
    one loop over samples (`allocator.fast.loop.nominal_series`); NaN where it fails.
    """
    run = nominal_series(samples, backend)
    S, N, d = len(samples), samples.n_arms, samples.d
    return run.value, run.x[:, :N * d].reshape(S, N, d)


@dataclass(frozen=True)
class MinTimeResult:
    """The fastest rest-to-rest law of a scenario's path, and its check by the study.

    Attributes:
        metric, rule: ``"lambda"`` (λ* ≥ 1) or ``"K1"`` (K1 ≥ 1 under ``rule``).
        law: the time law (the last solve, at ``law.limit_scale``).
        damping_free: the damping-free reachability law that started the
            transcription (None if the law is that one, or for K1).
        scenario: the input run by ``law`` (`with_time_law`).
        path_length: L [rad or m]. duration: the law's time [s].
        per_cycle: duration × 2π / L on a circle [s]; the duration on a line.
        study_min: min over the written scenario's study samples of the metric.
        saturated: fraction of the intervals whose study samples reach ≤ 1.01 (the
            law rides its limit there), over the intervals holding a sample.
        solves: time laws computed (1 + margin re-solves).
        runtime: [s].
    """

    metric: str
    rule: str
    law: TimeLaw
    damping_free: TimeLaw | None
    scenario: Scenario
    path_length: float
    duration: float
    per_cycle: float
    study_min: float
    saturated: float
    solves: int
    runtime: float


def solve_law(dyn: PathDynamics, metric: str = "lambda", rule: str = DEFAULT_RULE,
              margin: float = 1.0) -> tuple[TimeLaw, TimeLaw | None]:
    """The min-time law of ``dyn`` for ``metric``, and the damping-free start if one was used.

    λ*: reachability, then the transcription from it if the arms are damped, with
    the torque limits × ``margin`` (≤ 1). K1: `rule_reachability` (damping exact),
    held to K1 ≥ 1 / ``margin`` (K1 is far more sensitive to the limits than λ*:
    scaling them would make the path infeasible at rest first).
    """
    if metric == "K1":
        return rule_reachability(dyn, rule, True, floor=1.0 / margin), None
    if metric != "lambda":
        raise AllocatorError(f"metric must be lambda or K1, got '{metric}'")
    free = reachability(dyn, margin)
    if not dyn.damped:
        return free, None
    return transcription(dyn, free, True, margin), free


def _next_scale(tried: list[tuple[float, float]]) -> float:
    """The next torque-limit scale: regula falsi on (study min − 1) toward + MARGIN_TARGET / 2."""
    goal = MARGIN_TARGET / 2
    below = [p for p in tried if p[1] < goal]
    above = [p for p in tried if p[1] >= goal]
    if below and above:
        (s0, g0), (s1, g1) = min(below), max(above)  # the bracket's ends nearest the root
        if not (np.isfinite(g0) and np.isfinite(g1)):
            return 0.5 * (s0 + s1)
        return s0 + (goal - g0) * (s1 - s0) / (g1 - g0)
    s0, g0 = tried[-1]
    if not np.isfinite(g0):
        return 0.9 * s0
    return s0 * (1.0 + (g0 - goal) / 2.0)  # λ* moves ≈ 2× the limits' scale (measured)


MAX_SPEED_STEPS = 4  # re-solves with the joint speed caps tightened (samples between points)
SPEED_MARGIN = 1e-3  # relative room left under a speed limit when the caps are tightened


def min_time(scenario: Scenario, metric: str = "lambda", intervals: int = 200,
             rule: str = DEFAULT_RULE, check: bool = True, backend: str = "auto") -> MinTimeResult:
    """P6 on the scenario's path, from rest to rest, written as a table law and checked.

    Args:
        scenario: the study (circle: its whole swept angle; line: start to end).
        metric: ``"lambda"`` or ``"K1"``.
        intervals: K, the path grid's intervals.
        rule: K1's α/β rule.
        check: run the written scenario's study; where a sample between grid points
            has the metric below 1 − `STUDY_TOL`, solve again with a margin
            (`solve_law`), found by regula falsi on the study's minimum (up to
            `MAX_MARGIN_STEPS` times).
        backend: LP engine of the study's λ* (`allocator.solvers.warm.make_engine`).

    Raises:
        Infeasible: no rest-to-rest law exists on the grid.
        SolverFailed: a solver failed, or the check still fails after the margins.
    """
    t0 = perf_counter()
    dyn = path_dynamics(scenario, path_grid(scenario, intervals))
    L = float(dyn.s[-1])
    tried: list[tuple[float, float]] = []  # (limit scale, study min − 1)
    best: tuple[TimeLaw, TimeLaw | None, Scenario, float, float] | None = None
    scale = 1.0
    v_limits, scale_v, speed_steps = dyn.velocity_max, 1.0, 0
    for _ in range(MAX_MARGIN_STEPS + MAX_SPEED_STEPS + 1):
        try:
            law, free = solve_drive_law(solve_law, dyn, metric, rule, scale)
        except Infeasible:
            if scale == 1.0:
                raise
            tried.append((scale, math.inf))  # limits this tight cannot even hold the path
            scale = _next_scale(tried)
            continue
        after = with_time_law(scenario, law)
        if not check:
            best = (law, free, after, math.nan, math.nan)
            break
        speed = speed_ratio(after)  # the limits hold at the grid; between its points?
        if speed > 1 + SPEED_SLACK and speed_steps < MAX_SPEED_STEPS:
            speed_steps += 1  # the caps tightened by what the samples between exceed
            scale_v *= (1 - SPEED_MARGIN) / speed
            dyn = dataclasses.replace(dyn, velocity_max=tuple(v * scale_v for v in v_limits))
            tried, scale = [], 1.0  # another problem: its margins start again
            continue
        t, c = study_values(after, metric, rule, backend)
        if speed > 1 + SPEED_SLACK:  # still too fast between the grid's points
            c = np.full_like(c, np.nan)
        low = -math.inf if np.any(np.isnan(c)) else float(c.min())
        k = np.clip(np.searchsorted(law.t, t, side="right") - 1, 0, intervals - 1)
        lows = np.full(intervals, np.inf)
        np.minimum.at(lows, k, np.nan_to_num(c, nan=-np.inf))
        held = lows < np.inf
        saturated = float(np.mean(lows[held] <= 1.01)) if held.any() else math.nan
        tried.append((scale, low - 1))
        if low >= 1 - STUDY_TOL and (best is None or law.duration < best[0].duration):
            best = (law, free, after, low, saturated)
        if best is not None and best[3] <= 1 + MARGIN_TARGET:
            break
        scale = min(1.0, _next_scale(tried))
    if best is None:
        seen = [g + 1 for _, g in tried if np.isfinite(g)]
        raise SolverFailed("P6", "check failed", why=(
            f"no margin gave a law whose study has {metric} ≥ {1 - STUDY_TOL} at every sample "
            f"in {len(tried)} solves (best study min {max(seen, default=math.nan):.6g}; "
            f"{sum(1 for _, g in tried if g == math.inf)} margins could not hold the path at "
            f"rest)"))
    law, free, after, study_min, saturated = best
    solves = max(1, len(tried))
    per_cycle = law.duration * 2 * math.pi / L if scenario.trajectory.kind == "circle" \
        else law.duration
    return MinTimeResult(metric, rule, law, free, after, L, law.duration, per_cycle, study_min,
                         saturated, solves, perf_counter() - t0)
