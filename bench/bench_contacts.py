"""A planar study with point contacts against the welded one, per sample, in one run.

    python bench/bench_contacts.py [--repeats 5] [--rate 100] [--write]

The paper team (``paper_omx4``) and the same team holding its plate by four point
contacts (``paper_omx4_pads``: μ = 0.6, 30 N), both on their own samples built once
before (the samples differ only in the contacts' frames), interleaved ``--repeats``
times:

- ``welded``, ``pads``: the whole study (`run_study`, every method, certificates, P7);
- ``welded λ*,u*``, ``pads λ*,u*``: the two programs the contacts change most
  (``metrics=["lambda_opt", "u_opt"]``: P4 and P5 with the contact rows, and their
  certificates with the exact cone check).

The figures are each variant's time per sample and the ratios pads / welded within each
repeat (median and IQR). Writes bench/results/contacts.json.
"""

from __future__ import annotations

import argparse
import warnings

from common import PAPER, ROOT, fmt, interleaved, ratio, save, stats

from allocator.arms.states import build_samples
from allocator.scene.scenario import load_scenario
from allocator.study import run_study

PADS = ROOT / "problems" / "paper_omx4_pads.toml"
LOADS = ("lambda_opt", "u_opt")


def main() -> None:
    """Run, print and save."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # self-support warnings: the same on both teams
    welded, pads = load_scenario(PAPER), load_scenario(PADS)
    s_w, s_p = build_samples(welded, args.rate), build_samples(pads, args.rate)
    S = len(s_w)
    variants = {
        "welded": lambda: run_study(welded, samples=s_w),
        "pads": lambda: run_study(pads, samples=s_p),
        "welded λ*,u*": lambda: run_study(welded, samples=s_w, metrics=LOADS),
        "pads λ*,u*": lambda: run_study(pads, samples=s_p, metrics=LOADS),
    }
    times = interleaved(variants, args.repeats)
    per = {k: stats(v / S) for k, v in times.items()}
    full, loads = ratio(times, "pads", "welded"), ratio(times, "pads λ*,u*", "welded λ*,u*")
    print(f"paper team at {args.rate:g} Hz ({S} samples), {args.repeats} repeats")
    for k in variants:
        print(f"{k:14s} {fmt(per[k], 1e6, ' µs')}/sample")
    print(f"whole study, pads / welded: {fmt(full, 1.0, '×')}")
    print(f"λ* and u*, pads / welded:   {fmt(loads, 1.0, '×')}")
    path = save("contacts", {"samples": S, "rate_hz": args.rate, "repeats": args.repeats,
                             "per_sample_s": per, "ratio_pads_over_welded": full,
                             "ratio_loads_pads_over_welded": loads})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
