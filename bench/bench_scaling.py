"""How the cost grows with the number of arms N and with the number of samples.

    python bench/bench_scaling.py [--repeats 5] [--ticks 200] [--replot]

- per tick, N ∈ {2, 4, 8, 16, 32}, planar ring (d = 3, 3 joints per arm) and spatial
  (d = 6, 7 joints per arm), synthetic smooth motions at 1 kHz (common.ring_team):
  every metric (`CapabilityMonitor.tick`) and λ* alone (`.lambda_opt`), with the LP
  engine ``auto`` (the default), ``daqp`` (dense) and ``highs`` (sparse);
- per trajectory, S ∈ {100, 1000, 10000, 30000} samples, 4 arms: `batch_metrics`;
- where DAQP's time goes on P4 as N grows (update of the dense data against the solve).
Writes bench/scaling.png (cost against N and against S) and bench/results/scaling.json.
"""

from __future__ import annotations

import argparse
import json
from time import perf_counter

import numpy as np
from common import HERE, RESULTS, fmt, interleaved, ring_team, save, stats

from allocator.fast.batch import batch_metrics
from allocator.fast.monitor import CapabilityMonitor

ARMS = (2, 4, 8, 16, 32)
SAMPLES = (100, 1000, 10000, 30000)
BACKENDS = ("auto", "daqp", "highs")  # the warm LPs' solver backend


def slopes(ns, costs) -> list[float]:
    """Local log-log slopes d log(cost) / d log(N) between consecutive points."""
    return [float(np.log(c2 / c1) / np.log(n2 / n1))
            for n1, n2, c1, c2 in zip(ns, ns[1:], costs, costs[1:], strict=False)]


def per_tick(d: int, ticks: int, repeats: int) -> dict:
    """Cost per tick on every backend, for each N."""
    out: dict = {}
    for N in ARMS:
        samples = ring_team(N, d, ticks, seed=N)
        seq = [samples[k] for k in range(ticks)]
        variants = {}
        for eng in BACKENDS:
            mon = CapabilityMonitor(samples.tau_max, d, backend=eng)
            variants[f"tick_{eng}"] = lambda m=mon, seq=seq: [m.tick(s) for s in seq]
            mon2 = CapabilityMonitor(samples.tau_max, d, backend=eng)
            variants[f"lambda_{eng}"] = lambda m=mon2, seq=seq: [m.lambda_opt(s) for s in seq]
        times = interleaved(variants, repeats)
        out[N] = {k: stats(v / ticks) for k, v in times.items()}
        print(f"  d={d} N={N:2d}: " + ", ".join(
            f"{k} {s['median'] * 1e6:.0f}" for k, s in out[N].items()) + " µs")
    return out


def daqp_split(d: int, ticks: int = 50) -> dict:
    """Where DAQP's time goes on P4 (the profile behind the dense engine's growth).

    ``update``: daqp.Model.update with the new A and bounds (DAQP refactors its dense
    data, O(n³)); ``solve``: the warm re-solve after it; ``bounds_only``: an update of
    the bounds alone, for comparison. µs per call, best of 3 passes.
    """
    import daqp  # noqa: F401

    from allocator.fast.lp import DaqpEngine, P4Data
    from allocator.fast.stacked import stack, team_of

    out = {}
    for N in ARMS:
        samples = ring_team(N, d, ticks, seed=N)
        data = P4Data(team_of(samples), ticks)
        data.fill(stack(samples))
        eng = DaqpEngine(data)
        eng.solve(0)
        m = eng._model

        def best(f):
            runs = []
            for _ in range(3):
                t0 = perf_counter()
                for k in range(ticks):
                    f(k)
                runs.append((perf_counter() - t0) / ticks * 1e6)
            return min(runs)

        up = best(lambda k, m=m, dt=data: m.update(A=dt.A[k], bupper=dt.bu[k], blower=dt.bl[k]))
        sol = best(lambda k, m=m: m.solve())
        bnd = best(lambda k, m=m, dt=data: m.update(bupper=dt.bu[k], blower=dt.bl[k]))
        out[N] = {"n": data.n, "m": data.m, "update_us": up, "solve_us": sol,
                  "bounds_only_us": bnd}
        print(f"  d={d} N={N:2d} (n={data.n}, m={data.m}): update {up:.0f} µs, "
              f"warm solve {sol:.0f} µs, bounds-only update {bnd:.0f} µs")
    return out


def per_trajectory(d: int, repeats: int) -> dict:
    """Cost of `batch_metrics` for each number of samples."""
    out = {}
    for S in SAMPLES:
        samples = ring_team(4, d, S, seed=4)
        t = interleaved({"batch": lambda s=samples: batch_metrics(s)}, repeats)["batch"]
        out[S] = stats(t)
        per = out[S]["median"] / S * 1e6
        print(f"  d={d} S={S:6d}: {fmt(out[S], 1, ' s')} ({per:.1f} µs/sample)")
    return out


