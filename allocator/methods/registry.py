"""Every method of FORMULATIONS.md, as entries of one registry.

========================  ==========================================================
``K0``, ``K1``            the paper's closed forms (P0, P1 with the ``prop`` rule)
``K_alpha``               P2, joint α ≥ 0, β from the ``prop`` rule (LP)
``K_alpha_free``          P2 with α free (LP)
``K_alpha_beta``          P3, joint α ≥ 0 and β, by its exact LP reformulation
``K_beta_consistent``     P3′, β_i = k_i / Σ k, α ≥ 0, globally (envelope / branch and bound)
``lambda_opt``            P4, the optimal load distribution λ* (LP)
``u_opt``                 P5, the minimum worst-joint utilisation u* (LP)
========================  ==========================================================

Each is a `Method` (method.py): adding one is one more entry in `METHODS`.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..errors import AllocatorError, SolverFailed, close_match
from ..fast.series import fast_series, read_k0, read_k1, read_p2, read_p3, read_p4, read_p5
from ..programs.certify import (
    Certification,
    allocation_from_coefficients,
    allocation_from_moments,
    certify_wrenches,
)
from ..programs.closed_form import (
    RULES,
    capability_k1,
    capability_p0,
    rule_coefficients,
    self_supporting,
)
from ..programs.form import Program
from ..programs.joint import (
    as_samples,
    build_p0,
    build_p1,
    build_p2,
    build_p3_lp,
    p2_alpha,
    rule_beta,
)
from ..programs.load import P4Data, build_p4, build_p5_lp
from ..programs.stacked import stack, team_of
from ..progress import progress_bar
from ..sample import Sample, Samples
from ..solvers.dispatch import solve
from .consistent import p3_consistent, p3_consistent_series
from .exact import p3_exact
from .method import DEFAULT_SOLVER, Method, MethodValue

__all__ = ["CLOSED_FORMS", "DEFAULT_SOLVER", "ENGINES", "LP_METHODS", "METHODS", "Method",
           "MethodValue", "certify_method", "evaluate", "lambda_series", "p4_series", "series"]


def _coefficient_allocation(sample: Sample, alpha: np.ndarray | None,
                            beta: np.ndarray) -> np.ndarray:
    a = None if alpha is None else np.asarray(alpha, float)[None]
    return allocation_from_coefficients(as_samples(sample), a, np.asarray(beta, float)[None])[0]


# --- the paper's closed forms (P0, P1) --------------------------------------------------

def _paper(samples: Samples, which: str) -> tuple[np.ndarray, np.ndarray]:
    """K0 or K1 (rule ``prop``) at every sample, with the allocation each implies."""
    k0 = capability_p0(samples)
    alpha, beta = rule_coefficients("prop", k0)
    if which == "K0":
        values = k0.sum(axis=1)
        h = allocation_from_coefficients(samples, None, beta)
    else:
        values = capability_k1(samples, "prop", k0).sum(axis=1)
        h = allocation_from_coefficients(samples, alpha, beta)
    # +inf (nothing limits the load) keeps its allocation, as on the fast engine
    return values, np.where(np.isnan(values)[:, None, None], np.nan, h)


def _paper_at(which: str):
    def at_instant(sample: Sample, solver: str) -> MethodValue:
        S = as_samples(sample)
        k0 = capability_p0(S)
        alpha, beta = rule_coefficients("prop", k0)
        values, h = _paper(S, which)
        k = k0 if which == "K0" else capability_k1(S, "prop", k0)
        extras = {"k": k[0], "beta": beta[0]} | ({} if which == "K0" else {"alpha": alpha[0]})
        return MethodValue(value=float(values[0]), wrenches=h[0], claimed=bool(values[0] >= 1),
                           extras=extras)
    return at_instant


# --- the joint programs (P2, P3, P3′) ----------------------------------------------------

def _p2_at(alpha_nonneg: bool):
    def at_instant(sample: Sample, solver: str) -> MethodValue:
        beta = rule_beta(sample)
        try:
            sol = solve(build_p2(sample, beta, alpha_nonneg=alpha_nonneg), solver)
        except SolverFailed as e:
            if e.outcome != "unbounded":
                raise
            # nothing limits k: α = β, as the fast engine reads an unbounded P2
            return MethodValue(value=np.inf, wrenches=_coefficient_allocation(sample, beta, beta),
                               claimed=True, outcome="unbounded",
                               extras={"alpha": beta, "beta": beta})
        alpha = p2_alpha(sol.program, sol.x_found)
        return MethodValue(value=sol.value, wrenches=_coefficient_allocation(sample, alpha, beta),
                           claimed=sol.value >= 1,
                           extras={"k": sol.part("k"), "alpha": alpha, "beta": beta,
                                   "solution": sol})
    return at_instant


def _p3_at(sample: Sample, solver: str) -> MethodValue:
    res = p3_exact(sample, alpha_nonneg=True, solver=solver)
    h = allocation_from_moments(as_samples(sample), res.beta[None], res.m[None])[0]
    return MethodValue(value=res.value, wrenches=h, claimed=res.value >= 1,
                       extras={"k": res.k, "alpha": res.alpha, "beta": res.beta, "m": res.m,
                               "exact": res.exact, "solution": res.solution})


def _p3_programs(sample: Sample) -> list[Program]:
    return [build_p3_lp(sample, True, s) for s in (1, -1)] if sample.d == 3 else \
        [build_p3_lp(sample, False)]


def _p3_consistent_at(sample: Sample, solver: str) -> MethodValue:
    """P3′ at one instant, globally (`consistent.p3_consistent`, certified gap)."""
    r = p3_consistent(sample)
    return MethodValue(value=r.value,
                       wrenches=_coefficient_allocation(sample, r.alpha, r.beta),
                       claimed=bool(r.value >= 1),
                       extras={"k": r.k, "alpha": r.alpha, "beta": r.beta, "mu": r.mu,
                               "upper_bound": r.upper_bound, "gap": r.gap,
                               "status": r.status},
                       outcome=r.status if r.status in ("infeasible", "unbounded")
                       else "optimal")


def _p3_consistent_series(samples: Samples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P3′ at every sample, warm from the previous (`p3_consistent_series`), and its status."""
    ser = p3_consistent_series(samples)
    h = allocation_from_coefficients(samples, ser.alpha, ser.beta)
    status = np.array(["ok" if s == "optimal" else s for s in ser.status], dtype=object)
    return ser.value, np.where(np.isnan(ser.value)[:, None, None], np.nan, h), status


