"""Every method on every installed solver along a trajectory.

Reports values, the largest disagreement between solvers, and the time per sample.

Each LP (P0 per arm, P1, P2 both ways, P3's exact LPs, P4, P5) and the P5 QP is built
once per sample and handed to every installed backend of its class; P3 is also
solved as the bilinear NLP by IPOPT, which must not exceed the exact LP.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any

import numpy as np

from ..errors import SolverFailed
from ..fast.series import fast_series
from ..programs.closed_form import self_supporting
from ..programs.form import Program
from ..programs.load import build_p5_qp
from ..progress import progress_bar
from ..sample import Sample, Samples
from ..solvers.dispatch import installed_solvers, solve
from .registry import METHODS, series

Builder = Callable[[Sample], list[Program]]  # the programs whose best (or sum) is the value


def programs() -> dict[str, tuple[Builder, str]]:
    """Each compared name → (builder, combine): every method with `Method.programs`, then P5's QP.

    Read from `METHODS` at each call, so a method registered later is compared too.
    """
    out = {m.name: (m.programs, m.combine) for m in METHODS.values() if m.programs is not None}
    return out | {"P5_qp": (lambda s: [build_p5_qp(s)], "max")}  # torque-minimal, not a method


@dataclass
class MethodComparison:
    """One method over the samples: value per solver, spread between solvers, timing."""

    method: str
    kind: str
    values: dict[str, np.ndarray] = field(default_factory=dict)  # solver → (S,)
    seconds: dict[str, float] = field(default_factory=dict)  # solver → total [s]
    reference: np.ndarray | None = None  # the closed form (K0, K1), or the exact LP of P3
    reference_is_bound: bool = False  # the reference is only an upper bound (P3 in space)

    def _columns(self) -> np.ndarray:
        cols = list(self.values.values()) + ([self.reference] if self.reference is not None
                                             else [])
        return np.vstack(cols)

    def outcome_mismatches(self) -> int:
        """Samples where the solvers (and the reference) disagree on infeasible or unbounded."""
        V = self._columns()
        kind = np.select([np.isnan(V), np.isposinf(V), np.isneginf(V)], [0, 1, 2], 3)
        return int(np.any(kind != kind[:1], axis=0).sum())

    def disagreement(self) -> float:
        """Largest relative difference between any two solvers (and the reference).

        Against a reference that is only an upper bound, the amount by which a solver
        exceeds it (0 when every value stays below). Over the samples where every column
        is finite; disagreement on infeasible or unbounded is `outcome_mismatches`.
        """
        V = self._columns()
        if len(V) < 2:
            return 0.0
        V = V[:, np.isfinite(V).all(axis=0)]
        if V.shape[1] == 0:
            return 0.0
        if self.reference_is_bound and self.reference is not None:
            ref = V[-1]
            excess = (V[:-1] - ref) / np.maximum(1.0, np.abs(ref))
            return float(max(excess.max(), 0.0))
        scale = np.maximum(1.0, np.abs(V).max(axis=0))
        return float(((V.max(axis=0) - V.min(axis=0)) / scale).max())

    def summary(self, n: int) -> dict[str, Any]:
        """Min, mean, disagreement and per-solver figures over ``n`` samples (JSON-ready).

        Min and mean are over the finite values (None where there are none), with the
        samples that are infeasible (NaN) and unbounded (±inf) counted, as in a study.
        """
        first = next(iter(self.values.values()))
        out: dict[str, Any] = {"kind": self.kind, **_stats(first),
                               "max_disagreement": self.disagreement(),
                               "outcome_mismatches": self.outcome_mismatches()}
        if self.reference_is_bound and self.reference is not None:
            gap = self.reference - first
            gap = gap[np.isfinite(gap)]
            out["below_upper_bound_by"] = float(gap.max()) if gap.size else None
        return {**out,
                "solvers": {k: {**_stats(v), "ms_per_sample": 1e3 * self.seconds[k] / n}
                            for k, v in self.values.items()}}


def _stats(v: np.ndarray) -> dict[str, Any]:
    """Min and mean over the finite values (None: none), and the NaN and ±inf counted."""
    finite = v[np.isfinite(v)]
    return {"min": float(finite.min()) if finite.size else None,
            "mean": float(finite.mean()) if finite.size else None,
            "infeasible": int(np.isnan(v).sum()), "unbounded": int(np.isinf(v).sum())}


def _value(program: Program, solver: str) -> float:
    """The program's optimum by ``solver``: NaN where infeasible, ±inf where unbounded.

    Raises:
        SolverFailed: the backend gave up (no number is reported that no solver proved).
    """
    try:
        return solve(program, solver).value
    except SolverFailed as e:
        if e.outcome == "infeasible":
            return float("nan")
        if e.outcome == "unbounded":
            return float("inf") if program.sense == "max" else float("-inf")
        raise


def _combine(values: list[float], combine: str) -> float:
    """Σ (any NaN: NaN) or the best of the values that exist (all NaN: NaN)."""
    v = np.asarray(values, float)
    if combine == "sum":
        return float(v.sum())
    solved = v[~np.isnan(v)]
    return float(solved.max()) if solved.size else float("nan")


def _add_fast_engine(samples: Samples, out: dict[str, MethodComparison]) -> None:
    """The fast engine (`fast.series`) as one more column beside the backends.

    Every compared method that has a fast readout (`Method.fast`); its time is that of
    its readout and of the closed forms (`FastSeries.method_times`).
    """
    fs = fast_series(samples, [METHODS[m] for m in out
                               if m in METHODS and METHODS[m].fast is not None])
    for m, mc in out.items():
        if m in fs.certifications:
            mc.values["fast"] = fs.certifications[m].value
            mc.seconds["fast"] = fs.method_times[m]


def _nlp_values(samples: Samples, value: Callable[[Sample], float],
                proven: np.ndarray | None) -> np.ndarray:
    """IPOPT's value at every sample where the program has an optimum.

    Where an exact method (``proven``) shows that it has none (infeasible: NaN,
    unbounded: ±inf) there is no local optimum to find: IPOPT is not run and the
    column holds the proven outcome. A failure anywhere else raises.
    """
    out = np.empty(len(samples))
    with progress_bar(len(samples), "IPOPT", enabled=False) as tick:
        for s in range(len(samples)):
            out[s] = value(samples[s]) if proven is None or np.isfinite(proven[s]) else \
                proven[s]
            tick(1)
    return out


def _compare_one(samples: Samples, method: str, entry: Any, solvers: list[str] | None,
                 supported: np.ndarray) -> MethodComparison:
    """One method on every installed solver of its class, at every sample."""
    build, combine = entry
    S = len(samples)
    kind = build(samples[0])[0].kind
    names = [s for s in (solvers or installed_solvers(kind)) if s in installed_solvers(kind)]
    mc = MethodComparison(method, kind)
    # a per-arm method is infeasible where an arm cannot move itself, whatever its
    # program says (`Method.evaluate`): the backends answer the same question there
    skip: np.ndarray = ~supported if method in METHODS and METHODS[method].per_arm \
        else np.zeros(S, bool)
    progs = []
    with progress_bar(S, f"{method}: programs", enabled=False) as tick:
        for s in range(S):
            progs.append(None if skip[s] else build(samples[s]))
            tick(1)
    for name in names:
        vals = np.full(S, np.nan)
        t0 = perf_counter()
        with progress_bar(S, f"{method} on {name}", enabled=False) as tick:
            for s, ps in enumerate(progs):
                if ps is not None:
                    vals[s] = _combine([_value(p, name) for p in ps], combine)
                tick(1)
        mc.values[name], mc.seconds[name] = vals, perf_counter() - t0
    return mc


def compare(samples: Samples, methods: tuple[str, ...] | None = None,
            solvers: list[str] | None = None, nlp: bool = True,
            fast: bool = True) -> dict[str, MethodComparison]:
    """Run every method on every installed solver of its class at every sample.

    With ``fast``, the fast engine is one more column (``fast``) beside the backends.
    """
    out: dict[str, MethodComparison] = {}
    table = programs()
    # (S,) where every arm moves itself
    supported = np.asarray(self_supporting(samples).all(axis=1), bool)
    chosen = methods or tuple(table)
    with progress_bar(len(chosen), "methods", enabled=False,
                      phases=True) as done:  # the CLI reports it
        for method in chosen:
            out[method] = _compare_one(samples, method, table[method], solvers, supported)
            done(1)
    if fast:
        _add_fast_engine(samples, out)
    for m, mc in out.items():  # a closed form is the reference of its LPs
        if m in METHODS and METHODS[m].kind == "closed_form":
            mc.reference = METHODS[m].series(samples).value
    if nlp and (methods is None or "K_alpha_beta" in methods):
        from ..methods.nlp import solve_p3

        mc = MethodComparison("K_alpha_beta_ipopt", "NLP")
        if "K_alpha_beta" in out:  # IPOPT's local optima against the exact LP
            mc.reference = next(iter(out["K_alpha_beta"].values.values()))
            mc.reference_is_bound = samples.d == 6  # in space the LP is an upper bound
        t0 = perf_counter()
        mc.values["ipopt"] = _nlp_values(samples, lambda s: solve_p3(s, True).value,
                                         mc.reference)
        mc.seconds["ipopt"] = perf_counter() - t0
        out["K_alpha_beta_ipopt"] = mc
    if nlp and (methods is None or "K_beta_consistent" in methods):
        from .nlp import solve_p3_consistent

        mc = MethodComparison("K_beta_consistent", "global")
        t0 = perf_counter()
        mc.values["global"] = series(samples, ("K_beta_consistent",))["K_beta_consistent"].value
        mc.seconds["global"] = perf_counter() - t0
        t0 = perf_counter()  # IPOPT multi-start: local optima, never above the global value
        mc.values["ipopt"] = _nlp_values(samples, lambda s: solve_p3_consistent(s).value,
                                         mc.values["global"])
        mc.seconds["ipopt"] = perf_counter() - t0
        out["K_beta_consistent"] = mc
    return out
