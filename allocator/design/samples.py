"""The design samples of one cycle, and the numeric pipeline on them.

Every design program (grasp placement, time scaling) works on the samples
t_1 … t_K of one cycle of the scenario's trajectory, and checks its optimum with
the numeric pipeline (``build_samples``, then λ* = max λ of P4, or K1 of P1 under
a named α/β rule, at every sample). This module holds both: the sampling
(`cycle_scenario`, `distinct_samples`) and the capability series with its
minimum over the samples (`capability_series`, `p4_wrenches`, `worst`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import AllocatorError
from ..methods.registry import p4_series
from ..programs.closed_form import DEFAULT_RULE, capability_k1
from ..sample import Samples
from ..scene.scenario import Scenario

METRICS = ("lambda", "K1")


def at_rest(scenario: Scenario) -> bool:
    """A circle with angular_rate 0 (and no time-law table): the object stands still."""
    tr = scenario.trajectory
    return tr.kind == "circle" and tr.time_law != "table" and tr.angular_rate == 0


def cycle_time(scenario: Scenario) -> float:
    """The circle's period 2π/|ω| or the line's duration [s]."""
    tr = scenario.trajectory
    if tr.time_law == "table":  # per cycle of the path: duration × 2π / angle swept
        from ..scene.trajectory import path_length

        return tr.duration * 2 * math.pi / path_length(tr) if tr.kind == "circle" \
            else tr.duration
    if tr.kind == "circle":
        if tr.angular_rate == 0:
            raise AllocatorError("a circle with angular_rate 0 has no period")
        return 2 * math.pi / abs(tr.angular_rate)
    return tr.duration


def cycle_scenario(scenario: Scenario, per_cycle: int) -> Scenario:
    """The scenario sampled at ``per_cycle`` instants of one cycle.

    Circle: t_k = k T / K, k = 0 … K − 1, with T = 2π/|ω| the period. Line:
    K instants from start to end, both included (so is a circle with angular_rate 0,
    an object at rest).
    """
    if per_cycle < 2:
        raise AllocatorError(f"per_cycle must be at least 2, got {per_cycle}")
    tr = scenario.trajectory
    if at_rest(scenario):  # every instant of the duration is one cycle
        tr = dataclasses.replace(tr, sample_rate=(per_cycle - 1) / tr.duration)
    elif tr.kind == "circle":
        period = cycle_time(scenario)  # [s]
        tr = dataclasses.replace(tr, duration=period * (per_cycle - 1) / per_cycle,
                                 sample_rate=per_cycle / period)
    else:
        tr = dataclasses.replace(tr, sample_rate=(per_cycle - 1) / tr.duration)
    return dataclasses.replace(scenario, trajectory=tr)


def distinct_samples(scenario: Scenario) -> Scenario:
    """The scenario cut to the samples whose points of the path differ.

    A circle with a whole number K of samples per period repeats its sample
    points every cycle (t_k and t_k + T have the same phase); when it runs at
    least one cycle, its first K samples hold every point, and this returns
    `cycle_scenario` (scenario, K). Anything else is returned unchanged.
    """
    tr = scenario.trajectory
    if tr.kind != "circle" or tr.angular_rate == 0 or tr.time_law == "table":
        return scenario
    per = cycle_time(scenario) * tr.sample_rate
    K = int(round(per))
    if K < 2 or abs(per - K) > 1e-9 * per or round(tr.duration * tr.sample_rate) + 1 < K:
        return scenario
    return cycle_scenario(scenario, K)


def p4_wrenches(samples: Samples, solver: str = "highs") -> tuple[np.ndarray, np.ndarray]:
    """λ*_k (S,) and the optimal h (S, N, d) of P4 at every sample (`methods.registry.p4_series`).

    λ*_k is NaN and h_k zero where P4 is infeasible (the design programs start there).
    """
    lam, h = p4_series(samples, solver=solver)
    return lam, np.nan_to_num(h, nan=0.0, posinf=0.0, neginf=0.0)


def capability_series(samples: Samples, metric: str = "lambda", rule: str = DEFAULT_RULE,
                      solver: str = "highs") -> np.ndarray:
    """λ* (P4) or K1 (P1 under ``rule``) at every sample, shape (S,); NaN where infeasible."""
    if metric == "K1":
        return capability_k1(samples, rule).sum(axis=1)
    if metric != "lambda":
        raise AllocatorError(f"metric must be one of {', '.join(METRICS)}, got '{metric}'")
    return p4_wrenches(samples, solver)[0]


def worst(values: np.ndarray) -> float:
    """Min over samples, −inf if any sample is infeasible (NaN)."""
    v = np.asarray(values, float)
    return -math.inf if v.size == 0 or np.any(np.isnan(v)) else float(v.min())
