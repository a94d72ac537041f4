"""P3′ (K_beta_consistent): the global branch and bound against IPOPT, time and value.

    python bench/bench_consistent.py [--every 10] [--misses] [--scenarios paper_omx4 ...]

Time (paper scenario, every ``every``-th sample, one `Sample` each, interleaved per
sample so that the machine's load hits the variants alike):
- ``ipopt``: `methods.nlp.solve_p3_consistent` with its default multi-start;
- ``global``: `methods.consistent.p3_consistent`, DAQP bounds + HiGHS points, started
  from the previous timed sample's μ and reusing one HiGHS instance (as
  `p3_consistent_series` does; the timed samples are ``every`` apart, so the start
  is farther off than along the trajectory);
- ``global_highs``: the same with ``engine="highs"`` (HiGHS' simplex only).
Ratios are per sample (ipopt / global), summarised by median and IQR.

``--misses``: on each scenario at its own rate, the current study path
(`methods.registry.series(..., methods=("K_beta_consistent",))`, IPOPT with
continuation) against `p3_consistent_series`: how many samples IPOPT misses the
global optimum by more than 1e-9, the largest miss (absolute, relative, at which t),
min and mean of K_beta_consistent both ways, and the certified gaps.
"""

from __future__ import annotations

import argparse
from time import perf_counter

import numpy as np
from common import RESULTS, ROOT, fmt, save, stats

from allocator.methods.consistent import (
    HIGHS_OPTIONS,
    _new_highs,
    p3_consistent,
    p3_consistent_series,
)
from allocator.methods.nlp import solve_p3_consistent

MISS_TOL = 1e-9  # Σk by which IPOPT counts as missing the global optimum


def samples_of(name: str):
    """The Samples of ``problems/<name>.toml`` at the scenario's own rate."""
    from allocator.arms.states import build_samples
    from allocator.scene.scenario import load_scenario

    return build_samples(load_scenario(ROOT / "problems" / f"{name}.toml"))


def time_per_sample(samples, every: int) -> dict:
    """Per-sample wall times of the three variants, interleaved (rotating order)."""
    index = np.arange(0, len(samples), every)
    names = ("ipopt", "global", "global_highs")
    times = {n: [] for n in names}
    values = {n: [] for n in names}
    mu_prev = {"global": None, "global_highs": None}
    highs = _new_highs(HIGHS_OPTIONS)  # one HiGHS instance reused, as p3_consistent_series does
    solve_p3_consistent(samples[0])  # warm-up: build the NLP
    p3_consistent(samples[0], highs=highs)
    for j, s in enumerate(index):
        smp = samples[int(s)]
        for name in names[j % 3:] + names[:j % 3]:
            t0 = perf_counter()
            if name == "ipopt":
                v = solve_p3_consistent(smp).value
            else:
                r = p3_consistent(smp, mu_start=mu_prev[name], highs=highs,
                                  engine="daqp" if name == "global" else "highs")
                mu_prev[name], v = r.mu, r.value
            times[name].append(perf_counter() - t0)
            values[name].append(v)
    t = {n: np.array(v) for n, v in times.items()}
    out = {"samples": int(index.size), "every": every}
    for n in names:
        out[f"{n}_s"] = stats(t[n])
    out["ratio_ipopt_over_global"] = stats(t["ipopt"] / t["global"])
    out["ratio_ipopt_over_global_highs"] = stats(t["ipopt"] / t["global_highs"])
    v = {n: np.array(x) for n, x in values.items()}
    out["global_minus_ipopt_min"] = float(np.min(v["global"] - v["ipopt"]))
    out["global_daqp_vs_highs_max_abs"] = float(np.max(np.abs(v["global"] - v["global_highs"])))
    return out


def misses(name: str) -> dict:
    """IPOPT's study path against the global optimum at every sample of one scenario."""
    from allocator.methods.registry import series

    samples = samples_of(name)
    t0 = perf_counter()
    ipopt = series(samples, methods=("K_beta_consistent",))["K_beta_consistent"].value
    t_ipopt = perf_counter() - t0
    t0 = perf_counter()
    glob = p3_consistent_series(samples)
    t_global = perf_counter() - t0
    miss = glob.value - ipopt
    worst = int(np.nanargmax(miss))
    return {
        "samples": len(samples),
        "n_missed": int(np.sum(miss > MISS_TOL)),
        "largest_miss": float(miss[worst]),
        "largest_miss_relative": float(miss[worst] / glob.value[worst]),
        "largest_miss_t": float(samples.t[worst]),
        "global_below_ipopt_max": float(max(0.0, -np.nanmin(miss))),
        "ipopt_min": float(np.nanmin(ipopt)), "ipopt_mean": float(np.nanmean(ipopt)),
        "global_min": float(np.nanmin(glob.value)), "global_mean": float(np.nanmean(glob.value)),
        "n_certified": int(glob.certified.sum()), "max_gap": float(np.nanmax(glob.gap)),
        "n_lps_median": float(np.median(glob.n_lps)), "n_lps_max": int(glob.n_lps.max()),
        "series_ipopt_s_per_sample": t_ipopt / len(samples),
        "series_global_s_per_sample": t_global / len(samples),
        "missed_t": [float(x) for x in samples.t[miss > MISS_TOL]],
    }


def main() -> None:
    """Time the variants, optionally count IPOPT's misses, save bench/results/consistent.json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--misses", action="store_true")
    ap.add_argument("--scenarios", nargs="*",
                    default=["paper_omx4", "dual_panda_box", "tri_panda_tray"])
    args = ap.parse_args()
    out: dict = {}
    paper = samples_of("paper_omx4")
    out["time"] = tm = time_per_sample(paper, args.every)
    print(f"P3′ per sample on the paper trajectory ({tm['samples']} samples, every "
          f"{args.every}):")
    for n in ("ipopt", "global", "global_highs"):
        print(f"  {n:13s} {fmt(tm[f'{n}_s'], 1e3, ' ms')}")
    print(f"  ipopt / global       {fmt(tm['ratio_ipopt_over_global'], 1, '×')}")
    print(f"  ipopt / global_highs {fmt(tm['ratio_ipopt_over_global_highs'], 1, '×')}")
    print(f"  min(global − ipopt) {tm['global_minus_ipopt_min']:.3g}, "
          f"max |daqp − highs| {tm['global_daqp_vs_highs_max_abs']:.3g}")
    if args.misses:
        out["misses"] = {}
        for name in args.scenarios:
            m = out["misses"][name] = misses(name)
            print(f"{name}: {m['samples']} samples, IPOPT misses {m['n_missed']} by > "
                  f"{MISS_TOL:g}; largest {m['largest_miss']:.6g} "
                  f"({100 * m['largest_miss_relative']:.4g} %) at t = {m['largest_miss_t']:.4g} s;"
                  f" K_beta_consistent min/mean IPOPT {m['ipopt_min']:.6f}/{m['ipopt_mean']:.6f},"
                  f" global {m['global_min']:.6f}/{m['global_mean']:.6f}; certified "
                  f"{m['n_certified']}, max gap {m['max_gap']:.2g}; LPs median "
                  f"{m['n_lps_median']:g}, max {m['n_lps_max']}")
    previous = RESULTS / "consistent.json"
    if not args.misses and previous.exists():  # keep the last run's miss counts
        import json

        kept = json.loads(previous.read_text()).get("misses")
        if kept:
            out["misses"] = kept
    print("saved", save("consistent", out))


if __name__ == "__main__":
    main()
