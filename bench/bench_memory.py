"""Peak memory: the full paper study at 1 kHz (10,001 samples), a sweep's client, the CLI.

    python bench/bench_memory.py [--rate 1000]
    python bench/bench_memory.py --sweep [--points 2000 20000 100000]
    python bench/bench_memory.py --cli [--rates 10 1999.9 19999]

``--cli`` (bench/results/memory_cli.json): the user's command itself, ``allocator study
paper_omx4 --rate R --out <tmp>`` in a fresh process for each rate (19,999 Hz: 199,991
samples, every method and the single failures, the files written), its peak resident set
size (``VmHWM`` of the child, by ``resource.getrusage(RUSAGE_CHILDREN)``) and wall time;
the growth per 10⁵ samples between the first and the last rate.

Each measurement runs in a fresh subprocess and reports its peak resident set size
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``):
- ``imports``: Python with the library and its solvers imported, nothing computed;
- ``study``: build_samples(scenario, rate) and then batch_metrics on the result;
- ``metrics_only``: batch_metrics on samples loaded from a file written beforehand.
For the metrics it also reports tracemalloc's peak of Python-level allocations
(numpy arrays included) during batch_metrics.

``--sweep`` (bench/results/memory_sweep.json): the client's memory of `run_sweep` alone,
without the studies: each point is a stand-in row (`stand_in_row`, no study), so a
sweep of 10⁵ points takes about a minute and what grows is the runner's (the part
store, the final table, sweep.json and the picture) and Dask's. For each number of
points (the paper's mass × torque-limit grid of `bench_sweep.spec_of`, 64 points per
task), in-process (``workers=0``) and on a LocalCluster of 2 worker processes started
by `allocator.sweep.run.dask_client` (its scheduler runs in the client process, as for
`allocator sweep`), in a fresh subprocess: the peak RSS after the imports and the
cluster's start, before the final files, and at the end, and the growth per 10⁴ points
between the smallest and the largest sweep.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from common import HERE, PAPER, save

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


SWEEP_CHILD = r"""
import json, sys, tempfile
sys.path.insert(0, {bench!r})
import bench_memory, bench_sweep
from allocator.sweep import run, run_sweep
from allocator.sweep import outputs

def peak_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024

def main():
    n, where = int(sys.argv[1]), sys.argv[2]
    spec = bench_sweep.spec_of(n, rate=5.0)
    out = {{"points": len(spec.points), "where": where}}
    write = outputs.write_streamed
    def marked(*args, **kwargs):
        out["peak_before_files_mb"] = peak_mb()
        return write(*args, **kwargs)
    outputs.write_streamed = marked
    with tempfile.TemporaryDirectory() as tmp:
        if where == "dask":
            with run.dask_client(2, None) as client:
                out["peak_start_mb"] = peak_mb()
                run_sweep(spec, tmp, client=client, evaluate=bench_memory.stand_in_row)
        else:
            out["peak_start_mb"] = peak_mb()
            run_sweep(spec, tmp, workers=0, evaluate=bench_memory.stand_in_row)
    out["peak_mb"] = peak_mb()
    print(json.dumps(out))

if __name__ == "__main__":
    main()
"""


def stand_in_row(spec, point):
    """A point's row without its study (K0_min = mass × torque limit); a few µs."""
    from allocator.sweep.run import failed_row

    row = failed_row(spec, point, "ok", "")
    v = point.as_dict()
    row.update(K0_min=v["object.mass"] * v["arms.*.torque_limit"], reason="", seconds=0.0)
    return row


