"""The fast path over a whole trajectory: every metric at every sample.

P0 and P1 run by their closed forms over all samples at once, on the team's joints
stacked (`allocator.fast.stacked`); P2, P4 and P5 run sample by sample on LP data refilled
in place and warm-started engines (`allocator.fast.lp`). The online monitor
(`allocator.fast.monitor`) uses the same pieces one instant at a time.

One block-sparse LP over all samples was measured against these many small ones
and is slower by two orders of magnitude (bench/bench_block.py), so it is not used.

The names of `allocator.fast.stacked` and `allocator.fast.lp` that were defined here are
re-exported, so ``from allocator.fast.batch import P4Data`` keeps working.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import numpy as np

from ..programs.certify import Certification, certify_wrenches
from ..programs.closed_form import DEFAULT_RULE
from ..programs.stacked import (
    CHUNK,
    ClosedForms,
    Stacked,
    Team,
    closed_forms,
    scale_limit_segments,
    stack,
    stack_one,
    team_of,
)
from ..sample import Samples
from ..solvers.warm import outcome_names
from .loop import lambda_allocation, per_arm_infeasible
from .lp import (
    DAQP_SETTINGS,
    DaqpEngine,
    HighsEngine,
    LPData,
    P2Data,
    P4Data,
    P5Data,
    dense_is_cheaper,
    make_engine,
)
from .series import FastContext, FastMethod, fast_series

__all__ = [
    "CHUNK", "DAQP_SETTINGS", "BatchMetrics", "ClosedForms", "DaqpEngine", "HighsEngine",
    "LPData", "P2Data", "P4Data", "P5Data", "Stacked", "Team", "batch_metrics", "closed_forms",
    "dense_is_cheaper", "make_engine", "scale_limit_segments", "stack", "stack_one", "team_of",
]



@dataclass(frozen=True)
class BatchMetrics:
    """Every metric at every sample (FORMULATIONS.md names; study column names in `columns`).

    Attributes:
        t: (S,) [s]. arm_names: per arm.
        k0, k1: (S, N) k_i of P0 and P1 (rule ``rule``). K0, K1: (S,) their sums.
        alpha, beta: (S, N) the rule's coefficients (β ∝ k from P0 by default).
        K_alpha: (S,) P2 (α ≥ 0, β from the rule). k_alpha, alpha_opt: (S, N) its k and α.
        lambda_opt: (S,) λ* of P4. wrenches_lambda: (S, N, d) its h_i at scale λ*.
        u_opt: (S,) u* of P5. wrenches_u: (S, N, d) its h_i at the nominal load.
        certification_lambda, certification_u: the allocations h_i/λ* and u*'s h_i
            evaluated at the nominal load (certify.Certification).
        status: ``K_alpha``, ``lambda_opt``, ``u_opt`` → (S,) their outcome per sample
            (`allocator.solvers.base.OUTCOMES`; fast.loop's policy: +inf ``unbounded``,
            NaN ``infeasible``, per-arm K_alpha ``infeasible`` where an arm cannot move itself).
        times: seconds spent per stage.
        iterations: solver iterations per program, summed over samples.
        backends: the engine used per program.
        fallbacks: samples per program settled by the warm layer's cold HiGHS.
        certifications: method name → its `Certification`, for the ``methods`` asked for.
    """

    t: np.ndarray
    arm_names: tuple[str, ...]
    rule: str
    k0: np.ndarray
    k1: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    K_alpha: np.ndarray
    k_alpha: np.ndarray
    alpha_opt: np.ndarray
    lambda_opt: np.ndarray
    wrenches_lambda: np.ndarray
    u_opt: np.ndarray
    wrenches_u: np.ndarray
    certification_lambda: Certification
    certification_u: Certification
    status: dict[str, np.ndarray] = field(default_factory=dict)
    times: dict[str, float] = field(default_factory=dict)
    iterations: dict[str, int] = field(default_factory=dict)
    backends: dict[str, str] = field(default_factory=dict)
    fallbacks: dict[str, int] = field(default_factory=dict)
    certifications: dict[str, Certification] = field(default_factory=dict)

    @property
    def K0(self) -> np.ndarray:
        """Σ k_i of P0, (S,)."""
        return self.k0.sum(axis=1)

    @property
    def K1(self) -> np.ndarray:
        """Σ k_i of P1, (S,)."""
        return self.k1.sum(axis=1)

    def columns(self) -> dict[str, np.ndarray]:
        """Study columns: K0, K1, K_alpha, lambda_opt, u_opt, per-arm k0_/k1_<arm>, and more.

        The value of every further method asked for (``certifications``) is a column too.
        """
        out = {"K0": self.K0, "K1": self.K1, "K_alpha": self.K_alpha,
               "lambda_opt": self.lambda_opt, "u_opt": self.u_opt}
        out |= {name: c.value for name, c in self.certifications.items()}
        for i, name in enumerate(self.arm_names):
            out[f"k0_{name}"] = self.k0[:, i]
            out[f"k1_{name}"] = self.k1[:, i]
        return out


def batch_metrics(samples: Samples, rule: str = DEFAULT_RULE, chunk: int = CHUNK,
                  backend: str = "auto", methods: Sequence[FastMethod] = (),
                  **settings: Any) -> BatchMetrics:
    """k_i, K0, K1, P2, λ*, u* and the certified allocations at every sample.

    The study's fast engine (`allocator.fast.series.FastContext`): the closed forms run over
    all samples at once; the LPs run sample by sample on warm engines (the one loop,
    `allocator.fast.loop.lp_series`), their data filled ``chunk`` samples at a time (so
    memory stays bounded for long trajectories). Every sample follows fast.loop's policy:
    NaN where an LP is infeasible, +inf where it is unbounded (see ``status``), never an
    exception.

    Args:
        samples: the trajectory (`arms.states.build_samples`, or any arrays).
        rule: the K1 rule (`closed_form.RULES`); P2's β is the rule's β.
        chunk: samples per fill of the LP data.
        backend: the LP engine, ``"auto"``, ``"daqp"`` or ``"highs"`` (`make_engine`).
        methods: any further methods (`allocator.methods.registry.METHODS` entries), each
            by its fast readout on the same context: in ``certifications``.
        **settings: the engine's settings (DAQP's override `DAQP_SETTINGS`).
    """
    times: dict[str, float] = {}
    t0 = perf_counter()
    ctx = FastContext(samples, backend, chunk, rule, **settings)
    times["closed_forms"] = perf_counter() - t0
    cf, supported = ctx.cf, ctx.supported
    S, N, d = len(samples), ctx.team.n_arms, ctx.team.d
    p2, p4, p5 = ctx.solve(P2Data), ctx.solve(P4Data), ctx.solve(P5Data)
    extra = fast_series(samples, methods, backend, chunk, context=ctx).certifications \
        if methods else {}
    t0 = perf_counter()
    K_alpha, code2 = per_arm_infeasible(p2.value, p2.code, supported)
    x2 = np.where(supported[:, None], p2.x, np.nan)
    alpha_opt = np.where(np.isnan(x2[:, :N]), np.nan, P2Data.alpha_of(x2, cf))
    lam, u = p4.value, p5.value
    h_lam = p4.x[:, :N * d].reshape(S, N, d)
    h_u = p5.x[:, :N * d].reshape(S, N, d)
    alloc = lambda_allocation(p4.x, lam, p4.code, p5.x, supported, N, d)
    cert_lam = certify_wrenches(samples, alloc, lam, "lambda_opt", claimed=lam >= 1.0)
    cert_u = certify_wrenches(samples, h_u, u, "u_opt", claimed=u <= 1.0)
    times["certify"] = perf_counter() - t0
    runs = ctx.programs
    times |= {n: r.seconds for n, r in runs.items()}
    status = {"K_alpha": outcome_names(code2), "lambda_opt": p4.outcome, "u_opt": p5.outcome}
    return BatchMetrics(t=ctx.stacked.t, arm_names=ctx.team.arm_names, rule=rule, k0=cf.k0,
                        k1=cf.k1, alpha=cf.alpha, beta=cf.beta, K_alpha=K_alpha,
                        k_alpha=x2[:, :N], alpha_opt=alpha_opt, lambda_opt=lam,
                        wrenches_lambda=h_lam, u_opt=u, wrenches_u=h_u,
                        certification_lambda=cert_lam, certification_u=cert_u,
                        status=status, times=times,
                        iterations={n: r.iterations for n, r in runs.items()},
                        backends={n: r.backend for n, r in runs.items()},
                        fallbacks={n: r.fallbacks for n, r in runs.items()},
                        certifications=extra)
