"""The IPOPT settings of every NLP in the toolkit, in one place (CasADi ``nlpsol`` options).

- `ALLOCATION_OPTIONS`: P3 and P3′ at one sample (`allocator.methods.nlp`): tight
  tolerances, limits kept nearly hard;
- `DESIGN_OPTIONS`: the grasp and period designs (`allocator.design`);
- `POSTURE_OPTIONS`: the posture design, the allocation settings with fewer iterations
  and SX expansion.

``error_on_fail`` is off everywhere: the callers read IPOPT's ``return_status`` and
decide; a failed start never raises out of CasADi.
"""

from __future__ import annotations

from typing import Any

QUIET: dict[str, Any] = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                         "error_on_fail": False}

ALLOCATION_OPTIONS: dict[str, Any] = {
    **QUIET,
    "ipopt.tol": 1e-10,
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.acceptable_iter": 10,
    "ipopt.max_iter": 1000,
    "ipopt.bound_relax_factor": 1e-10,  # keep the limits nearly hard (default 1e-8)
}

DESIGN_OPTIONS: dict[str, Any] = {
    **QUIET,
    "ipopt.tol": 1e-9,
    "ipopt.constr_viol_tol": 1e-9,
    "ipopt.max_iter": 500,
    "ipopt.bound_relax_factor": 1e-10,
}

MIN_TIME_OPTIONS: dict[str, Any] = {  # P6's transcription (`allocator.design.min_time`)
    "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
    "ipopt.tol": 1e-9,
    "ipopt.constr_viol_tol": 1e-9,
    "ipopt.max_iter": 3000,
}

POSTURE_OPTIONS: dict[str, Any] = {
    **ALLOCATION_OPTIONS,
    "ipopt.max_iter": 300,
    "expand": True,  # SX: builds slower than MX for long paths, but solves 3-10x faster
}
