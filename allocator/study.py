"""The study: every metric at every sample of a scenario's trajectory.

A study is a table: one row per sample, one column per metric. Each metric is
computed by a provider, a function of the `Samples`; the paper's K0 and K1
come first, and later programs add their columns the same way.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from .arms.states import build_samples
from .arms.stream import iter_samples
from .errors import AllocatorError, SelfSupportWarning
from .fast.series import optimised_columns
from .methods.failure import failure_study, failure_summary
from .methods.registry import METHODS, optimised_metrics
from .programs.certify import Certification
from .programs.closed_form import RULES, SelfSupport, capability_k1, capability_p0
from .sample import Samples
from .scene.scenario import Scenario, sample_count

Columns = dict[str, np.ndarray]
Provider = Callable[[Samples, Columns, bool], Columns]  # (samples, columns so far, progress)


def paper_metrics(samples: Samples, columns: Columns, progress: bool = False) -> Columns:
    """K0, K1 (default rule), k0_<arm>, k1_<arm>, and K1_<rule> for every named rule."""
    k0 = capability_p0(samples)
    out: Columns = {"K0": k0.sum(axis=1)}
    k1_by_rule = {r: capability_k1(samples, r, k0) for r in RULES}
    out["K1"] = k1_by_rule["prop"].sum(axis=1)
    for i, name in enumerate(samples.arm_names):
        out[f"k0_{name}"] = k0[:, i]
    for i, name in enumerate(samples.arm_names):
        out[f"k1_{name}"] = k1_by_rule["prop"][:, i]
    for r, k1 in k1_by_rule.items():
        out[f"K1_{r}"] = k1.sum(axis=1)
    return out


ENGINES = ("fast", "reference")
TIE_TOL = 1e-9  # relative: values this close to a metric's minimum are ties for t_at_min


def _consistent(samples: Samples) -> Certification:
    """P3′ over the samples, as its registry entry solves it."""
    return METHODS["K_beta_consistent"].series(samples)


def optimised(samples: Samples, columns: Columns, progress: bool = False,
              engine: str = "fast") -> Columns:
    """Every optimised method and its certificate, on one of the `ENGINES`.

    ``fast``: the LP data built once and re-solved warm-started from sample to sample
    (`fast.series.optimised_columns`); ``reference``: one program built and solved per
    method per sample (`methods.registry.optimised_metrics`). The two agree to 1e-7.
    """
    if engine == "reference":
        return optimised_metrics(samples, columns, progress=progress)
    if engine != "fast":
        raise AllocatorError(f"unknown engine '{engine}'; engines are {', '.join(ENGINES)}")
    return optimised_columns(samples, columns, progress, consistent=_consistent)


def failure_metrics(samples: Samples, columns: Columns, progress: bool = False) -> Columns:
    """λ* of the survivors when one arm fails, for every arm (P7, `methods.failure`).

    Arm j lets go (``lambda_release_<arm>``) or goes limp (``lambda_limp_<arm>``), with
    ``certified_<mode>_<arm>`` and ``util_<mode>_<arm>``. A mode refused for an arm
    (limp where J_j is not square and invertible) has ``status_<column> = undefined``
    and its reason in the summary.
    """
    if samples.n_arms < 2:
        return {}
    study = failure_study(samples)
    out: Columns = dict(study.columns)
    for column in study.reasons:
        out[f"status_{column}"] = np.full(len(samples), "undefined", dtype=object)
    out["failure"] = study  # type: ignore[assignment]  # taken out by run_study
    return out


PROVIDERS: list[Provider] = [paper_metrics, optimised, failure_metrics]
PAPER_ONLY: list[Provider] = [paper_metrics]


@dataclass(frozen=True)
class StudyResult:
    """Columns over time, and which of them are headline metrics for the summary."""

    scenario: str
    t: np.ndarray
    columns: Columns
    metrics: tuple[str, ...]
    samples: Samples | None = field(default=None, repr=False, compare=False)
    failure: dict[str, Any] | None = None  # `methods.failure.failure_summary`, if computed

    def summary(self) -> dict[str, dict[str, float | None]]:
        """{metric: {min, mean, max, t_at_min, infeasible, unbounded[, gap_not_reached]}}.

        The statistics are over the samples where the metric is finite; ``infeasible``
        and ``unbounded`` count the samples where it is NaN and ±inf; ``gap_not_reached``
        (P3′) the samples whose global search stopped short of its gap.
        """
        out: dict[str, dict[str, float | None]] = {}
        for name in self.metrics:
            v = self.columns[name]
            ok = np.isfinite(v)
            counts = {"infeasible": int(np.isnan(v).sum()), "unbounded": int(np.isinf(v).sum())}
            own = self.columns.get(f"status_{name}")
            if own is not None and name == "K_beta_consistent":
                counts["gap_not_reached"] = int(np.sum(own == "gap_not_reached"))
            if not ok.any():
                out[name] = {"min": None, "mean": None, "max": None, "t_at_min": None, **counts}
                continue
            low = v[ok].min()  # the first instant at the minimum, to 1e-9: on a periodic
            # trajectory each cycle repeats it, and rounding must not pick the cycle
            k = int(np.flatnonzero(ok & (v <= low + TIE_TOL * max(1.0, abs(low))))[0])
            out[name] = {"min": float(low), "mean": float(v[ok].mean()),
                         "max": float(v[ok].max()), "t_at_min": float(self.t[k]), **counts}
        return out


def is_metric(name: str) -> bool:
    """Whether a column is a headline metric (for the summary).

    Headline metrics are the registered methods (`methods.registry.METHODS`) and K1
    under each named α/β rule; per-arm columns (k0_arm1 …) and certificate columns
    are not.
    """
    return (name in METHODS and METHODS[name].headline) or name in {f"K1_{r}" for r in RULES}


def run_study(scenario: Scenario, rate: float | None = None,
              providers: list[Provider] | None = None,
              samples: Samples | None = None, progress: bool = False,
              engine: str = "fast") -> StudyResult:
    """Every metric of ``providers`` (default: all registered) at every sample.

    ``engine`` (`ENGINES`) solves the optimised methods; ``progress`` draws progress
    bars on a terminal (never in a pipe).
    """
    if engine not in ENGINES:
        raise AllocatorError(f"unknown engine '{engine}'; engines are {', '.join(ENGINES)}")
    chosen = providers or [paper_metrics, partial(optimised, engine=engine), failure_metrics]
    if samples is not None:
        chunks: Iterable[Samples] = [samples]
    elif engine == "fast" and _sample_total(scenario, rate) > STREAM_CHUNK:
        chunks = iter_samples(scenario, rate, chunk=STREAM_CHUNK, progress=progress)
    else:
        chunks = [build_samples(scenario, rate, progress=progress, engine=engine)]
    parts: list[Columns] = []
    support: list[SelfSupport] = []
    failures: list[Any] = []
    kept: Samples | None = None
    for n, chunk in enumerate(chunks):  # one chunk unless the study streams
        kept = chunk if n == 0 else None  # a streamed study keeps no samples
        support.append(SelfSupport.of(chunk))
        columns: Columns = {}
        for provider in chosen:
            columns.update(provider(chunk, columns, progress))
        failures.append(columns.pop("failure", None))
        parts.append(columns)
    for line in SelfSupport.concatenate(support).report():
        warnings.warn(line, SelfSupportWarning, stacklevel=2)
    columns = _concatenate(parts)
    t = np.concatenate([s.t for s in support])
    metrics = tuple(n for n in columns if is_metric(n))
    columns.update({k: v for k, v in status_columns(columns).items() if k not in columns})
    failure = None if failures[0] is None else failure_summary(_joined_failures(failures))
    return StudyResult(scenario=scenario.name, t=t, columns=columns, metrics=metrics,
                       samples=kept if len(parts) == 1 else None, failure=failure)


STREAM_CHUNK = 10_000  # samples per chunk of a streamed study: memory is bounded by it


def _sample_total(scenario: Scenario, rate: float | None) -> int:
    traj = scenario.trajectory
    return sample_count(traj.duration, rate or traj.sample_rate)


def _concatenate(parts: list[Columns]) -> Columns:
    """The columns of consecutive chunks, joined (one chunk: as it is)."""
    if len(parts) == 1:
        return parts[0]
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


def _joined_failures(parts: list[Any]) -> Any:
    """The failure studies of consecutive chunks, as one (for its summary)."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    return dataclasses.replace(first, t=np.concatenate([p.t for p in parts]),
                               columns=_concatenate([p.columns for p in parts]))


def status_columns(columns: Columns) -> Columns:
    """``status_<column>`` for every numeric column that is not finite somewhere.

    NaN means the program has no feasible point at that sample (no k ≥ 0 within
    the limits); +inf means it is unbounded (the task wrench loads no joint). No
    non-finite number reaches a file without the column that says why.
    """
    out: Columns = {}
    for name, v in columns.items():
        if name.startswith("status_") or v.dtype.kind != "f" or np.all(np.isfinite(v)):
            continue
        status = np.full(v.shape, "ok", dtype=object)
        status[np.isnan(v)] = "infeasible"
        status[np.isinf(v)] = "unbounded"
        out[f"status_{name}"] = status
    return out
