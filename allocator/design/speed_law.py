"""P6 where a drive's torque falls with speed: the bounds read at a capped speed profile.

The LPs of `allocator.programs.min_time` are in (s̈, ṡ²); a torque–speed line
(`allocator.drives`) bounds the torque by a function of ṡ, which they cannot state.
`solve_drive_law` reads the bounds at a speed profile and searches the profile's cap for
the lowest whose law holds them (docs/FORMULATIONS.md, Drives).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import Infeasible, SolverFailed
from ..programs.closed_form import DEFAULT_RULE
from ..programs.min_time import PathDynamics

Solve = Callable[[PathDynamics, str, str, float], tuple[Any, Any]]

DRIVE_STEPS = 16  # solves of the torque–speed search (`solve_drive_law`) after the first
DRIVE_TOL = 1e-3  # its bracket on the speed cap c, relative


def solve_drive_law(solve_law: Solve, dyn: PathDynamics, metric: str = "lambda",
                    rule: str = DEFAULT_RULE, margin: float = 1.0) -> tuple[Any, Any]:
    """``solve_law`` where a drive's torque falls with speed (else ``solve_law`` itself).

    ``solve_law`` is `allocator.design.min_time.solve_law` (dyn, metric, rule, margin) →
    (law, start).

    The LPs in (s̈, ṡ²) cannot state a bound in ṡ. It is read at a speed profile ṡ_ref
    instead (``PathDynamics.speed``). A law whose speed stays at or below ṡ_ref holds the
    true bounds, which are looser at its own lower speeds. With ṡ_fast the law with the
    bounds at rest (the fastest: every bound read at a speed is tighter), the profiles
    tried are ṡ_ref = min(ṡ_fast, c): a law is below ṡ_fast everywhere, so it holds where
    it stays below the cap c. A cap too low gives a law too fast for it, one too high may
    read bounds that cannot carry the path; between, the law holds. Bisection on c finds
    such a cap, then the lowest it can, to `DRIVE_TOL`; the law of the lowest is returned.

    K1's search reads the bounds at each candidate's own speed (`PathDynamics.samples`):
    exact, so it is `solve_law` itself.

    Raises:
        Infeasible: no cap gives a law that holds the drives' bounds.
    """
    if metric == "K1" or not dyn.drives or all(d.speed_free for d in dyn.drives):
        return solve_law(dyn, metric, rule, margin)
    fast, _ = solve_law(dataclasses.replace(dyn, speed=None), metric, rule, margin)

    def attempt(c: float) -> tuple[str, tuple[Any, Any] | None]:
        ref = np.minimum(fast.sd, c)
        try:
            got = solve_law(dataclasses.replace(dyn, speed=ref), metric, rule, margin)
        except (Infeasible, SolverFailed):
            return "cannot carry", None  # the bounds read this fast cannot carry the path
        holds = np.all(got[0].sd <= ref * (1 + 1e-9) + 1e-12)
        return ("holds", got) if holds else ("too fast", None)

    lo, top = 0.0, float(fast.sd.max())  # lo: a cap whose law is too fast for it
    held: tuple[float, tuple[Any, Any]] | None = None
    word, got = attempt(top)
    if got is not None:
        held = (top, got)
    for _ in range(DRIVE_STEPS):
        hi = held[0] if held is not None else top
        if held is not None and hi - lo <= DRIVE_TOL * hi:
            break
        mid = 0.5 * (lo + hi)
        word, got = attempt(mid)
        if got is not None:
            held = (mid, got)
        elif word == "too fast" or held is not None:
            lo = mid
        else:
            top = mid  # cannot carry: lower the caps still to try
    if held is None:
        raise Infeasible("P6 with torque that falls with speed: no speed cap gives a law "
                         "that holds the drives' bounds")
    return held[1]
