"""The nonlinear programs P3 (joint α and β) and P3′ (β consistent with k), by IPOPT.

P3, over (k, α, β)::

    max Σ_i k_i
    s.t. |τ'_i + k_i J_iᵀ h_o^d + α_i J_iᵀ h_Δ(β)| ≤ τ_max,i   for every arm,
         Σ α = 1 (α ≥ 0, or α free),  Σ β = 1,  β ≥ 0,  k ≥ 0,

with h_Δ(β) = (0, −t_Δ(β)), t_Δ(β) = (Σ_i β_i r_i) × f_o. The term α_i t_Δ(β) is
bilinear. P3′ adds β_i Σ_j k_j = k_i (β_i = k_i / Σ_j k_j, the shares the
capabilities imply), with α ≥ 0.

Each NLP is built once per shape (joints per arm, task dimension, variant) as a
CasADi ``nlpsol``; a sample's numbers enter as its parameter vector, so
re-solving at another sample costs one IPOPT call per start. The torque rows are
divided by τ_max, so every row reads −1 ≤ g ≤ 1 (dimensionless utilisation).
α free is boxed, |α_i| ≤ `ALPHA_FREE_BOX`, to keep IPOPT's iterates finite.

IPOPT finds local optima. `solve_p3` runs it from several deterministic starts
and keeps the best; the exact LP of `allocator.methods.exact.p3_exact` certifies it
(the local optima never exceed the LP value).
"""

from __future__ import annotations

from dataclasses import dataclass
from time import perf_counter
from typing import Any, Literal, NamedTuple

import casadi as ca
import numpy as np

from ..errors import AllocatorError, SolverFailed
from ..programs.closed_form import (
    capability_p0,
    capability_p1,
    disturbance_moment,
    rule_coefficients,
)
from ..programs.joint import as_samples
from ..sample import Sample
from ..solvers.ipopt import ALLOCATION_OPTIONS
from ..spatial import force_part

SOLVER = "ipopt"
IPOPT_OPTIONS: dict[str, Any] = ALLOCATION_OPTIONS
ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
FEAS_TOL = 1e-7  # largest accepted violation of a row (utilisation) or bound at a solution
K_START_CAP = 10.0  # start value of a k_i whose P1 value is unbounded
ALPHA_FREE_BOX = 1e3  # |α_i| bound of the α-free NLP: keeps IPOPT's iterates finite
Kind = Literal["P3", "P3c"]  # P3c is P3′ (β consistent with k)


class Start(NamedTuple):
    """One starting point: a name, α (N,) and β (N,); k starts at P1's value for them.

    With ``fix_beta`` IPOPT first solves with β held at the start (P2 for that β,
    a convex program, so its global optimum) and then frees β from there.
    """

    name: str
    alpha: np.ndarray
    beta: np.ndarray
    fix_beta: bool = False


@dataclass(frozen=True, eq=False)
class Nlp:
    """A built NLP: the IPOPT function and the bounds that do not depend on the sample.

    Attributes:
        name: ``"P3"``, ``"P3_free"`` or ``"P3c"`` (P3′).
        solver: CasADi ``nlpsol`` over x = (k, α, β) with parameters p (`nlp_parameters`).
        n_joints: joints per arm. d: task dimension.
        alpha_nonneg: α ≥ 0 (else free).
        lbx, ubx: bounds of x. lbg, ubg: bounds of the rows g.
        n_torque: number of torque rows (the first rows of g).
    """

    name: str
    solver: ca.Function
    n_joints: tuple[int, ...]
    d: int
    alpha_nonneg: bool
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    n_torque: int

    @property
    def n_arms(self) -> int:
        """Number of arms N."""
        return len(self.n_joints)


