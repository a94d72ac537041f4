"""Per-tick latency of λ* (P4) and of P2 along the paper trajectory, ours against two baselines.

    python bench/bench_tick.py [--repeats 7] [--ticks 1001] [--profile]
    python bench/bench_tick.py --latency [--repeats 3] [--rate 1000] [--realtime]
    python bench/bench_tick.py --tail [--repeats 3] [--rate 1000]

Variants, each run over the same ticks (one `Sample` each), interleaved:
- ``ours``: `CapabilityMonitor.lambda_opt` / `.k_alpha` (fill the program in place,
  warm-started DAQP, read λ* and h_i; P2 includes P0's closed form for β);
- ``cvxpy``: one cvxpy problem with Parameters, built once, re-solved each tick by
  Clarabel (P2's parameters are computed by the same closed form);
- ``clarabel_raw``: Clarabel's own API on prebuilt per-tick data (setup + solve);
- ``daqp_cold``: the raw `daqp.solve` call on prebuilt arrays of the same program (the floor);
- ``daqp_warm``: the raw `daqp.Model.update` + `solve` on prebuilt arrays (the floor with
  the same warm start as ours).
Also the full tick (every metric) and the tick from joint states / object states.

``--latency``: the per-tick latency as a distribution (`bench_latency`): every tick of
the paper trajectory at ``--rate`` (10,001 ticks at 1 kHz) timed on its own, for λ*
alone and for the full tick, ``--repeats`` passes pooled; median, p99, p99.9 and max,
in wall time and in the thread's CPU time, with the garbage collector on (Python's
default), frozen (``gc.freeze()`` after setup: what was alive is never scanned again)
and off (``gc.disable()`` around the timing loop). Two controls run the same
way: the full tick on one fixed sample (no data-dependent work: the active set never
changes) and a fixed numpy workload of about the same median (the machine's own noise).
``--realtime`` runs the timing on one core under SCHED_FIFO (as a control loop would
run), if the OS grants it; the result records whether it did.

``--tail``: the full tick's tail under the default scheduler (`bench_tail`), written to
``bench/results/bench_tick.json``: p50, p99, p99.9 and max, wall and thread CPU time,
of the full tick with Python's default GC and inside `CapabilityMonitor.steady` (GC
collected, frozen and off in the loop), and of the numpy control (the machine's own
noise, the same run), passes interleaved; with the load average before and after, and
the garbage collections that ran during the default-GC passes.

``--against REV`` (with ``--tail``; default `BASELINE_REV`, the monitor before it moved
onto the warm layer): the same full tick of the code at git revision REV in the same run
(`bench_against`): REV is checked out into a throw-away
worktree, and passes of ours and of REV alternate, each in a fresh interpreter with its
own tree on the path; the medians' ratio and both tails are added to the JSON.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import os
import pstats
import sys
import warnings
from time import perf_counter_ns, thread_time_ns

import numpy as np
from common import fmt, interleaved, paper_samples, ratio, save, stats

from allocator.fast.lp import DAQP_SETTINGS, P2Data, P4Data
from allocator.fast.monitor import CapabilityMonitor
from allocator.fast.stacked import Team, closed_forms, stack, stack_one
from allocator.scene.trajectory import ObjectState


def cvxpy_p4(team: Team):
    """Max λ s.t. Σ G_i h_i = λ h_o^d, |τ'_i + J_iᵀ h_i| ≤ τ_max,i, λ ≥ 0, with Parameters."""
    import cvxpy as cp

    N, d = team.n_arms, team.d
    h = [cp.Variable(d) for _ in range(N)]
    lam = cp.Variable(nonneg=True)
    JT = [cp.Parameter((n, d)) for n in team.n_joints]
    bias = [cp.Parameter(n) for n in team.n_joints]
    G = [cp.Parameter((d, d)) for _ in range(N)]
    h_o = cp.Parameter(d)
    tm = np.split(team.tau_max, team.starts[1:])
    cons = [sum(G[i] @ h[i] for i in range(N)) == lam * h_o]
    for i in range(N):
        cons += [JT[i] @ h[i] <= tm[i] - bias[i], JT[i] @ h[i] >= -tm[i] - bias[i]]
    prob = cp.Problem(cp.Maximize(lam), cons)

    def set_params(sample):
        from allocator.spatial import grasp_matrix

        for i in range(N):
            JT[i].value = sample.jacobians[i].T
            bias[i].value = sample.tau_bias[i]
            G[i].value = grasp_matrix(sample.grasp_offsets[i], d)
        h_o.value = sample.wrench_object

    return prob, set_params, lam


