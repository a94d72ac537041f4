"""Start-up: how soon `allocator --help`, `--version` and a missing file's error answer.

Each command runs as a fresh process (``python -m allocator.cli …``), interleaved
with two baselines measured in the same run: a bare interpreter (``python -c pass``,
the floor) and the import of the library's heavy layers (``import allocator.study,
allocator.design.goals``: pinocchio, casadi, adam, cvxpy, what every command paid
before it could answer). Figures are medians over the repeats and the ratio of each
command to the heavy import; the absolute times are of this (shared) machine. The heavy
modules each command has imported are listed, ``allocator polytope`` on the paper
scenario's (a command that computes) among them.

    python bench/bench_startup.py [--repeats 9]

Writes bench/results/bench_startup.json.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys

import numpy as np
from common import ROOT, fmt, interleaved, save, stats

HEAVY = ("pinocchio", "casadi", "adam", "mujoco", "dask", "matplotlib", "cvxpy", "scipy")


def run(*args: str) -> None:
    """One fresh process; its exit code is not checked (the missing file exits 2)."""
    subprocess.run([sys.executable, *args], cwd=ROOT, env=ENV, capture_output=True)


ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def imported(argv: list[str]) -> list[str]:
    """The heavy modules a command has imported by the time it answers."""
    code = (f"import sys\nfrom allocator.cli import main\ntry:\n    main({argv!r})\n"
            f"except SystemExit:\n    pass\nprint('HEAVY', *sorted(m for m in {HEAVY!r} "
            "if m in sys.modules), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=ENV,
                          capture_output=True, text=True)
    line = next(ln for ln in done.stderr.splitlines() if ln.startswith("HEAVY"))
    return line.split()[1:]


def cpu_seconds(args: list[str], repeats: int) -> np.ndarray:
    """User + system CPU time [s] of each of ``repeats`` fresh processes (load-proof)."""
    out = []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        run(*args)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        out.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return np.array(out)


def main() -> None:
    """Measure, print, save."""
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=9)
    repeats = p.parse_args().repeats
    commands = {
        "--help": ["--help"],
        "--version": ["--version"],
        "missing file": ["study", "no_such_scenario.toml"],
    }
    variants = {"python -c pass": lambda: run("-c", "pass"),
                "heavy import": lambda: run("-c", "import allocator.study, "
                                            "allocator.design.goals")}
    for name, argv in commands.items():
        variants[name] = lambda argv=argv: run("-m", "allocator.cli", *argv)
    times = interleaved(variants, repeats)
    out: dict = {"repeats": repeats, "seconds": {}, "cpu_seconds": {},
                 "ratio_to_heavy_import": {}, "heavy_modules_imported": {}}
    argvs = {"python -c pass": ["-c", "pass"],
             "heavy import": ["-c", "import allocator.study, allocator.design.goals"],
             **{n: ["-m", "allocator.cli", *a] for n, a in commands.items()}}
    for name, t in times.items():
        cpu = cpu_seconds(argvs[name], repeats)
        out["seconds"][name] = {**stats(t), "max": float(np.max(t))}
        out["cpu_seconds"][name] = stats(cpu)
        print(f"{name:>16}: wall {fmt(stats(t), 1e3, ' ms')}; CPU {fmt(stats(cpu), 1e3, ' ms')}")
    for name, argv in commands.items():
        r = stats(times[name] / times["heavy import"])
        out["ratio_to_heavy_import"][name] = r
        out["heavy_modules_imported"][name] = imported(argv)
        print(f"{name:>16} / heavy import: {fmt(r)}; heavy modules imported: "
              f"{out['heavy_modules_imported'][name] or 'none'}")
    # a command that computes: only the layers it uses (no cvxpy, dask or mujoco)
    polytope = ["polytope", "paper_omx4", "--t", "0.5", "--out", "/tmp/bench_startup.png"]
    out["heavy_modules_imported"]["polytope"] = imported(polytope)
    print(f"{'polytope':>16}: heavy modules imported: "
          f"{' '.join(out['heavy_modules_imported']['polytope'])}")
    print(f"wrote {save('bench_startup', out)}")


if __name__ == "__main__":
    main()
