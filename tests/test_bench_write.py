"""A benchmark run by hand writes into bench/results/quick/, the committed results only
with --write (bench/common.py), as run_all.py's full run asks.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys

from .problems import ROOT

BENCH = ROOT / "bench"
PROBE = ("import sys; sys.path.insert(0, {bench!r}); import common; "
         "print(common.RESULTS); print(sys.argv[1:])")


def _results_dir(*args: str) -> tuple[str, list[str]]:
    env = {k: v for k, v in os.environ.items() if k != "BENCH_RESULTS"}
    done = subprocess.run([sys.executable, "-c", PROBE.format(bench=str(BENCH)), *args],
                          capture_output=True, text=True, env=env, check=True)
    path, argv = done.stdout.splitlines()
    return path, ast.literal_eval(argv)


def test_a_bench_script_writes_the_committed_results_only_with_write():
    quick, argv = _results_dir("--rates", "100")
    assert quick == str(BENCH / "results" / "quick") and argv == ["--rates", "100"]
    full, argv = _results_dir("--rates", "100", "--write")
    assert full == str(BENCH / "results") and argv == ["--rates", "100"]  # taken off argv


def test_run_all_asks_for_write_on_a_full_run_only():
    listed = subprocess.run([sys.executable, str(BENCH / "run_all.py"), "--list"],
                            capture_output=True, text=True, check=True).stdout.splitlines()
    assert listed and all(line.endswith("--write") for line in listed)
    quick = subprocess.run([sys.executable, str(BENCH / "run_all.py"), "--list", "--quick"],
                           capture_output=True, text=True, check=True).stdout.splitlines()
    assert quick and not any("--write" in line for line in quick)
