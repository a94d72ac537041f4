"""Every method of FORMULATIONS.md at one instant or along a trajectory.

Each method comes with the allocation it implies at the nominal load, certified.

Methods and their column names:

========================  ==========================================================
``K0``, ``K1``            the paper's closed forms (P0, P1 with the ``prop`` rule)
``K_alpha``               P2, joint α ≥ 0, β from the ``prop`` rule (LP)
``K_alpha_free``          P2 with α free (LP)
``K_alpha_beta``          P3, joint α ≥ 0 and β, by its exact LP reformulation
``K_beta_consistent``     P3′, β_i = k_i / Σ k, α ≥ 0 (NLP, IPOPT multi-start)
``lambda_opt``            P4, the optimal load distribution λ* (LP)
``u_opt``                 P5, the minimum worst-joint utilisation u* (LP)
========================  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..programs.certify import (
    Certification,
    allocation_from_coefficients,
    certify_coefficients,
    certify_wrenches,
)
from ..programs.closed_form import capability_k1, capability_p0, rule_coefficients
from ..programs.joint import as_samples, build_p2, p2_alpha, rule_beta
from ..programs.load import build_p4, build_p5_lp
from ..sample import Sample, Samples
from ..solvers.dispatch import solve
from ..spatial import moment_wrench
from .exact import p3_exact

# HiGHS: the most robust LP backend here. DAQP is ~20× faster on these small LPs but
# stops at its iteration limit on some degenerate P2 (α free) instances of the paper.
DEFAULT_SOLVER = "highs"

LP_METHODS = ("K_alpha", "K_alpha_free", "K_alpha_beta", "lambda_opt", "u_opt")
NLP_METHODS = ("K_beta_consistent",)
CLOSED_FORMS = ("K0", "K1")
METHODS = CLOSED_FORMS + LP_METHODS + NLP_METHODS


@dataclass(frozen=True)
class MethodValue:
    """One method at one instant: its number and the allocation it implies at scale 1.

    Attributes:
        value: K0, K1, Σk, λ* or u*.
        wrenches: (N, d) h_i [N, N·m] applied by arm i to the object.
        claimed: what the method claims (value ≥ 1; u* ≤ 1 for ``u_opt``).
        extras: the method's coefficients (α, β, k) or solver data.
    """

    value: float
    wrenches: np.ndarray
    claimed: bool
    extras: dict[str, Any]


def _coefficient_allocation(sample: Sample, alpha: np.ndarray | None,
                            beta: np.ndarray) -> np.ndarray:
    S = as_samples(sample)
    a = None if alpha is None else np.asarray(alpha, float)[None]
    return allocation_from_coefficients(S, a, np.asarray(beta, float)[None])[0]


def evaluate(sample: Sample, method: str, solver: str = DEFAULT_SOLVER,
             **options: Any) -> MethodValue:
    """``method`` (one of `METHODS`) at one instant, with its allocation."""
    S = as_samples(sample)
    if method in ("K0", "K1"):
        k0 = capability_p0(S)
        alpha, beta = rule_coefficients("prop", np.nan_to_num(k0))
        if method == "K0":
            v = float(k0.sum())
            return MethodValue(v, _coefficient_allocation(sample, None, beta[0]), v >= 1,
                               {"k": k0[0], "beta": beta[0]})
        k1 = capability_k1(S, "prop", k0)
        v = float(k1.sum())
        return MethodValue(v, _coefficient_allocation(sample, alpha[0], beta[0]), v >= 1,
                           {"k": k1[0], "alpha": alpha[0], "beta": beta[0]})
    if method in ("K_alpha", "K_alpha_free"):
        beta = rule_beta(sample)
        sol = solve(build_p2(sample, beta, alpha_nonneg=method == "K_alpha"), solver, **options)
        alpha = p2_alpha(sol.program, sol.x_found)
        return MethodValue(sol.value, _coefficient_allocation(sample, alpha, beta),
                           sol.value >= 1, {"k": sol.part("k"), "alpha": alpha,
                                                "beta": beta, "solution": sol})
    if method == "K_alpha_beta":
        res = p3_exact(sample, alpha_nonneg=True, solver=solver, **options)
        h = res.beta[:, None] * sample.wrench_object[None, :]
        m = res.m.reshape(sample.n_arms, -1)
        moments = np.zeros((sample.n_arms, 3))
        if sample.d == 3:
            moments[:, 1] = m[:, 0]
        else:
            moments[:] = m
        h = h + moment_wrench(moments, sample.d)
        return MethodValue(res.value, h, res.value >= 1,
                           {"k": res.k, "alpha": res.alpha, "beta": res.beta, "m": res.m,
                            "exact": res.exact, "solution": res.solution})
    if method == "lambda_opt":
        sol = solve(build_p4(sample), solver, **options)
        lam = sol.value
        h = sol.part("h") / lam if lam > 0 else sol.part("h")
        return MethodValue(lam, h, lam >= 1, {"solution": sol, "h_at_lambda": sol.part("h")})
    if method == "u_opt":
        sol = solve(build_p5_lp(sample), solver, **options)
        return MethodValue(sol.value, sol.part("h"), sol.value <= 1,
                           {"solution": sol})
    if method == "K_beta_consistent":
        from ..programs.nlp import solve_p3_consistent

        nlp_res = solve_p3_consistent(sample)
        return MethodValue(nlp_res.value,
                           _coefficient_allocation(sample, nlp_res.alpha, nlp_res.beta),
                           nlp_res.value >= 1, {"k": nlp_res.k, "alpha": nlp_res.alpha,
                                                "beta": nlp_res.beta,
                                                "statuses": nlp_res.statuses})
    raise ValueError(f"unknown method '{method}'; methods are {', '.join(METHODS)}")


def certify_method(sample: Sample, method: str, result: MethodValue) -> Certification:
    """The certificate of one method's allocation at one instant (a length-1 series)."""
    S = as_samples(sample)
    return certify_wrenches(S, result.wrenches[None], np.array([result.value]), method,
                            claimed=np.array([result.claimed]))