def cvxpy_p2(team: Team):
    """Max Σk s.t. |τ' + a k_i + c α_i| ≤ τ_max, Σα = 1, k, α ≥ 0, with Parameters a, c, τ'."""
    import cvxpy as cp

    N = team.n_arms
    k, alpha = cp.Variable(N, nonneg=True), cp.Variable(N, nonneg=True)
    a = [cp.Parameter(n) for n in team.n_joints]
    c = [cp.Parameter(n) for n in team.n_joints]
    bias = [cp.Parameter(n) for n in team.n_joints]
    tm = np.split(team.tau_max, team.starts[1:])
    cons = [cp.sum(alpha) == 1]
    for i in range(N):
        e = a[i] * k[i] + c[i] * alpha[i]
        cons += [e <= tm[i] - bias[i], e >= -tm[i] - bias[i]]
    prob = cp.Problem(cp.Maximize(cp.sum(k)), cons)

    def set_params(sample):
        st = stack_one(sample)
        cf = closed_forms(st, team)
        rate = np.split(cf.rate[0], team.starts[1:])
        counter = np.split(cf.counter[0], team.starts[1:])
        for i in range(N):
            a[i].value, c[i].value, bias[i].value = rate[i], counter[i], sample.tau_bias[i]

    return prob, set_params, k


def raw_variants(data, n_ticks):
    """The floor: DAQP's own calls on arrays prebuilt for every tick."""
    import daqp

    def cold():
        for k in range(n_ticks):
            daqp.solve(None, data.f, data.A[k], data.bu[k], data.bl[k], data.sense,
                       **DAQP_SETTINGS)

    model = daqp.Model()
    model.setup(np.zeros((data.n, data.n)), data.f, data.A[0], data.bu[0], data.bl[0],
                data.sense)
    s = model.settings
    s.update(DAQP_SETTINGS)
    model.settings = s

    def warm():
        for k in range(n_ticks):
            model.update(A=data.A[k], bupper=data.bu[k], blower=data.bl[k])
            model.solve()

    return cold, warm


def clarabel_variant(programs):
    """Clarabel's own API on prebuilt per-tick data: setup and solve each tick."""
    import clarabel

    from allocator.solvers.clarabel_ import data

    prebuilt = [data(p) for p in programs]
    settings = clarabel.DefaultSettings()
    settings.verbose = False

    def run():
        for P, q, A, b, cones in prebuilt:
            clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()

    return run


def bench_program(name, samples, ticks, repeats):
    """Every variant for P4 or P2 over the same ticks."""
    from allocator import programs as pr

    team = Team.of(samples.tau_max, samples.d)
    seq = [samples[k] for k in range(ticks)]
    mon = CapabilityMonitor(samples.tau_max, samples.d)
    st = stack(samples)
    if name == "P4":
        prob, set_params, var = cvxpy_p4(team)
        ours = lambda: [mon.lambda_opt(s) for s in seq]  # noqa: E731
        data = P4Data(team, ticks)
        data.fill(st.rows(slice(0, ticks)))
        programs = [pr.build_p4(s) for s in seq]
    else:
        prob, set_params, var = cvxpy_p2(team)
        ours = lambda: [mon.k_alpha(s) for s in seq]  # noqa: E731
        data = P2Data(team, ticks)
        data.fill(st.rows(slice(0, ticks)), closed_forms(st.rows(slice(0, ticks)), team))
        programs = [pr.build_p2(s) for s in seq]

    def cvx():
        for s in seq:
            set_params(s)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                prob.solve(solver="CLARABEL")

    set_params(seq[0])
    prob.solve(solver="CLARABEL")  # compile once, outside the timing
    cold, warm = raw_variants(data, ticks)
    times = interleaved({"ours": ours, "cvxpy": cvx, "clarabel_raw": clarabel_variant(programs),
                         "daqp_cold": cold, "daqp_warm": warm}, repeats)
    # agreement of ours with cvxpy on the last tick
    set_params(seq[-1])
    prob.solve(solver="CLARABEL")
    mine = mon.lambda_opt(seq[-1])[0] if name == "P4" else mon.k_alpha(seq[-1])[0]
    theirs = float(prob.value)
    per_tick = {k: stats(v / ticks) for k, v in times.items()}
    out = {"per_tick_s": per_tick,
           "ratio_cvxpy_over_ours": ratio(times, "cvxpy", "ours"),
           "ratio_ours_over_daqp_cold": ratio(times, "ours", "daqp_cold"),
           "ratio_ours_over_daqp_warm": ratio(times, "ours", "daqp_warm"),
           "ratio_clarabel_raw_over_ours": ratio(times, "clarabel_raw", "ours"),
           "agreement_last_tick": abs(mine - theirs)}
    print(f"\n{name} per tick over {ticks} ticks × {repeats} repeats")
    for k, s in per_tick.items():
        print(f"  {k:13s} {fmt(s, 1e6, ' µs')}")
    print(f"  cvxpy / ours        {fmt(out['ratio_cvxpy_over_ours'], 1, '×')}")
    print(f"  ours / daqp_cold    {fmt(out['ratio_ours_over_daqp_cold'], 1, '×')}")
    print(f"  ours / daqp_warm    {fmt(out['ratio_ours_over_daqp_warm'], 1, '×')}")
    print(f"  clarabel_raw / ours {fmt(out['ratio_clarabel_raw_over_ours'], 1, '×')}")
    print(f"  |ours − cvxpy| at the last tick: {out['agreement_last_tick']:.2e}")
    return out


