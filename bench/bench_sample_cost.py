"""What one sample of `allocator study` costs: the basis of the loader's sample cap.

    python bench/bench_sample_cost.py [--rates 10 40] [--repeats 3]

For each rate, in a fresh subprocess per repeat: the wall time of build_samples
and of run_study (every registered provider, as the CLI runs it) on the paper's
scenario, and the peak resident set size after each. The per-sample cost is the
difference between two rates divided by the difference in samples, so the fixed
costs (imports, model loading, first calls) drop out. The cap
``scene.scenario.MAX_SAMPLES`` is set so that a run at the cap takes well under an
hour at this cost, also on a loaded machine.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np
from common import HERE, save

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {bench!r})
import common  # noqa: F401  (puts the repository first on sys.path)
from allocator.arms.states import build_samples
from allocator.scene.scenario import load_scenario
from allocator.study import run_study
rate = float(sys.argv[1])
s = load_scenario(common.PAPER)
rss = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
out = {{"rss_start_mb": rss()}}
t0 = time.perf_counter(); samples = build_samples(s, rate); t1 = time.perf_counter()
out["rss_build_mb"] = rss()
run_study(s, samples=samples); t2 = time.perf_counter()
out.update(samples=len(samples), build_s=t1 - t0, study_s=t2 - t1, rss_study_mb=rss())
print(json.dumps(out))
"""


def run(rate: float) -> dict:
    """One fresh subprocess at ``rate`` [Hz]: times [s] and peak RSS [MB]."""
    code = CHILD.format(bench=str(HERE))
    done = subprocess.run([sys.executable, "-c", code, str(rate)], capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    """Per-sample cost and memory from the difference of two rates, over repeats."""
    from allocator.scene.scenario import MAX_SAMPLES

    p = argparse.ArgumentParser()
    p.add_argument("--rates", type=float, nargs=2, default=[10.0, 40.0])
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    lo, hi = a.rates
    per: dict[str, list[float]] = {"build_ms": [], "study_ms": [], "rss_kb": []}
    for _ in range(a.repeats):
        r0, r1 = run(lo), run(hi)
        ds = r1["samples"] - r0["samples"]
        per["build_ms"].append(1e3 * (r1["build_s"] - r0["build_s"]) / ds)
        per["study_ms"].append(1e3 * (r1["study_s"] - r0["study_s"]) / ds)
        per["rss_kb"].append(1024 * (r1["rss_study_mb"] - r0["rss_study_mb"]) / ds)
    summary = {k: {"median": float(np.median(v)), "min": float(np.min(v)),
                   "max": float(np.max(v))} for k, v in per.items()}
    total_ms = summary["build_ms"]["median"] + summary["study_ms"]["median"]
    summary["cap"] = {"max_samples": MAX_SAMPLES,
                      "minutes_at_cap": MAX_SAMPLES * total_ms / 6e4,
                      "rss_mb_at_cap": MAX_SAMPLES * summary["rss_kb"]["median"] / 1024}
    for k, v in summary.items():
        print(k, json.dumps(v))
    save("sample_cost", {"rates": [lo, hi], "repeats": a.repeats, **summary})


if __name__ == "__main__":
    main()