@dataclass(frozen=True)
class NlpResult:
    """The best of the IPOPT runs of one NLP at one sample.

    Attributes:
        name: the program (``"P3"``, ``"P3_free"``, ``"P3c"``).
        value: Σ k_i at the best start.
        k, alpha, beta: (N,) at the best start.
        t_delta: (3,) t_Δ(β) [N·m] at the best start.
        values: (n_starts,) Σ k_i per start, NaN where IPOPT failed.
        statuses: IPOPT's raw return_status per start.
        starts: the start names.
        best: index of the best start.
        solve_time: [s] wall time of all starts.
    """

    name: str
    value: float
    k: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    t_delta: np.ndarray
    values: np.ndarray
    statuses: tuple[str, ...]
    starts: tuple[str, ...]
    best: int
    solve_time: float

    @property
    def status(self) -> str:
        """IPOPT's status at the best start."""
        return self.statuses[self.best]


def _moment_rows(d: int) -> list[int]:
    if d not in (3, 6):
        raise AllocatorError(f"task dimension must be 3 or 6, got {d}")
    return [2] if d == 3 else [3, 4, 5]


_CACHE: dict[tuple, Nlp] = {}


def build_nlp(n_joints: tuple[int, ...], d: int, kind: Kind = "P3",
              alpha_nonneg: bool = True, alpha_box: float = ALPHA_FREE_BOX) -> Nlp:
    """Build (once per shape, then cached) P3 or P3′ as a CasADi ``nlpsol`` with IPOPT.

    Parameters p = (τ'/τ_max, a/τ_max, M/τ_max, R) with a_i = J_iᵀ h_o^d, M_i the
    moment rows of J_i transposed (n_i, p) and R the rows r_j × f_o (N, p); p = 1
    in the plane (the y component), 3 in space. The torque rows are
    g_i = τ'_i + k_i a_i − α_i M_i Rᵀ β (scaled by 1/τ_max, in [−1, 1]), then
    Σα − 1 = 0, Σβ − 1 = 0, and for P3′ β_i Σk − k_i = 0 for i < N (the last follows).

    α free is bounded by |α_i| ≤ ``alpha_box``: without a bound IPOPT's iterates
    can run off (α → ∞ as t_Δ → 0) and report a local infeasibility. Where the
    free-α LP value is only a supremum the box keeps the NLP below it.
    """
    if kind not in ("P3", "P3c"):
        raise AllocatorError(f"NLP kind must be 'P3' or 'P3c', got {kind!r}")
    n_joints = tuple(int(n) for n in n_joints)
    key = (n_joints, d, kind, alpha_nonneg, float(alpha_box))
    if key in _CACHE:
        return _CACHE[key]
    N, nt, pd = len(n_joints), sum(n_joints), len(_moment_rows(d))
    k, alpha, beta = ca.SX.sym("k", N), ca.SX.sym("alpha", N), ca.SX.sym("beta", N)
    p = ca.SX.sym("p", 2 * nt + nt * pd + N * pd)
    bias, rate = p[:nt], p[nt:2 * nt]
    M = ca.reshape(p[2 * nt:2 * nt + nt * pd], pd, nt).T  # (nt, pd), from row-major numpy
    R = ca.reshape(p[2 * nt + nt * pd:], pd, N).T  # (N, pd)
    t_delta = R.T @ beta  # (pd,) t_Δ(β) [N·m]
    rows, start = [], 0
    for i, n in enumerate(n_joints):
        sl = slice(start, start + n)
        rows.append(bias[sl] + k[i] * rate[sl] - alpha[i] * (M[sl, :] @ t_delta))
        start += n
    g = [*rows, ca.sum1(alpha) - 1.0, ca.sum1(beta) - 1.0]
    if kind == "P3c":
        g += [beta[i] * ca.sum1(k) - k[i] for i in range(N - 1)]
    n_eq = len(g) - len(rows)
    x = ca.vertcat(k, alpha, beta)
    name = kind if kind == "P3c" or alpha_nonneg else "P3_free"
    solver = ca.nlpsol(f"allocator_{name}", SOLVER,
                       {"x": x, "p": p, "f": -ca.sum1(k), "g": ca.vertcat(*g)}, IPOPT_OPTIONS)
    lo_alpha = np.zeros(N) if alpha_nonneg else np.full(N, -float(alpha_box))
    hi_alpha = np.ones(N) if alpha_nonneg else np.full(N, float(alpha_box))
    nlp = Nlp(name, solver, n_joints, d, alpha_nonneg,
              lbx=np.concatenate([np.zeros(N), lo_alpha, np.zeros(N)]),
              ubx=np.concatenate([np.full(N, np.inf), hi_alpha, np.ones(N)]),
              lbg=np.concatenate([-np.ones(nt), np.zeros(n_eq)]),
              ubg=np.concatenate([np.ones(nt), np.zeros(n_eq)]), n_torque=nt)
    _CACHE[key] = nlp
    return nlp


