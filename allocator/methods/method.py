"""What a method is: one record per way of answering "can the team carry the task?".

A `Method` says which column it fills, which program of FORMULATIONS.md it solves,
what its number claims, how it is evaluated at one instant, how it is continued along
a trajectory (by the reference path and by the fast engine), what it needs from other
methods, which columns it writes, and how its allocation is certified.
`registry.METHODS` lists them; `study`, `compare`, `solve`, the sweeps, the fast engine
and the CLI enumerate that list, so adding a method is one new entry there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..errors import AllocatorError, SolverFailed
from ..fast.series import FastContext, Readout
from ..programs.certify import Certification, certify_wrenches
from ..programs.closed_form import self_supporting
from ..programs.form import Program
from ..programs.joint import as_samples
from ..programs.lp import BlockLP
from ..programs.stacked import Team, closed_forms, stack_one, team_of
from ..sample import Sample, Samples
from ..solvers.dispatch import DEFAULT_SOLVER, solve


@dataclass(frozen=True, kw_only=True)
class MethodValue:
    """One method at one instant: its number and the allocation it implies at scale 1.

    Attributes:
        value: K0, K1, Σk, λ* or u*; NaN where the program has no feasible point,
            +inf where it is unbounded.
        wrenches: (N, d) h_i [N, N·m] applied by arm i to the object (NaN if none).
        claimed: what the method claims (value ≥ 1; u* ≤ 1 for ``u_opt``).
        extras: the method's coefficients (α, β, k) or solver data.
        outcome: ``optimal``, ``infeasible`` or ``unbounded`` (`Solution.outcome`).
    """

    value: float
    wrenches: np.ndarray
    claimed: bool
    extras: dict[str, Any] = field(default_factory=dict)
    outcome: str = "optimal"


@dataclass(frozen=True, kw_only=True)
class LPMethod:
    """A method that is one LP of blocks: the program, and how its solutions read.

    Both engines derive the method from it: the reference engine fills one sample and
    solves it cold by any backend (`Method.at_instant`), the fast engine fills chunks of
    samples and re-solves them warm (`Method.fast`); `compare` hands the program to every
    installed backend.

    Attributes:
        build: ``(team, size) -> BlockLP``, the program (a `BlockLP` subclass, or a partial).
        read: ``(lp, x (S, n), value (S,)) -> (S, N, d)``, the allocation h_i [N, N·m] at the
            nominal load that solutions x with values ``value`` imply (NaN where x is).
    """

    build: Callable[[Team, int], BlockLP]
    read: Callable[[BlockLP, np.ndarray, np.ndarray], np.ndarray]

    def data(self, sample: Sample) -> BlockLP:
        """The program filled with one sample (and the closed forms, for blocks that need them)."""
        team = team_of(sample)
        lp, st = self.build(team, 1), stack_one(sample)
        with np.errstate(invalid="ignore", divide="ignore"):  # K0 = inf: β = NaN
            lp.fill(st, closed_forms(st, team, with_k1=False))
        return lp


Evaluate = Callable[[Sample, str], MethodValue]  # (sample, solver) → value
OverSamples = Callable[[Samples], tuple[np.ndarray, ...]]  # → values (S,), h (S, N, d)[, status]
Programs = Callable[[Sample], list[Program]]  # the programs whose best (or sum) is the value


@dataclass(frozen=True, kw_only=True)
class Method:
    """One method of FORMULATIONS.md as data.

    Attributes:
        name: the study column (``K0``, ``lambda_opt``, …).
        program: the program it solves (``P0`` … ``P5``, ``P3′``).
        doc: one line in the notation of FORMULATIONS.md, for reports.
        solved_by: how it is solved, for the README and reports.
        claim: ``at_least_one`` (value ≥ 1 claims the task feasible) or
            ``at_most_one`` (u* ≤ 1 does).
        per_arm: built from per-arm capabilities (P0–P3′): infeasible (NaN) at a
            sample where some arm cannot move itself (|τ'_i| > τ_max,i).
        at_instant: ``(sample, solver) -> MethodValue``.
        over_samples: ``samples -> (values, wrenches)``: the whole trajectory at once
            (the closed forms, vectorised; P3′'s warm-started global search), or
            ``(values, wrenches, status)`` where the method reports its own outcome
            per sample (`Certification.status`); ``certified`` then also needs ``ok``.
        programs: the programs `compare` hands to every installed backend, and
            ``combine`` (``max`` or ``sum``) of their values.
        headline: shown in the study's summary and printed table.
        kind: how its number is found: ``closed_form`` (P0, P1), ``lp`` (an LP backend
            chosen with ``solver=``) or ``global`` (P3′'s global search, its own LPs).
        needs: the methods whose results it uses (K1 and P2 use P0's β = k / Σk); a study
            that asks for a method computes these too.
        study_columns: ``samples -> columns`` it writes beside its value (per-arm k, K1
            under every rule), or None.
        also_metrics: headline columns among those (``K1_<rule>``), which a study or a
            sweep may ask for by name.
        fast: its evaluation on the fast engine (`allocator.fast.series.Readout`: the LPs
            it solves over the trajectory and how their solutions read as its value and
            allocation); None: the fast engine uses `series` (P3′, whose global search
            is its own warm-started loop).
        statuses: the outcome words it reports beyond ``ok``, ``infeasible`` and
            ``unbounded`` (P3′: ``gap_not_reached``), counted in the study's summary.
        lp: the method as one LP of blocks (`LPMethod`): where given, ``at_instant``,
            ``fast`` and ``programs`` default to its program on each engine, so a new LP
            method is its program and this entry.
    """

    name: str
    program: str
    doc: str
    solved_by: str
    at_instant: Evaluate = None  # type: ignore[assignment]  # from ``lp`` when not given
    claim: Literal["at_least_one", "at_most_one"] = "at_least_one"
    per_arm: bool = False
    over_samples: OverSamples | None = None
    programs: Programs | None = None
    combine: Literal["max", "sum"] = "max"
    headline: bool = True
    kind: Literal["closed_form", "lp", "global"] = "lp"
    needs: tuple[str, ...] = ()
    study_columns: Callable[[Samples], dict[str, np.ndarray]] | None = None
    also_metrics: tuple[str, ...] = ()
    fast: Readout | None = None
    statuses: tuple[str, ...] = ()
    lp: LPMethod | None = None

    def __post_init__(self) -> None:
        if self.lp is not None:
            derived = {"at_instant": self._lp_at_instant, "fast": self._lp_fast,
                       "programs": lambda s: [self.lp.data(s).program()]}  # type: ignore
            for key, value in derived.items():
                if getattr(self, key) is None:
                    object.__setattr__(self, key, value)
        if self.at_instant is None:
            raise AllocatorError(f"method {self.name}: give at_instant or lp")

    def _lp_at_instant(self, sample: Sample, solver: str) -> MethodValue:
        """`lp`'s program at one instant, cold, by ``solver``."""
        assert self.lp is not None
        lp = self.lp.data(sample)
        sol = solve(lp.program(), solver)
        value = float(sol.value)
        h = self.lp.read(lp, np.asarray(sol.x, float)[None], np.array([value]))[0]
        return MethodValue(value=value, wrenches=h, claimed=bool(self.claims(value)),
                           extras={"solution": sol})

    def _lp_fast(self, ctx: FastContext) -> Certification:
        """`lp`'s program over the trajectory, warm, and its allocation certified."""
        assert self.lp is not None
        run = ctx.solve(self.lp.build)
        h = self.lp.read(ctx.lp(self.lp.build), run.x, run.value)
        return certify_wrenches(ctx.samples, h, run.value, self.name,
                                claimed=self.claims(run.value))

    @property
    def uses_solver(self) -> bool:
        """Solved by an LP backend chosen with ``solver=`` (not a closed form, not P3′)."""
        return self.kind == "lp"

    @property
    def kind_text(self) -> str:
        """``kind`` in words, for messages."""
        return {"closed_form": "a closed form", "lp": "an LP",
                "global": "a global search over its own LPs"}[self.kind]

    def claims(self, value: np.ndarray | float) -> np.ndarray:
        """Whether ``value`` claims the task feasible (NaN never does)."""
        v = np.asarray(value, float)
        return v <= 1.0 if self.claim == "at_most_one" else v >= 1.0

    def evaluate(self, sample: Sample, solver: str = DEFAULT_SOLVER) -> MethodValue:
        """The method at one instant; infeasible or unbounded programs give NaN or inf.

        A backend that gives up (``SolverFailed`` with outcome ``failed``) still raises:
        a number is reported only when a solver proved it.
        """
        if self.per_arm and not self_supporting(as_samples(sample)).all():
            return self.no_solution(sample, "infeasible")
        try:
            return self.at_instant(sample, solver)
        except SolverFailed as e:
            if e.outcome not in ("infeasible", "unbounded"):
                raise
            return self.no_solution(sample, e.outcome)

    def no_solution(self, sample: Sample, outcome: str) -> MethodValue:
        """The value of a program without an optimum: NaN (infeasible) or +inf (unbounded)."""
        value = np.nan if outcome == "infeasible" else np.inf
        if self.claim == "at_most_one" and outcome == "unbounded":
            value = -np.inf
        return MethodValue(value=value, wrenches=np.full((sample.n_arms, sample.d), np.nan),
                           claimed=False, outcome=outcome)

    def series(self, samples: Samples, solver: str = DEFAULT_SOLVER,
               tick: Callable[[int], object] | None = None) -> Certification:
        """The method at every sample, certified.

        By `over_samples` where the method has it, else sample by sample. Per-arm
        methods are infeasible (NaN) where an arm cannot move itself, on either path.
        """
        S, N, d = len(samples), samples.n_arms, samples.d
        status = None
        if self.over_samples is not None:
            values, wrenches, *own = self.over_samples(samples)
            status = np.asarray(own[0], dtype=object) if own else None
            if self.per_arm:
                unsupported = np.asarray(~self_supporting(samples).all(axis=1))
                values = np.where(unsupported, np.nan, values)
                wrenches = np.where(unsupported[:, None, None], np.nan, wrenches)
                if status is not None:
                    status = np.where(unsupported, "infeasible", status)
            if tick is not None:
                tick(S)
        else:
            values, wrenches = np.empty(S), np.empty((S, N, d))
            for s in range(S):
                r = self.evaluate(samples[s], solver)
                values[s], wrenches[s] = r.value, r.wrenches
                if tick is not None:
                    tick(1)
        claimed = self.claims(values)  # NaN claims nothing; ±inf claims by the method's rule
        cert = certify_wrenches(samples, wrenches, values, self.name, claimed=claimed)
        if status is None:
            return cert
        # the method's own words (P3′'s gap_not_reached) withhold the certificate;
        # ok, infeasible and unbounded leave it to the allocation's check
        withheld = np.isin(status.astype(str), list(self.statuses))
        return dataclasses.replace(cert, certified=cert.certified & ~withheld,
                                   status=status)