# --- the load distributions (P4, P5) -----------------------------------------------------

def _lambda_at(sample: Sample, solver: str) -> MethodValue:
    """λ* and its allocation at the nominal load.

    Where every arm can move itself, h*/λ* is feasible at λ = 1 (a convex combination
    of h* and h = 0); otherwise the nominal allocation is P5's, which is within the
    limits exactly when the task is feasible.
    """
    try:
        sol = solve(build_p4(sample), solver)
    except SolverFailed as e:
        if e.outcome != "unbounded":
            raise
        # nothing limits λ: the nominal allocation is P5's, as on the fast engine
        h = solve(build_p5_lp(sample), solver).part("h")
        return MethodValue(value=np.inf, wrenches=h, claimed=True, outcome="unbounded")
    lam = sol.value
    if self_supporting(as_samples(sample)).all():
        h = sol.part("h") / lam if lam > 0 else sol.part("h")
    else:
        h = solve(build_p5_lp(sample), solver).part("h")
    return MethodValue(value=lam, wrenches=h, claimed=lam >= 1,
                       extras={"solution": sol, "h_at_lambda": sol.part("h")})


def _u_at(sample: Sample, solver: str) -> MethodValue:
    sol = solve(build_p5_lp(sample), solver)
    return MethodValue(value=sol.value, wrenches=sol.part("h"), claimed=sol.value <= 1,
                       extras={"solution": sol})


def _cone_columns(samples: Samples) -> dict[str, np.ndarray]:
    """``lambda_cone``: λ* with the contacts' exact cones (an SOCP, Clarabel), in space.

    Written only where some grasp can slip in space: there ``lambda_opt`` takes the
    inscribed pyramid (an LP, a certified lower bound), this the second-order cones
    themselves. NaN where P4 is infeasible, +inf where it is unbounded.
    """
    if samples.d != 6 or samples.contacts is None or not samples.contacts.model.any:
        return {}
    lp, st = P4Data(team_of(samples), 1, exact_cones=True), stack(samples)  # built once
    out = np.empty(len(samples))
    for k in range(len(samples)):
        lp.fill(st.rows(slice(k, k + 1)))
        try:
            out[k] = solve(lp.program(), "clarabel").value
        except SolverFailed as e:
            if e.outcome not in ("infeasible", "unbounded"):
                raise
            out[k] = np.nan if e.outcome == "infeasible" else np.inf
    return {"lambda_cone": out}