def nlp_for(sample: Sample, kind: Kind = "P3", alpha_nonneg: bool = True) -> Nlp:
    """`build_nlp` for the shape of ``sample``."""
    return build_nlp(tuple(b.shape[0] for b in sample.tau_bias), sample.d, kind, alpha_nonneg)


def nlp_parameters(nlp: Nlp, sample: Sample) -> np.ndarray:
    """The parameter vector p of ``nlp`` at ``sample`` (see `build_nlp`)."""
    if tuple(b.shape[0] for b in sample.tau_bias) != nlp.n_joints or sample.d != nlp.d:
        raise AllocatorError(f"sample (joints {[b.shape[0] for b in sample.tau_bias]}, "
                             f"d = {sample.d}) does not fit NLP {nlp.name} "
                             f"(joints {list(nlp.n_joints)}, d = {nlp.d})")
    rows = _moment_rows(sample.d)
    tau_max = np.concatenate(sample.tau_max)  # [N·m]
    bias = np.concatenate(sample.tau_bias) / tau_max
    rate = np.concatenate([J.T @ sample.wrench_object for J in sample.jacobians]) / tau_max
    M = np.vstack([J[rows].T for J in sample.jacobians]) / tau_max[:, None]
    R = np.cross(sample.grasp_offsets, force_part(sample.wrench_object))  # (N, 3) [N·m]
    R = R[:, [1]] if sample.d == 3 else R
    return np.concatenate([bias, rate, M.reshape(-1), R.reshape(-1)])


def default_starts(sample: Sample, n_random: int = 2, seed: int = 0) -> list[Start]:
    """Deterministic starts: the named rules, the vertices of β, then seeded draws.

    ``prop``: β ∝ k from P0, α = β, solved first with β fixed (so P3 starts from
    P2's optimum for that β); ``uniform``: β = α = 1/N; ``prop_alpha_uniform``:
    β ∝ k from P0, α = 1/N; ``vertex<j>``: β = e_j, α = 1/N, solved first with β
    fixed (P3's optimum often puts β at a vertex; from inside the simplex the
    α-free NLP tends to run to |α| → box, t_Δ → 0 instead); ``random<j>``:
    α, β ~ Dirichlet(1, …, 1) with seed ``seed``.
    """
    k0 = capability_p0(as_samples(sample))
    out = []
    for rule in ("prop", "uniform", "prop_alpha_uniform"):
        alpha, beta = rule_coefficients(rule, k0)
        out.append(Start(rule, alpha[0], beta[0], rule == "prop"))
    N = sample.n_arms
    out += [Start(f"vertex{j}", np.full(N, 1.0 / N), np.eye(N)[j], True) for j in range(N)]
    rng = np.random.default_rng(seed)
    for j in range(n_random):
        beta, alpha = rng.dirichlet(np.ones(N)), rng.dirichlet(np.ones(N))
        out.append(Start(f"random{j}", alpha, beta))
    return out


def _start_point(nlp: Nlp, sample: Sample, start: Start, consistent: bool) -> np.ndarray:
    alpha, beta = np.asarray(start.alpha, float), np.asarray(start.beta, float)
    if alpha.shape != (nlp.n_arms,) or beta.shape != (nlp.n_arms,):
        raise AllocatorError(f"start {start.name}: α and β must have shape ({nlp.n_arms},)")
    k = capability_p1(as_samples(sample), alpha[None], beta[None])[0]
    k = np.nan_to_num(k, nan=0.0, posinf=K_START_CAP)
    if consistent:  # k = s β, the largest s that keeps every k_i within P1's value
        pos = beta > 0
        s = float(np.min(k[pos] / beta[pos])) if np.any(pos) else 0.0
        k = s * beta
    return np.concatenate([k, alpha, beta])


