"""The `allocator` command line. Thin: it parses, calls the library, prints.

Every :class:`AllocatorError` becomes one readable line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .errors import AllocatorError

Command = Callable[[argparse.Namespace], int]


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*header)] + [fmt.format(*r) for r in rows])


def summary_table(summary: dict[str, dict[str, float | None]]) -> str:
    """The study summary as an aligned text table."""
    def f(x: float | None, digits: int = 4) -> str:
        return "—" if x is None else f"{x:.{digits}f}"

    rows = [[n, f(s["min"]), f(s["mean"]), f(s["max"]), f(s["t_at_min"], 3)]
            for n, s in summary.items()]
    return _table(rows, ["metric", "min", "mean", "max", "t_at_min [s]"])


def cmd_study(args: argparse.Namespace) -> int:
    """`allocator study`: every metric along the trajectory, three files and a table."""
    from .report.reproduction import write_study
    from .scene.scenario import load_scenario
    from .study import run_study

    scenario = load_scenario(args.scenario)
    result = run_study(scenario, rate=args.rate, progress=True)
    out = Path(args.out or Path("out") / scenario.name)
    write_study(result, out, scenario)
    print(f"{scenario.name}: {len(result.t)} samples, {scenario.d}-D task, "
          f"{len(scenario.arms)} arms")
    print(summary_table(result.summary()))
    written = [out / n for n in ("timeseries.csv", "summary.json", "capability.png",
                                 "certificates.png") if (out / n).is_file()]
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _samples_until(scenario, t: float):
    """Samples from 0 to t (IK warm-started along the way, so the branch is the study's)."""
    import dataclasses

    from .arms.states import build_samples

    if not t >= 0 or t > scenario.trajectory.duration:
        from .errors import ScenarioError

        raise ScenarioError(scenario.path, "--t", f"must be in [0, "
                            f"{scenario.trajectory.duration}] s, got {t}")
    rate = scenario.trajectory.sample_rate
    n = max(1, int(np.ceil(t * rate)))
    traj = dataclasses.replace(scenario.trajectory, duration=max(t, 1e-9),
                               sample_rate=n / max(t, 1e-9))
    return build_samples(dataclasses.replace(scenario, trajectory=traj))


def cmd_solve(args: argparse.Namespace) -> int:
    """`allocator solve`: every method at one instant, with its allocation."""
    from .methods.registry import METHODS, certify_method, evaluate
    from .scene.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    samples = _samples_until(scenario, args.t)
    sample = samples[len(samples) - 1]
    methods = METHODS if args.method == "all" else (args.method,)
    rows = []
    for m in methods:
        r = evaluate(sample, m, args.solver)
        c = certify_method(sample, m, r)[0]
        rows.append([m, f"{r.value:.6f}", f"{c.worst_utilisation:.4f}", f"{c.residual:.2e}",
                     "yes" if c.claimed else "no", "yes" if c.certified else "no"])
        if len(methods) == 1 or m == args.detail:
            detail = (m, r, c)
    print(f"{scenario.name} at t = {sample.t:.4f} s (solver {args.solver})")
    print(_table(rows, ["method", "value", "worst util", "residual", "claims", "certified"]))
    m, r, c = detail
    print(f"\nallocation of {m} at the nominal load:")
    wrench_names = ["f_x [N]", "f_z [N]", "t_y [N·m]"] if sample.d == 3 else \
        ["f_x [N]", "f_y [N]", "f_z [N]", "t_x [N·m]", "t_y [N·m]", "t_z [N·m]"]
    arows = []
    for i, name in enumerate(samples.arm_names):
        arows.append([name] + [f"{x:+.4f}" for x in r.wrenches[i]] +
                     [" ".join(f"{x:+.4f}" for x in c.torques[i]), f"{c.utilisation[i]:.4f}"])
    print(_table(arows, ["arm"] + wrench_names + ["τ [N·m]", "util"]))
    verdict = "is certified" if c.certified else ("is NOT certified" if c.claimed else
                                                  "claims nothing")
    print(f"{m} = {r.value:.6f} {verdict}: worst utilisation {c.worst_utilisation:.4f}, "
          f"object-wrench residual {c.residual:.2e}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """`allocator compare`: every method on every installed solver."""
    from .arms.states import build_samples
    from .methods.compare import compare
    from .report.files import write_csv, write_json
    from .scene.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    samples = build_samples(scenario, rate=args.rate, progress=True)
    n = len(samples)
    result = compare(samples)
    summary = {m: mc.summary(n) for m, mc in result.items()}
    rows = []
    for m, s in summary.items():
        for solver, v in s["solvers"].items():
            rows.append([m, solver, f"{v['min']:.6f}", f"{v['mean']:.6f}",
                         f"{s['max_disagreement']:.1e}", f"{v['ms_per_sample']:.3f}"])
    print(f"{scenario.name}: {n} samples")
    print(_table(rows, ["method", "solver", "min", "mean", "max disagreement", "ms/sample"]))
    out = Path(args.out or Path("out") / scenario.name)
    write_json(out / "compare.json", {"scenario": scenario.name, "n_samples": n,
                                      "methods": summary})
    cols: dict[str, np.ndarray] = {"t": samples.t}
    for m, mc in result.items():
        for solver, v in mc.values.items():
            cols[f"{m}__{solver}"] = v
    write_csv(out / "compare.csv", cols)
    print(f"wrote {out / 'compare.json'}, {out / 'compare.csv'}")
    return 0


def cmd_design(args: argparse.Namespace) -> int:
    """`allocator design`: grasp, period or posture optimisation."""
    from .design.goals import design
    from .scene.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out or Path("out") / scenario.name)
    options = {}
    if args.goal == "posture":
        options = {k: v for k, v in (("t", args.t), ("samples", args.samples),
                                     ("starts", args.starts), ("baseline", args.baseline))
                   if v is not None}
    elif any(v is not None for v in (args.t, args.samples, args.starts, args.baseline)):
        from .errors import ScenarioError

        raise ScenarioError(scenario.path, "--t/--samples/--starts/--baseline",
                            "only apply to --goal posture")
    result = design(scenario, args.goal, metric=args.metric, out=out, **options)
    print(result.summary())
    print(f"wrote {out / (result.after.name + '.toml')} and its _summary.md / _summary.json")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """`allocator reproduce`: regenerate docs/reproduction.md."""
    from .report.reproduction import write_reproduction

    path = write_reproduction(args.scenario, args.out)
    print(f"wrote {path}")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """`allocator validate`: the plan's accelerations checked in MuJoCo."""
    from .check.validate import ALLOCATIONS, validate
    from .scene.scenario import load_scenario

    report = validate(load_scenario(args.scenario), samples=args.samples, rate=args.rate,
                      allocation=ALLOCATIONS[args.allocation])
    print(report.summary())
    return 0 if report.passed else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    """`allocator sweep`: one study per point of a design space, on Dask."""
    import signal

    from .sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    if args.workers is not None and args.workers < 0:
        from .errors import ScenarioError

        raise ScenarioError(spec.path, "--workers", f"must be >= 0, got {args.workers}")
    out = Path(args.out or Path("out") / Path(args.sweep).stem)

    def terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)  # SIGTERM keeps finished points too
    try:
        result = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume, progress=True)
    except KeyboardInterrupt:
        print(f"allocator: interrupted; finished points are kept in {out / 'sweep.parts'}, "
              f"rerun with --resume to compute the rest", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    counts = ", ".join(f"{n} {s}" for s, n in sorted(result.counts.items()))
    print(f"{Path(args.sweep).name}: {len(result.rows)} points ({counts}); "
          f"{result.computed} computed now")
    print("wrote " + ", ".join(str(p) for p in result.files))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(prog="allocator", description=(
        "Task capability and load distribution for teams of arms carrying one object."))
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("study", help="every metric along a scenario's trajectory")
    s.add_argument("scenario", help="scenario TOML file")
    s.add_argument("--out", help="output directory (default: out/<scenario name>)")
    s.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    s.set_defaults(run=cmd_study)

    so = sub.add_parser("solve", help="every method at one instant, with its allocation")
    so.add_argument("scenario", help="scenario TOML file")
    so.add_argument("--t", type=float, required=True, help="time [s]")
    so.add_argument("--method", default="all", help="one method, or all (default)")
    so.add_argument("--detail", default="lambda_opt",
                    help="method whose allocation is printed when --method is all")
    so.add_argument("--solver", default="highs", help="LP backend (default highs)")
    so.set_defaults(run=cmd_solve)

    c = sub.add_parser("compare", help="every method on every installed solver")
    c.add_argument("scenario", help="scenario TOML file")
    c.add_argument("--out", help="output directory (default: out/<scenario name>)")
    c.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    c.set_defaults(run=cmd_compare)

    de = sub.add_parser("design", help="optimise grasps, period or posture; write the new "
                        "scenario and a before/after summary")
    de.add_argument("scenario", help="scenario TOML file")
    de.add_argument("--goal", required=True, choices=("grasp", "period", "posture"))
    de.add_argument("--metric", default="lambda", choices=("lambda", "K1"),
                    help="capability to design for: λ* (default) or the paper's K1")
    de.add_argument("--out", help="output directory (default: out/<scenario name>)")
    de.add_argument("--t", type=float, help="posture: design at this instant [s] "
                    "(default: the worst instant of the study)")
    de.add_argument("--samples", type=int, help="posture: number of design samples along "
                    "the trajectory (default 1)")
    de.add_argument("--starts", type=int, help="posture: IPOPT starts (default 4)")
    de.add_argument("--baseline", type=int, help="posture: random postures of the "
                    "brute-force baseline (default 0: none)")
    de.set_defaults(run=cmd_design)

    v = sub.add_parser("validate", help="check the plan's accelerations in MuJoCo")
    v.add_argument("scenario", help="scenario TOML file")
    v.add_argument("--samples", type=int, default=5, help="samples checked (default 5)")
    v.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    v.add_argument("--allocation", default="qp", choices=("qp", "lp", "lstsq"),
                   help="torques from P5's QP (default), P5's LP, or minimum-norm wrenches")
    v.set_defaults(run=cmd_validate)

    sw = sub.add_parser("sweep", help="one study per point of a design space (Dask)")
    sw.add_argument("sweep", help="sweep TOML file")
    sw.add_argument("--out", help="output directory (default: out/<sweep file name>)")
    sw.add_argument("--workers", type=int, help="worker processes of a local Dask cluster "
                    "(default: one per core; 0: in-process, without Dask)")
    sw.add_argument("--scheduler", help="a running Dask scheduler: tcp://HOST:PORT or a "
                    "scheduler file")
    sw.add_argument("--resume", action="store_true",
                    help="keep the finished points of an interrupted run; compute the rest")
    sw.set_defaults(run=cmd_sweep)

    r = sub.add_parser("reproduce", help="regenerate docs/reproduction.md from the paper study")
    r.add_argument("scenario", nargs="?", default="problems/paper_omx4.toml")
    r.add_argument("--out", default="docs/reproduction.md")
    r.set_defaults(run=cmd_reproduce)
    return p


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"allocator: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (2 for any AllocatorError)."""
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _one_line_warning
            return int(args.run(args))
    except AllocatorError as e:
        print(f"allocator: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("allocator: interrupted; no output was left half-written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
