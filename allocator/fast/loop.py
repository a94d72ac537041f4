"""The one loop over samples, and the one policy every trajectory path follows.

`lp_series` solves one program (`allocator.fast.lp.LPData`) at every sample on a warm
engine (`allocator.solvers.warm`), its data filled ``chunk`` samples at a time: each
sample ends in an outcome of `allocator.solvers.base.OUTCOMES`, and its value is

- the optimum where the LP is ``optimal``;
- +inf (a maximisation; −inf a minimisation) where it is ``unbounded``;
- NaN where it is ``infeasible`` (or the solvers ``failed``: listed apart).

On top of it, one policy for λ* (`lambda_allocation`) and for the per-arm methods
(`per_arm_infeasible`), used by the study's fast engine (`allocator.fast.series`), the
batch path (`allocator.fast.batch`), the monitor (`allocator.fast.monitor`), the failure
study (`allocator.methods.failure`) and min-time's study (`allocator.design.min_time`):

- λ*'s allocation at the nominal load is h*/λ* of P4, except where some arm cannot move
  itself (|τ'_i| > τ_max,i: h*/λ* need not be within the limits there) or where P4 is
  unbounded (no h*): there it is P5's allocation, which carries h_o^d within u* τ_max;
- the per-arm methods (P0–P3′) have no feasible point where an arm cannot move itself:
  NaN, outcome ``infeasible``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from time import perf_counter
from typing import Any

import numpy as np

from ..programs.stacked import CHUNK, ClosedForms, Stacked, arms_self_supporting, stack, team_of
from ..sample import Samples
from ..solvers.warm import (
    FAILED,
    INFEASIBLE,
    OPTIMAL,
    UNBOUNDED,
    WarmEngine,
    outcome_names,
    solve_rows,
)
from .lp import LPData, P4Data, P5Data, make_engine

__all__ = ["CHUNK", "LPSeries", "LambdaSeries", "lambda_allocation", "lambda_allocation_at",
           "lambda_series", "lp_series", "needs_p5", "nominal_series", "per_arm_infeasible",
           "stacked_fill"]

Fill = Callable[[slice], None]
"""Writes the samples of a slice into rows 0 … len(slice) of the program's data."""


@dataclass(frozen=True)
class LPSeries:
    """One program at every sample.

    Attributes:
        x: (S, n) the solutions (NaN where not optimal).
        value: (S,) in the program's sense (module docstring).
        code: (S,) int8 outcome codes, ``OUTCOMES[code]`` (`outcome`).
        backend: the engine's backend. iterations: summed. fallbacks: samples settled
            by the cold HiGHS. seconds: fill and solve time.
    """

    x: np.ndarray
    value: np.ndarray
    code: np.ndarray
    backend: str = ""
    iterations: int = 0
    fallbacks: int = 0
    seconds: float = 0.0

    @property
    def outcome(self) -> np.ndarray:
        """(S,) the outcome words."""
        return outcome_names(self.code)

    @property
    def failed(self) -> np.ndarray:
        """Indices of the samples no solver settled (NaN there, not a proof of infeasibility)."""
        return np.flatnonzero(self.code == FAILED)


def stacked_fill(data: LPData, st: Stacked, cf: ClosedForms | None = None) -> Fill:
    """The `Fill` of ``data`` from stacked samples (and closed forms, for P2)."""

    def fill(sl: slice) -> None:
        data.fill(st.rows(sl), None if cf is None else rows_of(cf, sl))

    return fill


def rows_of(cf: ClosedForms, sl: slice) -> ClosedForms:
    """The closed forms of the samples ``sl``."""
    return ClosedForms(*(getattr(cf, f)[sl] for f in ClosedForms.__dataclass_fields__))


def lp_series(data: LPData, fill: Fill, count: int, backend: str = "auto",
              skip: np.ndarray | None = None, engine: WarmEngine | None = None,
              **settings: Any) -> LPSeries:
    """The program of ``data`` at ``count`` samples, warm from sample to sample.

    The data are filled ``data.size`` samples at a time and solved by the one loop
    (`allocator.solvers.warm.solve_rows`).

    Args:
        data: the program's data, ``size`` rows (a chunk of samples).
        fill: writes a chunk's samples into the data (`stacked_fill`).
        count: samples S.
        backend: ``"auto"``, ``"daqp"`` or ``"highs"`` (`allocator.solvers.warm.make_engine`).
        skip: (S,) bool, samples not to solve (NaN, outcome ``failed``).
        engine: an engine on ``data`` to reuse (its warm start carries over).
        **settings: the engine's settings.
    """
    eng = make_engine(data, backend, **settings) if engine is None else engine
    x = np.full((count, data.n), np.nan)
    value = np.full(count, np.nan)
    code = np.full(count, FAILED, dtype=np.int8)
    it0, fb0, t0 = eng.iterations, eng.fallbacks, perf_counter()
    for start in range(0, count, data.size):
        sl = slice(start, min(count, start + data.size))
        fill(sl)
        solve_rows(eng, sl.stop - start, start=start,
                   skip=None if skip is None else skip[sl], x=x, value=value, code=code)
    return LPSeries(x, value, code, eng.backend, eng.iterations - it0, eng.fallbacks - fb0,
                    perf_counter() - t0)