def _violation(nlp: Nlp, x: np.ndarray, g: np.ndarray) -> float:
    return float(max(np.max(nlp.lbg - g), np.max(g - nlp.ubg),
                     np.max(nlp.lbx - x), np.max(x - nlp.ubx), 0.0))


def _run(nlp: Nlp, p: np.ndarray, x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
         start: str) -> tuple[np.ndarray, np.ndarray, str]:
    try:
        out = nlp.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    except RuntimeError as e:
        raise SolverFailed(SOLVER, "runtime error", nlp, f"{nlp.name}, start {start}: "
                           f"{e}") from e
    status = str(nlp.solver.stats().get("return_status", "unknown"))
    return np.array(out["x"]).ravel(), np.array(out["g"]).ravel(), status


def solve_nlp(nlp: Nlp, sample: Sample, starts: list[Start]) -> NlpResult:
    """Run IPOPT on ``nlp`` at ``sample`` from every start; keep the best feasible one.

    A start counts only if IPOPT reports one of `ACCEPTED` and the point violates
    no row or bound by more than `FEAS_TOL`.

    Raises:
        SolverFailed: no start succeeded; ``status`` is IPOPT's raw return_status of
            the first start.
    """
    if not starts:
        raise AllocatorError("solve_nlp needs at least one start")
    p = nlp_parameters(nlp, sample)
    N = nlp.n_arms
    values, statuses, xs = np.full(len(starts), np.nan), [], []
    t0 = perf_counter()
    for j, start in enumerate(starts):
        x0 = _start_point(nlp, sample, start, nlp.name == "P3c")
        if start.fix_beta:
            lbx, ubx = nlp.lbx.copy(), nlp.ubx.copy()
            lbx[2 * N:] = ubx[2 * N:] = x0[2 * N:]
            x, _, status = _run(nlp, p, x0, lbx, ubx, start.name)
            x0 = x if status in ACCEPTED else x0
        x, g, status = _run(nlp, p, x0, nlp.lbx, nlp.ubx, start.name)
        statuses.append(status)
        xs.append(x)
        if status in ACCEPTED and _violation(nlp, x, g) <= FEAS_TOL:
            values[j] = float(x[:N].sum())
    elapsed = perf_counter() - t0
    if np.all(np.isnan(values)):
        raise SolverFailed(SOLVER, statuses[0], nlp,
                           f"{nlp.name} at t = {sample.t:.4f} s: no start succeeded "
                           f"({', '.join(sorted(set(statuses)))})")
    best = int(np.nanargmax(values))
    k, alpha, beta = xs[best][:N], xs[best][N:2 * N], xs[best][2 * N:]
    t_delta = disturbance_moment(as_samples(sample), beta[None])[0]
    return NlpResult(nlp.name, float(values[best]), k, alpha, beta, t_delta, values,
                     tuple(statuses), tuple(s.name for s in starts), best, elapsed)


def solve_p3(sample: Sample, alpha_nonneg: bool = True, n_random: int = 2, seed: int = 0,
             starts: list[Start] | None = None) -> NlpResult:
    """P3 (joint α and β, bilinear) by IPOPT multi-start (`default_starts` unless given)."""
    nlp = nlp_for(sample, "P3", alpha_nonneg)
    return solve_nlp(nlp, sample, starts or default_starts(sample, n_random, seed))


def solve_p3_consistent(sample: Sample, n_random: int = 2, seed: int = 0,
                        starts: list[Start] | None = None) -> NlpResult:
    """P3′: P3 with α ≥ 0 and β_i Σ_j k_j = k_i (β_i = k_i / Σ_j k_j), by IPOPT multi-start."""
    nlp = nlp_for(sample, "P3c", True)
    return solve_nlp(nlp, sample, starts or default_starts(sample, n_random, seed))
