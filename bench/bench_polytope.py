"""The team's wrench polytope: the `allocator polytope` command, the 6-D sections, the plane.

    python bench/bench_polytope.py [--repeats 5] [--rate 2] [--quick] [--baseline SRC]

Measured in one run, each variant interleaved with its baseline:
- ``command``: ``allocator polytope problems/dual_panda_box.toml --t 1`` as a user runs it:
  the ``allocator`` console script in a fresh process, imports included, in the
  environment this script was started in less ``PYTHONDONTWRITEBYTECODE`` (a user's
  Python keeps its bytecode cache; one untimed run writes it), the median, quartiles,
  minimum and maximum over at least 3 runs (the ≤ 8 s target), with its CPU time and
  the load average before and after; against ``command_full``, the same picture from
  the full 6-D H-representation (``team_polytope(full=True)``: the vertex enumeration
  and Qhull in 6-D the command used before), skipped by ``--quick``; and, with
  ``--baseline SRC`` (a source tree of another version, e.g. from ``git archive``), the
  same command on that tree, interleaved run by run (``command_baseline``);
- ``sections`` / ``full_6d``: `team_polytope` of that sample in-process, its two sections
  from support LPs against T's full H-representation;
- in the plane, on the paper trajectory: ``polytope`` (four parallelepipeds, their
  Minkowski sum, the ray's exit) against ``p4_lp`` (λ* alone, one HiGHS solve), and two
  arms at a common point, our `minkowski_sum` against pycapacity's `force_polytope_sum`;
- the largest |ray exit − λ*| over the samples, and the counts the README quotes (the
  command's output for both bundled pictures, the instant `allocator draw` draws).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
from common import ROOT, fmt, interleaved, paper_samples, ratio, save, stats

from allocator.polytope import arm_polytope, minkowski_sum, team_polytope
from allocator.programs.load import build_p4
from allocator.solvers.dispatch import solve

PANDA = ROOT / "problems" / "dual_panda_box.toml"
ARGS = ["polytope", str(PANDA), "--t", "1", "--out", "/tmp/bench_polytope_spatial.png"]
SCRIPT = Path(sys.executable).with_name("allocator")  # the console script a user types
COMMAND = [str(SCRIPT), *ARGS]
FULL = [sys.executable, "-c", """
import sys
from allocator.cli import main
import allocator.polytope as p
team = p.team_polytope
p.team_polytope = lambda s, full=None: team(s, full=True)
sys.exit(main(sys.argv[1:]))
""", *ARGS]
MIN_COMMAND_RUNS = 3


def user_env(source: Path = ROOT) -> dict[str, str]:
    """This environment as a user's shell has it, the library read from ``source``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(source)
    return env


CPU: dict[str, list[float]] = {}  # CPU seconds (user + system) of each command run