def needs_p5(code4: np.ndarray, supported: np.ndarray) -> np.ndarray:
    """(S,) bool: where λ*'s allocation is P5's (an arm cannot move itself, or P4 unbounded)."""
    return (~supported & (code4 == OPTIMAL)) | (code4 == UNBOUNDED)


def lambda_allocation(x4: np.ndarray, value4: np.ndarray, code4: np.ndarray,
                      x5: np.ndarray | None, supported: np.ndarray, n_arms: int,
                      d: int) -> np.ndarray:
    """λ*'s allocation at the nominal load (S, N, d) [N, N·m], by the policy of the module.

    Args:
        x4: (S, N·d + 1) P4's solutions x = [h, λ].
        value4: (S,) λ*.
        code4: (S,) P4's outcome codes.
        x5: P5's solutions (S, ≥ N·d), needed where `needs_p5`; None if nowhere.
        supported: (S,) every arm moves itself (`allocator.programs.self_supporting`).
        n_arms: N.
        d: task dimension.

    Where P4 is optimal with λ* > 0 and every arm moves itself, h*/λ*; with λ* = 0, h*
    (a point of the limits; λ* < 1 claims nothing); where P4 is infeasible or failed, NaN.
    """
    S, Nd = len(value4), n_arms * d
    h = x4[:, :Nd].copy()
    lam = value4
    pos = (code4 == OPTIMAL) & (lam > 0)
    h[pos] /= lam[pos, None]
    p5 = needs_p5(code4, supported)
    if p5.any():
        if x5 is None:
            raise ValueError("P5's solutions are needed where an arm cannot move itself "
                             "or P4 is unbounded")
        h[p5] = x5[p5, :Nd]
    h[(code4 == INFEASIBLE) | (code4 == FAILED)] = np.nan
    return h.reshape(S, n_arms, d)


def lambda_allocation_at(x4: np.ndarray, value4: float, code4: int, x5: np.ndarray | None,
                         supported: bool, Nd: int) -> np.ndarray:
    """`lambda_allocation` at one sample (N·d,), the same policy without the stacking.

    x4: P4's x = [h, λ]; value4: λ*; code4: its outcome code; x5: P5's x (needed where
    `needs_p5`); supported: every arm moves itself; Nd: N·d. A new array.
    """
    if code4 == INFEASIBLE or code4 == FAILED:
        return np.full(Nd, np.nan)
    if (code4 == OPTIMAL and not supported) or code4 == UNBOUNDED:  # needs_p5
        if x5 is None:
            raise ValueError("P5's solutions are needed where an arm cannot move itself "
                             "or P4 is unbounded")
        return x5[:Nd].copy()
    h = x4[:Nd].copy()
    if code4 == OPTIMAL and value4 > 0:
        h /= value4
    return h


def per_arm_infeasible(value: np.ndarray, code: np.ndarray,
                       supported: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A per-arm method's (value, code): NaN, ``infeasible``, where an arm cannot move itself."""
    return (np.where(supported, value, np.nan),
            np.where(supported, code, np.int8(INFEASIBLE)).astype(np.int8))




@dataclass(frozen=True)
class LambdaSeries:
    """λ* (P4) at every sample with its allocation at the nominal load, by the module's policy.

    Attributes:
        value: (S,) λ*: +inf where P4 is unbounded, NaN where infeasible.
        code: (S,) P4's outcome codes (`outcome`).
        allocation: (S, N, d) λ*'s allocation at the nominal load [N, N·m] (`lambda_allocation`).
        at_lambda: (S, N, d) P4's h_i at scale λ* (NaN where P4 is not optimal).
        p4, p5: the runs (P5 only at the samples that need it; None if none does).
    """

    value: np.ndarray
    code: np.ndarray
    allocation: np.ndarray
    at_lambda: np.ndarray
    p4: LPSeries
    p5: LPSeries | None

    @property
    def outcome(self) -> np.ndarray:
        """(S,) the outcome words."""
        return outcome_names(self.code)


def lambda_series(samples: Samples, backend: str = "auto", chunk: int = CHUNK,
                  **settings: Any) -> LambdaSeries:
    """λ* and its allocation at every sample (P4, and P5 where the policy needs it)."""
    team, st = team_of(samples), stack(samples)
    S, N, d = len(samples), team.n_arms, team.d
    size = max(1, min(chunk, S))
    supported = np.asarray(arms_self_supporting(st, team).all(axis=1))
    d4 = P4Data(team, size)
    p4 = lp_series(d4, stacked_fill(d4, st), S, backend, **settings)
    need = needs_p5(p4.code, supported)
    p5 = None
    if need.any():
        d5 = P5Data(team, size)
        p5 = lp_series(d5, stacked_fill(d5, st), S, backend, skip=~need, **settings)
    h = lambda_allocation(p4.x, p4.value, p4.code, None if p5 is None else p5.x, supported, N, d)
    return LambdaSeries(value=p4.value, code=p4.code, allocation=h,
                        at_lambda=p4.x[:, :N * d].reshape(S, N, d), p4=p4, p5=p5)


def nominal_series(samples: Samples, backend: str = "auto", chunk: int = CHUNK,
                   **settings: Any) -> LPSeries:
    """P5 (u*, x = [h, u]) at every sample."""
    team, st = team_of(samples), stack(samples)
    d5 = P5Data(team, max(1, min(chunk, len(samples))))
    return lp_series(d5, stacked_fill(d5, st), len(samples), backend, **settings)
