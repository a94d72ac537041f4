"""The `allocator` command line. Thin: it parses, calls the library, prints.

Every :class:`AllocatorError` becomes one readable line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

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

    rows = [[n, f(s["min"]), f(s["mean"]), f(s["max"]), f(s["t_at_min"], 3),
             str(s.get("infeasible", 0))] for n, s in summary.items()]
    return _table(rows, ["metric", "min", "mean", "max", "t_at_min [s]", "infeasible"])


def _check_rate(scenario, rate: float | None) -> None:
    """A ``--rate`` override, checked before any work: finite, > 0, 2 … MAX_SAMPLES samples."""
    from .arms.states import check_rate
    from .scene.scenario import check_sample_grid

    check_rate(rate)
    if rate is not None:
        check_sample_grid(scenario.trajectory.duration, rate, scenario.path, "--rate")


def add_set_flag(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable): edit the scenario by key path, as a sweep's axes do."""
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="set a scenario key before the run, e.g. object.mass=2.5 or "
                        "'arms.*.torque_limit=1.2' (repeatable; key paths as in sweeps)")


def load_scenario_arg(args: argparse.Namespace) -> Any:
    """The command's scenario: ``args.scenario`` with its ``--set`` edits (scene.keys)."""
    from .scene.keys import edit_scenario

    return edit_scenario(args.scenario, getattr(args, "set", None),
                         rate=getattr(args, "rate", None))


def cmd_study(args: argparse.Namespace) -> int:
    """`allocator study`: every metric along the trajectory, three files and a table."""
    from .report.files import output_dir
    from .report.reproduction import write_study
    from .study import run_study, study_plan

    scenario = load_scenario_arg(args)
    if args.metrics is not None:
        study_plan(args.metrics, "--metrics")  # checked before any work
    out = output_dir(args.out, Path("out") / scenario.name)  # before any work
    _check_rate(scenario, args.rate)
    result = run_study(scenario, rate=args.rate, metrics=args.metrics, progress=True,
                       engine=args.engine)
    write_study(result, out, scenario)
    print(f"{scenario.name}: {len(result.t)} samples, {scenario.d}-D task, "
          f"{len(scenario.arms)} arms")
    print(summary_table(result.summary()))
    for mode, worst in (result.failure or {}).items():
        if worst["worst_arm"] is not None:
            lam = worst["min_lambda"]
            where = "infeasible" if lam is None else f"min λ* {lam:.4f}"
            print(f"worst single failure ({mode}): {worst['worst_arm']}, {where} at t = "
                  f"{worst['t_at_min']:.3f} s; the task "
                  f"{'survives' if worst['survives'] else 'does NOT survive'}")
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


def _solve_methods(args: argparse.Namespace, known: Sequence[str]) -> tuple[str, ...]:
    """The methods `solve` evaluates, with --method, --detail and --solver checked first.

    An unknown method or solver is an error. So is ``--solver`` given for a single
    method that uses no LP solver (a closed form, or the NLP through IPOPT): it
    would be ignored, and a choice the user made must not vanish without a word.
    With ``--method all`` the solver applies to the LP methods and is kept.
    """
    from .errors import ScenarioError, SolverNotFound
    from .solvers.dispatch import installed_solvers

    if args.method != "all" and args.method not in known:
        raise ScenarioError("", "--method", f"unknown method {args.method!r}; methods are: "
                            f"all, {', '.join(known)}")
    if args.method == "all" and args.detail not in known:
        raise ScenarioError("", "--detail", f"unknown method {args.detail!r}; methods are: "
                            f"{', '.join(known)}")
    if args.solver is None:
        args.solver = "highs"
    else:
        from .methods.registry import METHODS

        method = METHODS[args.method]
        if not method.uses_solver:
            raise ScenarioError("", "--solver", f"method {args.method!r} uses no LP solver "
                                f"(it is {method.kind_text}); drop --solver {args.solver}")
        lp = installed_solvers("LP")
        if args.solver not in lp:
            raise SolverNotFound(args.solver, lp)
    return tuple(known) if args.method == "all" else (args.method,)


