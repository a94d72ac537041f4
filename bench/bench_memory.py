"""Peak memory of the full paper study at 1 kHz (10,001 samples, every metric).

    python bench/bench_memory.py [--rate 1000]

Each measurement runs in a fresh subprocess and reports its peak resident set size
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``):
- ``imports``: Python with the library and its solvers imported, nothing computed;
- ``study``: build_samples(scenario, rate) and then batch_metrics on the result;
- ``metrics_only``: batch_metrics on samples loaded from a file written beforehand.
For the metrics it also reports tracemalloc's peak of Python-level allocations
(numpy arrays included) during batch_metrics.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from common import HERE, save

CHILD = r"""
import json, pickle, resource, sys, tracemalloc
sys.path.insert(0, {bench!r})
import common  # noqa: F401  (puts the repository first on sys.path)
from allocator.fast.batch import batch_metrics
from allocator.fast.monitor import CapabilityMonitor  # noqa: F401
from allocator.scene.scenario import load_scenario
from allocator.arms.states import build_samples
mode, rate, path = sys.argv[1], float(sys.argv[2]), sys.argv[3]
out = {{}}
if mode == "study":
    samples = build_samples(load_scenario(common.PAPER), rate)
    b = batch_metrics(samples)
    out["samples"] = len(samples)
elif mode == "dump":
    samples = build_samples(load_scenario(common.PAPER), rate)
    pickle.dump(samples, open(path, "wb"))
elif mode == "metrics_only":
    samples = pickle.load(open(path, "rb"))
    tracemalloc.start()
    b = batch_metrics(samples)
    out["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def run(mode: str, rate: float, path: str) -> dict:
    """One measurement in a fresh interpreter."""
    code = CHILD.format(bench=str(HERE))
    res = subprocess.run([sys.executable, "-c", code, mode, str(rate), path], check=True,
                         capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    """Run and print the measurements."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "samples.pkl")
        out = {"imports": run("imports", args.rate, path),
               "study": run("study", args.rate, path)}
        run("dump", args.rate, path)
        out["metrics_only"] = run("metrics_only", args.rate, path)
    for k, v in out.items():
        print(f"  {k:13s} " + ", ".join(f"{a} {b:.1f}" if isinstance(b, float) else f"{a} {b}"
                                        for a, b in v.items()))
    print(f"peak RSS of the full study: {out['study']['maxrss_mb']:.0f} MB "
          f"({out['study']['maxrss_mb'] - out['imports']['maxrss_mb']:.0f} MB above the imports)")
    print(f"written {save('memory', {'rate': args.rate, **out})}")


if __name__ == "__main__":
    main()
