"""P3′ (K_beta_consistent): the branch and bound against its previous version and against IPOPT.

    python bench/bench_consistent.py [--rate 100] [--chunk 50] [--scenarios NAME ...]
                                     [--scenario-rate 20] [--scenario-chunk 5] [--misses [NAME ...]]

Cost, on the paper's trajectory at ``--rate`` as a study solves it (`p3_consistent_series`,
each sample warm from the last):
- ``now``: this version (in the plane its exact envelope, `consistent_plane`);
- ``cells``: this version's branch and bound everywhere (``search="cells"``);
- ``before``: `methods/consistent.py` at commit `BASELINE` (read from git), on the same
  samples: the version that cost ~93 % of a study.
``--scenarios``: the same comparison on other scenarios (e.g. ``tri_panda_tray``, where
the parameter u is 2-D), at ``--scenario-rate`` in chunks of ``--scenario-chunk``; there
the total time and LPs over every sample count too (`s_total_per_sample`), since a few
samples hold most of the cost.
``--agree``: the scenarios (at their own rate) on which both also run every sample, for
the largest |now − before| there (default ``dual_panda_box``).
The trajectory is cut into chunks of ``--chunk`` samples; each solves each chunk, in
rotating order, so that the machine's load hits them alike. Ratios are per chunk
(before / now), summarised by median and IQR; with them LPs and cells per sample, µs
per LP (chunk time / LPs) and µs per cell (chunk time / cells), and the largest
|now − before| (both are certified to a gap of 1e-9, so it is ≤ 2e-9).

``--misses [NAME ...]``: on each scenario (default the three) at its own rate, IPOPT
against the global optimum (`p3_consistent_series`): single start (the study's path
before the global solver: each sample from the previous sample's α, β, the first from
``prop``) and multi-start (`nlp.default_starts`, 9 starts per sample). How many samples
IPOPT misses the global optimum by more than 1e-9, the largest miss (absolute, relative,
at which t), the means both ways and the certified gaps.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import subprocess
import sys
from time import perf_counter
from types import ModuleType

import numpy as np
from common import RESULTS, ROOT, fmt, save, stats

from allocator.methods.consistent import p3_consistent_series
from allocator.methods.nlp import Start, default_starts, solve_p3_consistent

BASELINE = "14e9ed3"  # the P3′ measured before its warm start (~146 µs a cell, 28.5 cells)
MISS_TOL = 1e-9  # Σk by which IPOPT counts as missing the global optimum


def before_module(commit: str = BASELINE) -> ModuleType:
    """`allocator.methods.consistent` as it was at ``commit``, importable beside today's."""
    src = subprocess.run(["git", "-C", str(ROOT), "show",
                          f"{commit}:allocator/methods/consistent.py"],
                         check=True, capture_output=True, text=True).stdout
    # its DAQP settings moved to the LP layer since
    src = src.replace("from ..fast.lp import DAQP_SETTINGS, EQUALITY",
                      "from ..solvers.daqp_ import EQUALITY\n"
                      "        from ..solvers.warm import DAQP_SETTINGS")
    name = "allocator.methods._consistent_before"
    spec = importlib.util.spec_from_loader(name, loader=None)
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "allocator.methods"
    sys.modules[name] = mod
    exec(compile(src, f"<consistent.py at {commit}>", "exec"), mod.__dict__)
    return mod


def samples_of(name: str, rate: float | None = None):
    """The Samples of ``problems/<name>.toml`` (at ``rate``, else the scenario's own)."""
    from allocator.arms.states import build_samples
    from allocator.scene.scenario import load_scenario

    return build_samples(load_scenario(ROOT / "problems" / f"{name}.toml"), rate)


def chunk(samples, start: int, stop: int):
    """Samples start … stop − 1 as a `Samples`."""
    from allocator.sample import Samples

    sl = slice(start, stop)
    return Samples(t=samples.t[sl], wrench_object=samples.wrench_object[sl],
                   grasp_offsets=samples.grasp_offsets[sl],
                   jacobians=tuple(J[sl] for J in samples.jacobians),
                   tau_bias=tuple(b[sl] for b in samples.tau_bias), tau_max=samples.tau_max,
                   arm_names=samples.arm_names)