def run(cmd: list[str], name: str = "", source: Path = ROOT) -> str:
    """The command's standard output; raises if it fails. Its CPU time goes to CPU[name]."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True,
                          env=user_env(source))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if name:
        CPU.setdefault(name, []).append(after.ru_utime - before.ru_utime
                                        + after.ru_stime - before.ru_stime)
    return done.stdout


def spread(values: np.ndarray) -> dict[str, float]:
    """`stats` with the minimum and maximum."""
    return {**stats(values), "min": float(np.min(values)), "max": float(np.max(values))}


def main() -> None:
    """Time the variants, print medians and ratios, save bench/results/polytope.json."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate", type=float, default=2.0, help="paper samples per second [Hz]")
    ap.add_argument("--quick", action="store_true",
                    help="one repeat in-process, no full 6-D path (the command: --repeats, ≥ 3)")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="a source tree of another version: its command, interleaved")
    ap.add_argument("--baseline-label", default=None,
                    help="what the baseline tree is (e.g. its commit); default: its path")
    args = ap.parse_args()
    repeats = 1 if args.quick else args.repeats
    from pycapacity.robot import force_polytope_sum

    from allocator.arms.states import build_samples
    from allocator.methods.registry import evaluate
    from allocator.report.draw import samples_through, worst_instant
    from allocator.scene.scenario import load_scenario

    # the command as a user runs it, in fresh processes (one untimed run writes the
    # bytecode cache), against the full 6-D path and an optional baseline tree
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    out = run(COMMAND)
    commands = {"command": lambda: run(COMMAND, "command")}
    if args.baseline is not None:
        run(COMMAND, source=args.baseline.resolve())
        commands["command_baseline"] = lambda: run(COMMAND, "command_baseline",
                                                   args.baseline.resolve())
    command_times = interleaved(commands, max(args.repeats, MIN_COMMAND_RUNS), warmup=False)
    baseline = {}
    if args.baseline is not None:  # run by run, before the full path's extra run
        baseline = {"baseline": args.baseline_label or str(args.baseline),
                    "command_baseline_over_command": ratio(command_times, "command_baseline",
                                                           "command"),
                    "command_baseline_over_command_cpu": stats(
                        np.array(CPU["command_baseline"]) / np.array(CPU["command"]))}
    if not args.quick:
        cmd_times = interleaved({"command": lambda: run(COMMAND, "command"),
                                 "command_full": lambda: run(FULL, "command_full")}, 1,
                                warmup=False)
        command_times["command_full"] = cmd_times["command_full"]
        command_times["command"] = np.concatenate([command_times["command"], cmd_times["command"]])
    load_after = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(out.strip())

    # in-process, one sample of the Pandas: sections from LPs against the 6-D H-representation
    panda = samples_through(load_scenario(PANDA), 1.0)[0]
    s6 = panda[len(panda) - 1]
    lam6 = evaluate(s6, "lambda_opt").value
    tp6 = team_polytope(s6)
    variants6 = {"sections": lambda: team_polytope(s6)}
    full6 = None
    if not args.quick:
        full6 = team_polytope(s6, full=True)
        variants6["full_6d"] = lambda: team_polytope(s6, full=True)
    t6 = interleaved(variants6, 1, warmup=False)  # the full 6-D path takes a minute

    # the plane: the paper trajectory
    samples = paper_samples(args.rate)
    picks = [samples[k] for k in range(len(samples))]
    gap = max(abs(team_polytope(s).exit_scale - solve(build_p4(s), "highs").value)
              for s in picks)
    two = [(s.jacobians[0], s.jacobians[1], s.tau_max[0], s.tau_max[1], s.tau_bias[0],
            s.tau_bias[1]) for s in picks]
    variants = {
        "polytope": lambda: [team_polytope(s) for s in picks],
        "p4_lp": lambda: [solve(build_p4(s), "highs").value for s in picks],
        "ours_sum2": lambda: [minkowski_sum([arm_polytope(J1, b1, m1), arm_polytope(J2, b2, m2)])
                              for J1, J2, m1, m2, b1, b2 in two],
        "pycapacity_sum2": lambda: [force_polytope_sum(J1, J2, m1, -m1, m2, -m2, b1, b2)
                                    for J1, J2, m1, m2, b1, b2 in two],
    }
    times = interleaved(variants, repeats)
    per = {k: stats(v / len(picks)) for k, v in times.items()}
    for k, s in per.items():
        print(f"{k:16s} per sample {fmt(s, 1e3, ' ms')}")
    r_lp = ratio(times, "polytope", "p4_lp")
    r_pc = ratio(times, "pycapacity_sum2", "ours_sum2")
    print(f"polytope / P4 LP: {fmt(r_lp)}; pycapacity / ours (two arms): {fmt(r_pc)}")
    print(f"largest |ray exit − λ*| over {len(picks)} samples: {gap:.2e}")

    # what the README quotes: both pictures' counts, and the instant `allocator draw` draws
    paper = load_scenario(ROOT / "problems" / "paper_omx4.toml")
    paper_all = build_samples(paper)
    k_worst = worst_instant(paper_all)
    tp3 = team_polytope(paper_all[k_worst])
    assert tp3.team is not None
    forces, moments = tp6.sections["forces"], tp6.sections["moments"]
    command = {k: spread(v) for k, v in command_times.items()}
    for k, s in command.items():
        print(f"{k:16s} wall {fmt(s, 1.0, ' s')}, CPU {np.median(CPU[k]):.3g} s")
    sec6 = {k: stats(v) for k, v in t6.items()}
    payload = {
        "samples": len(picks), "repeats": repeats, "quick": args.quick,
        "command": "allocator polytope problems/dual_panda_box.toml --t 1",
        "command_how": "the allocator console script, a fresh process per run, imports "
                       "included, bytecode cache written by one untimed run",
        "command_wall_s": command,
        "command_cpu_s": {k: spread(np.array(v)) for k, v in CPU.items()},
        "load_average": {"before": load_before, "after": load_after},
        "command_output": out.strip().splitlines()[0],
        "spatial_in_process_s": sec6,
        "per_sample_s": per, "polytope_over_p4": r_lp,
        "pycapacity_over_ours_two_arms": r_pc,
        "max_exit_minus_lambda": float(gap),
        "spatial": {"lambda_opt": lam6, "exit": tp6.exit_scale,
                    "forces": [int(forces.vertices.shape[0]), int(forces.A.shape[0])],
                    "moments": [int(moments.vertices.shape[0]), int(moments.A.shape[0])]},
        "planar_worst": {"t": float(paper_all.t[k_worst]),
                         "vertices": int(tp3.team.vertices.shape[0]),
                         "facets": int(tp3.team.A.shape[0]), "exit": tp3.exit_scale},
    }
    cpu = float(np.median(CPU["command"]))
    wall = command["command"]
    figures = {"command_s": f"{wall['median']:.1f} s",
               "command_range_s": f"{wall['min']:.1f}–{wall['max']:.1f} s over "
                                  f"{wall['n']} runs",
               "command_cpu_s": f"{cpu:.1f} s",
               "draw_t": f"{float(paper_all.t[k_worst]):.2f} s",
               "spatial_counts": (f"forces at zero moment {forces.vertices.shape[0]} vertices "
                                  f"and {forces.A.shape[0]} facets, moments at zero force "
                                  f"{moments.vertices.shape[0]} vertices and "
                                  f"{moments.A.shape[0]} facets, λ* = {tp6.exit_scale:.4f}")}
    if full6 is not None:
        assert full6.team is not None
        payload["spatial"]["full"] = [int(full6.team.vertices.shape[0]),
                                      int(full6.team.A.shape[0])]
        payload["spatial"]["full_exit"] = full6.exit_scale
        payload["command_full_over_command"] = stats(
            command_times["command_full"] / np.median(command_times["command"]))
        payload["full_6d_over_sections"] = ratio(t6, "full_6d", "sections")
        figures["full_counts"] = (f"{full6.team.vertices.shape[0]} vertices and "
                                  f"{full6.team.A.shape[0]} facets")
        print(f"full 6-D: {figures['full_counts']}; command full / sections "
              f"{payload['command_full_over_command']['median']:.3g}×")
    if baseline:
        payload.update(baseline)
        print(f"baseline / command: wall {fmt(baseline['command_baseline_over_command'])}, "
              f"CPU {fmt(baseline['command_baseline_over_command_cpu'])}")
    path = save("polytope", payload, figures=figures)
    print(f"wrote {path}")
    assert re.search(r"λ\* = [0-9.]+", out)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
