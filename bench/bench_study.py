"""The full paper study at 1 kHz (10,001 samples, every metric): ours against the naive study.

    python bench/bench_study.py [--repeats 5] [--stride 50]

- dynamics: `arms.states.build_samples(scenario, rate=1000)` (IK + Pinocchio per arm per
  sample), timed once on its own;
- ``ours``: `batch.batch_metrics` on all 10,001 samples (closed forms vectorised,
  warm-started DAQP per LP, certification);
- ``naive``: per sample, the closed forms on that sample and one cvxpy LP (Clarabel)
  built and solved for each of P2, P4, P5 (`solve(build_pX(sample), "cvxpy")`).
  It is timed on every ``stride``-th sample and extrapolated linearly to 10,001;
- ``reference``: the same per-sample loop with HiGHS instead of cvxpy (informative).
Ratios are taken within each repeat.
"""

from __future__ import annotations

import argparse
from time import perf_counter

import numpy as np
from common import fmt, interleaved, paper_samples, save, stats

from allocator import programs as pr
from allocator.fast.batch import batch_metrics
from allocator.programs.closed_form import capability_k1, capability_p0
from allocator.solvers.dispatch import solve


def per_sample_study(samples, idx, solver):
    """Every metric, one sample at a time, one LP per program per sample."""
    out = []
    for k in idx:
        s = samples[k]
        one = pr.as_samples(s)
        k0 = capability_p0(one)
        k1 = capability_k1(one, k0=k0)
        out.append((k0.sum(), k1.sum(), solve(pr.build_p2(s), solver).objective,
                    solve(pr.build_p4(s), solver).objective,
                    solve(pr.build_p5_lp(s), solver).objective))
    return np.array(out)


def main() -> None:
    """Run, print and save."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--stride", type=int, default=50)
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()

    t0 = perf_counter()
    samples = paper_samples(args.rate)
    t_dyn = perf_counter() - t0
    S = len(samples)
    idx = list(range(0, S, args.stride))
    print(f"dynamics (build_samples at {args.rate:g} Hz, {S} samples): {t_dyn:.2f} s "
          f"({t_dyn / S * 1e6:.0f} µs/sample)")

    result = {}
    times = interleaved({
        "ours": lambda: result.__setitem__("ours", batch_metrics(samples)),
        "naive": lambda: result.__setitem__("naive", per_sample_study(samples, idx, "cvxpy")),
        "reference": lambda: result.__setitem__("ref", per_sample_study(samples, idx, "highs")),
    }, args.repeats, warmup=False)
    scale = S / len(idx)  # linear extrapolation of the subset to every sample
    naive_full = times["naive"] * scale
    ref_full = times["reference"] * scale
    b = result["ours"]
    ours_cols = np.stack([b.K0[idx], b.K1[idx], b.K_alpha[idx], b.lambda_opt[idx],
                          b.u_opt[idx]], axis=1)
    diff_naive = float(np.nanmax(np.abs(ours_cols - result["naive"])))
    diff_ref = float(np.nanmax(np.abs(ours_cols - result["ref"])))
    out = {
        "samples": S, "subset": len(idx), "stride": args.stride, "repeats": args.repeats,
        "dynamics_s": t_dyn,
        "ours_s": stats(times["ours"]),
        "ours_stages_s_last_run": b.times,
        "naive_extrapolated_s": stats(naive_full),
        "reference_highs_extrapolated_s": stats(ref_full),
        "ratio_naive_over_ours": stats(naive_full / times["ours"]),
        "ratio_reference_over_ours": stats(ref_full / times["ours"]),
        "ratio_with_dynamics": stats((naive_full + t_dyn) / (times["ours"] + t_dyn)),
        "max_abs_diff_vs_naive": diff_naive, "max_abs_diff_vs_reference": diff_ref,
    }
    print(f"ours (batch, {S} samples)        {fmt(out['ours_s'], 1, ' s')}")
    print(f"naive cvxpy (×{scale:.1f} from {len(idx)}) {fmt(out['naive_extrapolated_s'], 1, ' s')}")
    print(f"reference HiGHS (extrapolated)  {fmt(out['reference_highs_extrapolated_s'], 1, ' s')}")
    print(f"naive / ours                    {fmt(out['ratio_naive_over_ours'], 1, '×')}")
    print(f"reference / ours                {fmt(out['ratio_reference_over_ours'], 1, '×')}")
    print(f"(naive + dynamics) / (ours + dynamics) {fmt(out['ratio_with_dynamics'], 1, '×')}")
    print("stages of ours (last run): " + ", ".join(f"{k} {v:.3f} s" for k, v in b.times.items()))
    print(f"max |ours − naive| {diff_naive:.2e}, |ours − reference| {diff_ref:.2e} "
          f"(K0, K1, K_alpha, λ*, u* on the subset)")
    print(f"written {save('study', out)}")


if __name__ == "__main__":
    main()
