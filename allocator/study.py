"""The study: every metric at every sample of a scenario's trajectory.

A study is a table: one row per sample, one column per metric. Its columns come
from the methods of `methods.registry.METHODS` (each method's value, the columns it
adds, its certificate), then P7's failure columns. ``run_study(..., metrics=[...])``
computes only the methods asked for and what they need (`study_plan`).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .arms.collision import Clearance, team_clearance, unchecked_team
from .arms.speed import JointSpeed, joint_speed
from .arms.states import build_samples
from .arms.stream import CHUNK, iter_samples
from .errors import AllocatorError, SelfSupportWarning, UnknownMetric
from .methods.failure import failure_study, failure_summary
from .methods.registry import ENGINES, METHODS, series
from .programs.closed_form import SelfSupport
from .sample import Samples, first_minimum
from .scene.scenario import Scenario, sample_count

Columns = dict[str, np.ndarray]

FAILURE = "failure"  # the name that asks for P7's columns (`methods.failure`)


@dataclass(frozen=True, kw_only=True)
class StudyPlan:
    """What a study computes: methods (their dependencies included) and P7 or not.

    Attributes:
        methods: names in `METHODS`, in its order.
        failure: whether P7's columns (``lambda_release_<arm>``, ``lambda_limp_<arm>``
            and their certificates) are computed.
    """

    methods: tuple[str, ...]
    failure: bool


def known_metrics() -> tuple[str, ...]:
    """Every headline metric a study can report: the methods, then their extra columns.

    Read from `METHODS` at each call, so a method registered later is known too.
    """
    extra = [c for m in METHODS.values() for c in m.also_metrics if c not in METHODS]
    return tuple(m for m, v in METHODS.items() if v.headline) + tuple(extra)


def study_plan(metrics: Iterable[str] | str | None = None, key: str = "metrics") -> StudyPlan:
    """The plan of a study asked for ``metrics`` (None: everything).

    ``metrics`` are names of `known_metrics` (a comma-separated string is split) and
    `FAILURE` for P7's columns. Each method's `Method.needs` are added.

    Raises:
        UnknownMetric: a name that is neither (with the closest known name), or none given.
    """
    if metrics is None:
        return StudyPlan(methods=tuple(METHODS), failure=True)
    names = [n.strip() for n in metrics.split(",")] if isinstance(metrics, str) else \
        [str(n) for n in metrics]
    known = known_metrics() + (FAILURE,)
    if not names or not all(names):
        raise UnknownMetric(key, "", known)
    owner = {c: m for m, v in METHODS.items() for c in (m, *v.also_metrics)}
    chosen: set[str] = set()
    for n in names:
        if n == FAILURE:
            continue
        if n not in owner:
            raise UnknownMetric(key, n, known)
        todo = [owner[n]]
        while todo:  # the method and what it needs, transitively
            m = todo.pop()
            if m not in chosen:
                chosen.add(m)
                todo.extend(METHODS[m].needs)
    return StudyPlan(methods=tuple(m for m in METHODS if m in chosen), failure=FAILURE in names)


def method_columns(samples: Samples, plan: StudyPlan, engine: str = "fast",
                   progress: bool = False) -> Columns:
    """The study's columns of ``plan``'s methods, and of P7 if it asks for it.

    ``engine`` (`ENGINES`): ``fast`` (LP data built once, re-solved warm from sample to
    sample) or ``reference`` (one program per method per sample); they agree to 1e-7
    (`methods.registry.series`).

    Per method its value and `Method.study_columns`; then per method
    ``certified_<m>`` (1 if its claim is certified), ``util_<m>`` (worst utilisation)
    and ``residual_<m>`` (net object-wrench residual [N, N·m]).
    """
    certs = series(samples, plan.methods, progress=progress, engine=engine)
    out: Columns = {}
    for m in plan.methods:
        out[m] = certs[m].value
        columns = METHODS[m].study_columns
        if columns is not None:
            out.update(columns(samples))
    slips = {m: certs[m].slip for m in plan.methods if certs[m].slip is not None}
    for m in plan.methods:
        c = certs[m]
        if c.status is not None and np.any(c.status != "ok"):  # its own outcome (P3′)
            out[f"status_{m}"] = c.status
        if c.slip is not None:  # how many grasps its allocation would let slip
            out[f"slips_{m}"] = c.slip.sum(axis=1).astype(float)
        out[f"certified_{m}"] = c.certified.astype(float)
        out[f"util_{m}"] = c.worst_utilisation
        out[f"residual_{m}"] = c.residual
    if plan.failure:
        out.update(failure_metrics(samples))
    if slips:
        out["contact_slips"] = slips  # type: ignore[assignment]  # taken out by run_study
    return out


def slip_summary(t: np.ndarray, slips: dict[str, np.ndarray],
                 arm_names: tuple[str, ...]) -> dict[str, Any]:
    """Per method, per arm where its allocation leaves the contact: samples and spans [s].

    ``slips``: method → (S, N) bool (`Certification.slip`). Methods whose allocation keeps
    every contact are left out; the spans are at most six, with how many more.
    """
    out: dict[str, Any] = {}
    for m, slip in slips.items():
        arms = {}
        for i, name in enumerate(arm_names):
            mask = slip[:, i]
            if not mask.any():
                continue
            edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
            spans = [[float(t[a]), float(t[b - 1])] for a, b in zip(edges[::2], edges[1::2])]
            arms[name] = {"samples": int(mask.sum()), "spans_s": spans[:6],
                          "more_spans": max(0, len(spans) - 6)}
        if arms:
            out[m] = arms
    return out


def failure_metrics(samples: Samples) -> Columns:
    """λ* of the survivors when one arm fails, for every arm (P7, `methods.failure`).

    Arm j lets go (``lambda_release_<arm>``) or goes limp (``lambda_limp_<arm>``), with
    ``certified_<mode>_<arm>`` and ``util_<mode>_<arm>``. A mode refused for an arm
    (limp where J_j is not square and invertible) has ``status_<column> = undefined``
    and its reason in the summary. Nothing for a team of one arm.
    """
    if samples.n_arms < 2:
        return {}
    study = failure_study(samples)
    out: Columns = dict(study.columns)
    for column in study.reasons:
        out[f"status_{column}"] = np.full(len(samples), "undefined", dtype=object)
    out["failure"] = study  # type: ignore[assignment]  # taken out by run_study
    return out


@dataclass(frozen=True)
class StudyResult:
    """Columns over time, and which of them are headline metrics for the summary."""

    scenario: str
    t: np.ndarray
    columns: Columns
    metrics: tuple[str, ...]
    samples: Samples | None = field(default=None, repr=False, compare=False)
    failure: dict[str, Any] | None = None  # `methods.failure.failure_summary`, if computed
    clearance: dict[str, Any] | None = None  # `arms.collision.Clearance.summary`, if checked
    joint_speed: dict[str, Any] | None = None  # `arms.speed.JointSpeed.summary`, if over
    contacts: dict[str, Any] | None = None  # `slip_summary`, where grasps can slip

    def summary(self) -> dict[str, dict[str, float | None]]:
        """{metric: {min, mean, max, t_at_min, infeasible, unbounded[, gap_not_reached]}}.

        The statistics are over the samples where the metric is finite; ``infeasible``
        and ``unbounded`` count the samples where it is NaN and ±inf; each of the method's
        own `Method.statuses` (P3′'s ``gap_not_reached``: its global search stopped short of
        its gap) counts the samples with that status. ``t_at_min`` is the time of the
        first finite sample at the minimum, ties within `allocator.sample.TIE_TOL`
        (`allocator.sample.first_minimum`).
        """
        out: dict[str, dict[str, float | None]] = {}
        for name in self.metrics:
            v = self.columns[name]
            ok = np.isfinite(v)
            own = self.columns.get(f"status_{name}")
            fast = np.zeros(v.shape, bool) if own is None else own == "joint_speed"
            counts = {"infeasible": int(np.isnan(v).sum()), "unbounded": int(np.isinf(v).sum())}
            if fast.any():  # of the infeasible ones, those where a joint is too fast
                counts["joint_speed"] = int(fast.sum())
            words = METHODS[name].statuses if name in METHODS else ()
            for word in words:
                counts[word] = 0 if own is None else int(np.sum(own == word))
            if not ok.any():
                out[name] = {"min": None, "mean": None, "max": None, "t_at_min": None, **counts}
                continue
            k = first_minimum(np.where(ok, v, np.nan))  # the first cycle's, to `TIE_TOL`
            assert k is not None
            out[name] = {"min": float(v[ok].min()), "mean": float(v[ok].mean()),
                         "max": float(v[ok].max()), "t_at_min": float(self.t[k]), **counts}
        return out


def is_metric(name: str) -> bool:
    """Whether a column is a headline metric (for the summary).

    Headline metrics are `known_metrics`: the registered methods
    (`methods.registry.METHODS`) and their `Method.also_metrics` (K1 under each named
    α/β rule); per-arm columns (k0_arm1 …) and certificate columns are not.
    """
    return name in known_metrics()


def run_study(scenario: Scenario, rate: float | None = None, *,
              metrics: Iterable[str] | str | None = None,
              samples: Samples | None = None, progress: bool = False,
              engine: str = "fast") -> StudyResult:
    """The metrics asked for (default: every method and P7) at every sample.

    Args:
        scenario: the team, the object and its trajectory.
        rate: sample rate [Hz] (default: the scenario's).
        metrics: names of `known_metrics` and `FAILURE` (see `study_plan`): only those
            methods, the methods they need and their certificates are computed, and P7
            only if `FAILURE` is among them. None: the full study.
        samples: the samples to study instead of building them from the scenario.
        progress: progress bars on a terminal (never in a pipe).
        engine: one of `ENGINES`, how the trajectory is computed: its samples
            (`arms.states.build_samples`) and its methods (`method_columns`).

    Raises:
        UnknownMetric: a metric that is not known, before any work.
    """
    if engine not in ENGINES:
        raise AllocatorError(f"unknown engine '{engine}'; engines are {', '.join(ENGINES)}")
    plan = study_plan(metrics)
    if samples is not None:
        chunks: Iterable[Samples] = [samples]
    elif engine == "fast" and _sample_total(scenario, rate) > STREAM_CHUNK:
        chunks = iter_samples(scenario, rate, chunk=min(STREAM_PIECE, STREAM_CHUNK),
                              progress=progress)
    else:
        chunks = [build_samples(scenario, rate, progress=progress, engine=engine)]
    joined = _Joined()
    support: list[SelfSupport] = []
    failures: list[Any] = []
    clear: list[Clearance] = []
    speeds: list[JointSpeed] = []
    slips: dict[str, list[np.ndarray]] = {}
    arm_names: tuple[str, ...] = ()
    kept: Samples | None = None
    for n, chunk in enumerate(chunks):  # one chunk unless the study streams
        kept = chunk if n == 0 else None  # a streamed study keeps no samples
        support.append(SelfSupport.of(chunk))
        columns = method_columns(chunk, plan, engine, progress)
        if chunk.q:  # the joint states are known: can the team follow the path at all?
            arms = _arms_of(scenario)
            # a joint faster than its limit: infeasible, whatever the split
            speeds.append(joint_speed(arms, chunk.t, chunk.dq))
            columns |= _joint_speed_columns(speeds[-1], columns, plan.methods)
            bare = unchecked_team(scenario)  # no geometry anywhere: no distances to take
            clear.append(team_clearance(scenario, arms, chunk.t, chunk.q)
                         if bare is None else bare)
            columns |= _clearance_columns(clear[-1], columns)
        failures.append(_slim(columns.pop("failure", None)))
        for m, slip in columns.pop("contact_slips", {}).items():  # type: ignore[union-attr]
            slips.setdefault(m, []).append(slip)
        arm_names = chunk.arm_names
        joined.add(columns, 0 if samples is not None else _sample_total(scenario, rate))
        del columns
    reduced = SelfSupport.concatenate(support)
    if reduced.cannot_move_itself():  # the warning names the URDF's joints, as errors do
        from .arms.states import load_arms

        names = [arm.joint_names for arm in load_arms(scenario)]
        for line in reduced.report(names):
            warnings.warn(line, SelfSupportWarning, stacklevel=2)
    columns = joined.columns()
    t = np.concatenate([s.t for s in support])
    metrics_found = tuple(n for n in columns if is_metric(n))
    columns.update({k: v for k, v in status_columns(columns).items() if k not in columns})
    failure = None if failures[0] is None else \
        failure_summary(_joined_failures(failures, columns, t))
    return StudyResult(scenario=scenario.name, t=t, columns=columns, metrics=metrics_found,
                       samples=kept if joined.chunks == 1 else None, failure=failure,
                       clearance=Clearance.join(clear).summary() if clear else None,
                       joint_speed=_joined_speed(speeds),
                       contacts=slip_summary(t, {m: np.concatenate(v) for m, v in
                                                 slips.items()}, arm_names) if slips else None)


def cone_summary(result: StudyResult) -> dict[str, Any] | None:
    """λ* with the pyramid (``lambda_opt``) beside the exact cones' (``lambda_cone``), or None.

    Only where the study has both (grasps that can slip, in space): each one's minimum
    over the finite samples and its time, and the largest gap cone − pyramid (≥ 0 up to
    the solvers' tolerance: the pyramid lies inside the cone).
    """
    cone, pyr = result.columns.get("lambda_cone"), result.columns.get("lambda_opt")
    if cone is None or pyr is None:
        return None
    out: dict[str, Any] = {}
    for name, v in (("pyramid", pyr), ("cone", cone)):
        ok = np.isfinite(v)
        k = int(np.flatnonzero(ok)[np.argmin(v[ok])]) if ok.any() else None
        out[name] = {"min": None if k is None else float(v[k]),
                     "t_at_min": None if k is None else float(result.t[k])}
    both = np.isfinite(cone) & np.isfinite(pyr)
    out["largest_gap"] = float(np.max(cone[both] - pyr[both])) if both.any() else None
    return out


def certificate_counts(result: StudyResult) -> dict[str, dict[str, int]]:
    """Per method: at how many samples it claims feasibility, and how many are certified."""
    out = {}
    for m in result.metrics:
        cert = result.columns.get(f"certified_{m}")
        if cert is None:
            continue
        v = result.columns[m]
        claimed = METHODS[m].claims(v) if m in METHODS else v >= 1.0
        out[m] = {"samples": int(v.size), "claimed": int(claimed.sum()),
                  "certified": int((cert > 0.5).sum())}
    return out


def _arms_of(scenario: Scenario) -> tuple[Any, ...]:
    """The scenario's arm models, from the worker's cache (`arms.cache`)."""
    from .arms.cache import cached_arms

    return cached_arms(scenario)


def _joint_speed_columns(speed: JointSpeed, columns: Columns, methods: Iterable[str]) -> Columns:
    """Every method NaN (status ``joint_speed``) and uncertified where a joint is too fast."""
    out: Columns = {}
    if not speed.over.any():
        return out
    values = dict.fromkeys([*methods, *(c for c in columns if is_metric(c) or c.startswith(
        ("k0_", "k1_", "lambda_release_", "lambda_limp_")))])
    for c, v in columns.items():
        if c.startswith("certified_"):
            out[c] = np.where(speed.over, 0.0, v)
    for m in values:
        v = np.where(speed.over, np.nan, columns[m])
        status = columns.get(f"status_{m}")
        if status is None:  # its outcome words as `status_columns` gives them, else ok
            status = status_columns({m: columns[m]}).get(
                f"status_{m}", np.full(v.shape, "ok", dtype=object))
        status = np.where(speed.over, "joint_speed", status).astype(object)
        out |= {m: v, f"status_{m}": status}
    return out


def _joined_speed(parts: list[JointSpeed]) -> dict[str, Any] | None:
    """The summary of the chunks' joint speeds, if some joint is over its limit somewhere."""
    if not parts or not any(p.over.any() for p in parts):
        return None
    joined: dict[tuple[str, str], list[Any]] = {}
    for p in parts:
        for arm, joint, t0, peak, limit, n in p.worst:
            if (arm, joint) in joined:
                w = joined[(arm, joint)]
                w[3], w[5] = max(w[3], peak), w[5] + n
            else:
                joined[(arm, joint)] = [arm, joint, t0, peak, limit, n]
    whole = JointSpeed(np.concatenate([p.t for p in parts]),
                       np.concatenate([p.over for p in parts]),
                       tuple(tuple(w) for w in joined.values()))
    return whole.summary() | {"lines": whole.lines()}


def _clearance_columns(clear: Clearance, columns: Columns) -> Columns:
    """``clearance`` [m] and ``collision`` (1 where two bodies intersect), certificates withheld.

    Every ``certified_<m>`` is 0 where bodies intersect: an allocation along a path the
    team cannot follow certifies nothing.
    """
    out: Columns = {}
    if clear.pairs:
        out["clearance"] = clear.clearance
        out["collision"] = clear.collided.astype(float)
        status = np.full(clear.t.shape, "ok", dtype=object)
        status[clear.collided] = ["collision: " + p for p in clear.pair[clear.collided]]
        out["status_clearance"] = status
        if clear.collided.any():
            for name, v in columns.items():
                if name.startswith("certified_"):
                    out[name] = np.where(clear.collided, 0.0, v)
    return out


STREAM_CHUNK = CHUNK  # a study of more samples streams (`arms.stream.CHUNK`); one of at most
# this many keeps its samples (`StudyResult.samples`)
STREAM_PIECE = 2_000  # samples a streamed study computes at once: its working memory beside
# its output columns (bench/bench_memory.py --cli)


def _sample_total(scenario: Scenario, rate: float | None) -> int:
    traj = scenario.trajectory
    return sample_count(traj.duration, rate or traj.sample_rate)


class _Joined:
    """The columns of consecutive chunks, written into arrays of the whole length at once.

    A streamed study knows its number of samples before it starts, so each chunk's
    columns are copied into their place and dropped: the study holds its output columns
    once (not the chunks and their concatenation side by side). A study of one chunk
    keeps that chunk's columns as they are.
    """

    def __init__(self) -> None:
        self.full: Columns = {}
        self.at = self.chunks = 0

    def add(self, columns: Columns, total: int) -> None:
        """The next chunk's columns; ``total``: the study's samples (0: one chunk only)."""
        k = len(next(iter(columns.values()))) if columns else 0
        self.chunks += 1
        if self.chunks == 1 and total <= k:  # the whole study in one chunk
            self.full, self.at = columns, k
            return
        if self.chunks == 1:
            self.full = {n: np.empty((total, *v.shape[1:]), v.dtype) for n, v in columns.items()}
        if self.at + k > total:
            raise AllocatorError(f"a streamed study counted {total} samples, its chunks "
                                 f"hold more ({self.at + k} so far)")
        for n, v in columns.items():
            self.full[n][self.at:self.at + k] = v
        self.at += k

    def columns(self) -> Columns:
        """The study's columns, as far as they are filled."""
        return {n: v[:self.at] for n, v in self.full.items()}


def _slim(study: Any) -> Any:
    """A chunk's failure study, kept only as its summary needs it (`failure_summary`).

    Its reasons and statuses; not its columns, which the study's own columns hold (and
    `_joined_failures` takes back), nor the survivors' wrenches and certifications, which
    are per sample and per arm and are not summarised.
    """
    if study is None:
        return None
    names = {n: np.zeros(0) for n in study.columns if n.startswith(("lambda_", "certified_"))}
    return dataclasses.replace(study, columns=names, certifications={}, wrenches={}, status={})


def _joined_failures(parts: list[Any], columns: Columns, t: np.ndarray) -> Any:
    """The failure studies of consecutive chunks as one, its columns the study's."""
    return dataclasses.replace(parts[0], t=t, columns={n: columns[n] for n in parts[0].columns})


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