def _k0_columns(samples: Samples) -> dict[str, np.ndarray]:
    """K0 and k0_<arm> (P0's per-arm capability)."""
    k0 = capability_p0(samples)
    return {"K0": k0.sum(axis=1)} | {f"k0_{a}": k0[:, i] for i, a in enumerate(samples.arm_names)}


def _k1_columns(samples: Samples) -> dict[str, np.ndarray]:
    """K1 (rule ``prop``), k1_<arm>, and K1_<rule> for every named rule."""
    k0 = capability_p0(samples)
    by_rule = {r: capability_k1(samples, r, k0) for r in RULES}
    return ({"K1": by_rule["prop"].sum(axis=1)}
            | {f"k1_{a}": by_rule["prop"][:, i] for i, a in enumerate(samples.arm_names)}
            | {f"K1_{r}": k1.sum(axis=1) for r, k1 in by_rule.items()})


def _p0_programs(sample: Sample) -> list[Program]:
    return [build_p0(sample, i) for i in range(sample.n_arms)]


def _p1_programs(sample: Sample) -> list[Program]:
    beta = rule_beta(sample)
    return [build_p1(sample, beta, beta)]


METHODS: dict[str, Method] = {m.name: m for m in (
    Method(name="K0", program="P0", doc="P0, the paper's K0",
           solved_by="closed form, vectorised", at_instant=_paper_at("K0"),
           over_samples=lambda S: _paper(S, "K0"), programs=_p0_programs, combine="sum",
           per_arm=True, kind="closed_form", study_columns=_k0_columns, fast=read_k0),
    Method(name="K1", program="P1", doc="P1, the paper's K1 (β ∝ k, α = β)",
           solved_by="closed form, vectorised", at_instant=_paper_at("K1"),
           over_samples=lambda S: _paper(S, "K1"), programs=_p1_programs, per_arm=True,
           kind="closed_form", needs=("K0",), study_columns=_k1_columns, fast=read_k1,
           also_metrics=tuple(f"K1_{r}" for r in RULES)),
    Method(name="K_alpha", program="P2", doc="P2, joint α ≥ 0, β ∝ k",
           solved_by="LP (HiGHS by default)", at_instant=_p2_at(True), per_arm=True,
           needs=("K0",), fast=read_p2(True, "K_alpha"),
           programs=lambda s: [build_p2(s, rule_beta(s), True)]),
    Method(name="K_alpha_free", program="P2", doc="P2, joint α free, β ∝ k",
           solved_by="LP (HiGHS by default)", at_instant=_p2_at(False), per_arm=True,
           needs=("K0",), fast=read_p2(False, "K_alpha_free"),
           programs=lambda s: [build_p2(s, rule_beta(s), False)]),
    Method(name="K_alpha_beta", program="P3", doc="P3, joint α ≥ 0 and β (exact LP)",
           solved_by="its exact LP reformulation (two LPs in the plane)", at_instant=_p3_at,
           per_arm=True, programs=_p3_programs, fast=read_p3),
    Method(name="K_beta_consistent", program="P3′",
           doc="P3′, β = k / Σk, α ≥ 0 (global, gap ≤ 1e-9)",
           solved_by="in the plane the exact envelope of its fixed-moment LP, in space a branch "
                     "and bound over μ = T(β), an LP per cell (certified gap 1e-9)",
           at_instant=_p3_consistent_at, over_samples=_p3_consistent_series, per_arm=True,
           kind="global", statuses=("gap_not_reached",)),
    Method(name="lambda_opt", program="P4", doc="P4, optimal load distribution λ*",
           solved_by="LP", at_instant=_lambda_at, programs=lambda s: [build_p4(s)],
           fast=read_p4, study_columns=_cone_columns),
    Method(name="u_opt", program="P5", doc="P5, minimum utilisation u* (claims when ≤ 1)",
           solved_by="LP", at_instant=_u_at, claim="at_most_one",
           programs=lambda s: [build_p5_lp(s)], fast=read_p5),
)}
CLOSED_FORMS = tuple(n for n, m in METHODS.items() if m.kind == "closed_form")
LP_METHODS = tuple(n for n, m in METHODS.items() if m.uses_solver)  # solved by `solver=`
ENGINES = ("fast", "reference")  # how a trajectory is solved (`series`)


