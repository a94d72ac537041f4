"""Methods over a whole trajectory, on the fast engine.

The same numbers as the reference path (`allocator.methods.registry.series` with
``engine="reference"``: one `Program` built and solved per method per sample), from
LP data built once per team shape and refilled in place (`allocator.fast.lp.LPData`),
re-solved sample after sample by warm-started engines (`allocator.fast.lp.make_engine`).

This module knows no method by name. `fast_series` is handed the methods
(`allocator.methods.registry.METHODS` entries); each brings its `Readout`, which asks a
`FastContext` for the LPs it needs and reads its value and allocation from their
solutions. The readouts of the registered methods are here:

========================  ==========================================================
`read_k0`, `read_k1`      P0, P1 by their closed forms over all samples at once
`read_p2`                 P2, β from the ``prop`` rule: LP in (k, s), `P2sData`
`read_p3`                 P3 by its exact LP(s) in (k, m, β), `P3Data`: two sign LPs
                          (m ≥ 0, m ≤ 0) in the plane, one with m_i ∈ R³ free in space
`read_p4`                 P4, λ* (`P4Data`)
`read_p5`                 P5, u* (`P5Data`)
========================  ==========================================================

A method without a readout (P3′, whose branch and bound is its own warm-started loop) is
computed by its own ``series``. Each method's allocation at the nominal load is
certified by `programs.certify` exactly as the reference path does it. Every LP runs on
the warm layer (`allocator.solvers.warm`) and follows the policy of `allocator.fast.loop`:
an LP with no feasible point at a sample gives NaN there and an unbounded one +inf (the
study's ``status_<column>``); a solver failure at one sample never aborts the trajectory
(NaN, listed in `FastSeries.failures`). λ*'s allocation is
`allocator.fast.loop.lambda_allocation`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from time import perf_counter
from typing import Any, Protocol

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
from .stacked import CHUNK, ClosedForms, Stacked, Team, closed_forms, stack, team_of

__all__ = [
    "FastContext", "FastMethod", "FastSeries", "P2sData", "P3Data", "Readout", "fast_series",
    "read_k0", "read_k1", "read_p2", "read_p3", "read_p4", "read_p5",
]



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
        certifications: method name → its `Certification`, for the requested methods.
        times: seconds per stage (``closed_forms``, one per LP).
        iterations: solver iterations per LP, summed over samples.
        backends: the engine per LP.
        failures: LP name → indices of the samples whose status no solver settled (NaN there).
        fallbacks: LP name → number of samples re-solved cold by HiGHS.
        method_times: seconds per method: its readout (the LPs it was first to ask for)
            plus the shared closed forms.
    """

    certifications: dict[str, Certification]
    times: dict[str, float] = field(default_factory=dict)
    iterations: dict[str, int] = field(default_factory=dict)
    backends: dict[str, str] = field(default_factory=dict)
    failures: dict[str, np.ndarray] = field(default_factory=dict)
    fallbacks: dict[str, int] = field(default_factory=dict)
    method_times: dict[str, float] = field(default_factory=dict)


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


Readout = Callable[["FastContext"], Certification]
"""A method on the fast engine: the solved context → its value and allocation, certified."""


class FastMethod(Protocol):
    """What the fast engine reads of a method (`allocator.methods.method.Method`)."""

    @property
    def name(self) -> str:
        """Its column."""
        ...

    @property
    def per_arm(self) -> bool:
        """Infeasible (NaN) where an arm cannot move itself."""
        ...

    @property
    def fast(self) -> Readout | None:
        """Its evaluation on the fast engine; None: its own `series` instead."""
        ...

    def series(self, samples: Samples) -> Certification:
        """The method over the samples by its own path (e.g. P3′'s branch and bound)."""
        ...


