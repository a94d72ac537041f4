"""Sweep throughput on Dask: 1 and 2 workers, the per-point overhead, a 1,000-point sweep.

    python bench/bench_sweep.py [--repeats 3] [--points 40] [--full-points 12] [--big 1000]

- throughput: points per second of one sweep of the paper scenario (mass × torque limit),
  on a `LocalCluster` of 1 and of 2 worker processes (started once, outside the timing),
  and in-process (``--workers 0``); interleaved, ratios within each repeat. Two kinds of
  point: ``closed`` (K0 and K1 only: the closed forms, ~0.1 s a point at 20 Hz) and
  ``full`` (every metric, λ* and the NLP included);
- per-point overhead: (wall of the sweep − Σ of the same points' `evaluate_point` called
  directly in this process) / points, for the in-process runner (part store and the three
  files) and for one Dask worker (scheduling, pickling, the part store);
- big: ``--big`` points of the paper scenario at 20 Hz (K0, K1) on 2 workers, as
  `allocator sweep` runs it: cluster start-up and the files included; wall time once.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
from pathlib import Path
from time import perf_counter

import numpy as np
from common import PAPER, fmt, interleaved, save, stats

from allocator.sweep import parse_sweep, run_sweep
from allocator.sweep.run import evaluate_point


def spec_of(n: int, metrics: list[str], rate: float):
    """A mass × torque-limit grid of about ``n`` points of the paper scenario."""
    a = max(1, int(math.sqrt(n)))
    b = math.ceil(n / a)
    data = {"scenario": PAPER.name, "metrics": metrics, "rate": rate, "axes": [
        {"key": "object.mass", "start": 1.0, "stop": 3.0, "num": a},
        {"key": "arms.*.torque_limit", "start": 0.9, "stop": 1.5, "num": b}]}
    return parse_sweep(data, base_dir=PAPER.parent, path="bench_sweep.toml")


def throughput(kind: str, spec, repeats: int, clients: dict, tmp: Path) -> dict:
    """Points per second in-process and on each client; overhead per point."""
    n = len(spec.points)
    variants = {"direct": lambda: [evaluate_point(spec, p) for p in spec.points],
                "workers=0": lambda: run_sweep(spec, tmp / "w0", workers=0)}
    for name, c in clients.items():
        variants[name] = lambda c=c, name=name: run_sweep(spec, tmp / name, client=c)
    times = interleaved(variants, repeats, warmup=True)
    out = {"points": n, "rate_hz": spec.rate, "metrics": list(spec.metrics)}
    for name, t in times.items():
        out[f"points_per_s_{name}"] = stats(n / t)
    out["speedup_2_over_1_workers"] = stats(times["workers=1"] / times["workers=2"])
    out["overhead_per_point_s_workers=0"] = stats((times["workers=0"] - times["direct"]) / n)
    out["overhead_per_point_s_workers=1"] = stats((times["workers=1"] - times["direct"]) / n)
    print(f"--- {kind}: {n} points at {spec.rate} Hz, metrics {', '.join(spec.metrics)}")
    for name, t in times.items():
        print(f"  {name:10s} {fmt(stats(n / t))} points/s")
    print(f"  2 workers / 1 worker: {fmt(out['speedup_2_over_1_workers'], unit='×')}")
    for w in ("0", "1"):
        print(f"  overhead per point, workers={w}: "
              f"{fmt(out[f'overhead_per_point_s_workers={w}'], 1e3, ' ms')}")
    return out


def main() -> None:
    """Run the three measurements and save bench/results/sweep.json."""
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--points", type=int, default=40, help="points of the closed-form sweep")
    p.add_argument("--full-points", type=int, default=12, help="points of the full sweep")
    p.add_argument("--big", type=int, default=1000, help="points of the big sweep (0: skip; "
                   "the results then go to sweep_throughput.json)")
    args = p.parse_args()
    from distributed import Client, LocalCluster

    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    result: dict = {}
    try:
        clusters = {f"workers={w}": LocalCluster(n_workers=w, threads_per_worker=1,
                                                 host="127.0.0.1",
                                                 dashboard_address="127.0.0.1:0")
                    for w in (1, 2)}
        clients = {k: Client(c) for k, c in clusters.items()}
        result["closed"] = throughput("closed", spec_of(args.points, ["K0", "K1"], 20.0),
                                      args.repeats, clients, tmp)
        result["full"] = throughput("full", spec_of(args.full_points, ["K1", "lambda_opt"],
                                                    5.0), args.repeats, clients, tmp)
        for k in clients:
            clients[k].close()
            clusters[k].close()
        if args.big:
            spec = spec_of(args.big, ["K0", "K1"], 20.0)
            t0 = perf_counter()
            res = run_sweep(spec, tmp / "big", workers=2)
            wall = perf_counter() - t0
            seconds = np.array([r["seconds"] for r in res.rows])
            result["big"] = {"points": len(spec.points), "rate_hz": 20.0,
                             "metrics": ["K0", "K1"], "workers": 2, "wall_s": wall,
                             "points_per_s": len(spec.points) / wall,
                             "point_seconds": stats(seconds), "counts": res.counts}
            print(f"--- big: {len(spec.points)} points at 20 Hz on 2 workers: {wall:.1f} s "
                  f"wall ({len(spec.points) / wall:.1f} points/s), per point "
                  f"{fmt(stats(seconds), 1e3, ' ms')}; {res.counts}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"wrote {save('sweep' if args.big else 'sweep_throughput', result)}")


if __name__ == "__main__":
    main()