def series(samples: Samples, methods: tuple[str, ...] = LP_METHODS + NLP_METHODS,
           solver: str = DEFAULT_SOLVER, progress: bool = False) -> dict[str, Certification]:
    """Each method at every sample, certified; closed forms are vectorised."""
    from ..progress import progress_bar

    out: dict[str, Certification] = {}
    S, N, d = len(samples), samples.n_arms, samples.d
    k0 = capability_p0(samples)
    alpha, beta = rule_coefficients("prop", np.nan_to_num(k0))
    out["K0"] = certify_coefficients(samples, None, beta, k0.sum(axis=1), "K0")
    out["K1"] = certify_coefficients(samples, alpha, beta,
                                     capability_k1(samples, "prop", k0).sum(axis=1), "K1")
    with progress_bar(S * len(methods), "programs", enabled=progress) as tick:
        for method in methods:
            values, claims = np.empty(S), np.empty(S, bool)
            wrenches = np.empty((S, N, d))
            previous: MethodValue | None = None
            for s in range(S):
                if method in NLP_METHODS and previous is not None:
                    r = _p3_consistent_continued(samples[s], previous)
                else:
                    r = evaluate(samples[s], method, solver)
                values[s], claims[s], wrenches[s] = r.value, r.claimed, r.wrenches
                previous = r
                tick(1)
            out[method] = certify_wrenches(samples, wrenches, values, method, claimed=claims)
    return out


def _p3_consistent_continued(sample: Sample, previous: MethodValue) -> MethodValue:
    """P3′ along a trajectory, started from the previous sample's optimum.

    The starts are the previous optimum and the ``prop`` rule; the full
    multi-start runs at the first sample only.
    """
    from ..programs.nlp import Start, default_starts, solve_p3_consistent

    starts = [Start("previous", previous.extras["alpha"], previous.extras["beta"]),
              default_starts(sample, n_random=0)[0]]
    res = solve_p3_consistent(sample, starts=starts)
    return MethodValue(res.value, _coefficient_allocation(sample, res.alpha, res.beta),
                       res.value >= 1, {"k": res.k, "alpha": res.alpha, "beta": res.beta,
                                        "statuses": res.statuses})


def optimised_metrics(samples: Samples, columns: dict[str, np.ndarray],
                      progress: bool = False) -> dict[str, np.ndarray]:
    """Study provider: every optimised method's column and its certificate.

    Per method: ``certified_<m>`` (1 if its claim is certified), ``util_<m>``
    (worst utilisation) and ``residual_<m>`` (net object-wrench residual [N, N·m]).
    """
    certs = series(samples, progress=progress)
    out: dict[str, np.ndarray] = {}
    for m in LP_METHODS + NLP_METHODS:
        out[m] = certs[m].value
    for m, c in certs.items():
        out[f"certified_{m}"] = c.certified.astype(float)
        out[f"util_{m}"] = c.worst_utilisation
        out[f"residual_{m}"] = c.residual
    return out


def lambda_series(samples: Samples, grasp_box: np.ndarray | None = None,
                  solver: str = DEFAULT_SOLVER) -> np.ndarray:
    """λ* (P4) at every sample, optionally with box limits |h_i| ≤ grasp_box [N, N·m]."""
    return np.array([solve(build_p4(samples[s], grasp_box=grasp_box), solver).value
                     for s in range(len(samples))])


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
