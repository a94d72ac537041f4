"""A study of two metrics against the full study: `run_study(..., metrics=["K0", "lambda_opt"])`.

    python bench/bench_study_metrics.py [--repeats 5] [--rate 100]

On the paper scenario, both on the same samples (the study's own cost: methods,
certificates and, for the full study, P3′'s branch and bound and P7's 2N failure
LPs), interleaved, ``--repeats`` times:

- ``full``: `run_study(scenario, samples=samples)`, every method and P7;
- ``K0,lambda_opt``: `run_study(scenario, samples=samples, metrics=["K0", "lambda_opt"])`.

- the same two end to end (``full e2e``, ``K0,lambda_opt e2e``): `run_study(scenario,
  rate=...)`, which also builds the samples (IK and dynamics, shared by both), as
  ``allocator study [--metrics K0,lambda_opt]`` does.

The figures are the ratios full / asked per repeat (median and IQR).
Writes bench/results/study_metrics.json.
"""

from __future__ import annotations

import argparse
import warnings
from time import perf_counter

from common import PAPER, fmt, interleaved, ratio, save, stats

from allocator.arms.states import build_samples
from allocator.scene.scenario import load_scenario
from allocator.study import run_study

ASKED = ("K0", "lambda_opt")


def main() -> None:
    """Run, print and save."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # self-support warnings: the same in both variants

    scenario = load_scenario(PAPER)
    t0 = perf_counter()
    samples = build_samples(scenario, args.rate)
    t_dyn = perf_counter() - t0
    S = len(samples)
    asked = ",".join(ASKED)
    out: dict = {}
    variants = {
        "full": lambda: out.__setitem__("full", run_study(scenario, samples=samples)),
        asked: lambda: out.__setitem__(asked, run_study(scenario, samples=samples,
                                                        metrics=ASKED)),
        "full e2e": lambda: run_study(scenario, rate=args.rate),
        f"{asked} e2e": lambda: run_study(scenario, rate=args.rate, metrics=ASKED),
    }
    times = interleaved(variants, args.repeats)
    for name in ASKED:  # the same numbers either way
        assert (out["full"].columns[name] == out[asked].columns[name]).all(), name
    per = {k: stats(v / S) for k, v in times.items()}
    r = ratio(times, "full", asked)
    e2e = ratio(times, "full e2e", f"{asked} e2e")
    print(f"paper scenario, {S} samples at {args.rate:g} Hz, {args.repeats} repeats")
    print(f"full study:       {fmt(per['full'], 1e6, ' µs')}/sample")
    print(f"{asked}: {fmt(per[asked], 1e6, ' µs')}/sample")
    print(f"ratio full / {asked}: {fmt(r, 1.0, '×')}")
    print(f"end to end (samples built too): full {fmt(per['full e2e'], 1e6, ' µs')}/sample, "
          f"{asked} {fmt(per[f'{asked} e2e'], 1e6, ' µs')}/sample, ratio {fmt(e2e, 1.0, '×')}")
    print(f"dynamics (build_samples, once): {t_dyn / S * 1e6:.0f} µs/sample")
    path = save("study_metrics", {
        "samples": S, "rate_hz": args.rate, "repeats": args.repeats, "asked": list(ASKED),
        "per_sample_s": per, "ratio_full_over_asked": r,
        "columns": {"full": len(out["full"].columns), asked: len(out[asked].columns)},
        "dynamics_per_sample_s_once": t_dyn / S,
        "ratio_end_to_end": e2e,
    })
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
