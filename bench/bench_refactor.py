"""Speed kept through a refactor: this checkout against an earlier commit, in one run.

    python bench/bench_refactor.py [--against 5ba84f9] [--repeats 5]

Writes bench/results/refactor.json. The earlier commit's ``allocator/`` and ``problems/``
are unpacked from git into a temporary folder (``git archive``); each repeat runs one
worker process per tree, in rotating order, so the machine's load hits both alike. A
worker times, after one warm-up call:

- ``study``: the whole study of ``paper_omx4`` at 100 Hz (`run_study`, every method and
  certificate; the arm states come from the samples built once before, without their
  joint states, so what is timed is the programs: the clearance check that joint states
  bring is timed by ``bench_clearance.py``);
- ``study_space``: the same for ``dual_panda_box`` at 20 Hz, the methods of the fast
  engine (K0, K1, K_alpha, K_alpha_beta, lambda_opt, u_opt);
- ``tick``: one `CapabilityMonitor.tick` of the paper team, the median over 1001 samples;
- ``sweep_point``: one sweep point (`allocator.sweep.run.study_point`, K0 and λ* at
  10 Hz, the arm states from the worker's cache).

The ratio (this checkout / the earlier one) is taken within each repeat and summarised by
its median and interquartile range: below 1.10 is "no slower, within 10 %".
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import ROOT, save  # noqa: E402

WORKER = r'''
import dataclasses, json, sys, time
import numpy as np
from allocator import load_scenario, run_study
from allocator.arms.states import build_samples
from allocator.fast import CapabilityMonitor
from allocator.sweep.run import study_point

problems = sys.argv[1]
out = {}

def timed(f, n):
    f()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter(); f(); ts.append(time.perf_counter() - t0)
    return float(np.median(ts))

paper = load_scenario(f"{problems}/paper_omx4.toml")
samples = build_samples(paper, rate=100.0)
# the programs only: without joint states the study checks no clearance (a later feature,
# timed by bench_clearance.py), so both trees do the same work
samples = dataclasses.replace(samples, q=(), dq=(), ddq=())
out["study"] = timed(lambda: run_study(paper, rate=100.0, samples=samples), 3)
space = load_scenario(f"{problems}/dual_panda_box.toml")
s_space = dataclasses.replace(build_samples(space, rate=20.0), q=(), dq=(), ddq=())
fast = ["K0", "K1", "K_alpha", "K_alpha_beta", "lambda_opt", "u_opt"]
out["study_space"] = timed(lambda: run_study(space, rate=20.0, samples=s_space,
                                             metrics=fast), 3)
mon = CapabilityMonitor.from_scenario(paper)
ticks = build_samples(paper, rate=100.0)
for k in range(len(ticks)):
    mon.tick(ticks[k])
per = []
for k in range(len(ticks)):
    t0 = time.perf_counter(); mon.tick(ticks[k]); per.append(time.perf_counter() - t0)
out["tick"] = float(np.median(per))
out["sweep_point"] = timed(lambda: study_point(paper, 10.0, ("K0", "lambda_opt")), 5)
print(json.dumps(out))
'''


def unpack(commit: str, into: Path) -> Path:
    """``allocator/`` and ``problems/`` of ``commit`` under ``into``."""
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "allocator", "problems"],
                          check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(blob)) as tar:
        tar.extractall(into, filter="data")
    return into


def run_worker(tree: Path) -> dict[str, float]:
    """One worker process importing ``allocator`` from ``tree``."""
    env = {"PYTHONPATH": str(tree), "MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin",
           "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "HOME": str(Path.home())}
    res = subprocess.run([sys.executable, "-c", WORKER, str(tree / "problems")],
                         capture_output=True, text=True, env=env, cwd=tree)
    if res.returncode:
        raise SystemExit(f"worker in {tree} failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    """Interleave the two trees' workers and write the ratios."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default="5ba84f9", help="the earlier commit")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = unpack(args.against, Path(tmp) / "old")
        trees = {"this": ROOT, args.against: old}
        runs: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
        order = list(trees)
        for r in range(args.repeats):
            for name in order[r % 2:] + order[:r % 2]:
                runs[name].append(run_worker(trees[name]))
            print(f"repeat {r + 1}/{args.repeats}: "
                  + ", ".join(f"{k} {runs['this'][-1][k] / runs[args.against][-1][k]:.3f}"
                              for k in runs["this"][-1]), flush=True)
    out: dict[str, object] = {"against": args.against, "repeats": args.repeats,
                              "workloads": {}}
    for key in runs["this"][0]:
        a = np.array([x[key] for x in runs["this"]])
        b = np.array([x[key] for x in runs[args.against]])
        ratio = a / b
        q1, med, q3 = np.percentile(ratio, [25, 50, 75])
        out["workloads"][key] = {  # type: ignore[index]
            "this_s": float(np.median(a)), "against_s": float(np.median(b)),
            "ratio_median": float(med), "ratio_iqr": [float(q1), float(q3)],
            "no_slower_within_10pct": bool(med <= 1.10)}
    path = save("refactor", out)
    print(json.dumps(out["workloads"], indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