def cost(samples, size: int, commit: str, cells: bool = True) -> dict:
    """Per-chunk cost of the series now and at ``commit``, interleaved (rotating order).

    ``cells``: also this version's branch and bound everywhere (``search="cells"``), the
    plane's method before its exact envelope.
    """
    old = before_module(commit)
    runs = {"now": p3_consistent_series, "before": old.p3_consistent_series}
    if cells:
        runs["cells"] = functools.partial(p3_consistent_series, search="cells")
    names = list(runs)
    first = chunk(samples, 0, min(3, len(samples)))
    for f in runs.values():  # warm-up: imports, first LPs
        f(first)
    per: dict[str, dict[str, list[float]]] = {n: {"s": [], "lps": [], "cells": [], "n": []}
                                             for n in names}
    values = {n: [] for n in names}
    certified = {n: 0 for n in names}
    for j, start in enumerate(range(0, len(samples), size)):
        sub = chunk(samples, start, min(start + size, len(samples)))
        for name in names[j % len(names):] + names[:j % len(names)]:
            t0 = perf_counter()
            ser = runs[name](sub)
            dt = perf_counter() - t0
            per[name]["s"].append(dt)
            per[name]["n"].append(len(sub))
            per[name]["lps"].append(float(np.sum(ser.n_lps)))
            n_cells = getattr(ser, "n_cells", None)  # the baseline's series has no n_cells
            per[name]["cells"].append(float(np.sum(n_cells)) if n_cells is not None
                                      else np.nan)
            values[name].append(ser.value)
            certified[name] += int(np.sum(ser.certified))
    out: dict = {"samples": len(samples), "chunk": size, "baseline": commit}
    for name in names:
        p = {k: np.array(v) for k, v in per[name].items()}
        out[name] = {
            "s_per_sample": stats(p["s"] / p["n"]),
            "s_total_per_sample": float(p["s"].sum() / p["n"].sum()),
            "lps_per_sample": float(p["lps"].sum() / p["n"].sum()),
            "us_per_lp": stats(1e6 * p["s"] / p["lps"]),
            "certified": certified[name],
        }
        if np.isfinite(p["cells"]).all():
            out[name]["cells_per_sample"] = float(p["cells"].sum() / p["n"].sum())
            if np.all(p["cells"] > 0):
                out[name]["us_per_cell"] = stats(1e6 * p["s"] / p["cells"])
    t_now = np.array(per["now"]["s"])
    t_before = np.array(per["before"]["s"])
    out["ratio_before_over_now"] = stats(t_before / t_now)
    out["ratio_total_before_over_now"] = float(t_before.sum() / t_now.sum())
    if cells:
        out["ratio_cells_over_now"] = stats(np.array(per["cells"]["s"]) / t_now)
    v = {n: np.concatenate(values[n]) for n in names}
    out["max_abs_now_minus_before"] = float(np.nanmax(np.abs(v["now"] - v["before"])))
    if cells:
        out["max_abs_now_minus_cells"] = float(np.nanmax(np.abs(v["now"] - v["cells"])))
    out["_values"] = v
    return out


def agreement(name: str, commit: str) -> dict:
    """Now against ``commit`` on every sample of ``problems/<name>.toml`` at its own rate."""
    old = before_module(commit)
    samples = samples_of(name)
    now, before = p3_consistent_series(samples), old.p3_consistent_series(samples)
    return {"samples": len(samples),
            "max_abs_now_minus_before": float(np.nanmax(np.abs(now.value - before.value))),
            "certified_now": int(np.sum(now.certified)),
            "certified_before": int(np.sum(before.certified)),
            "same_status": bool(tuple(now.status) == tuple(before.status))}


