"""Sweeps: a point against a naive script, Dask throughput, per-task overhead, a big sweep.

    python bench/bench_sweep.py [--repeats 5] [--points 24] [--dask-points 400]
    python bench/bench_sweep.py --big 100000 [--workers 2]   # the big sweep alone

Writes bench/results/bench_sweep.json (``--big`` adds its entry under ``big`` and keeps
the rest of the file).

- ``point``: the marginal cost of a K0 + λ* point of the paper team at 10 Hz (101
  samples) over mass × torque limit, against the naive script (`naive_point`: per point,
  Pinocchio IK per arm and sample warm-started from the last, q̇ and q̈ from J, J and τ'
  by Pinocchio, K0 per arm in closed form, and one scipy/HiGHS LP per sample for λ*).
  The sweep's marginal cost is (T(n₂) − T(n₁)) / (n₂ − n₁) of two in-process sweeps
  (``run_sweep(..., workers=0)``, the part store and the three files included), so
  start-up costs cancel; the naive script's cost is per point, its models loaded once
  outside the loop. Interleaved; the ratio naive / sweep is taken within each repeat.
- ``dask``: points per second of a K0 + λ* sweep at 5 Hz on a LocalCluster of 1 and of 2
  worker processes (started once, outside the timing), and Dask's per-task overhead:
  the wall time per task of a no-op task mapped over the cluster.
- ``big``: ``--big N`` points (K0 and λ*, 5 Hz) on ``--workers`` workers as
  `allocator sweep` runs them (files included): wall time, points per second after the
  cluster's start, and the peak resident memory of the client and of each worker (the
  cluster and client of `allocator.sweep.run.dask_client`, as `allocator sweep` starts);
  ``--stop-after S`` interrupts it after S seconds and reports the points finished. Run at two
  sizes, the peaks tell whether memory grows with the number of points. The projection
  to 64 workers scales the 2-worker rate by 32 (points are independent; Dask's per-task
  overhead, measured, is far below a task's work).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import shutil
import sys
import tempfile
from pathlib import Path
from time import perf_counter

import numpy as np
from common import PAPER, RESULTS, fmt, interleaved, machine, stats
from scipy.optimize import linprog

from allocator.sweep import parse_sweep, run_sweep

RATE = 10.0  # [Hz]: 101 samples over the paper's 10 s
METRICS = ["K0", "lambda_opt"]


def spec_of(n: int, rate: float = RATE, metrics: list[str] = METRICS):
    """A mass × torque-limit grid of about ``n`` points of the paper scenario."""
    a = max(1, int(math.sqrt(n)))
    b = math.ceil(n / a)
    data = {"scenario": PAPER.name, "metrics": metrics, "rate": rate, "axes": [
        {"key": "object.mass", "start": 1.0, "stop": 3.0, "num": a},
        {"key": "arms.*.torque_limit", "start": 0.9, "stop": 1.5, "num": b}]}
    return parse_sweep(data, base_dir=PAPER.parent, path="bench_sweep.toml")


# -- the naive script ---------------------------------------------------------------------

def _lp(c, A_ub, b_ub, A_eq=None, b_eq=None, bounds=None):
    r = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    return (r.fun, r.x) if r.status == 0 else (np.nan, None)


def naive_k0_lambda(Js, taus, tau_max, r, h_o):
    """K0 (P0 per arm in closed form) and λ* (P4, one LP) at one planar sample, by HiGHS."""
    N = len(Js)
    lo = [-tm - b for b, tm in zip(taus, tau_max)]
    hi = [tm - b for b, tm in zip(taus, tau_max)]
    k0 = 0.0
    for J, lo_i, hi_i in zip(Js, lo, hi):  # max k s.t. lo ≤ (J_iᵀ h_o) k ≤ hi, k ≥ 0
        a = J.T @ h_o
        if np.any(lo_i > 0) or np.any(hi_i < 0):
            k0 = np.nan
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            k0 += np.min(np.where(a > 0, hi_i / a, np.where(a < 0, lo_i / a, np.inf)))
    n = 3 * N + 1
    G = np.zeros((3, n))
    for i in range(N):
        G[:, 3 * i:3 * i + 3] = np.eye(3)
        G[2, 3 * i] += r[i, 2]
        G[2, 3 * i + 1] -= r[i, 0]
    Jt = np.zeros((sum(t.size for t in taus), n))
    k = 0
    for i, J in enumerate(Js):
        Jt[k:k + J.shape[1], 3 * i:3 * i + 3] = J.T
        k += J.shape[1]
    G[:, -1] = -h_o
    v4, _ = _lp(-np.eye(n)[-1], np.vstack([Jt, -Jt]),
                np.concatenate([np.concatenate(hi), -np.concatenate(lo)]), G, np.zeros(3),
                [(None, None)] * (n - 1) + [(0, None)])
    return k0, -v4


def naive_point(arms, scenario, rate):
    """Min K0 and min λ* of one scenario: Pinocchio IK per sample, two HiGHS LPs per sample."""
    import pinocchio as pin

    from allocator.arms.states import grasp_target_arrays
    from allocator.scene.trajectory import object_motion
    from allocator.spatial import object_wrench

    motion = object_motion(scenario.trajectory, rate)
    inertia = motion.rotation @ scenario.object.inertia @ motion.rotation.transpose(0, 2, 1)
    wrench = object_wrench(scenario.object.mass, inertia, motion.accel, motion.omega,
                           motion.omega_dot, scenario.gravity, 3)
    rows = [0, 2, 4]
    tau_max = [np.broadcast_to(np.asarray(a.torque_limit, float), (arm.n,))
               for a, arm in zip(scenario.arms, arms)]
    per_arm = []
    for arm in arms:
        g = grasp_target_arrays(arm, motion)
        q = np.asarray(arm.spec.ik_seed, float)
        Js, taus = [], []
        for k in range(motion.t.size):
            q = arm.inverse_kinematics(pin.SE3(g.rotation[k], g.position[k]), q,
                                       t=float(motion.t[k]), q_reference=arm.spec.ik_seed)
            model, data, R = arm.model, arm.data, arm.rotation_base_to_world
            J6 = pin.computeFrameJacobian(model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
            J = np.vstack([R @ J6[:3], R @ J6[3:]])[rows]
            Jp = np.linalg.pinv(J)
            dq = Jp @ g.twist[k][rows]
            pin.forwardKinematics(model, data, q, dq, np.zeros(arm.n))
            drift = pin.getFrameClassicalAcceleration(model, data, arm.frame_id,
                                                      pin.LOCAL_WORLD_ALIGNED)
            d6 = np.concatenate([R @ drift.linear, R @ drift.angular])
            ddq = Jp @ (g.accel[k] - d6)[rows]
            model.gravity.linear = R.T @ scenario.gravity
            taus.append(pin.rnea(model, data, q, dq, ddq) + model.damping * dq)
            Js.append(J)
        per_arm.append((Js, taus, g.offset))
    k0, lam = [], []
    for k in range(motion.t.size):
        r = np.array([p[2][k] for p in per_arm])
        a, b = naive_k0_lambda([p[0][k] for p in per_arm], [p[1][k] for p in per_arm],
                               tau_max, r, wrench[k])
        k0.append(a)
        lam.append(b)
    return float(np.min(k0)), float(np.min(lam))


def check_naive(spec, arms, points) -> float:
    """Largest |naive − sweep| of min K0 and min λ* over ``points`` (the two must agree)."""
    from allocator.scene.scenario import parse_scenario
    from allocator.sweep.run import evaluate_point
    from allocator.sweep.spec import point_scenario_data

    worst = 0.0
    for p in points:
        sc = parse_scenario(point_scenario_data(spec, p), base_dir=spec.base_dir,
                            path=spec.scenario_path)
        k0, lam = naive_point(arms, sc, spec.rate)
        row = evaluate_point(spec, p)
        worst = max(worst, abs(k0 - row["K0_min"]), abs(lam - row["lambda_opt_min"]))
    return worst


def point_cost(repeats: int, n_points: int, tmp: Path) -> dict:
    """Marginal cost of a sweep point against the naive script's point, same run."""
    from allocator.arms.states import load_arms
    from allocator.scene.scenario import load_scenario, parse_scenario
    from allocator.sweep.spec import point_scenario_data

    small, large = spec_of(max(2, n_points // 4)), spec_of(n_points)
    n1, n2 = len(small.points), len(large.points)
    arms = load_arms(load_scenario(PAPER))
    naive_pts = large.points[:3]
    scen = [parse_scenario(point_scenario_data(large, p), base_dir=large.base_dir,
                           path=large.scenario_path) for p in naive_pts]
    agree = check_naive(large, arms, naive_pts)
    times = interleaved({
        "sweep_small": lambda: run_sweep(small, tmp / "small", workers=0),
        "sweep_large": lambda: run_sweep(large, tmp / "large", workers=0),
        "naive": lambda: [naive_point(arms, s, RATE) for s in scen],
    }, repeats, warmup=True)
    marginal = (times["sweep_large"] - times["sweep_small"]) / (n2 - n1)
    naive = times["naive"] / len(scen)
    out = {"rate_hz": RATE, "samples": int(round(10.0 * RATE)) + 1, "metrics": METRICS,
           "points": [n1, n2], "sweep_marginal_s": stats(marginal),
           "naive_point_s": stats(naive), "naive_over_sweep": stats(naive / marginal),
           "naive_agrees_to": agree}
    print(f"--- a K0 + λ* point at {RATE:g} Hz: sweep marginal "
          f"{fmt(out['sweep_marginal_s'], 1e3, ' ms')}, naive "
          f"{fmt(out['naive_point_s'], 1e3, ' ms')}"
          f", naive / sweep {fmt(out['naive_over_sweep'], unit='×')} "
          f"(values agree to {agree:.1e})")
    return out


# -- Dask ----------------------------------------------------------------------------------

def _noop(x):
    return x


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def dask_throughput(repeats: int, n_points: int, tmp: Path) -> dict:
    """Points/s on 1 and 2 workers (K0 + λ*, 5 Hz), and the per-task overhead."""
    from distributed import Client, LocalCluster

    spec = spec_of(n_points, rate=5.0)
    clusters = {w: LocalCluster(n_workers=w, threads_per_worker=1, host="127.0.0.1",
                                dashboard_address="127.0.0.1:0") for w in (1, 2)}
    clients = {w: Client(c) for w, c in clusters.items()}
    try:
        for c in clients.values():  # warm the workers' caches and imports
            run_sweep(spec_of(4, rate=5.0), tmp / "warm", client=c)
        times = interleaved({f"workers={w}": (lambda c=c, w=w: run_sweep(
            spec, tmp / f"w{w}", client=c)) for w, c in clients.items()}, repeats, warmup=False)
        n_tasks = 1000
        c2 = clients[2]
        c2.gather(c2.map(_noop, range(50), pure=False))
        task = []
        for _ in range(repeats):
            t0 = perf_counter()
            c2.gather(c2.map(_noop, range(n_tasks), pure=False))
            task.append((perf_counter() - t0) / n_tasks)
    finally:
        for w in clients:
            clients[w].close()
            clusters[w].close()
    n = len(spec.points)
    out = {"points": n, "rate_hz": 5.0, "metrics": METRICS}
    for name, t in times.items():
        out[f"points_per_s_{name}"] = stats(n / t)
    out["speedup_2_over_1_workers"] = stats(times["workers=1"] / times["workers=2"])
    out["task_overhead_s"] = stats(np.array(task))
    print(f"--- Dask: {n} points at 5 Hz: " + ", ".join(
        f"{k} {fmt(out[f'points_per_s_{k}'])} points/s" for k in times) +
        f"; 2/1 workers {fmt(out['speedup_2_over_1_workers'], unit='×')}; per-task overhead "
        f"{fmt(out['task_overhead_s'], 1e3, ' ms')} (2 workers, no-op tasks)")
    return out


def big(n: int, workers: int, tmp: Path, stop_after: float | None = None) -> dict:
    """``n`` points on a new LocalCluster, as `allocator sweep` runs it; wall and peak memory.

    ``stop_after`` [s]: interrupt the sweep then (as Ctrl-C does: finished batches stay in
    the part store) and report the points finished so far and their rate.
    """
    import _thread
    import threading

    import pyarrow.parquet as pq

    from allocator.sweep.run import dask_client

    spec = spec_of(n, rate=5.0)
    timer = threading.Timer(stop_after, _thread.interrupt_main) if stop_after else None
    t0 = perf_counter()
    done = True
    with dask_client(workers, None) as client:  # the cluster `allocator sweep` starts
        t_up = perf_counter() - t0
        if timer:
            timer.start()
        try:
            res = run_sweep(spec, tmp / "big", client=client)
            seconds = np.asarray(res.rows.column("seconds").to_numpy(), dtype=float)
            counts = res.counts
        except KeyboardInterrupt:
            done = False
            parts = sorted((tmp / "big" / "sweep.parts").glob("part-*.parquet"))
            seconds = np.concatenate([pq.read_table(f).column("seconds").to_numpy()
                                      for f in parts]) if parts else np.array([np.nan])
            counts = {"finished": int(np.isfinite(seconds).sum())}
        finally:
            if timer:
                timer.cancel()
        wall = perf_counter() - t0
        worker_peaks = client.run(_peak_rss_mb)
    finished = len(spec.points) if done else int(np.isfinite(seconds).sum())
    rate = finished / (wall - t_up)
    out = {"points": len(spec.points), "finished": finished, "completed": done,
           "rate_hz": 5.0, "metrics": METRICS, "workers": workers, "wall_s": wall,
           "cluster_start_s": t_up, "points_per_s": rate, "point_seconds": stats(seconds),
           "counts": counts, "peak_rss_mb_client": _peak_rss_mb(),
           "peak_rss_mb_workers": sorted(worker_peaks.values()),
           "projected_s_64_workers": len(spec.points) / (rate * 64 / workers)}
    print(f"--- big: {finished} of {len(spec.points)} points on {workers} workers in "
          f"{wall:.1f} s ({rate:.1f} points/s after a {t_up:.1f} s start); peak RSS client "
          f"{out['peak_rss_mb_client']:.0f} MB, workers "
          f"{', '.join(f'{m:.0f}' for m in out['peak_rss_mb_workers'])} MB; 64 workers: "
          f"{out['projected_s_64_workers']:.1f} s; {counts}")
    return out


def main() -> None:
    """Run the measurements and save bench/results/bench_sweep.json."""
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--points", type=int, default=24, help="points of the larger sweep of the "
                   "marginal cost (the smaller has a quarter)")
    p.add_argument("--dask-points", type=int, default=400)
    p.add_argument("--big", type=int, default=0, help="run only the big sweep of N points")
    p.add_argument("--workers", type=int, default=2, help="workers of the big sweep")
    p.add_argument("--stop-after", type=float, help="big sweep: interrupt it after this many "
                   "seconds and report the points finished")
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    path = RESULTS / "bench_sweep.json"
    result = json.loads(path.read_text()) if path.is_file() else {}
    try:
        if args.big:
            result.setdefault("big", {})[str(args.big)] = {
                "machine": machine(), "argv": ["python", "bench/bench_sweep.py", *sys.argv[1:]],
                **big(args.big, args.workers, tmp, args.stop_after)}
        else:
            result["machine"] = machine()
            result["argv"] = ["python", "bench/bench_sweep.py", *sys.argv[1:]]
            result["point"] = point_cost(args.repeats, args.points, tmp)
            result["dask"] = dask_throughput(max(1, args.repeats // 2), args.dask_points, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
