"""Run every benchmark, each writing bench/results/<name>.json, then regenerate the READMEs.

    python bench/run_all.py                 # the full runs (tens of minutes), then render.py
    python bench/run_all.py --quick         # a few minutes: small runs into bench/results/quick/
    python bench/run_all.py --only naive    # the runs whose script or file contains "naive"
    python bench/run_all.py --list          # what would run

Each run is a fresh subprocess (``python bench/<script> ARGS``, with ``--write`` on a full
run: a script run by hand writes into bench/results/quick/ unless given ``--write``,
`common.RESULTS`), so one script's imports,
caches and memory do not touch the next. A quick run writes into bench/results/quick/
(``BENCH_RESULTS``), never over the committed full-run files, and renders nothing; a full
run ends with ``bench/render.py``, which rewrites the marked figures of README.md and
bench/README.md from the files just written. The results convention (paths, JSON shape,
markers) is in the docstring of bench/render.py.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


@dataclass(frozen=True)
class Run:
    """One command: its script, its full and quick arguments, the result files it writes."""

    script: str
    full: tuple[str, ...]
    quick: tuple[str, ...] | None  # None: skipped in quick mode (minutes even when small)
    files: tuple[str, ...]


RUNS: tuple[Run, ...] = (
    Run("bench_tick.py", ("--repeats", "9"), ("--repeats", "2", "--ticks", "101"), ("tick",)),
    Run("bench_tick.py", ("--latency", "--repeats", "2"),
        ("--latency", "--repeats", "1", "--rate", "100"), ("latency",)),
    Run("bench_tick.py", ("--latency", "--realtime", "--repeats", "2"), None,
        ("latency_realtime",)),
    Run("bench_tick.py", ("--tail", "--rate", "1000", "--repeats", "2"),
        ("--tail", "--rate", "100", "--repeats", "1"), ("bench_tick",)),
    Run("bench_startup.py", ("--repeats", "9"), ("--repeats", "2"), ("bench_startup",)),
    Run("bench_study_metrics.py", ("--repeats", "5"), ("--repeats", "1", "--rate", "20"),
        ("study_metrics",)),
    Run("bench_naive.py", ("--repeats", "3", "--stride", "100"),
        ("--repeats", "1", "--stride", "50", "--rate", "50"), ("naive",)),
    Run("bench_study.py", ("--repeats", "5", "--stride", "50"),
        ("--repeats", "1", "--stride", "50", "--rate", "50"), ("study",)),
    Run("bench_sample_cost.py", ("--rates", "100", "400", "--repeats", "3"),
        ("--rates", "10", "20", "--repeats", "1"), ("sample_cost",)),
    Run("bench_consistent.py", ("--rate", "100", "--chunk", "100", "--scenarios",
                                "tri_panda_tray", "--scenario-rate", "20", "--scenario-chunk",
                                "5", "--misses", "paper_omx4", "dual_panda_box"),
        ("--rate", "10", "--chunk", "50"), ("consistent",)),
    Run("bench_dynamics.py", ("--repeats", "3"), ("--repeats", "1", "--quick"), ("dynamics",)),
    Run("bench_dynamics.py", ("--streams-only",), None, ("dynamics_streams",)),
    Run("bench_scaling.py", ("--repeats", "7", "--ticks", "300"),
        ("--repeats", "1", "--ticks", "20", "--quick"), ("scaling",)),
    Run("bench_block.py", ("--repeats", "3", "--samples", "101", "1001"),
        ("--repeats", "1", "--samples", "101"), ("block_101_1001",)),
    Run("bench_block.py", ("--repeats", "1", "--samples", "10001"), None, ("block_10001",)),
    Run("bench_memory.py", (), ("--rate", "50"), ("memory",)),
    Run("bench_memory.py", ("--sweep",), ("--sweep", "--points", "500", "2000"),
        ("memory_sweep",)),
    Run("bench_memory.py", ("--cli",), ("--cli", "--rates", "10", "200"), ("memory_cli",)),
    Run("bench_min_time.py", ("--repeats", "7", "--intervals", "100"),
        ("--repeats", "1", "--intervals", "20"), ("min_time",)),
    Run("bench_casadi.py", ("--repeats", "7"), ("--repeats", "1", "--programs", "5"), ("casadi",)),
    Run("bench_polytope.py", ("--repeats", "3"), ("--quick",), ("polytope",)),
    Run("bench_waypoints.py", ("--repeats", "7"), ("--repeats", "1", "--rate", "20"),
        ("waypoints",)),
    Run("bench_refactor.py", ("--repeats", "5"), None, ("refactor",)),
    Run("bench_contacts.py", ("--repeats", "5"), ("--repeats", "1", "--rate", "20"),
        ("contacts",)),
    Run("bench_study_space.py", ("--repeats", "3"), ("--repeats", "1", "--rates", "5", "10"),
        ("study_space",)),
    Run("bench_clearance.py", ("--repeats", "5"), ("--repeats", "1", "--rate", "20"),
        ("clearance",)),
    Run("bench_sweep.py", ("--repeats", "3", "--points", "36", "--dask-points", "400"),
        ("--repeats", "1", "--points", "12", "--dask-points", "40"), ("bench_sweep",)),
    Run("bench_sweep.py", ("--big", "2000"), None, ("bench_sweep",)),
    Run("bench_sweep.py", ("--big", "20000"), None, ("bench_sweep",)),
    Run("bench_sweep.py", ("--big", "100000"), None, ("bench_sweep",)),
)
SCRIPTS = tuple(dict.fromkeys(r.script for r in RUNS))


def writes(script: str) -> tuple[str, ...]:
    """The result files (stems) that the full runs of ``script`` write."""
    return tuple(f for r in RUNS if r.script == script for f in r.files)


def main(argv: list[str] | None = None) -> int:
    """Run the selected benchmarks in turn; render the READMEs after a full run."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="small runs into bench/results/quick/, no README changes")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME",
                    help="only runs whose script or result file contains NAME")
    ap.add_argument("--list", action="store_true", help="print the commands and stop")
    ap.add_argument("--timeout", type=float, default=None,
                    help="seconds per run (default: 600 quick, none full)")
    ap.add_argument("--no-render", action="store_true", help="do not run render.py at the end")
    args = ap.parse_args(argv)
    runs = [r for r in RUNS if not args.quick or r.quick is not None]
    if args.only:
        runs = [r for r in runs if any(n in r.script or any(n in f for f in r.files)
                                       for n in args.only)]
    env = dict(os.environ)
    if args.quick:
        env["BENCH_RESULTS"] = str(HERE / "results" / "quick")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    timeout = args.timeout if args.timeout is not None else (600.0 if args.quick else None)
    failed: list[str] = []
    t_all = time.perf_counter()
    for r in runs:
        cmd = [sys.executable, str(HERE / r.script),
               *(r.quick if args.quick else (*r.full, "--write"))]
        shown = " ".join(["python", f"bench/{r.script}", *cmd[2:]])
        if args.list:
            print(shown)
            continue
        print(f"== {shown}", flush=True)
        t0 = time.perf_counter()
        try:
            done = subprocess.run(cmd, cwd=ROOT, env=env, timeout=timeout, check=False)
            ok = done.returncode == 0
        except subprocess.TimeoutExpired:
            ok = False
        print(f"== {'ok' if ok else 'FAILED'} in {time.perf_counter() - t0:.1f} s: {shown}",
              flush=True)
        if not ok:
            failed.append(shown)
    if args.list:
        return 0
    print(f"== {len(runs) - len(failed)}/{len(runs)} runs ok in "
          f"{time.perf_counter() - t_all:.0f} s")
    for f in failed:
        print(f"   failed: {f}")
    if not args.quick and not args.no_render and not failed and not args.only:
        subprocess.run([sys.executable, str(HERE / "render.py")], cwd=ROOT, check=False)
    elif not args.quick and not args.no_render:
        print("== READMEs not rendered (a partial run); `python bench/render.py` renders them")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