class FastContext:
    """One trajectory on the fast engine: stacked once, its closed forms, its solved LPs.

    A `Readout` asks for the LPs it needs by name (`solve`); each is built once per
    team shape, filled chunk by chunk and solved warm from sample to sample, and shared
    by every method that asks for the same name (λ*'s nominal allocation is u*'s P5).

    Attributes:
        samples, team, stacked: the trajectory, its team, its joints stacked.
        cf: the closed forms P0 and P1 (rule ``prop``) and what P2 reuses.
        supported: (S,) every arm can move itself (`closed_form.self_supporting`).
        programs: LP name → its solved `_Program`.
    """

    def __init__(self, samples: Samples, backend: str = "auto", chunk: int = CHUNK,
                 **settings: Any) -> None:
        self.samples, self.team = samples, team_of(samples)
        self.backend, self.settings = backend, settings
        t0 = perf_counter()
        self.stacked = stack(samples)
        with np.errstate(invalid="ignore", divide="ignore"):  # K0 = inf: β = inf/inf = NaN
            self.cf = closed_forms(self.stacked, self.team, "prop")
        self.closed_form_seconds = perf_counter() - t0
        self.size = max(1, min(chunk, len(samples)))
        self.supported = np.asarray(self_supporting(samples).all(axis=1))
        self.programs: dict[str, _Program] = {}
        self._names: dict[str, str] = {}  # repr(build) → LP name, not to build it again

    def solve(self, build: Callable[[Team, int], LPData], maximise: bool = True) -> _Program:
        """The LP ``build(team, size)`` solved at every sample (once per LP name).

        The name is the built data's ``name``; a second call with the same name (or the
        same ``build``) returns the first solution.
        """
        known = self._names.get(repr(build))
        if known is not None:
            return self.programs[known]
        data = build(self.team, self.size)
        self._names[repr(build)] = data.name
        if data.name in self.programs:
            return self.programs[data.name]
        S, st, cf = len(self.samples), self.stacked, self.cf
        prog = _Program(data, self.backend, self.settings, S, maximise)
        t0 = perf_counter()
        for start in range(0, S, self.size):
            sl = slice(start, min(S, start + self.size))
            part = st.rows(sl)
            data.fill(part, ClosedForms(*(getattr(cf, f)[sl]
                                          for f in ClosedForms.__dataclass_fields__)))
            prog.solve_rows(start, sl.stop - start, part.t)
        prog.seconds += perf_counter() - t0
        self.programs[data.name] = prog
        return prog


def fast_series(samples: Samples, methods: Sequence[FastMethod], backend: str = "auto",
                chunk: int = CHUNK, **settings: Any) -> FastSeries:
    """Each method at every sample, certified, on warm-started engines (see the module doc).

    Args:
        samples: the trajectory (`arms.states.build_samples`, or any arrays).
        methods: the methods (`allocator.methods.registry.METHODS` entries): each by its
            `FastMethod.fast` readout, or by its own ``series`` where it has none.
        backend: the LP engine, ``"auto"``, ``"daqp"`` or ``"highs"`` (fast.lp.make_engine).
        chunk: samples whose LP data are filled at once.
        **settings: the engine's settings.
    """
    ctx = FastContext(samples, backend, chunk, **settings)
    out: dict[str, Certification] = {}
    method_times: dict[str, float] = {}
    mask = ~ctx.supported
    for m in methods:
        t0 = perf_counter()
        if m.fast is None:
            out[m.name] = m.series(samples)
        else:
            cert = m.fast(ctx)
            out[m.name] = _infeasible_where(samples, cert, mask) if m.per_arm and mask.any() \
                else cert
        method_times[m.name] = perf_counter() - t0 + ctx.closed_form_seconds
    programs = ctx.programs
    times = {"closed_forms": ctx.closed_form_seconds} | {n: p.seconds for n, p in programs.items()}
    return FastSeries(out, times, {n: p.engine.iterations for n, p in programs.items()},
                      {n: p.engine.backend for n, p in programs.items()},
                      {n: np.array(p.failed, dtype=np.intp) for n, p in programs.items()},
                      {n: p.fallbacks for n, p in programs.items()}, method_times)