def plot(res: dict, path) -> None:
    """bench/scaling.png: cost against N (left) and against samples (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {3: "tab:blue", 6: "tab:red"}
    styles = {"auto": "-", "daqp": "--", "highs": ":"}
    for d, label in ((3, "planar"), (6, "spatial")):
        tick = res["per_tick"][d]
        for what, marker in (("tick", "o"), ("lambda", "s")):
            for eng in BACKENDS:
                y = [tick[N][f"{what}_{eng}"]["median"] * 1e6 for N in ARMS]
                lo = [tick[N][f"{what}_{eng}"]["q1"] * 1e6 for N in ARMS]
                hi = [tick[N][f"{what}_{eng}"]["q3"] * 1e6 for N in ARMS]
                ax1.plot(ARMS, y, styles[eng], marker=marker, color=colors[d],
                         alpha=1.0 if eng == "auto" else 0.45, ms=4,
                         label=f"{label}, {'all metrics' if what == 'tick' else 'λ* only'}, {eng}")
                if eng == "auto":  # interquartile range over the repeats
                    ax1.fill_between(ARMS, lo, hi, color=colors[d], alpha=0.12)
        traj = res["per_trajectory"][d]
        ax2.plot(SAMPLES, [traj[S]["median"] for S in SAMPLES], "o-", color=colors[d],
                 label=f"{label}, 4 arms, all metrics")
    base = res["per_tick"][3][ARMS[0]]["tick_auto"]["median"] * 1e6
    ax1.plot(ARMS, [base * N / ARMS[0] for N in ARMS], "k-", lw=0.8, alpha=0.5,
             label="∝ N (linear)")
    ax1.set(xscale="log", yscale="log", xlabel="arms N", ylabel="cost per tick [µs]",
            title="per tick (CapabilityMonitor)")
    ax1.minorticks_off()
    ax1.set_xticks(ARMS, [str(n) for n in ARMS])
    ax1.legend(fontsize=6, ncol=2)
    s0 = res["per_trajectory"][3][SAMPLES[0]]["median"]
    ax2.plot(SAMPLES, [s0 * S / SAMPLES[0] for S in SAMPLES], "k-", lw=0.8, alpha=0.5,
             label="∝ S (linear)")
    ax2.set(xscale="log", yscale="log", xlabel="samples S", ylabel="cost [s]",
            title="whole trajectory (batch_metrics)")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def _int_keys(obj):
    """JSON's string keys back to ints where they are numbers."""
    if isinstance(obj, dict):
        return {(int(k) if k.isdigit() else k): _int_keys(v) for k, v in obj.items()}
    return obj


def main() -> None:
    """Run, print, plot and save."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--replot", action="store_true",
                    help="only redraw bench/scaling.png from bench/results/scaling.json")
    ap.add_argument("--quick", action="store_true", help="a smoke run: N ≤ 8, S ≤ 1000")
    args = ap.parse_args()
    if args.quick:  # the module's tables, read by every part below
        global ARMS, SAMPLES
        ARMS, SAMPLES = ARMS[:3], SAMPLES[:2]
    if args.replot:
        plot(_int_keys(json.loads((RESULTS / "scaling.json").read_text())), HERE / "scaling.png")
        return
    res: dict = {"ticks": args.ticks, "repeats": args.repeats, "quick": args.quick, "per_tick": {},
                 "per_trajectory": {}, "slopes": {}}
    for d in (3, 6):
        print(f"per tick, d = {d} (µs, medians of {args.repeats})")
        res["per_tick"][d] = per_tick(d, args.ticks, args.repeats)
    res["daqp_split"] = {}
    for d in (3, 6):
        print(f"DAQP on P4, d = {d}: update of A and bounds against the warm solve")
        res["daqp_split"][d] = daqp_split(d)
    for d in (3, 6):
        print(f"per trajectory, d = {d}")
        res["per_trajectory"][d] = per_trajectory(d, max(3, args.repeats // 2))
    for d in (3, 6):
        for key in ("tick_auto", "lambda_auto", "tick_highs", "lambda_highs", "tick_daqp"):
            c = [res["per_tick"][d][N][key]["median"] for N in ARMS]
            res["slopes"][f"d{d}_{key}"] = {
                "local": slopes(ARMS, c),
                "cost_per_arm_us": [x / N * 1e6 for x, N in zip(c, ARMS, strict=True)],
                "ratio_32_over_2": c[-1] / c[0]}
        c = [res["per_trajectory"][d][S]["median"] for S in SAMPLES]
        res["slopes"][f"d{d}_trajectory"] = {"local": slopes(SAMPLES, c)}
    print("\nlocal log-log slopes between N = 2, 4, 8, 16, 32 (1 = linear)")
    for key, v in res["slopes"].items():
        print(f"  {key:20s} " + " ".join(f"{x:5.2f}" for x in v["local"])
              + ("   cost/N [µs]: " + " ".join(f"{x:.1f}" for x in v["cost_per_arm_us"])
                 if "cost_per_arm_us" in v else ""))
    png = HERE / "scaling.png" if RESULTS == HERE / "results" else RESULTS / "scaling.png"
    plot(res, png)  # a run into another results directory (run_all --quick) keeps its own
    print(f"written {png} and {save('scaling', res)}")


if __name__ == "__main__":
    main()