def ipopt_series(samples, multi: bool) -> np.ndarray:
    """IPOPT's P3′ at every sample: multi-start, or one start continued from the last."""
    values = np.full(len(samples), np.nan)
    prev: tuple[np.ndarray, np.ndarray] | None = None
    for s in range(len(samples)):
        smp = samples[s]
        if multi:
            r = solve_p3_consistent(smp)
        else:
            starts = ([Start("previous", prev[0], prev[1])] if prev is not None
                      else default_starts(smp)[:1])
            r = solve_p3_consistent(smp, starts=starts)
        values[s] = r.value
        if np.all(np.isfinite(r.alpha)) and np.all(np.isfinite(r.beta)):
            prev = (r.alpha, r.beta)
    return values


def misses(name: str) -> dict:
    """IPOPT (single start and multi-start) against the global optimum at every sample."""
    samples = samples_of(name)
    t0 = perf_counter()
    glob = p3_consistent_series(samples)
    out: dict = {"samples": len(samples),
                 "global_s_per_sample": (perf_counter() - t0) / len(samples),
                 "global_min": float(np.nanmin(glob.value)),
                 "global_mean": float(np.nanmean(glob.value)),
                 "n_certified": int(glob.certified.sum()), "max_gap": float(np.nanmax(glob.gap)),
                 "n_lps_median": float(np.median(glob.n_lps)), "n_lps_max": int(glob.n_lps.max())}
    for mode, multi in (("single", False), ("multi", True)):
        t0 = perf_counter()
        ipopt = ipopt_series(samples, multi)
        dt = perf_counter() - t0
        miss = glob.value - ipopt
        worst = int(np.nanargmax(miss))
        out[mode] = {
            "s_per_sample": dt / len(samples),
            "n_missed": int(np.sum(miss > MISS_TOL)),
            "largest_miss": float(miss[worst]),
            "largest_miss_relative": float(miss[worst] / glob.value[worst]),
            "largest_miss_t": float(samples.t[worst]),
            "global_below_ipopt_max": float(max(0.0, -np.nanmin(miss))),
            "ipopt_min": float(np.nanmin(ipopt)), "ipopt_mean": float(np.nanmean(ipopt)),
            "missed_t": [float(x) for x in samples.t[miss > MISS_TOL]],
            "ratio_ipopt_over_global": dt / out["global_s_per_sample"] / len(samples),
        }
    return out


