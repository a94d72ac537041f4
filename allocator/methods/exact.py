"""P3 solved exactly: the best of its LP reformulations (FORMULATIONS.md, P3).

α ≥ 0 in the plane: two LPs, one per sign of t_Δ, and the better is P3's optimum.
Otherwise one LP with free moments m_i, which in space is an upper bound only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SolverFailed
from ..programs.joint import build_p3_lp, t_delta
from ..sample import Sample
from ..solvers.base import Solution

ALPHA_EPS = 1e-12  # |t_Δ| [N·m] below which α cannot be recovered from m


@dataclass(frozen=True)
class P3Result:
    """The best of the P3 LPs and the coefficients it implies.

    Attributes:
        value: Σ k_i at the optimum.
        k, beta: (N,). m: (N,) or (N, 3) [N·m]. t_delta: (3,) t_Δ(β) [N·m].
        alpha: α_i = m_i / (−t_Δ), or None where it is not recoverable
            (t_Δ ≈ 0, or in space m_i not parallel to t_Δ).
        exact: True if ``value`` is P3's optimum; False if it is an upper bound (space).
        solution: the winning LP's `Solution`.
        failed: program name → raw status of a sign LP that did not solve.
    """

    value: float
    k: np.ndarray
    beta: np.ndarray
    m: np.ndarray
    t_delta: np.ndarray
    alpha: np.ndarray | None
    exact: bool
    solution: Solution
    failed: dict[str, str]


def _recover_alpha(m: np.ndarray, td: np.ndarray, d: int) -> np.ndarray | None:
    t = np.array([td[1]]) if d == 3 else td
    tt = float(t @ t)
    if tt <= ALPHA_EPS ** 2:
        return None
    m2 = m.reshape(len(m), -1)
    alpha = m2 @ (-t) / tt
    if np.abs(m2 - alpha[:, None] * (-t)).max() > 1e-9 * max(1.0, np.abs(m2).max()):
        return None
    return alpha


def p3_exact(sample: Sample, alpha_nonneg: bool = True, solver: str = "highs",
             **options: Any) -> P3Result:
    """P3 by its LP reformulation (two LPs for α ≥ 0 in the plane; one otherwise).

    Raises:
        SolverFailed: if every LP failed (the first failure is raised).
    """
    from ..solvers.dispatch import (
        solve,  # local: solve imports the backends, which import this module
    )

    plane = sample.d == 3
    progs = ([build_p3_lp(sample, True, s) for s in (1, -1)] if alpha_nonneg and plane
             else [build_p3_lp(sample, False)])
    sols: list[Solution] = []
    errors: list[SolverFailed] = []
    for prog in progs:
        try:
            sols.append(solve(prog, solver=solver, **options))
        except SolverFailed as e:
            errors.append(e)
    if not sols:
        raise errors[0]
    best = max(sols, key=lambda s: float(s.objective or -np.inf))
    k, m, beta = (best.part(key) for key in ("k", "m", "beta"))
    td = t_delta(sample, beta)
    return P3Result(float(best.objective or np.nan), k, beta, m, td,
                    _recover_alpha(m, td, sample.d), plane, best,
                    {e.program.name: e.status for e in errors})