def _infeasible_where(samples: Samples, cert: Certification, mask: np.ndarray) -> Certification:
    """``cert`` with no value and no allocation (NaN) at the samples of ``mask``."""
    value = np.where(mask, np.nan, cert.value)
    h = np.where(mask[:, None, None], np.nan, cert.wrenches)
    return certify_wrenches(samples, h, value, cert.method,
                            claimed=cert.claimed & ~mask & np.isfinite(value))


# --- the readouts of the registered methods (methods.registry.METHODS) --------------------

def _rule_coefficients(cf: ClosedForms) -> tuple[np.ndarray, np.ndarray]:
    """α, β of the ``prop`` rule from P0's k (NaN read as 0), as methods.registry does."""
    return rule_coefficients("prop", cf.k0)


def read_k0(ctx: FastContext) -> Certification:
    """K0 (P0) by its closed form; the allocation h_i = β_i h_o^d."""
    beta = _rule_coefficients(ctx.cf)[1]
    return certify_coefficients(ctx.samples, None, beta, ctx.cf.k0.sum(axis=1), "K0")


def read_k1(ctx: FastContext) -> Certification:
    """K1 (P1, rule ``prop``) by its closed form; α, β of the rule."""
    alpha, beta = _rule_coefficients(ctx.cf)
    return certify_coefficients(ctx.samples, alpha, beta, ctx.cf.k1.sum(axis=1), "K1")


def read_p2(alpha_nonneg: bool, method: str) -> Readout:
    """P2 (β of the ``prop`` rule, α ≥ 0 or free) by `P2sData`; α = s / ‖t_Δ‖."""
    def readout(ctx: FastContext) -> Certification:
        prog = ctx.solve(partial(P2sData, alpha_nonneg=alpha_nonneg))
        N, beta = ctx.samples.n_arms, ctx.cf.beta
        t_norm = np.linalg.norm(ctx.cf.t_delta, axis=1)  # as `P2sData.fill`
        with np.errstate(divide="ignore", invalid="ignore"):
            alpha = np.where((t_norm < T_DELTA_EPS)[:, None], beta,
                             prog.x[:, N:] / t_norm[:, None])
        alpha[np.isnan(prog.value)] = np.nan  # no solution, no allocation
        return certify_coefficients(ctx.samples, alpha, beta, prog.value, method)
    return readout


def read_p3(ctx: FastContext) -> Certification:
    """P3 by its exact LP(s) (`P3Data`): the best sign LP per sample (the first on ties).

    h_i = β_i h_o^d + (0, m_i) (in the plane m_i is the moment about y).
    """
    samples = ctx.samples
    signs = (1, -1) if samples.d == 3 else (0,)
    progs = [ctx.solve(partial(P3Data, sign=sg)) for sg in signs]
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


def _nominal_allocation(ctx: FastContext) -> np.ndarray:
    """(S, N, d) P5's allocation at the nominal load (u* ≤ 1 iff the task is feasible)."""
    S, N, d = len(ctx.samples), ctx.samples.n_arms, ctx.samples.d
    return ctx.solve(P5Data, maximise=False).x[:, :N * d].reshape(S, N, d)


def read_p4(ctx: FastContext, method: str = "lambda_opt") -> Certification:
    """λ* (P4, `P4Data`) and its allocation at the nominal load (`loop.lambda_allocation`).

    h*/λ* where every arm can move itself; P5's allocation where an arm cannot (h*/λ*
    need not be within the limits there) or where P4 is unbounded.
    """
    N, d = ctx.samples.n_arms, ctx.samples.d
    prog = ctx.solve(P4Data)
    lam = prog.value
    x5 = ctx.solve(P5Data, maximise=False).x if needs_p5(prog.code, ctx.supported).any() \
        else None
    h = lambda_allocation(prog.x, lam, prog.code, x5, ctx.supported, N, d)
    return certify_wrenches(ctx.samples, h, lam, method, claimed=lam >= 1)


def read_p5(ctx: FastContext) -> Certification:
    """u* (P5, `P5Data`) and its allocation."""
    u = ctx.solve(P5Data, maximise=False).value
    return certify_wrenches(ctx.samples, _nominal_allocation(ctx), u, "u_opt", claimed=u <= 1)
