"""Methods over a whole trajectory, on the fast engine.

The same numbers as the reference path (`allocator.methods.registry.series` with
``engine="reference"``: one `Program` built and solved per method per sample), from
LP data built once per team shape and refilled in place (`allocator.fast.lp.BlockLP`),
re-solved sample after sample by warm-started engines (`allocator.fast.lp.make_engine`).

This module knows no method by name. `fast_series` is handed the methods
(`allocator.methods.registry.METHODS` entries); each brings its `Readout`, which asks a
`FastContext` for the LPs it needs and reads its value and allocation from their
solutions. The readouts of the registered methods are here:

========================  ==========================================================
`read_k0`, `read_k1`      P0, P1 by their closed forms over all samples at once
`read_p2`                 P2, β from the ``prop`` rule: LP in (k, s), `P2Data`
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

from ..programs.certify import (
    Certification,
    allocation_from_moments,
    certify_coefficients,
    certify_wrenches,
)
from ..programs.closed_form import DEFAULT_RULE, rule_coefficients
from ..programs.joint import P2Data, P3Data
from ..programs.load import P4Data, P5Data
from ..programs.lp import BlockLP
from ..programs.stacked import CHUNK, ClosedForms, Team, closed_forms, stack, team_of
from ..sample import Samples
from ..solvers.warm import WarmEngine, make_engine
from .loop import LPSeries, lambda_allocation, lp_series, needs_p5, stacked_fill

__all__ = [
    "FastContext", "FastMethod", "FastSeries", "Readout", "Workspace", "fast_series",
    "read_k0", "read_k1", "read_p2", "read_p3", "read_p4", "read_p5",
]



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


class Workspace:
    """LP data and warm engines kept from one `FastContext` to the next (a monitor's ticks).

    A context built with a workspace reuses the data and engine of every LP it has held
    (same name, same team shape and size), so each tick starts warm from the last.
    """

    def __init__(self) -> None:
        self.held: dict[tuple, tuple[BlockLP, WarmEngine]] = {}

    def reset(self) -> None:
        """Forget the warm starts."""
        for _, engine in self.held.values():
            engine.reset()


class FastContext:
    """One trajectory on the fast engine: stacked once, its closed forms, its solved LPs.

    A `Readout` asks for the LPs it needs by their definition (`solve`); each is built once
    per team shape, filled chunk by chunk and solved warm from sample to sample by the one
    loop (`allocator.fast.loop.lp_series`), and shared by every method that asks for the same
    program (λ*'s nominal allocation is u*'s P5).

    Attributes:
        samples, team, stacked: the trajectory, its team, its joints stacked.
        cf: the closed forms P0 and P1 (rule ``rule``) and what P2 reuses.
        supported: (S,) every arm can move itself (`closed_form.self_supporting`).
        programs: LP name → its run (`LPSeries`).
        data: LP name → its `BlockLP` (its layout, to read solutions with ``part``).
    """

    def __init__(self, samples: Samples, backend: str = "auto", chunk: int = CHUNK,
                 rule: str = DEFAULT_RULE, workspace: Workspace | None = None,
                 **settings: Any) -> None:
        self.samples, self.team = samples, team_of(samples)
        self.backend, self.settings, self.workspace = backend, settings, workspace
        t0 = perf_counter()
        self.stacked = stack(samples)
        with np.errstate(invalid="ignore", divide="ignore"):  # K0 = inf: β = inf/inf = NaN
            self.cf = closed_forms(self.stacked, self.team, rule)
        self.closed_form_seconds = perf_counter() - t0
        self.size = max(1, min(chunk, len(samples)))
        self.supported = np.asarray(self.cf.supported.all(axis=1))
        self.programs: dict[str, LPSeries] = {}
        self.data: dict[str, BlockLP] = {}
        self._names: dict[str, str] = {}  # repr(build) → LP name, not to build it again

    def solve(self, build: Callable[[Team, int], BlockLP]) -> LPSeries:
        """The LP ``build(team, size)`` solved at every sample (once per LP name).

        The name is the built data's ``name``; a second call with the same name (or the
        same ``build``) returns the first solution.
        """
        known = self._names.get(repr(build))
        if known is not None:
            return self.programs[known]
        data, engine = self._held(build)
        self._names[repr(build)] = data.name
        if data.name not in self.programs:
            fill = stacked_fill(data, self.stacked, self.cf)
            self.programs[data.name] = lp_series(data, fill, len(self.samples), self.backend,
                                                 engine=engine, **self.settings)
            self.data[data.name] = data
        return self.programs[data.name]

    def lp(self, build: Callable[[Team, int], BlockLP]) -> BlockLP:
        """The data of the LP ``build`` (after `solve`): its layout, to read its solutions."""
        return self.data[self._names[repr(build)]]

    def _held(self, build: Callable[[Team, int], BlockLP]) -> tuple[BlockLP, WarmEngine | None]:
        if self.workspace is None:
            return build(self.team, self.size), None
        key = (repr(build), self.team.n_joints, self.team.d, self.size)
        if key not in self.workspace.held:
            data = build(self.team, self.size)
            self.workspace.held[key] = (data, make_engine(data, self.backend, **self.settings))
        return self.workspace.held[key]


def fast_series(samples: Samples, methods: Sequence[FastMethod], backend: str = "auto",
                chunk: int = CHUNK, context: FastContext | None = None,
                **settings: Any) -> FastSeries:
    """Each method at every sample, certified, on warm-started engines (see the module doc).

    Args:
        samples: the trajectory (`arms.states.build_samples`, or any arrays).
        methods: the methods (`allocator.methods.registry.METHODS` entries): each by its
            `FastMethod.fast` readout, or by its own ``series`` where it has none.
        backend: the LP engine, ``"auto"``, ``"daqp"`` or ``"highs"`` (fast.lp.make_engine).
        chunk: samples whose LP data are filled at once.
        context: a context of these samples to reuse (its LPs already solved are shared).
        **settings: the engine's settings.
    """
    ctx = FastContext(samples, backend, chunk, **settings) if context is None else context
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
    return FastSeries(out, times, {n: p.iterations for n, p in programs.items()},
                      {n: p.backend for n, p in programs.items()},
                      {n: p.failed.astype(np.intp) for n, p in programs.items()},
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
    """P2 (β of the ``prop`` rule, α ≥ 0 or free) by `P2Data`; α = s / ‖t_Δ‖."""
    def readout(ctx: FastContext) -> Certification:
        prog = ctx.solve(partial(P2Data, alpha_nonneg=alpha_nonneg))
        beta = ctx.cf.beta
        alpha = P2Data.alpha_of(prog.x, ctx.cf)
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
    return ctx.solve(P5Data).x[:, :N * d].reshape(S, N, d)


def read_p4(ctx: FastContext, method: str = "lambda_opt") -> Certification:
    """λ* (P4, `P4Data`) and its allocation at the nominal load (`loop.lambda_allocation`).

    h*/λ* where every arm can move itself; P5's allocation where an arm cannot (h*/λ*
    need not be within the limits there) or where P4 is unbounded.
    """
    N, d = ctx.samples.n_arms, ctx.samples.d
    prog = ctx.solve(P4Data)
    lam = prog.value
    x5 = ctx.solve(P5Data).x if needs_p5(prog.code, ctx.supported).any() \
        else None
    h = lambda_allocation(prog.x, lam, prog.code, x5, ctx.supported, N, d)
    return certify_wrenches(ctx.samples, h, lam, method, claimed=lam >= 1)


def read_p5(ctx: FastContext) -> Certification:
    """u* (P5, `P5Data`) and its allocation."""
    u = ctx.solve(P5Data).value
    return certify_wrenches(ctx.samples, _nominal_allocation(ctx), u, "u_opt", claimed=u <= 1)
