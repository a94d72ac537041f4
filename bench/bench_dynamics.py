"""Arm states along the trajectory: the fast `build_samples` against the reference tracker.

    python bench/bench_dynamics.py [--repeats 5] [--big 200000] [--skip-big] [--streams-only]

- ``paper``: `build_samples(paper, rate=1000)` (10,001 samples, 4 planar arms), the
  reference (`engine="reference"`: IK, rates and RNEA per arm per sample through
  Pinocchio) against the fast path, interleaved, arms built once, both warmed up;
  per-sample cost and the ratio within each repeat.
- ``panda``: the same on `dual_panda_box` at its own rate (201 samples, two 7-DoF
  Pandas on their posture rule, whose IK stays sequential).
- ``cold``: the first fast call in a fresh process (imports adam, builds and maps
  the CasADi functions) at 1 kHz, in a subprocess.
- ``imports``: the peak RSS of a fresh process that only imports (the baseline);
- ``stream``: `iter_samples` over 1e5 and ``--big`` samples of the paper circle
  (rates 1e4 and 1e5 Hz), each in a fresh subprocess: wall time, peak resident set
  size (``ru_maxrss``) and, for 1e5, tracemalloc's peak; the chunks are dropped as
  they come, as a streaming study would after writing its columns.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np
from common import HERE, PAPER, ROOT, fmt, interleaved, ratio, save, stats

CHILD = r"""
import json, resource, sys, time, tracemalloc
sys.path.insert(0, {bench!r})
import common  # noqa: F401  (puts the repository first on sys.path)
from allocator.arms.states import build_samples, load_arms
from allocator.arms.stream import iter_samples
from allocator.scene.scenario import load_scenario
mode, rate, chunk, trace = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
s = load_scenario(common.PAPER)
out = {{}}
if mode == "imports":
    import adam.casadi  # noqa: F401  (what the fast path imports on first use)
    out["samples"] = 0
elif mode == "cold":
    t0 = time.perf_counter()
    S = build_samples(s, rate)
    out["seconds"] = time.perf_counter() - t0
    out["samples"] = len(S)
else:
    arms = load_arms(s)
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    n, check = 0, 0.0
    for c in iter_samples(s, rate, chunk=chunk, arms=arms):
        n += len(c)
        check += float(c.tau_bias[0].sum())
    out["seconds"] = time.perf_counter() - t0
    out["samples"] = n
    if trace:
        out["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def child(mode: str, rate: float, chunk: int = 10_000, trace: bool = False) -> dict:
    """One measurement in a fresh interpreter."""
    code = CHILD.format(bench=str(HERE))
    res = subprocess.run([sys.executable, "-c", code, mode, str(rate), str(chunk),
                          "1" if trace else "0"], check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def pair(path, rate: float | None, repeats: int) -> dict:
    """Interleaved reference and fast `build_samples` on one scenario, arms built once."""
    from allocator.arms.states import build_samples, load_arms
    from allocator.scene.scenario import load_scenario

    s = load_scenario(path)
    arms = load_arms(s)
    n = len(build_samples(s, rate, arms=arms))
    times = interleaved({
        "reference": lambda: build_samples(s, rate, arms=arms, engine="reference"),
        "fast": lambda: build_samples(s, rate, arms=arms),
    }, repeats)
    ref = build_samples(s, rate, arms=arms, engine="reference")
    fast = build_samples(s, rate, arms=arms)
    gap = max(float(np.abs(a - b).max()) for f in ("q", "dq", "ddq", "jacobians", "tau_bias")
              for a, b in zip(getattr(ref, f), getattr(fast, f)))
    return {"samples": n, "arms": len(arms),
            "per_sample_us": {k: stats(v / n * 1e6) for k, v in times.items()},
            "total_s": {k: stats(v) for k, v in times.items()},
            "ratio_reference_over_fast": ratio(times, "reference", "fast"),
            "max_abs_gap_to_shipped_reference": gap}


def main() -> None:
    """Run every part, print the figures and write bench/results/dynamics.json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--big", type=int, default=200_000, help="samples of the big stream "
                    "(at most the loader's cap, MAX_SAMPLES)")
    ap.add_argument("--skip-big", action="store_true")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: paper at 100 Hz, one stream of 10,001 samples, no big one")
    ap.add_argument("--streams-only", action="store_true",
                    help="only the streams, the big one traced too; writes dynamics_streams.json")
    args = ap.parse_args()
    out: dict = {"repeats": args.repeats}
    if args.streams_only:
        out["stream"] = {}
        for n in (100_000, args.big):
            r = child("stream", n / 10.0, trace=True)
            r["per_sample_us"] = r["seconds"] / r["samples"] * 1e6
            out["stream"][str(n)] = r
            print(f"stream {r['samples']} samples traced: {r['seconds']:.1f} s, peak RSS "
                  f"{r['maxrss_mb']:.0f} MB, tracemalloc peak {r['tracemalloc_peak_mb']:.1f} MB")
        print(f"wrote {save('dynamics_streams', out)}")
        return

    out["quick"] = args.quick
    out["paper"] = pair(PAPER, 100.0 if args.quick else 1000.0, args.repeats)
    out["panda"] = pair(ROOT / "problems" / "dual_panda_box.toml", None, args.repeats)
    for name in ("paper", "panda"):
        r = out[name]
        print(f"{name}: {r['samples']} samples, {r['arms']} arms")
        for k, v in r["per_sample_us"].items():
            print(f"  {k:9s} {fmt(v, unit=' µs')} per sample")
        print(f"  ratio     {fmt(r['ratio_reference_over_fast'], unit='×')}")
        print(f"  largest |fast − shipped reference| {r['max_abs_gap_to_shipped_reference']:.2g}")

    out["cold"] = child("cold", 1000.0)
    print(f"cold first call at 1 kHz: {out['cold']['seconds']:.2f} s "
          f"({out['cold']['samples']} samples, imports and CasADi builds included)")

    out["imports"] = child("imports", 1000.0)
    print(f"imports only (library, adam): peak RSS {out['imports']['maxrss_mb']:.0f} MB")
    out["stream"] = {}
    sizes = [10_000] if args.quick else [100_000] + ([] if args.skip_big else [args.big])
    for n in sizes:
        rate = (n - 0) / 10.0  # [Hz] over the paper's 10 s: n + 1 samples
        r = child("stream", rate, trace=(n == sizes[0]))
        r["per_sample_us"] = r["seconds"] / r["samples"] * 1e6
        out["stream"][str(n)] = r
        extra = (f", tracemalloc peak {r['tracemalloc_peak_mb']:.1f} MB"
                 if "tracemalloc_peak_mb" in r else "")
        print(f"stream {r['samples']} samples in chunks of 10,000: {r['seconds']:.1f} s "
              f"({r['per_sample_us']:.1f} µs per sample), peak RSS {r['maxrss_mb']:.0f} MB"
              f"{extra}")
    if not (args.skip_big or args.quick):  # the time alone, without tracemalloc, for 1e5 too
        r = child("stream", 100_000 / 10.0)
        out["stream"]["100000_untraced"] = r
        print(f"stream {r['samples']} samples untraced: {r['seconds']:.1f} s, "
              f"peak RSS {r['maxrss_mb']:.0f} MB")
    print(f"wrote {save('dynamics', out)}")


if __name__ == "__main__":
    main()