def bench_full_tick(samples, ticks, repeats):
    """Every metric per tick: from a Sample, from joint states, from the object's state (IK)."""
    from common import PAPER

    from allocator.scene.scenario import load_scenario
    from allocator.scene.trajectory import object_motion

    scenario = load_scenario(PAPER)
    seq = [samples[k] for k in range(ticks)]
    mon = CapabilityMonitor.from_scenario(scenario)
    motion = object_motion(scenario.trajectory)
    objs = [ObjectState.from_motion(motion, k) for k in range(ticks)]
    joints = [([q[k] for q in samples.q], [v[k] for v in samples.dq], [a[k] for a in samples.ddq])
              for k in range(ticks)]

    def by_object():
        mon.reset()
        for k, o in enumerate(objs):
            mon.tick_object(o, float(motion.t[k]))

    times = interleaved({
        "sample": lambda: [mon.tick(s) for s in seq],
        "joints": lambda: [mon.tick_joints(*j, o, 0.0) for j, o in zip(joints, objs, strict=True)],
        "object_ik": by_object}, repeats)
    per_tick = {k: stats(v / ticks) for k, v in times.items()}
    print(f"\nfull tick (every metric) over {ticks} ticks × {repeats} repeats")
    for k, s in per_tick.items():
        print(f"  from {k:10s} {fmt(s, 1e6, ' µs')}")
    return {"per_tick_s": per_tick}


PERCENTILES = (50, 90, 99, 99.9)
GC_MODES = ("gc_on", "gc_frozen", "gc_off")  # Python's default; gc.freeze() after setup; off


def _distribution(ns: np.ndarray) -> dict[str, float]:
    """Median, p90, p99, p99.9 and max [µs] of per-tick times [ns], and p99 / median."""
    us = ns / 1e3
    q = np.percentile(us, PERCENTILES)
    return {"median": float(q[0]), "p90": float(q[1]), "p99": float(q[2]),
            "p99.9": float(q[3]), "max": float(us.max()), "n": int(us.size),
            "p99_over_median": float(q[2] / q[0])}


def _per_tick(fn, items, clock) -> np.ndarray:
    """Each call fn(item) timed on its own by ``clock`` [ns]."""
    out = np.empty(len(items), np.int64)
    for k, item in enumerate(items):
        t0 = clock()
        fn(item)
        out[k] = clock() - t0
    return out


def _iterations_vs_tail(mon: CapabilityMonitor, seq) -> dict[str, float]:
    """DAQP iterations (P2 + P4 + P5) per full tick, over all ticks and the slowest 1 %."""
    engines = (mon.p2, mon.p4, mon.p5)
    cpu, its = np.empty(len(seq)), np.empty(len(seq))
    for k, s in enumerate(seq):
        i0 = sum(e.iterations for e in engines)
        t0 = thread_time_ns()
        mon.tick(s)
        cpu[k] = thread_time_ns() - t0
        its[k] = sum(e.iterations for e in engines) - i0
    values, counts = np.unique(its, return_counts=True)
    slow = cpu > np.percentile(cpu, 99)
    return {"mode": float(values[np.argmax(counts)]),
            "share_at_mode": float(counts.max() / its.size), "mean_all": float(its.mean()),
            "mean_slowest_1pct": float(its[slow].mean())}


