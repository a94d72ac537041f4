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

from ..fast.series import fast_series
from ..programs.form import Program
from ..programs.load import build_p5_qp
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

    def disagreement(self) -> float:
        """Largest relative difference between any two solvers (and the reference).

        Against a reference that is only an upper bound, the amount by which a solver
        exceeds it (0 when every value stays below).
        """
        if self.reference_is_bound and self.reference is not None:
            V = np.vstack(list(self.values.values()))
            excess = (V - self.reference) / np.maximum(1.0, np.abs(self.reference))
            return float(max(excess.max(), 0.0))
        cols = list(self.values.values()) + ([self.reference] if self.reference is not None
                                             else [])
        if len(cols) < 2:
            return 0.0
        V = np.vstack(cols)
        scale = np.maximum(1.0, np.abs(V).max(axis=0))
        return float(((V.max(axis=0) - V.min(axis=0)) / scale).max())

    def summary(self, n: int) -> dict[str, Any]:
        """Min, mean, disagreement and per-solver figures over ``n`` samples (JSON-ready)."""
        first = next(iter(self.values.values()))
        out: dict[str, Any] = {"kind": self.kind, "min": float(first.min()),
                               "mean": float(first.mean()),
                               "max_disagreement": self.disagreement()}
        if self.reference_is_bound and self.reference is not None:
            out["below_upper_bound_by"] = float((self.reference - first).max())
        return {**out,
                "solvers": {k: {"min": float(v.min()), "mean": float(v.mean()),
                                "ms_per_sample": 1e3 * self.seconds[k] / n}
                            for k, v in self.values.items()}}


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


def compare(samples: Samples, methods: tuple[str, ...] | None = None,
            solvers: list[str] | None = None, nlp: bool = True,
            engine: bool = True) -> dict[str, MethodComparison]:
    """Run every method on every installed solver of its class at every sample.

    With ``engine``, the fast engine is one more column (``fast``) beside the backends.
    """
    out: dict[str, MethodComparison] = {}
    S = len(samples)
    table = programs()
    for method in methods or tuple(table):
        build, combine = table[method]
        kind = build(samples[0])[0].kind
        names = [s for s in (solvers or installed_solvers(kind)) if s in installed_solvers(kind)]
        mc = MethodComparison(method, kind)
        progs = [build(samples[s]) for s in range(S)]
        for name in names:
            vals = np.empty(S)
            t0 = perf_counter()
            for s in range(S):
                objs = [solve(p, name).value for p in progs[s]]
                vals[s] = sum(objs) if combine == "sum" else max(objs)
            mc.values[name], mc.seconds[name] = vals, perf_counter() - t0
        out[method] = mc
    if engine:
        _add_fast_engine(samples, out)
    for m, mc in out.items():  # a closed form is the reference of its LPs
        if m in METHODS and METHODS[m].kind == "closed_form":
            mc.reference = METHODS[m].series(samples).value
    if nlp and (methods is None or "K_alpha_beta" in methods):
        from ..methods.nlp import solve_p3

        mc = MethodComparison("K_alpha_beta_ipopt", "NLP")
        t0 = perf_counter()
        mc.values["ipopt"] = np.array([solve_p3(samples[s], True).value for s in range(S)])
        mc.seconds["ipopt"] = perf_counter() - t0
        if "K_alpha_beta" in out:  # IPOPT's local optima against the exact LP
            mc.reference = next(iter(out["K_alpha_beta"].values.values()))
            mc.reference_is_bound = samples.d == 6  # in space the LP is an upper bound
        out["K_alpha_beta_ipopt"] = mc
    if nlp and (methods is None or "K_beta_consistent" in methods):
        from .nlp import solve_p3_consistent

        mc = MethodComparison("K_beta_consistent", "global")
        t0 = perf_counter()
        mc.values["global"] = series(samples, ("K_beta_consistent",))["K_beta_consistent"].value
        mc.seconds["global"] = perf_counter() - t0
        t0 = perf_counter()  # IPOPT multi-start: local optima, never above the global value
        mc.values["ipopt"] = np.array([solve_p3_consistent(samples[s]).value for s in range(S)])
        mc.seconds["ipopt"] = perf_counter() - t0
        out["K_beta_consistent"] = mc
    return out