def _method(name: str) -> Method:
    if name not in METHODS:
        close = close_match(name, tuple(METHODS))
        hint = "" if close is None else f" (did you mean '{close}'?)"
        raise AllocatorError(f"unknown method '{name}'{hint}; methods are {', '.join(METHODS)}")
    return METHODS[name]


def evaluate(sample: Sample, method: str, solver: str = DEFAULT_SOLVER) -> MethodValue:
    """``method`` (a name in `METHODS`) at one instant, with its allocation."""
    return _method(method).evaluate(sample, solver)


def certify_method(sample: Sample, method: str, result: MethodValue) -> Certification:
    """The certificate of one method's allocation at one instant (a length-1 series)."""
    m = _method(method)
    claimed = m.claims(result.value)  # NaN claims nothing; ±inf by the method's rule
    return certify_wrenches(as_samples(sample), result.wrenches[None], np.array([result.value]),
                            method, claimed=np.atleast_1d(claimed))


def series(samples: Samples, methods: Iterable[str] | None = None,
           solver: str = DEFAULT_SOLVER, progress: bool = False,
           engine: str = "reference") -> dict[str, Certification]:
    """Each method (default: all) at every sample, certified, on one of the `ENGINES`.

    ``reference``: one program built and solved per method per sample by ``solver``
    (closed forms vectorised, P3′ by its warm-started branch and bound); ``fast``: the
    fast engine (`allocator.fast.series.fast_series`), each method by its
    `Method.fast` readout on LP data built once and re-solved warm from sample to
    sample (DAQP, HiGHS where DAQP is not trusted; ``solver`` is not used). The two
    agree to 1e-7.

    Raises:
        AllocatorError: an unknown engine or method.
    """
    chosen = [_method(n) for n in (METHODS if methods is None else methods)]
    if engine == "fast":
        return fast_series(samples, chosen).certifications
    if engine != "reference":
        raise AllocatorError(f"unknown engine '{engine}'; engines are {', '.join(ENGINES)}")
    out: dict[str, Certification] = {}
    total = len(samples) * len(chosen)
    with progress_bar(total, "programs", enabled=progress) as tick:
        for m in chosen:
            out[m.name] = m.series(samples, solver, tick)
    return out


def p4_series(samples: Samples, grasp_box: np.ndarray | None = None,
              solver: str = DEFAULT_SOLVER) -> tuple[np.ndarray, np.ndarray]:
    """λ*_k (S,) of P4 and the optimal h at λ* (S, N, d), optionally with grasp boxes.

    λ*_k = max λ s.t. Σ_i G_i h_i = λ h_o^d, |τ'_i + J_iᵀ h_i| ≤ τ_max,i and, if given,
    |h_i| ≤ grasp_box [N, N·m]. NaN (h NaN) where P4 is infeasible, +inf where it is
    unbounded; a backend that gives up raises `SolverFailed`.
    """
    S, N, d = len(samples), samples.n_arms, samples.d
    lam, h = np.empty(S), np.empty((S, N, d))
    for k in range(S):
        try:
            sol = solve(build_p4(samples[k], grasp_box=grasp_box), solver)
        except SolverFailed as e:
            if e.outcome not in ("infeasible", "unbounded"):
                raise
            lam[k], h[k] = (np.nan if e.outcome == "infeasible" else np.inf), np.nan
            continue
        lam[k], h[k] = sol.value, sol.part("h")
    return lam, h


def lambda_series(samples: Samples, grasp_box: np.ndarray | None = None,
                  solver: str = DEFAULT_SOLVER) -> np.ndarray:
    """λ* (P4) at every sample (`p4_series`), optionally with grasp boxes [N, N·m]."""
    return p4_series(samples, grasp_box, solver)[0]


def grasp_moment_sweep(samples: Samples, moment_limits: np.ndarray,
                       solver: str = DEFAULT_SOLVER) -> np.ndarray:
    """Worst λ* over the samples when each gripper holds at most t_max of moment.

    Forces are unlimited. One value per t_max [N·m] in ``moment_limits``.
    """
    box = np.full(samples.d, np.inf)
    out = []
    for t_max in np.asarray(moment_limits, float):
        box_t = box.copy()
        box_t[2 if samples.d == 3 else slice(3, 6)] = t_max
        out.append(lambda_series(samples, box_t, solver).min())
    return np.array(out)
