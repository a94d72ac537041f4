"""The design front door: ``design(scenario, goal) -> DesignResult``.

Goals, each a nonlinear program over the joint states at the design samples
(see the module of each):

- ``"grasp"`` (:mod:`allocator.design.grasp.optimise`): grasp points on the box's edges
  maximising min over the trajectory of λ* (or K1);
- ``"period"`` (:mod:`allocator.design.period`): the shortest cycle time with
  λ* ≥ 1 (or K1 ≥ 1) throughout, by bisection, checked by CasADi;
- ``"posture"`` (:mod:`allocator.design.posture.design`): reference postures of
  redundant arms maximising λ*;
- ``"min-time"`` (:mod:`allocator.design.min_time`): the fastest rest-to-rest time
  law along the path with λ* ≥ 1 (or K1 ≥ 1) throughout (P6), written as a table.

Every result is an optimised scenario plus a before/after summary, in which
both scenarios are evaluated by the same numeric pipeline over their full
trajectories (``build_samples``, then λ* by P4 and K1 by P1).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from time import perf_counter
from typing import Any, NamedTuple

import numpy as np

from ..errors import AllocatorError, ScenarioError
from ..programs.closed_form import DEFAULT_RULE
from ..scene.scenario import Scenario
from ..scene.write import write_scenario


class SummaryRow(NamedTuple):
    """One line of the before/after summary."""

    quantity: str
    before: str
    after: str
    unit: str = ""


@dataclass(frozen=True)
class DesignResult:
    """An optimised scenario and how it compares with the input.

    Attributes:
        goal: a name in `GOALS`. metric: ``"lambda"`` or ``"K1"``.
        before, after: the input and the optimised scenario.
        rows: the before/after summary.
        numbers: the same in plain numbers (for JSON).
        details: the goal's own result (GraspResult, PeriodResult, PostureDesign,
            MinTimeResult).
        runtime: [s].
    """

    goal: str
    metric: str
    before: Scenario
    after: Scenario
    rows: tuple[SummaryRow, ...]
    numbers: dict[str, Any]
    details: Any
    runtime: float

    def summary(self) -> str:
        """The before/after summary as a Markdown table."""
        head = ["quantity", "before", "after", "unit"]
        body = [list(r) for r in self.rows]
        widths = [max(len(str(x[i])) for x in [head] + body) for i in range(4)]
        line = lambda cells: "| " + " | ".join(  # noqa: E731
            str(c).ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"
        rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
        title = (f"Design '{self.goal}' of {self.before.name} ({self.metric}): "
                 f"{self.runtime:.1f} s")
        return "\n".join([title, "", line(head), rule] + [line(r) for r in body])

    def write(self, out_dir: Path | str) -> tuple[Path, Path, Path]:
        """Write ``<after.name>.toml``, ``<after.name>_summary.md`` and ``…_summary.json``.

        ``after.name`` is ``<scenario>_<goal>`` (``_K1`` appended for the K1 metric).
        """
        out = Path(out_dir)
        header = (f"Written by allocator design --goal {self.goal} (metric {self.metric}) from "
                  f"{self.before.path or self.before.name}.\n" +
                  "\n".join(f"{r.quantity}: {r.before} -> {r.after} {r.unit}".rstrip()
                            for r in self.rows if r.quantity.startswith("min")))
        toml_path = write_scenario(self.after, out / f"{self.after.name}.toml", header)
        md, js = out / f"{self.after.name}_summary.md", out / f"{self.after.name}_summary.json"
        try:
            md.write_text(self.summary() + "\n", encoding="utf-8")
            js.write_text(json.dumps(self.numbers, indent=2, default=_plain) + "\n",
                          encoding="utf-8")
        except OSError as e:
            raise ScenarioError(str(out), "", f"cannot write the summary: {e}") from e
        return toml_path, md, js


def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return str(x)


def _num(x: float | None, digits: int = 4) -> str:
    if x is None or np.isnan(x):
        return "—"
    return "infeasible" if x == -math.inf else f"{x:.{digits}f}"


def _vec(v: np.ndarray | None, digits: int = 4) -> str:
    return "—" if v is None else "(" + ", ".join(f"{x:.{digits}f}" for x in v) + ")"


def evaluate_scenario(scenario: Scenario, rule: str = DEFAULT_RULE,
                      solver: str = "highs") -> dict[str, float]:
    """Min over the full trajectory of λ* and K1 (at its distinct sample points).

    −inf where a program is infeasible somewhere; NaN if the arms cannot follow
    the trajectory at all.
    """
    from ..arms.states import build_samples
    from .samples import capability_series, distinct_samples, worst

    try:
        S = build_samples(distinct_samples(scenario))
    except AllocatorError:
        return {"lambda": math.nan, "K1": math.nan}
    return {"lambda": worst(capability_series(S, "lambda", solver=solver)),
            "K1": worst(capability_series(S, "K1", rule))}


def compare_scenarios(before: Scenario, after: Scenario, rule: str = DEFAULT_RULE,
                      solver: str = "highs") -> tuple[tuple[SummaryRow, ...], dict[str, Any]]:
    """Rows and numbers of the before/after summary.

    They are min λ*, min K1, the cycle time, the grasps and the IK seeds.
    """
    from .samples import at_rest, cycle_time

    def cycle(s: Scenario) -> float | None:  # None: an object at rest has no cycle
        return None if at_rest(s) else cycle_time(s)

    b, a = evaluate_scenario(before, rule, solver), evaluate_scenario(after, rule, solver)
    rows = [SummaryRow("min λ*", _num(b["lambda"]), _num(a["lambda"]), "-"),
            SummaryRow(f"min K1 ({rule})", _num(b["K1"]), _num(a["K1"]), "-"),
            SummaryRow("cycle time", _num(cycle(before)), _num(cycle(after)), "s")]
    numbers: dict[str, Any] = {"before": {"min_lambda": b["lambda"], "min_K1": b["K1"],
                                          "cycle_time_s": cycle(before)},
                               "after": {"min_lambda": a["lambda"], "min_K1": a["K1"],
                                         "cycle_time_s": cycle(after)}, "arms": {}}
    for ab, aa in zip(before.arms, after.arms, strict=True):
        rows.append(SummaryRow(f"{ab.name} grasp point", _vec(ab.grasp_point),
                               _vec(aa.grasp_point), "m"))
        if not np.array_equal(ab.grasp_rpy_deg, aa.grasp_rpy_deg):
            rows.append(SummaryRow(f"{ab.name} grasp rpy", _vec(ab.grasp_rpy_deg, 2),
                                   _vec(aa.grasp_rpy_deg, 2), "deg"))
        if not np.array_equal(np.asarray(ab.ik_seed), np.asarray(aa.ik_seed)):
            rows.append(SummaryRow(f"{ab.name} ik_seed", _vec(ab.ik_seed),
                                   _vec(aa.ik_seed), "rad"))
        numbers["arms"][ab.name] = {
            "grasp_point_before": ab.grasp_point, "grasp_point_after": aa.grasp_point,
            "grasp_rpy_deg_before": ab.grasp_rpy_deg, "grasp_rpy_deg_after": aa.grasp_rpy_deg,
            "ik_seed_before": ab.ik_seed, "ik_seed_after": aa.ik_seed}
    return tuple(rows), numbers


# --- the goals ---------------------------------------------------------------------------

Rows = list[SummaryRow]
Summary = tuple[dict[str, Any], Rows]  # the goal's numbers and rows of the summary


@dataclass(frozen=True, kw_only=True)
class Goal:
    """One design goal as data, like `allocator.methods.method.Method`.

    Attributes:
        name: the ``--goal`` name.
        doc: one line, for help texts.
        run: ``(scenario, metric, rule, options) -> details``, the goal's own result.
        after: ``(scenario, details) -> Scenario``, the optimised scenario.
        summary: ``(scenario, details, metric, rule, check) -> (numbers, rows)``: what
            the goal adds to the before/after summary (``check``: period's CasADi check).
        metrics: the metrics it designs for.
    """

    name: str
    doc: str
    run: Callable[[Scenario, str, str, dict[str, Any]], Any]
    after: Callable[[Scenario, Any], Scenario]
    summary: Callable[[Scenario, Any, str, str, bool], Summary]
    metrics: tuple[str, ...] = ("lambda", "K1")


def _grasp_run(scenario: Scenario, metric: str, rule: str, options: dict[str, Any]) -> Any:
    from .grasp.optimise import optimise_grasps

    return optimise_grasps(scenario, metric=metric, rule=rule, **options)


def _grasp_summary(scenario: Scenario, details: Any, metric: str, rule: str,
                   check: bool) -> Summary:
    extra = {"nlp_value": details.value, "numeric_value": details.value_numeric,
             "grid_best": details.grid_best, "design_samples_per_cycle": details.per_cycle,
             "value_before_at_design_samples": details.value_before}
    rows = [SummaryRow(f"min {metric} at the {details.per_cycle} design samples",
                       _num(details.value_before), _num(details.value_numeric), "-"),
            SummaryRow("grid baseline (best)", "", "not run" if details.grid is None
                       else _num(details.grid_best), "-")]
    return extra, rows


def _period_run(scenario: Scenario, metric: str, rule: str, options: dict[str, Any]) -> Any:
    from .period import shortest_period

    return shortest_period(scenario, metric, rule=rule, **options)


def _period_after(scenario: Scenario, details: Any) -> Scenario:
    from .period import time_scaled

    return time_scaled(scenario, details.period)


def _period_summary(scenario: Scenario, details: Any, metric: str, rule: str,
                    check: bool) -> Summary:
    """The bisection's figures and, with ``check``, CasADi's period at its samples."""
    from .period import shortest_period_nlp

    extra: dict[str, Any] = {"period_s": details.period, "bracket_s": details.bracket,
                             "monotone": details.monotone,
                             "samples_per_cycle": details.per_cycle}
    rows = [SummaryRow("shortest period (bisection)", _num(details.period_before, 6),
                       _num(details.period, 6), "s"),
            SummaryRow("monotone on the check grid", "", str(details.monotone), "")]
    if check:
        try:
            nlp = shortest_period_nlp(scenario, metric, per_cycle=details.per_cycle, rule=rule)
            extra["period_nlp_s"] = nlp.period
            rows.append(SummaryRow("shortest period (CasADi)", "", _num(nlp.period, 6), "s"))
        except AllocatorError as e:  # e.g. redundant arms: no CasADi check
            extra["period_nlp_s"] = None
            extra["period_nlp_error"] = str(e)
            rows.append(SummaryRow("shortest period (CasADi)", "", f"not run: {e}", ""))
    return extra, rows


def _min_time_run(scenario: Scenario, metric: str, rule: str, options: dict[str, Any]) -> Any:
    from .min_time import min_time

    return min_time(scenario, metric, rule=rule, **options)


def _min_time_summary(scenario: Scenario, details: Any, metric: str, rule: str,
                      check: bool) -> Summary:
    law = details.law
    extra = {"duration_s": details.duration, "per_cycle_s": details.per_cycle,
             "path_length": details.path_length, "intervals": law.s.size - 1,
             "method": law.method, "limit_scale": law.limit_scale, "metric_floor": law.floor,
             "study_min": details.study_min, "saturated_fraction": details.saturated,
             "solves": details.solves,
             "duration_damping_free_s": None if details.damping_free is None
             else details.damping_free.duration}
    rows = [SummaryRow("rest-to-rest time", _num(scenario.trajectory.duration, 6),
                       _num(details.duration, 6), "s"),
            SummaryRow("time per cycle" if scenario.trajectory.kind == "circle" else "time", "",
                       _num(details.per_cycle, 6), "s"),
            SummaryRow(f"solver ({law.method})", "",
                       f"{law.s.size - 1} intervals, limits × {law.limit_scale:.6f}, {metric} ≥ "
                       f"{law.floor:.6f} at the grid", "")]
    if details.damping_free is not None:
        rows.append(SummaryRow("damping-free time (reachability)", "",
                               _num(details.damping_free.duration, 6), "s"))
    return extra, rows


def _posture_run(scenario: Scenario, metric: str, rule: str, options: dict[str, Any]) -> Any:
    try:
        from .posture.design import design_posture
    except ImportError as e:
        raise AllocatorError(f"goal 'posture' needs allocator.design.posture.design, which "
                             f"does not import here: {e}") from e
    return design_posture(scenario, **options)


GOALS: dict[str, Goal] = {g.name: g for g in (
    Goal(name="grasp", doc="grasp points on the box's edges maximising min λ* (or K1)",
         run=_grasp_run, after=lambda s, d: d.scenario, summary=_grasp_summary),
    Goal(name="period", doc="the shortest cycle time with λ* ≥ 1 (or K1 ≥ 1) throughout",
         run=_period_run, after=_period_after, summary=_period_summary),
    Goal(name="posture", doc="reference postures of redundant arms maximising λ*",
         run=_posture_run, after=lambda s, d: d.optimised_scenario(),
         summary=lambda s, d, m, r, c: (d.summary(), []), metrics=("lambda",)),
    Goal(name="min-time", doc="the fastest rest-to-rest time law with λ* ≥ 1 (or K1 ≥ 1)",
         run=_min_time_run, after=lambda s, d: d.scenario, summary=_min_time_summary),
)}
METRICS = {"lambda": "λ*", "K1": "K1"}  # what a goal may design for, and its symbol


def _check_loaded(scenario: Scenario) -> None:
    """Raise where the object needs no wrench at any instant: nothing limits λ* or K1.

    With zero gravity and an object at rest (or moving at constant velocity) h_o^d = 0
    at every sample, every capability is +inf, and no design can change that.
    """
    from ..scene.trajectory import object_motion
    from .nlp import object_wrenches  # every goal's programs are built there anyway

    h = object_wrenches(scenario, object_motion(scenario.trajectory))
    if not np.any(np.abs(h) > 1e-12):
        raise AllocatorError(
            f"{scenario.name}: nothing to design: the object needs no wrench at any instant "
            "(no gravity and no acceleration), so λ* and K1 are unbounded everywhere")


def design(scenario: Scenario, goal: str, metric: str = "lambda", out: Path | str | None = None,
           rule: str = DEFAULT_RULE, check: bool = True, **options: Any) -> DesignResult:
    """Run one design goal of `GOALS` on ``scenario`` and compare the result with it.

    Args:
        scenario: the study.
        goal: a name in `GOALS` (``grasp``, ``period``, ``posture``, ``min-time``).
        metric: ``"lambda"`` (λ*, P4) or ``"K1"`` (the paper's, under ``rule``);
            posture designs λ* only (`Goal.metrics`).
        out: if given, write the optimised scenario and the summary there (`DesignResult.write`).
        rule: K1's α/β rule.
        check: period only: also run the CasADi formulation at the bisection's
            samples and record how far it is from the bisection.
        **options: passed on to the goal's run: `grasp.optimise.optimise_grasps` (arms,
            per_cycle, angle_max_deg, grid_points, ...), `period.shortest_period`
            (per_cycle, rtol, ...), `posture.design.design_posture`, or
            `min_time.min_time` (intervals, check).

    Raises:
        AllocatorError: unknown goal or metric, posture design not available, or
            the goal's own errors.
    """
    if goal not in GOALS:
        raise AllocatorError(f"goal must be one of {', '.join(GOALS)}, got '{goal}'")
    if metric not in METRICS:
        raise AllocatorError(f"metric must be lambda or K1, got '{metric}'")
    g = GOALS[goal]
    if metric not in g.metrics:
        labels = " or ".join(METRICS[m] for m in g.metrics)
        raise AllocatorError(f"{goal} design maximises {labels}; use metric '{g.metrics[0]}'")
    _check_loaded(scenario)
    from ..progress import progress_bar

    t0 = perf_counter()
    # the CLI reports it, the loops inside beside it
    with progress_bar(3, f"{goal} design (search, its checks, before/after)",
                      enabled=False, phases=True) as phase:
        details = g.run(scenario, metric, rule, options)
        phase(1)
        extra, rows_extra = g.summary(scenario, details, metric, rule, check)
        phase(1)
        suffix = "" if metric == "lambda" else f"_{metric}"
        after = dataclasses.replace(g.after(scenario, details),
                                    name=f"{scenario.name}_{goal}{suffix}", path="")
        rows, numbers = compare_scenarios(scenario, after, rule)
        phase(1)
    numbers |= {"goal": goal, "metric": metric, "rule": rule, "details": extra}
    result = DesignResult(goal, metric, scenario, after, rows + tuple(rows_extra), numbers,
                          details, perf_counter() - t0)
    if out is not None:
        result.write(out)
    return result