def bench_latency(samples, repeats: int) -> dict:
    """Per-tick latency distributions of λ* alone and of the full tick (module docstring)."""
    seq = [samples[k] for k in range(len(samples))]
    mon = CapabilityMonitor(samples.tau_max, samples.d)
    fixed = [seq[len(seq) // 2]] * len(seq)
    rng = np.random.default_rng(0)
    M = rng.normal(size=(24, 24))

    def control(_):  # a fixed workload: small dense products and solves, no data dependence
        x = M
        for _ in range(12):
            x = np.linalg.solve(M + 24 * np.eye(24), x @ M)
        return x

    variants = {"lambda_opt": (lambda s: mon.lambda_opt(s), seq),
                "full_tick": (mon.tick, seq),
                "full_tick_fixed_sample": (mon.tick, fixed),
                "numpy_control": (control, seq)}
    for fn, items in variants.values():  # warm-up pass
        _per_tick(fn, items, perf_counter_ns)
    out: dict = {}
    retries0 = {e: getattr(mon, e).fallbacks for e in ("p2", "p4", "p5")}
    gc_events: list[int] = []

    def on_gc(phase, info):
        if phase == "start":
            gc_events.append(info["generation"])

    gc.callbacks.append(on_gc)
    try:
        for label in GC_MODES:
            if label == "gc_frozen":
                gc.collect()
                gc.freeze()  # everything alive now (modules, the monitor) leaves the GC's scans
            pooled: dict[str, dict[str, list[np.ndarray]]] = {
                name: {"wall": [], "cpu": []} for name in variants}
            collections = [0, 0, 0]
            for r in range(repeats):
                names = list(variants)
                for name in names[r % len(names):] + names[:r % len(names)]:
                    fn, items = variants[name]
                    for clock, key in ((perf_counter_ns, "wall"), (thread_time_ns, "cpu")):
                        n0 = len(gc_events)
                        if label == "gc_off":
                            gc.disable()
                        try:
                            pooled[name][key].append(_per_tick(fn, items, clock))
                        finally:
                            for g in gc_events[n0:]:
                                collections[g] += 1
                            gc.enable()
            if label == "gc_frozen":
                gc.unfreeze()
            out[label] = {name: {key: _distribution(np.concatenate(v)) for key, v in d.items()}
                          for name, d in pooled.items()}
            out[label]["gc_collections_by_generation"] = collections
    finally:
        gc.callbacks.remove(on_gc)
    out["cold_retries"] = {e: getattr(mon, e).fallbacks - retries0[e]
                           for e in ("p2", "p4", "p5")}
    out["iterations_vs_tail"] = _iterations_vs_tail(mon, seq)
    print(f"\nper-tick latency over {len(seq)} ticks × {repeats} passes [µs]")
    for label in GC_MODES:
        print(f"  {label} (collections during timing, generations 0/1/2: "
              f"{out[label]['gc_collections_by_generation']})")
        for name in variants:
            for key in ("wall", "cpu"):
                d = out[label][name][key]
                print(f"    {name:24s} {key:4s} median {d['median']:7.1f}  p90 {d['p90']:7.1f}  "
                      f"p99 {d['p99']:7.1f}  p99.9 {d['p99.9']:8.1f}  max {d['max']:8.0f}  "
                      f"p99/median {d['p99_over_median']:.2f}")
    print(f"  cold retries during timing: {out['cold_retries']}")
    it = out["iterations_vs_tail"]
    print(f"  DAQP iterations per full tick: {it['share_at_mode']:.1%} of ticks at "
          f"{it['mode']:g}; mean {it['mean_all']:.2f} over all ticks, "
          f"{it['mean_slowest_1pct']:.2f} over the slowest 1 % (CPU time)")
    return out


TAIL_PERCENTILES = (50, 99, 99.9)


def _tail(ns: np.ndarray) -> dict[str, float]:
    """p50, p99, p99.9, max [µs] of per-tick times [ns], and p99 / p50."""
    us = ns / 1e3
    q = np.percentile(us, TAIL_PERCENTILES)
    return {"p50": float(q[0]), "p99": float(q[1]), "p99.9": float(q[2]),
            "max": float(us.max()), "n": int(us.size), "p99_over_p50": float(q[1] / q[0])}


def bench_tail(samples, repeats: int) -> dict:
    """The full tick's latency tail, GC default against `CapabilityMonitor.steady` (module doc)."""
    seq = [samples[k] for k in range(len(samples))]
    mon = CapabilityMonitor(samples.tau_max, samples.d)
    rng = np.random.default_rng(0)
    M = rng.normal(size=(24, 24))

    def control(_):
        x = M
        for _ in range(12):
            x = np.linalg.solve(M + 24 * np.eye(24), x @ M)
        return x

    def timed(fn, clock, steady):
        if not steady:
            return _per_tick(fn, seq, clock)
        with mon.steady():
            return _per_tick(fn, seq, clock)

    variants = {"full_tick": (mon.tick, False), "full_tick_steady": (mon.tick, True),
                "numpy_control": (control, False)}
    for fn, steady in variants.values():  # warm-up
        timed(fn, perf_counter_ns, steady)
    load0 = os.getloadavg()
    pooled = {name: {"wall": [], "cpu": []} for name in variants}
    collections = [0, 0, 0]  # by generation, during the full tick's default-GC passes
    counting = [False]

    def on_gc(phase, info):
        if phase == "start" and counting[0]:
            collections[info["generation"]] += 1

    gc.callbacks.append(on_gc)
    try:
        for r in range(repeats):
            names = list(variants)
            for name in names[r % len(names):] + names[:r % len(names)]:
                fn, steady = variants[name]
                for clock, key in ((perf_counter_ns, "wall"), (thread_time_ns, "cpu")):
                    counting[0] = name == "full_tick"
                    pooled[name][key].append(timed(fn, clock, steady))
                    counting[0] = False
    finally:
        gc.callbacks.remove(on_gc)
    out = {name: {key: _tail(np.concatenate(v)) for key, v in d.items()}
           for name, d in pooled.items()}
    out["gc_collections_default_by_generation"] = collections
    out["load_average_before_after"] = [load0[0], os.getloadavg()[0]]
    out["fallbacks"] = {e: getattr(mon, e).fallbacks for e in ("p2", "p4", "p5")}
    print(f"\nfull tick tail over {len(seq)} ticks × {repeats} passes [µs] "
          f"(load average {load0[0]:.1f} → {out['load_average_before_after'][1]:.1f}; "
          f"collections with the default GC, generations 0/1/2: {collections})")
    for name in variants:
        for key in ("wall", "cpu"):
            d = out[name][key]
            print(f"  {name:18s} {key:4s} p50 {d['p50']:7.1f}  p99 {d['p99']:8.1f}  "
                  f"p99.9 {d['p99.9']:8.1f}  max {d['max']:8.0f}  p99/p50 {d['p99_over_p50']:.2f}")
    return out


BASELINE_REV = "14e9ed3"  # the monitor before it moved onto the warm layer (solvers.warm)
_CHILD = r"""
import gc, sys
from time import perf_counter_ns
import numpy as np
from allocator.arms.states import build_samples
from allocator.scene.scenario import load_scenario
from allocator.fast.monitor import CapabilityMonitor
samples = build_samples(load_scenario(sys.argv[1]), float(sys.argv[2]))
seq = [samples[k] for k in range(len(samples))]
mon = CapabilityMonitor(samples.tau_max, samples.d)
def per_tick():
    out = np.empty(len(seq), np.int64)
    for k, s in enumerate(seq):
        t0 = perf_counter_ns()
        mon.tick(s)
        out[k] = perf_counter_ns() - t0
    return out
per_tick()  # warm-up
default = per_tick()
gc.collect(); gc.freeze(); gc.disable()  # CapabilityMonitor.steady, for trees without it
steady = per_tick()
gc.enable(); gc.unfreeze()
np.save(sys.argv[3], np.stack([default, steady]))
"""


def bench_against(rev: str, rate: float, repeats: int) -> dict:
    """The full tick (wall; default GC, steady) of ours and of git revision ``rev``, alternating."""
    import subprocess
    import tempfile
    from pathlib import Path

    from common import PAPER, ROOT

    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), rev],
                       check=True, capture_output=True)
        try:
            trees = {"ours": ROOT, rev: base}
            pooled: dict[str, list[np.ndarray]] = {name: [] for name in trees}
            for r in range(repeats):
                names = list(trees)
                for name in names[r % 2:] + names[:r % 2]:
                    out = Path(tmp) / f"{name}_{r}.npy"
                    env = {**os.environ, "PYTHONPATH": str(trees[name])}
                    subprocess.run([sys.executable, "-c", _CHILD, str(PAPER), str(rate), str(out)],
                                   check=True, env=env, cwd=tmp)
                    pooled[name].append(np.load(out))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           check=False, capture_output=True)
    res: dict = {"revision": rev}
    for name, runs in pooled.items():
        ns = np.concatenate(runs, axis=1)
        res[name] = {"default_gc": _tail(ns[0]), "steady": _tail(ns[1])}
    for mode in ("default_gc", "steady"):
        res[f"p50_ours_over_{rev}_{mode}"] = res["ours"][mode]["p50"] / res[rev][mode]["p50"]
    print(f"\nfull tick, ours against {rev}, {repeats} passes each, alternating [µs, wall]")
    for name in trees:
        for mode in ("default_gc", "steady"):
            d = res[name][mode]
            print(f"  {name:8s} {mode:10s} p50 {d['p50']:7.1f}  p99 {d['p99']:8.1f}  "
                  f"p99.9 {d['p99.9']:8.1f}  max {d['max']:8.0f}  p99/p50 {d['p99_over_p50']:.2f}")
    for mode in ("default_gc", "steady"):
        print(f"  p50 ours / {rev} ({mode}): {res[f'p50_ours_over_{rev}_{mode}']:.2f}")
    return res