def cmd_solve(args: argparse.Namespace) -> int:
    """`allocator solve`: every method at one instant, with its allocation."""
    from .methods.registry import METHODS, certify_method, evaluate

    methods = _solve_methods(args, tuple(METHODS))
    scenario = load_scenario_arg(args)
    samples = _samples_until(scenario, args.t)
    sample = samples[len(samples) - 1]
    rows = []
    for m in methods:
        r = evaluate(sample, m, args.solver)
        c = certify_method(sample, m, r)[0]
        rows.append([m, f"{r.value:.6f}", f"{c.worst_utilisation:.4f}", f"{c.residual:.2e}",
                     "yes" if c.claimed else "no", "yes" if c.certified else "no"])
        if len(methods) == 1 or m == args.detail:
            detail = (m, r, c)
    print(f"{scenario.name} at t = {sample.t:.4f} s (LP solver {args.solver})")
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
    from .report.files import output_dir, staged_dir, write_csv, write_json

    scenario = load_scenario_arg(args)
    out = output_dir(args.out, Path("out") / scenario.name)  # before any work
    _check_rate(scenario, args.rate)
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
    cols: dict[str, np.ndarray] = {"t": samples.t}
    for m, mc in result.items():
        for solver, v in mc.values.items():
            cols[f"{m}__{solver}"] = v
    with staged_dir(out, ("compare.json", "compare.csv")) as stage:
        write_json(stage / "compare.json", {"scenario": scenario.name, "n_samples": n,
                                            "methods": summary})
        write_csv(stage / "compare.csv", cols)
    print(f"wrote {out / 'compare.json'}, {out / 'compare.csv'}")
    return 0


def cmd_design(args: argparse.Namespace) -> int:
    """`allocator design`: grasp, period or posture optimisation."""
    from .design.goals import design
    from .report.files import output_dir, staged_dir

    scenario = load_scenario_arg(args)
    out = output_dir(args.out, Path("out") / scenario.name)  # before any work
    options = {}
    if args.goal == "posture":
        options = {k: v for k, v in (("t", args.t), ("samples", args.samples),
                                     ("starts", args.starts), ("baseline", args.baseline))
                   if v is not None}
    elif args.goal == "min-time" and args.intervals is not None:
        options = {"intervals": args.intervals}
    if args.goal != "posture" and any(v is not None for v in (args.t, args.samples, args.starts,
                                                               args.baseline)):
        from .errors import ScenarioError

        raise ScenarioError(scenario.path, "--t/--samples/--starts/--baseline",
                            "only apply to --goal posture")
    if args.goal != "min-time" and args.intervals is not None:
        from .errors import ScenarioError

        raise ScenarioError(scenario.path, "--intervals", "only applies to --goal min-time")
    result = design(scenario, args.goal, metric=args.metric, **options)
    name = result.after.name
    files = (f"{name}.toml", f"{name}_time_law.csv", f"{name}_summary.md", f"{name}_summary.json")
    with staged_dir(out, files) as stage:
        result.write(stage)  # the files appear together
    print(result.summary())
    print(f"wrote {out / (result.after.name + '.toml')} and its _summary.md / _summary.json")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """`allocator reproduce`: regenerate docs/reproduction.md."""
    from .errors import OutputError
    from .report.files import output_dir
    from .report.reproduction import write_reproduction

    if not args.out.strip() or Path(args.out).is_dir():
        raise OutputError(f"--out: must name a file, got {args.out!r}")
    output_dir(str(Path(args.out).parent), ".")  # before any work
    path = write_reproduction(args.scenario, args.out)
    print(f"wrote {path}")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """`allocator validate`: the plan's accelerations checked in MuJoCo."""
    scenario = load_scenario_arg(args)  # read the input before importing MuJoCo
    _check_rate(scenario, args.rate)
    from .check.validate import ALLOCATIONS, validate

    report = validate(scenario, samples=args.samples, rate=args.rate,
                      allocation=ALLOCATIONS[args.allocation])
    print(report.summary())
    return 0 if report.passed else 1


