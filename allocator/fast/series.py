"""Every method of FORMULATIONS.md over a whole trajectory, on the fast engine.

The same numbers as `allocator.methods.registry.series` (the reference path: one
`Program` built and solved per method per sample), from LP data built once per
team shape and refilled in place (`allocator.fast.lp.LPData`), re-solved sample
after sample by warm-started engines (`allocator.fast.lp.make_engine`):

========================  ==========================================================
``K0``, ``K1``            P0, P1 by their closed forms over all samples at once
``K_alpha``               P2, α ≥ 0, β from the ``prop`` rule: LP in (k, s), `P2sData`
``K_alpha_free``          P2 with α free: the same LP with s free
``K_alpha_beta``          P3 by its exact LP(s) in (k, m, β), `P3Data`: two sign LPs
                          (m ≥ 0, m ≤ 0) in the plane, one with m_i ∈ R³ free in space
``lambda_opt``            P4, λ* (`P4Data`)
``u_opt``                 P5, u* (`P5Data`)
``K_beta_consistent``     P3′: not solved here; a callable passed as ``consistent``
========================  ==========================================================

Each method's allocation at the nominal load is certified by `programs.certify`
exactly as the reference path does it. Every LP runs on the warm layer
(`allocator.solvers.warm`) and follows the policy of `allocator.fast.loop`: an LP with
no feasible point at a sample gives NaN there and an unbounded one +inf (the study's
``status_<column>``); a solver failure at one sample never aborts the trajectory (NaN,
listed in `FastSeries.failures`). λ*'s allocation is `allocator.fast.loop.lambda_allocation`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import numpy as np

from ..errors import AllocatorError
from ..programs.certify import (
    Certification,
    allocation_from_moments,
    certify_coefficients,
    certify_wrenches,
)
from ..programs.closed_form import rule_coefficients, self_supporting
from ..programs.joint import T_DELTA_EPS
from ..sample import Samples
from ..solvers.warm import FAILED, solve_rows
from .loop import lambda_allocation, needs_p5
from .lp import LPData, P4Data, P5Data, make_engine
from .stacked import ClosedForms, Stacked, Team, closed_forms, stack, team_of

__all__ = [
    "CHUNK", "FAST_METHODS", "METHOD_COLUMNS", "ConsistentSolver", "FastSeries", "P2sData",
    "P3Data", "evaluate_series", "fast_series", "optimised_columns",
]

CHUNK = 2048  # samples whose LP data are held at once (bounds memory)
LP_METHODS = ("K_alpha", "K_alpha_free", "K_alpha_beta", "lambda_opt", "u_opt")
CONSISTENT = "K_beta_consistent"
FAST_METHODS = LP_METHODS  # what this module solves itself; P3′ comes through ``consistent``
# built from per-arm capabilities: infeasible where an arm cannot move itself (FORMULATIONS.md)
PER_ARM = ("K0", "K1", "K_alpha", "K_alpha_free", "K_alpha_beta")
# the value columns of `optimised_columns`, in the registry's order (methods.registry.METHODS)
METHOD_COLUMNS = ("K_alpha", "K_alpha_free", "K_alpha_beta", CONSISTENT, "lambda_opt", "u_opt")

ConsistentSolver = Callable[[Samples], Certification]
"""P3′ over a trajectory: samples → its `Certification` (value K_beta_consistent, certified)."""


class P2sData(LPData):
    """P2 in the reference's scaling (programs.build_p2): x = [k (N), s (N)].

    s_i = α_i ‖t_Δ‖ [N·m]; rows Σ s = ‖t_Δ‖ and
    −τ_max − τ' ≤ a k_i + u s_i ≤ τ_max − τ' with a = J_iᵀ h_o^d, u = J_iᵀ (0, −t_Δ/‖t_Δ‖);
    k ≥ 0, s ≥ 0 (or free with ``alpha_nonneg=False``). Where ‖t_Δ‖ < T_DELTA_EPS, s = 0
    (α has no effect; α = β). α = s / ‖t_Δ‖.
    """

    name = "P2"

    def __init__(self, team: Team, size: int, alpha_nonneg: bool = True) -> None:
        N, J = team.n_arms, team.n_total
        super().__init__(team, 2 * N, 1 + J, size)
        self.name = "P2" if alpha_nonneg else "P2_free"
        self.alpha_nonneg = alpha_nonneg
        self.f[:N] = -1.0
        self.A[:, 0, N:] = 1.0
        self.equalities(slice(0, 1))
        self.bl[:, :N] = 0.0
        rows = 1 + np.arange(J)
        self._k_flat = rows * self.n + team.arm_of_joint
        self._s_flat = rows * self.n + N + team.arm_of_joint
        self.t_norm = np.zeros(size)

    def fill(self, st: Stacked, cf: ClosedForms | None) -> None:
        """See `LPData.fill`; ``cf`` gives a, c = J_iᵀ h_Δ and t_Δ."""
        if cf is None:
            raise AllocatorError("P2 needs the closed forms (a = J_iᵀ h_o^d, c = J_iᵀ h_Δ)")
        S, n, N = len(st), self.n, self.team.n_arms
        t_norm = np.linalg.norm(cf.t_delta, axis=1)  # ‖t_Δ‖ [N·m]
        active = t_norm >= T_DELTA_EPS
        self.t_norm[:S] = t_norm
        inv = 1.0 / np.where(active, t_norm, 1.0)
        self.A2[:S, self._k_flat] = cf.rate
        # u = c / ‖t_Δ‖; 0 where s is fixed at 0 (also where β, hence t_Δ, is NaN: K0 = inf)
        self.A2[:S, self._s_flat] = np.where(active[:, None], cf.counter * inv[:, None], 0.0)
        rhs = np.where(active, t_norm, 0.0)
        self.bu[:S, n] = self.bl[:S, n] = rhs
        self.bu[:S, N:n] = np.where(active, np.inf, 0.0)[:, None]
        self.bl[:S, N:n] = np.where(active, 0.0 if self.alpha_nonneg else -np.inf,
                                    0.0)[:, None]
        np.subtract(self.team.tau_max, st.bias, out=self.bu[:S, n + 1:])
        np.subtract(-self.team.tau_max, st.bias, out=self.bl[:S, n + 1:])

    def dynamic(self) -> np.ndarray:
        """See `LPData.dynamic`."""
        return np.concatenate([self._k_flat, self._s_flat])


class P3Data(LPData):
    """P3's exact LP (programs.build_p3_lp): x = [k (N), m (N·p), β (N)], p = 1 plane, 3 space.

    max Σk s.t. Σ m_i + Σ β_i (r_i × f_o) = 0 (p rows; the moment rows of −t_Δ(β)), Σβ = 1,
    −τ_max − τ' ≤ a k_i + J_{i,mom}ᵀ m_i ≤ τ_max − τ', k ≥ 0, β ≥ 0, and m ≥ 0
    (``sign=+1``), m ≤ 0 (``sign=−1``) or m free (``sign=0``; in space an upper bound of P3).
    """

    name = "P3"

    def __init__(self, team: Team, size: int, sign: int = 0) -> None:
        N, J, d = team.n_arms, team.n_total, team.d
        p = 1 if d == 3 else 3
        super().__init__(team, N * (2 + p), p + 1 + J, size)
        self.name = {1: "P3_pos", -1: "P3_neg", 0: "P3_free"}[sign]
        self.p, self.sign = p, sign
        self._mom = [2] if d == 3 else [3, 4, 5]  # moment rows of the task wrench
        self.f[:N] = -1.0
        for i in range(N):  # Σ m_i
            self.A[:, np.arange(p), N + p * i + np.arange(p)] = 1.0
        self.A[:, p, N + p * N:] = 1.0  # Σ β = 1
        self.equalities(slice(0, p + 1))
        n = self.n
        self.bu[:, n:n + p] = self.bl[:, n:n + p] = 0.0
        self.bu[:, n + p] = self.bl[:, n + p] = 1.0
        self.bl[:, :N] = 0.0
        self.bl[:, N + p * N:n] = 0.0
        if sign > 0:
            self.bl[:, N:N + p * N] = 0.0
        elif sign < 0:
            self.bu[:, N:N + p * N] = 0.0
        row0 = p + 1
        rows = row0 + np.arange(J)
        self._k_flat = rows * n + team.arm_of_joint
        self._m_flat = ((row0 + np.repeat(np.arange(J), p)) * n
                        + N + (team.arm_of_joint[:, None] * p + np.arange(p)).reshape(-1))
        self._rf_flat = (np.arange(p)[:, None] * n + N + p * N + np.arange(N)).reshape(-1)

    def fill(self, st: Stacked, cf: ClosedForms | None) -> None:
        """See `LPData.fill`; ``cf`` gives a = J_iᵀ h_o^d."""
        if cf is None:
            raise AllocatorError("P3 needs the closed forms (a = J_iᵀ h_o^d)")
        S, n, p = len(st), self.n, self.p
        h = st.wrench_object
        f = np.zeros((S, 3))
        if self.team.d == 3:
            f[:, 0], f[:, 2] = h[:, 0], h[:, 1]
        else:
            f[:] = h[:, :3]
        rf = np.cross(st.grasp_offsets, f[:, None, :])  # (S, N, 3) r_i × f_o [N·m]
        rf = rf[:, :, [1]] if p == 1 else rf
        self.A2[:S, self._rf_flat] = rf.transpose(0, 2, 1).reshape(S, -1)
        self.A2[:S, self._k_flat] = cf.rate
        self.A2[:S, self._m_flat] = st.Jt[:, :, self._mom].reshape(S, -1)
        np.subtract(self.team.tau_max, st.bias, out=self.bu[:S, n + p + 1:])
        np.subtract(-self.team.tau_max, st.bias, out=self.bl[:S, n + p + 1:])

    def dynamic(self) -> np.ndarray:
        """See `LPData.dynamic`."""
        return np.concatenate([self._rf_flat, self._k_flat, self._m_flat])


@dataclass(frozen=True)
class FastSeries:
    """Every method at every sample (`Certification` per method) and how it was computed.

    Attributes:
        certifications: method name → its `Certification` (K0, K1 and the requested methods).
        times: seconds per stage (``closed_forms``, one per LP, ``certify``, ``consistent``).
        iterations: solver iterations per LP, summed over samples.
        backends: the engine per LP.
        failures: LP name → indices of the samples whose status no solver settled (NaN there).
        fallbacks: LP name → number of samples re-solved cold by HiGHS.
    """

    certifications: dict[str, Certification]
    times: dict[str, float] = field(default_factory=dict)
    iterations: dict[str, int] = field(default_factory=dict)
    backends: dict[str, str] = field(default_factory=dict)
    failures: dict[str, np.ndarray] = field(default_factory=dict)
    fallbacks: dict[str, int] = field(default_factory=dict)


class _Program:
    """One LP over the trajectory: its data, its warm engine (the layer's policy), its answers."""

    def __init__(self, data: LPData, backend: str, settings: dict[str, Any], S: int,
                 maximise: bool = True) -> None:
        data.maximise = maximise
        self.data = data
        self.engine = make_engine(data, backend, **settings)
        self.x = np.full((S, data.n), np.nan)
        self.value = np.full(S, np.nan)  # in the program's sense: +inf unbounded (max)
        self.code = np.full(S, FAILED, dtype=np.int8)  # OUTCOMES[code]
        self.seconds = 0.0

    def solve_rows(self, start: int, count: int, t: np.ndarray) -> None:
        """Solve rows 0…count of the data as samples start…start+count (`solve_rows`)."""
        solve_rows(self.engine, count, start=start, x=self.x, value=self.value, code=self.code)

    @property
    def failed(self) -> list[int]:
        """Samples whose status no solver settled (NaN there)."""
        return np.flatnonzero(self.code == FAILED).tolist()

    @property
    def fallbacks(self) -> int:
        """Samples settled by the layer's cold HiGHS."""
        return self.engine.fallbacks


def fast_series(samples: Samples, methods: tuple[str, ...] = FAST_METHODS,
                backend: str = "auto", consistent: ConsistentSolver | None = None,
                chunk: int = CHUNK, **settings: Any) -> FastSeries:
    """Each method at every sample, certified, on warm-started engines (see the module doc).

    Args:
        samples: the trajectory (arms.states.build_samples, or any arrays).
        methods: names among `METHOD_COLUMNS`; K0 and K1 are always included.
        backend: the LP engine, ``"auto"``, ``"daqp"`` or ``"highs"`` (fast.lp.make_engine).
        consistent: P3′ over the samples, needed if ``"K_beta_consistent"`` is in ``methods``
            (e.g. the global parametric-LP solver, or the reference IPOPT series).
        chunk: samples whose LP data are filled at once.
        **settings: the engine's settings.

    Raises:
        AllocatorError: an unknown method, or P3′ asked for without ``consistent``.
    """
    unknown = [m for m in methods if m not in METHOD_COLUMNS + ("K0", "K1")]
    if unknown:
        raise AllocatorError(f"unknown method '{unknown[0]}'; methods are "
                             f"{', '.join(('K0', 'K1') + METHOD_COLUMNS)}")
    if CONSISTENT in methods and consistent is None:
        raise AllocatorError(f"'{CONSISTENT}' (P3′) is not solved by the fast engine; pass "
                             "its solver as consistent=…")
    team, times = team_of(samples), {}
    S, N, d = len(samples), samples.n_arms, samples.d
    t0 = perf_counter()
    st = stack(samples)
    with np.errstate(invalid="ignore", divide="ignore"):  # K0 = inf: β = inf/inf = NaN
        cf = closed_forms(st, team, "prop")
    times["closed_forms"] = perf_counter() - t0
    size = max(1, min(chunk, S))
    programs: dict[str, _Program] = {}
    if "K_alpha" in methods:
        programs["P2"] = _Program(P2sData(team, size, True), backend, settings, S)
    if "K_alpha_free" in methods:
        programs["P2_free"] = _Program(P2sData(team, size, False), backend, settings, S)
    if "K_alpha_beta" in methods:
        for sign in ((1, -1) if d == 3 else (0,)):
            prog = _Program(P3Data(team, size, sign), backend, settings, S)
            programs[prog.data.name] = prog
    if "lambda_opt" in methods:
        programs["P4"] = _Program(P4Data(team, size), backend, settings, S)
    if "u_opt" in methods:
        programs["P5"] = _Program(P5Data(team, size), backend, settings, S, False)
    t2n: dict[str, np.ndarray] = {name: np.empty(S) for name in programs
                                  if name.startswith("P2")}
    for start in range(0, S, size):
        sl = slice(start, min(S, start + size))
        part = st.rows(sl)
        cf_part = ClosedForms(*(getattr(cf, f)[sl] for f in ClosedForms.__dataclass_fields__))
        for name, prog in programs.items():
            t0 = perf_counter()
            prog.data.fill(part, cf_part)
            if name in t2n:
                t2n[name][sl] = prog.data.t_norm[:sl.stop - start]  # type: ignore[attr-defined]
            prog.solve_rows(start, sl.stop - start, part.t)
            prog.seconds += perf_counter() - t0
    t0 = perf_counter()
    out = _closed_form_certificates(samples, cf)
    beta = cf.beta
    for method, name in (("K_alpha", "P2"), ("K_alpha_free", "P2_free")):
        if name not in programs:
            continue
        prog = programs[name]
        t_norm = t2n[name]
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = np.where((t_norm < T_DELTA_EPS)[:, None], beta, prog.x[:, N:] / t_norm[:, None])
        alpha[np.isnan(prog.value)] = np.nan  # no solution, no allocation
        out[method] = certify_coefficients(samples, alpha, beta, prog.value, method)
    if "K_alpha_beta" in methods:
        out["K_alpha_beta"] = _p3_certificate(samples, [programs[n] for n in programs
                                                        if n.startswith("P3")])
    supported = np.asarray(self_supporting(samples).all(axis=1))  # every arm moves itself
    if "lambda_opt" in methods:
        prog = programs["P4"]
        lam = prog.value
        p5 = programs.get("P5")
        if p5 is None and needs_p5(prog.code, supported).any():  # P5's allocation is needed
            p5 = _Program(P5Data(team, size), backend, settings, S, False)
            for start in range(0, S, size):
                sl = slice(start, min(S, start + size))
                part = st.rows(sl)
                p5.data.fill(part, ClosedForms(*(getattr(cf, f)[sl]
                                                 for f in ClosedForms.__dataclass_fields__)))
                p5.solve_rows(start, sl.stop - start, part.t)
        h = lambda_allocation(prog.x, lam, prog.code, None if p5 is None else p5.x, supported,
                              N, d)
        out["lambda_opt"] = certify_wrenches(samples, h, lam, "lambda_opt", claimed=lam >= 1)
    if "u_opt" in methods:
        prog = programs["P5"]
        u = prog.value
        out["u_opt"] = certify_wrenches(samples, prog.x[:, :N * d].reshape(S, N, d), u,
                                        "u_opt", claimed=u <= 1)
    if not supported.all():
        for m in PER_ARM:
            if m in out:
                out[m] = _infeasible_where(samples, out[m], ~supported)
    times["certify"] = perf_counter() - t0
    if CONSISTENT in methods and consistent is not None:
        t0 = perf_counter()
        out[CONSISTENT] = consistent(samples)
        times["consistent"] = perf_counter() - t0
    times.update({name: p.seconds for name, p in programs.items()})
    return FastSeries(out, times, {n: p.engine.iterations for n, p in programs.items()},
                      {n: p.engine.backend for n, p in programs.items()},
                      {n: np.array(p.failed, dtype=np.intp) for n, p in programs.items()},
                      {n: p.fallbacks for n, p in programs.items()})


def _infeasible_where(samples: Samples, cert: Certification, mask: np.ndarray) -> Certification:
    """``cert`` with no value and no allocation (NaN) at the samples of ``mask``."""
    value = np.where(mask, np.nan, cert.value)
    h = np.where(mask[:, None, None], np.nan, cert.wrenches)
    return certify_wrenches(samples, h, value, cert.method,
                            claimed=cert.claimed & ~mask & np.isfinite(value))


def _closed_form_certificates(samples: Samples, cf: ClosedForms) -> dict[str, Certification]:
    """K0 and K1 as methods.registry.series certifies them (β from P0's k, NaN read as 0)."""
    with np.errstate(over="ignore"):  # K0 = inf: nan_to_num gives the largest float
        alpha, beta = rule_coefficients("prop", np.nan_to_num(cf.k0))
    return {"K0": certify_coefficients(samples, None, beta, cf.k0.sum(axis=1), "K0"),
            "K1": certify_coefficients(samples, alpha, beta, cf.k1.sum(axis=1), "K1")}


def _p3_certificate(samples: Samples, progs: list[_Program]) -> Certification:
    """The best sign LP per sample (the first on ties, as methods.exact), certified.

    h_i = β_i h_o^d + (0, m_i) (in the plane m_i is the moment about y).
    """
    S, N, d = len(samples), samples.n_arms, samples.d
    p = 1 if d == 3 else 3
    values = np.stack([pr.value for pr in progs])  # (L, S)
    filled = np.where(np.isnan(values), -np.inf, values)
    best = np.argmax(filled, axis=0)  # first maximum: P3_pos on ties
    value = values[best, np.arange(S)]
    x = np.stack([pr.x for pr in progs])[best, np.arange(S)]  # (S, n)
    beta = x[:, N + p * N:]
    h = allocation_from_moments(samples, beta, x[:, N:N + p * N])
    return certify_wrenches(samples, h, value, "K_alpha_beta", claimed=value >= 1)


def evaluate_series(samples: Samples, methods: tuple[str, ...] = FAST_METHODS,
                    backend: str = "auto", consistent: ConsistentSolver | None = None,
                    **settings: Any) -> dict[str, Certification]:
    """`fast_series`'s certifications: the drop-in for methods.registry.series.

    Same keys and same `Certification` fields as ``series(samples, methods)``.
    """
    return fast_series(samples, methods, backend, consistent, **settings).certifications


def optimised_columns(samples: Samples, columns: dict[str, np.ndarray] | None = None,
                      progress: bool = False, consistent: ConsistentSolver | None = None,
                      backend: str = "auto") -> dict[str, np.ndarray]:
    """Study provider on the fast engine: the columns of methods.registry.optimised_metrics.

    Per method of `METHOD_COLUMNS` (P3′ only if ``consistent`` is given) its value, and for
    every method (K0 and K1 too) ``certified_<m>``, ``util_<m>``, ``residual_<m>``.
    ``columns`` and ``progress`` are accepted for the provider signature and unused.
    """
    methods = FAST_METHODS + ((CONSISTENT,) if consistent is not None else ())
    certs = evaluate_series(samples, methods, backend, consistent)
    out: dict[str, np.ndarray] = {}
    for m in METHOD_COLUMNS:
        if m in certs:
            out[m] = certs[m].value
    for m in ("K0", "K1") + METHOD_COLUMNS:
        if m not in certs:
            continue
        c = certs[m]
        out[f"certified_{m}"] = c.certified.astype(float)
        out[f"util_{m}"] = c.worst_utilisation
        out[f"residual_{m}"] = c.residual
    return out