def sweep_memory(points: list[int]) -> dict:
    """The client's peaks for each number of points, in-process and on Dask."""
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "sweep_child.py"  # a file: Dask's spawned workers import it
        script.write_text(SWEEP_CHILD.format(bench=str(HERE)))
        out: dict = {}
        for where in ("in_process", "dask"):
            runs = []
            for n in points:
                res = subprocess.run([sys.executable, str(script), str(n), where], check=True,
                                     capture_output=True, text=True)
                runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
                r = runs[-1]
                print(f"  {where:10s} {r['points']:7,d} points: peak {r['peak_mb']:.0f} MB "
                      f"(start {r['peak_start_mb']:.0f}, before the files "
                      f"{r['peak_before_files_mb']:.0f})")
            lo, hi = runs[0], runs[-1]
            per = 1e4 / max(hi["points"] - lo["points"], 1)
            out[where] = {"runs": runs,
                          "growth_mb_per_1e4_points": (hi["peak_mb"] - lo["peak_mb"]) * per,
                          "growth_before_files_mb_per_1e4_points":
                              (hi["peak_before_files_mb"] - lo["peak_before_files_mb"]) * per}
    return out


def run(mode: str, rate: float, path: str) -> dict:
    """One measurement in a fresh interpreter."""
    code = CHILD.format(bench=str(HERE))
    res = subprocess.run([sys.executable, "-c", code, mode, str(rate), path], check=True,
                         capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def cli_memory(rates: list[float]) -> dict:
    """Peak RSS [MB] and wall time [s] of `allocator study` at each rate, a process each."""
    import time

    runs = []
    for rate in rates:
        with tempfile.TemporaryDirectory() as tmp:
            code = ("import resource, subprocess, sys, json, time; t0 = time.perf_counter(); "
                    "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL, "
                    "stderr=subprocess.DEVNULL); print(json.dumps({'seconds': "
                    "time.perf_counter() - t0, 'maxrss_mb': resource.getrusage("
                    "resource.RUSAGE_CHILDREN).ru_maxrss / 1024}))")
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", code, sys.executable, "-m",
                                  "allocator.cli", "study", str(PAPER), "--rate",
                                  f"{rate:g}", "--out", str(Path(tmp) / "out")],
                                 check=True, capture_output=True, text=True)
            r = json.loads(res.stdout.strip().splitlines()[-1])
            with open(Path(tmp) / "out" / "summary.json") as f:
                r["samples"] = json.load(f)["n_samples"]
            r["rate_hz"] = rate
            runs.append(r)
            print(f"  {rate:9g} Hz: {r['samples']:7,d} samples, peak {r['maxrss_mb']:.0f} MB, "
                  f"{r['seconds']:.1f} s (wall {time.perf_counter() - t0:.1f} s)")
    lo, hi = runs[0], runs[-1]
    per = 1e5 / max(hi["samples"] - lo["samples"], 1)
    return {"runs": runs, "largest": hi,
            "growth_mb_per_1e5_samples": (hi["maxrss_mb"] - lo["maxrss_mb"]) * per}


def main() -> None:
    """Run and print the measurements."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--sweep", action="store_true", help="the memory of a sweep's client")
    ap.add_argument("--points", type=int, nargs="+", default=[2000, 20000, 100000])
    ap.add_argument("--cli", action="store_true", help="`allocator study` itself, per rate")
    ap.add_argument("--rates", type=float, nargs="+", default=[10.0, 1999.9, 19999.0])
    args = ap.parse_args()
    if args.cli:
        res = cli_memory(args.rates)
        print(f"largest: {res['largest']['samples']:,d} samples, peak "
              f"{res['largest']['maxrss_mb']:.0f} MB; "
              f"{res['growth_mb_per_1e5_samples']:+.0f} MB per 10^5 samples")
        print(f"written {save('memory_cli', {'rates': args.rates, **res})}")
        return
    if args.sweep:
        res = sweep_memory(args.points)
        for where, r in res.items():
            print(f"{where}: {r['growth_mb_per_1e4_points']:+.2f} MB per 10^4 points "
                  f"({r['growth_before_files_mb_per_1e4_points']:+.2f} before the files)")
        print(f"written {save('memory_sweep', {'points': args.points, **res})}")
        return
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
