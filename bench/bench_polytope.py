"""The team's wrench polytope: its cost against P4's LP, and against pycapacity's sum.

    python bench/bench_polytope.py [--repeats 5] [--rate 2]

Variants, interleaved over the same samples of the paper trajectory:
- ``polytope``: `team_polytope` (four parallelepipeds, their Minkowski sum by Qhull,
  facets merged, the task ray's exit);
- ``p4_lp``: λ* alone, P4 built and solved by HiGHS (the baseline: one number);
- ``ours_sum2`` / ``pycapacity_sum2``: two arms at a common point, our
  `minkowski_sum` of `arm_polytope` against pycapacity's `force_polytope_sum` on the
  same Jacobians and limits.
Also the largest |ray exit − λ*| over the samples (the identity the tests assert).
"""

from __future__ import annotations

import argparse

import numpy as np
from common import fmt, interleaved, paper_samples, ratio, save, stats

from allocator.programs.load import build_p4
from allocator.programs.polytope import arm_polytope, minkowski_sum, team_polytope
from allocator.solvers.dispatch import solve


def main() -> None:
    """Time the variants, print medians and ratios, save bench/results/polytope.json."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate", type=float, default=2.0, help="paper samples per second [Hz]")
    args = ap.parse_args()
    from pycapacity.robot import force_polytope_sum

    samples = paper_samples(args.rate)
    picks = [samples[k] for k in range(len(samples))]
    gap = max(abs(team_polytope(s).exit_scale - solve(build_p4(s), "highs").value)
              for s in picks)
    two = [(s.jacobians[0], s.jacobians[1], s.tau_max[0], s.tau_max[1], s.tau_bias[0],
            s.tau_bias[1]) for s in picks]
    variants = {
        "polytope": lambda: [team_polytope(s) for s in picks],
        "p4_lp": lambda: [solve(build_p4(s), "highs").value for s in picks],
        "ours_sum2": lambda: [minkowski_sum([arm_polytope(J1, b1, m1), arm_polytope(J2, b2, m2)])
                              for J1, J2, m1, m2, b1, b2 in two],
        "pycapacity_sum2": lambda: [force_polytope_sum(J1, J2, m1, -m1, m2, -m2, b1, b2)
                                    for J1, J2, m1, m2, b1, b2 in two],
    }
    times = interleaved(variants, args.repeats)
    per = {k: stats(v / len(picks)) for k, v in times.items()}
    for k, s in per.items():
        print(f"{k:16s} per sample {fmt(s, 1e3, ' ms')}")
    r_lp = ratio(times, "polytope", "p4_lp")
    r_pc = ratio(times, "pycapacity_sum2", "ours_sum2")
    print(f"polytope / P4 LP: {fmt(r_lp)}; pycapacity / ours (two arms): {fmt(r_pc)}")
    print(f"largest |ray exit − λ*| over {len(picks)} samples: {gap:.2e}")
    path = save("polytope", {"samples": len(picks), "repeats": args.repeats,
                             "per_sample_s": per, "polytope_over_p4": r_lp,
                             "pycapacity_over_ours_two_arms": r_pc,
                             "max_exit_minus_lambda": float(gap)})
    print(f"wrote {path}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