def realtime() -> str:
    """Pin this process to the last core and run it under SCHED_FIFO (priority 10) if allowed."""
    try:
        cpu = max(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (OSError, AttributeError) as e:
        return f"SCHED_OTHER (SCHED_FIFO refused: {e})"
    return f"SCHED_FIFO priority 10, pinned to CPU {cpu}"


def main() -> None:
    """Run, print and save (or profile with --profile)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--ticks", type=int, default=1001)
    ap.add_argument("--profile", action="store_true", help="cProfile our λ* tick and stop")
    ap.add_argument("--latency", action="store_true",
                    help="per-tick latency distributions only (bench_latency)")
    ap.add_argument("--rate", type=float, default=1000.0,
                    help="--latency, --tail: sample rate [Hz]")
    ap.add_argument("--tail", action="store_true",
                    help="the full tick's p50/p99/p99.9/max only (bench_tail), to bench_tick.json")
    ap.add_argument("--against", metavar="REV", default=BASELINE_REV,
                    help="--tail: also the full tick of git revision REV, passes alternating "
                         f"(default {BASELINE_REV}, before the warm layer; '' for none)")
    ap.add_argument("--realtime", action="store_true",
                    help="--latency: time on one core under SCHED_FIFO if permitted")
    args = ap.parse_args()
    if args.tail:
        samples = paper_samples(args.rate)
        res = {"rate": args.rate, "ticks": len(samples), "repeats": args.repeats,
               "scheduling": "SCHED_OTHER (default)", **bench_tail(samples, args.repeats)}
        if args.against:
            res["against"] = bench_against(args.against, args.rate, args.repeats)
        print(f"\nwritten {save('bench_tick', res)}")
        return
    if args.latency:
        samples = paper_samples(args.rate)
        scheduling = realtime() if args.realtime else "SCHED_OTHER (default)"
        print(f"scheduling: {scheduling}")
        try:
            res = {"rate": args.rate, "ticks": len(samples), "repeats": args.repeats,
                   "scheduling": scheduling, **bench_latency(samples, args.repeats)}
        finally:
            if args.realtime:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        print(f"\nwritten {save('latency_realtime' if args.realtime else 'latency', res)}")
        return
    samples = paper_samples()
    ticks = min(args.ticks, len(samples))
    if args.profile:
        mon = CapabilityMonitor(samples.tau_max, samples.d)
        seq = [samples[k] for k in range(ticks)]
        prof = cProfile.Profile()
        prof.runcall(lambda: [mon.lambda_opt(s) for s in seq * 5])
        pstats.Stats(prof).sort_stats("tottime").print_stats(12)
        return
    res = {"ticks": ticks, "repeats": args.repeats,
           "P4": bench_program("P4", samples, ticks, args.repeats),
           "P2": bench_program("P2", samples, ticks, args.repeats),
           "full_tick": bench_full_tick(samples, ticks, max(3, args.repeats // 2))}
    print(f"\nwritten {save('tick', res)}")


if __name__ == "__main__":
    main()
