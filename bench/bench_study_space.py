"""The whole study per sample in space beside the plane's, and each method's share of it.

    python bench/bench_study_space.py [--repeats 3] [--rates 20 100] [--write]

Every bundled scenario (the paper team in the plane; dual_panda_box, dual_panda_waypoints
and tri_panda_tray in space) on its own samples built once before, at two rates:

- ``study``: `run_study(scenario, samples=samples)`, every method, certificates, P7 and the
  clearance check that the samples' joint states bring (the Pandas' collision geometry);
- ``programs``: the same on the samples without their joint states (no clearance);
- per method M: `run_study(..., metrics=[M])` on those (M, what it needs, its
  certificate); P7 (``failure``) likewise; ``clearance`` is study − programs. Each one's
  cost over their sum is its share.

The cost of a sample is marginal: (time at the high rate − time at the low rate) / (the
samples between), so a study's fixed cost (programs built, files) does not count. Repeats
are interleaved (every variant of every scenario at both rates once per repeat). The
figures are medians, the shares, and the ratio space / plane of the whole study's marginal
cost within each repeat (each scenario at its own size: arms, joints, d). Writes
bench/results/study_space.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings
from time import perf_counter

import numpy as np
from common import ROOT, save, stats

from allocator.arms.states import build_samples
from allocator.methods.registry import METHODS
from allocator.scene.scenario import load_scenario
from allocator.study import FAILURE, run_study

SCENARIOS = ("paper_omx4", "dual_panda_box", "dual_panda_waypoints", "tri_panda_tray")
PLANE = "paper_omx4"


def main() -> None:
    """Run, print and save."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rates", type=float, nargs=2, default=(20.0, 100.0))
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    lo, hi = sorted(args.rates)
    cases = {}
    for name in SCENARIOS:
        sc = load_scenario(ROOT / "problems" / f"{name}.toml")
        cases[name] = (sc, build_samples(sc, lo), build_samples(sc, hi))
    parts = [*METHODS, FAILURE]
    runs = ["study", "programs", *parts]
    times: dict[str, dict[str, list[float]]] = {n: {p: [] for p in runs} for n in SCENARIOS}
    for r in range(args.repeats + 1):  # the first round warms up
        for name, (sc, s_lo, s_hi) in cases.items():
            for part in runs:
                metrics = None if part in ("study", "programs") else [part]
                a, b = s_lo, s_hi
                if part != "study":  # the programs only: no joint states, no clearance
                    a, b = (dataclasses.replace(x, q=(), dq=(), ddq=()) for x in (a, b))
                t0 = perf_counter()
                run_study(sc, samples=a, metrics=metrics)
                t1 = perf_counter()
                run_study(sc, samples=b, metrics=metrics)
                if r:
                    times[name][part].append(((perf_counter() - t1) - (t1 - t0))
                                             / (len(b) - len(a)))
    out: dict = {"rates_hz": [lo, hi], "repeats": args.repeats, "scenarios": {}}
    plane = np.array(times[PLANE]["study"])
    for name, (sc, _, samples) in cases.items():
        S = len(samples)
        per = {p: np.array(v) for p, v in times[name].items()}
        per["clearance"] = np.maximum(per["study"] - per["programs"], 0.0)
        med = {p: float(np.median(v)) for p, v in per.items()}
        parts_all = [*parts, "clearance"]
        total = sum(med[p] for p in parts_all)
        out["scenarios"][name] = {
            "samples": S, "d": sc.d, "arms": len(sc.arms),
            "per_sample_s": {p: stats(v) for p, v in per.items()},
            "share": {p: med[p] / total for p in parts_all},
            "ratio_over_plane": stats(per["study"] / plane),
        }
        top = sorted(parts_all, key=lambda p: -med[p])[:3]
        print(f"{name:22s} d = {sc.d}, {S} samples: study {med['study'] * 1e3:.3f} ms/sample "
              f"({float(np.median(per['study'] / plane)):.1f}× the plane's); largest shares: "
              + ", ".join(f"{p} {med[p] / total:.0%}" for p in top))
    path = save("study_space", out)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