def main() -> None:
    """Measure the cost (and, with --misses, IPOPT's misses); save bench/results/consistent.json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--chunk", type=int, default=50)
    ap.add_argument("--baseline", default=BASELINE)
    ap.add_argument("--misses", nargs="*", default=None,
                    help="IPOPT against the global optimum on these scenarios (default the three)")
    ap.add_argument("--agree", nargs="*", default=["dual_panda_box"],
                    help="scenarios on which now and before must agree at every sample")
    ap.add_argument("--scenarios", nargs="*", default=[],
                    help="scenarios on which now and before are also costed (e.g. tri_panda_tray)")
    ap.add_argument("--scenario-rate", type=float, default=20.0)
    ap.add_argument("--scenario-chunk", type=int, default=5)
    args = ap.parse_args()
    out: dict = {}
    paper = samples_of("paper_omx4", args.rate)
    out["cost"] = c = cost(paper, args.chunk, args.baseline)
    c.pop("_values")
    print(f"P3′ on the paper trajectory at {args.rate:g} Hz ({c['samples']} samples, chunks of "
          f"{args.chunk}), now against {args.baseline}:")
    for n in ("before", "cells", "now"):
        r = c[n]
        cells = (f", {r['cells_per_sample']:.2f} cells/sample"
                 + (f", {fmt(r['us_per_cell'], 1, ' µs/cell')}" if "us_per_cell" in r else "")
                 if "cells_per_sample" in r else "")
        print(f"  {n:6s} {fmt(r['s_per_sample'], 1e3, ' ms/sample')}, "
              f"{r['lps_per_sample']:.2f} LPs/sample, {fmt(r['us_per_lp'], 1, ' µs/LP')}{cells}; "
              f"certified {r['certified']}")
    print(f"  before / now {fmt(c['ratio_before_over_now'], 1, '×')}; cells / now "
          f"{fmt(c['ratio_cells_over_now'], 1, '×')}; max |now − before| "
          f"{c['max_abs_now_minus_before']:.2g}, |now − cells| {c['max_abs_now_minus_cells']:.2g}")
    out["scenarios"] = {}
    for name in args.scenarios:
        sc = out["scenarios"][name] = cost(samples_of(name, args.scenario_rate),
                                           args.scenario_chunk, args.baseline, cells=False)
        sc["rate"] = args.scenario_rate
        # the HiGHS-only engine (every LP by simplex) as the referee of both
        ref = p3_consistent_series(samples_of(name, args.scenario_rate), engine="highs")
        for n, v in sc.pop("_values").items():
            sc[f"max_abs_{n}_minus_highs"] = float(np.nanmax(np.abs(v - ref.value)))
        sc["certified_highs"] = int(np.sum(ref.certified))
        print(f"P3′ on {name} at {args.scenario_rate:g} Hz ({sc['samples']} samples, chunks of "
              f"{args.scenario_chunk}):")
        for n in ("before", "now"):
            r = sc[n]
            print(f"  {n:6s} {fmt(r['s_per_sample'], 1e3, ' ms/sample')} (all samples "
                  f"{1e3 * r['s_total_per_sample']:.2f} ms/sample), "
                  f"{r['lps_per_sample']:.1f} LPs/sample; certified {r['certified']}")
        print(f"  before / now {fmt(sc['ratio_before_over_now'], 1, '×')} per chunk, "
              f"{sc['ratio_total_before_over_now']:.2f}× in all; max |now − before| "
              f"{sc['max_abs_now_minus_before']:.2g}; against the HiGHS-only engine (certified "
              f"{sc['certified_highs']}): now {sc['max_abs_now_minus_highs']:.2g}, before "
              f"{sc['max_abs_before_minus_highs']:.2g}")
    out["agreement"] = {}
    for name in args.agree:
        a = out["agreement"][name] = agreement(name, args.baseline)
        print(f"  {name}: {a['samples']} samples, max |now − before| "
              f"{a['max_abs_now_minus_before']:.2g}, certified {a['certified_now']} "
              f"(before {a['certified_before']}), same statuses {a['same_status']}")
    figures = {"p3_speedup": f"{c['ratio_before_over_now']['median']:.1f}×",
               "p3_lps_per_sample": f"{c['now']['lps_per_sample']:.1f}",
               "p3_lps_per_sample_before": f"{c['before']['lps_per_sample']:.1f}"}
    if args.misses is not None:
        out["misses"] = {}
        for name in args.misses or ["paper_omx4", "dual_panda_box", "tri_panda_tray"]:
            m = out["misses"][name] = misses(name)
            print(f"{name}: {m['samples']} samples; global certified {m['n_certified']}, max gap "
                  f"{m['max_gap']:.2g}, LPs median {m['n_lps_median']:g}, max {m['n_lps_max']}")
            for mode in ("single", "multi"):
                r = m[mode]
                print(f"  IPOPT {mode:6s}: misses {r['n_missed']} by > {MISS_TOL:g}; largest "
                      f"{r['largest_miss']:.6g} ({100 * r['largest_miss_relative']:.4g} %) at "
                      f"t = {r['largest_miss_t']:.4g} s; mean {r['ipopt_mean']:.6f} vs global "
                      f"{m['global_mean']:.6f}; {r['ratio_ipopt_over_global']:.1f}× the "
                      f"global solver's time")
    else:  # keep the last run's miss counts
        previous = RESULTS / "consistent.json"
        if previous.exists():
            kept = json.loads(previous.read_text())
            if kept.get("misses"):
                out["misses"] = kept["misses"]
    if out.get("misses"):
        pm = out["misses"].get("paper_omx4")
        if pm and "single" in pm:
            figures["ipopt_single_misses"] = str(pm["single"]["n_missed"])
            figures["ipopt_multi_misses"] = str(pm["multi"]["n_missed"])
    print("saved", save("consistent", {**out, "figures": figures}))


if __name__ == "__main__":
    main()