def cmd_draw(args: argparse.Namespace) -> int:
    """`allocator draw`: the team at one instant, with an allocation and joint utilisation."""
    from .report.draw import write_draw

    scenario = load_scenario_arg(args)
    out = Path(args.out or Path("out") / scenario.name / "draw.png")
    frame = write_draw(scenario, out, t=args.t, method=args.method)
    print(f"{scenario.name} at t = {frame.t:.4f} s: " + ", ".join(
        f"{m} = {v:.4f}" for m, v in frame.metrics.items()))
    print(f"wrote {out}")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    """`allocator animate`: the team along the trajectory, with K0, K1, λ* below."""
    from .report.animate import write_animation

    scenario = load_scenario_arg(args)
    out = Path(args.out or Path("out") / scenario.name / "animation.gif")
    n = write_animation(scenario, out, fps=args.fps, rate=args.rate, method=args.method)
    print(f"wrote {out} ({n} frames)")
    return 0


def cmd_polytope(args: argparse.Namespace) -> int:
    """`allocator polytope`: the team's wrench polytope with the task ray and λ*."""
    from .report.draw import write_polytope

    scenario = load_scenario_arg(args)
    out = Path(args.out or Path("out") / scenario.name / "polytope.png")
    tp = write_polytope(scenario, out, t=args.t)
    print(f"{scenario.name}: team polytope with {tp.team.vertices.shape[0]} vertices and "
          f"{tp.team.A.shape[0]} facets; the task ray leaves it at λ* = {tp.exit_scale:.6f}")
    print(f"wrote {out}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """`allocator sweep`: one study per point of a design space, on Dask."""
    import signal

    from .sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    if args.workers is not None and args.workers < 0:
        from .errors import ScenarioError

        raise ScenarioError(spec.path, "--workers", f"must be >= 0, got {args.workers}")
    from .report.files import output_dir

    out = output_dir(args.out, Path("out") / Path(args.sweep).stem)  # before any work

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
    s.add_argument("--engine", default="fast", choices=("fast", "reference"),
                   help="fast (default): LP data built once, warm-started; reference: one "
                   "program per method per sample")
    s.add_argument("--metrics", help="comma-separated metrics to compute (default: all), "
                   "e.g. K0,lambda_opt; 'failure' adds the single-arm failure columns "
                   "(lambda_release_<arm>, lambda_limp_<arm>)")
    add_set_flag(s)
    s.set_defaults(run=cmd_study)

    so = sub.add_parser("solve", help="every method at one instant, with its allocation")
    so.add_argument("scenario", help="scenario TOML file")
    so.add_argument("--t", type=float, required=True, help="time [s]")
    so.add_argument("--method", default="all", help="one method, or all (default)")
    so.add_argument("--detail", default="lambda_opt",
                    help="method whose allocation is printed when --method is all")
    so.add_argument("--solver", help="LP backend of the LP methods (default highs); an "
                    "error with a method that uses none")
    add_set_flag(so)
    so.set_defaults(run=cmd_solve)

    c = sub.add_parser("compare", help="every method on every installed solver")
    c.add_argument("scenario", help="scenario TOML file")
    c.add_argument("--out", help="output directory (default: out/<scenario name>)")
    c.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    add_set_flag(c)
    c.set_defaults(run=cmd_compare)

    de = sub.add_parser("design", help="optimise grasps, period or posture; write the new "
                        "scenario and a before/after summary")
    de.add_argument("scenario", help="scenario TOML file")
    from .design.goals import GOALS

    de.add_argument("--goal", required=True, choices=tuple(GOALS))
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
    de.add_argument("--intervals", type=int, help="min-time: intervals of the path grid "
                    "(default 200)")
    add_set_flag(de)
    de.set_defaults(run=cmd_design)

    v = sub.add_parser("validate", help="check the plan's accelerations in MuJoCo")
    v.add_argument("scenario", help="scenario TOML file")
    v.add_argument("--samples", type=int, default=5, help="samples checked (default 5)")
    v.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    v.add_argument("--allocation", default="qp", choices=("qp", "lp", "lstsq"),
                   help="torques from P5's QP (default), P5's LP, or minimum-norm wrenches")
    add_set_flag(v)
    v.set_defaults(run=cmd_validate)

    dr = sub.add_parser("draw", help="the arms, the object and an allocation at one instant")
    dr.add_argument("scenario", help="scenario TOML file")
    dr.add_argument("--t", type=float, help="time [s] (default: the worst instant of K1)")
    dr.add_argument("--method", default="lambda_opt",
                    help="method whose allocation is drawn (default lambda_opt, λ*)")
    dr.add_argument("--out", help="PNG file (default: out/<scenario name>/draw.png)")
    add_set_flag(dr)
    dr.set_defaults(run=cmd_draw)

    an = sub.add_parser("animate", help="the team along the trajectory, K0, K1 and λ* below")
    an.add_argument("scenario", help="scenario TOML file")
    an.add_argument("--out", help=".gif (Pillow) or .mp4 (ffmpeg) file "
                    "(default: out/<scenario name>/animation.gif)")
    an.add_argument("--fps", type=int, default=10, help="frames per second (default 10)")
    an.add_argument("--rate", type=float,
                    help="samples drawn per second of trajectory [Hz] (default 10)")
    an.add_argument("--method", default="lambda_opt",
                    help="method whose allocation is drawn (default lambda_opt, λ*)")
    add_set_flag(an)
    an.set_defaults(run=cmd_animate)

    po = sub.add_parser("polytope", help="the team's wrench polytope, the task ray and λ*")
    po.add_argument("scenario", help="scenario TOML file")
    po.add_argument("--t", type=float, help="time [s] (default: the worst instant of K1)")
    po.add_argument("--out", help="PNG file (default: out/<scenario name>/polytope.png)")
    add_set_flag(po)
    po.set_defaults(run=cmd_polytope)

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


class _Warnings:
    """Warnings of one run, held back and shown once each when the run has ended.

    Held back so that a warning followed by an error is one stderr line (the
    error's, which counts the warnings), never two.
    """

    def __init__(self) -> None:
        self.seen: list[str] = []

    def show(self, message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        if text not in self.seen:
            self.seen.append(text)

    def flush(self) -> None:
        for text in self.seen:
            print(f"allocator: warning: {text}", file=sys.stderr)

    def suffix(self) -> str:
        n = len(self.seen)
        if not n:
            return ""
        first = self.seen[0] if len(self.seen[0]) <= 160 else self.seen[0][:157] + "..."
        return f" (after {n} warning{'s' if n > 1 else ''}, the first: {first})"


class _Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is."""


def _on_sigterm(signum, frame) -> None:
    raise _Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (2 for any AllocatorError).

    SIGINT and SIGTERM stop the run with one line (codes 130 and 143); outputs
    are moved into place all together or not at all. Warnings are shown after
    the run, or counted in the error line if it fails.
    """
    import signal

    args = build_parser().parse_args(argv)
    held = _Warnings()
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread
        previous = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = held.show
            code = int(args.run(args))
        held.flush()
        return code
    except AllocatorError as e:
        message = " ".join(str(e).split())  # one line, whatever the message holds
        print(f"allocator: error: {message}{held.suffix()}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        what = "terminated (SIGTERM)" if isinstance(e, _Terminated) else "interrupted"
        print(f"allocator: {what}; no output was left half-written (a run's files appear "
              f"all together or not at all)", file=sys.stderr)
        return 143 if isinstance(e, _Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    raise SystemExit(main())
