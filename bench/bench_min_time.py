"""P6 reachability on the paper circle: stage LPs on prebuilt arrays against a `Program` each.

    python bench/bench_min_time.py [--repeats 5] [--intervals 100]

Variants, interleaved, each solving the same 2K backward LPs (min and max ṡ² of
every interval, with the controllable sets of the reference run as the next sets):
- ``ours``: `allocator.design.min_time._StageSolver`, one HiGHS instance re-fed the
  interval's slice of `stage_arrays` (built once for the whole path);
- ``program``: the same LP as a `Program` per solve (dense rows → `solve(..., "highs")`,
  the generic front door every other program uses).
Also the whole `reachability` call and the whole `transcription` (IPOPT, damping on).
"""

from __future__ import annotations

import argparse

import numpy as np
from common import PAPER, fmt, interleaved, ratio, save, stats


def main() -> None:
    """Run the benchmark, print it and write bench/results/min_time.json."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--intervals", type=int, default=100)
    args = ap.parse_args()

    from allocator.design.min_time import (
        X_CAP,
        _StageSolver,
        path_dynamics,
        path_grid,
        reachability,
        transcription,
    )
    from allocator.programs.form import Program
    from allocator.programs.min_time import stage_arrays
    from allocator.scene.scenario import load_scenario
    from allocator.solvers.dispatch import solve

    sc = load_scenario(PAPER)
    dyn = path_dynamics(sc, path_grid(sc, args.intervals))
    ref = reachability(dyn)
    arr = stage_arrays(dyn)
    K, m, n = arr.A.shape
    ctrl = ref.controllable
    eq = np.isclose(arr.lo[0], arr.hi[0])  # the balance rows (same pattern at every interval)

    def program(k: int, sign: float) -> Program:
        A = np.vstack([arr.A[k], np.r_[2 * arr.step[k], 1.0, np.zeros(n - 2)]])
        lo, hi = np.r_[arr.lo[k], ctrl[k + 1, 0]], np.r_[arr.hi[k], ctrl[k + 1, 1]]
        ineq = np.r_[~eq, True]
        c = np.zeros(n)
        c[1] = -sign  # the form minimises; "max" reports −(cᵀx)
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        lb[1], ub[1] = 0.0, X_CAP
        return Program(name="P6_stage", sense="max", c=c, A_eq=A[:m][eq], b_eq=lo[:m][eq],
                       A_ub=np.vstack([A[ineq], -A[ineq]]), b_ub=np.r_[hi[ineq], -lo[ineq]],
                       lb=lb, ub=ub, layout={"z": (slice(0, n), (n,))})

    lp = _StageSolver(arr)
    unit = np.zeros(n)
    unit[1] = 1.0

    def ours() -> list[float]:
        out = []
        for k in range(K):
            for sign in (1.0, -1.0):
                z = lp.solve(k, sign * unit, (0.0, X_CAP), (ctrl[k + 1, 0], ctrl[k + 1, 1]))
                out.append(z[1])
        return out

    def generic() -> list[float]:
        out = []
        for k in range(K):
            for sign in (1.0, -1.0):
                out.append(solve(program(k, sign), "highs").x[1])
        return out

    a, b = np.array(ours()), np.array(generic())
    agree = float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))
    times = interleaved({"ours": ours, "program": generic}, args.repeats)
    whole = interleaved({"reachability": lambda: reachability(dyn),
                         "transcription": lambda: transcription(dyn, ref)},
                        max(2, args.repeats // 2), warmup=False)
    n_lp = 2 * K
    payload = {
        "intervals": K, "lps_per_pass": n_lp, "max_relative_disagreement": agree,
        "per_lp_us": {name: stats(t / n_lp * 1e6) for name, t in times.items()},
        "ratio_program_over_ours": ratio(times, "program", "ours"),
        "whole_s": {name: stats(t) for name, t in whole.items()},
        "min_time_s": ref.duration,
    }
    for name, s in payload["per_lp_us"].items():
        print(f"{name:>8}: {fmt(s, unit=' µs')} per stage LP")
    print(f"program / ours: {fmt(payload['ratio_program_over_ours'])}; "
          f"largest disagreement {agree:.2g}")
    for name, s in payload["whole_s"].items():
        print(f"{name:>14}: {fmt(s, unit=' s')} for K = {K}")
    print(f"wrote {save('min_time', payload)}")


if __name__ == "__main__":
    main()
