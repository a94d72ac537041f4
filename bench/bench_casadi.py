"""The CasADi backend's cost per solve, now that it builds a qpOASES solver for every call.

    python bench/bench_casadi.py [--repeats 7] [--programs 40]

Variants, on the same P4 LPs of the paper trajectory (every 25th sample):

- ``casadi``: `allocator.solvers.casadi_.solve` (a new ``conic`` per call; no warm start
  or failure carried from one program to the next);
- ``casadi_shared``: one ``conic`` built once and reused for every program (what the
  backend did before, which let a failed solve break every later one of its shape);
- ``highs``: the HiGHS backend, the reference.

Reported: ms per solve, and the ratios casadi / casadi_shared and casadi / highs
(per repeat, median and IQR).
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np
from common import fmt, interleaved, paper_samples, ratio, save, stats

from allocator.programs.load import build_p4
from allocator.solvers import casadi_, highs_
from allocator.solvers.base import quiet_stdout


def shared_solver(program):
    """One qpOASES ``conic`` for the shape of ``program`` (dense patterns)."""
    n, m = program.n, program.b_eq.size + program.b_ub.size
    with quiet_stdout():
        return ca.conic("shared", "qpoases", {"h": ca.Sparsity(n, n),
                                              "a": ca.Sparsity.dense(m, n)},
                        {"printLevel": "none", "sparse": False, "error_on_fail": False})


def solve_shared(f, program) -> float:
    """The conic's cost (−λ for P4) with the shared solver ``f``."""
    A = np.vstack([program.A_eq, program.A_ub])
    out = f(g=program.c, a=A, lbx=program.lb, ubx=program.ub,
            lba=np.concatenate([program.b_eq, np.full(program.b_ub.size, -np.inf)]),
            uba=np.concatenate([program.b_eq, program.b_ub]))
    assert f.stats()["success"]
    return float(out["cost"])


def main() -> None:
    """Time the variants and save bench/results/casadi.json."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--programs", type=int, default=40)
    args = ap.parse_args()
    samples = paper_samples()
    step = max(1, len(samples) // args.programs)
    programs = [build_p4(samples[k]) for k in range(0, len(samples), step)][:args.programs]
    f = shared_solver(programs[0])
    for p in programs:  # the three agree before anything is timed
        ref = highs_.solve(p).objective
        assert abs(casadi_.solve(p).objective - ref) <= 1e-7 * max(1.0, abs(ref))
        assert abs(-solve_shared(f, p) - ref) <= 1e-7 * max(1.0, abs(ref))
    times = interleaved({
        "casadi": lambda: [casadi_.solve(p) for p in programs],
        "casadi_shared": lambda: [solve_shared(f, p) for p in programs],
        "highs": lambda: [highs_.solve(p) for p in programs],
    }, args.repeats)
    per = {k: stats(v / len(programs)) for k, v in times.items()}
    for k, s in per.items():
        print(f"{k:14s} {fmt(s, 1e3, ' ms')} per solve")
    r_shared, r_highs = ratio(times, "casadi", "casadi_shared"), ratio(times, "casadi", "highs")
    print(f"casadi / casadi_shared: {fmt(r_shared)}")
    print(f"casadi / highs:         {fmt(r_highs)}")
    path = save("casadi", {"programs": len(programs), "per_solve_s": per,
                           "ratio_casadi_over_shared": r_shared,
                           "ratio_casadi_over_highs": r_highs})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
