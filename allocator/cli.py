"""The `allocator` command line. Thin: it parses, calls the library, prints.

Every :class:`AllocatorError`, a command-line mistake (:class:`ArgumentError`)
included, becomes one readable line on stderr and exit code 2. Nothing heavy is
imported before a command needs it, so ``--help``, ``--version`` and a missing
file answer at once (``bench/bench_startup.py``). Every command reads its
scenario through :func:`load` and runs inside one progress :func:`activity`.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from . import __version__
from .errors import AllocatorError, ArgumentError, suggest

Command = Callable[[argparse.Namespace], int]

# Size parameters, capped before any work: (smallest, largest) accepted.
SIZE_CAPS = {
    "--intervals": (1, 20_000),    # min-time path grid (default 200)
    "--samples": (1, 1_000),       # posture design samples; samples checked by validate
    "--starts": (1, 100),          # posture IPOPT starts
    "--baseline": (0, 100_000),    # posture brute-force baseline's random postures
    "--fps": (1, 120),             # animation frames per second of file
    "--workers": (0, 1_024),       # sweep worker processes
}
MAX_FRAMES = 5_000  # frames of one animation (duration × --rate)


class _Parser(argparse.ArgumentParser):
    """argparse, with its mistakes raised as :class:`ArgumentError` (one line, exit 2)."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix("allocator").strip()
        raise ArgumentError("", f"{command}: {message}" if command else message)


def _count(flag: str) -> Callable[[str], int]:
    """An argparse type: a whole number within ``SIZE_CAPS[flag]``."""
    lo, hi = SIZE_CAPS[flag]

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be a whole number in {lo} … {hi}, "
                                             f"got {value}")
        return value

    parse.__name__ = "whole number"
    return parse


def _number(text: str) -> float:
    """An argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


_number.__name__ = "number"


def _rate(text: str) -> float:
    """An argparse type: a sample rate, a finite number > 0 [Hz]."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"rate: must be a finite number > 0 [Hz], got {text!r}")
    return value


_rate.__name__ = "rate"


def load(args: argparse.Namespace) -> Any:
    """The scenario of a command: a file, or a bundled example by name (`scene.examples`)."""
    from .scene.examples import scenario_file

    path = scenario_file(args.scenario)  # a missing file is reported before numpy is loaded
    from .scene.keys import edit_scenario

    # ``--set KEY=VALUE`` edits, with the key paths and checks of a sweep's axes
    return edit_scenario(path, getattr(args, "set", None), rate=getattr(args, "rate", None))


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*header)] + [fmt.format(*r) for r in rows])


def summary_table(summary: dict[str, dict[str, float | None]],
                  certified: dict[str, dict[str, int]] | None = None, n: int = 0) -> str:
    """The study summary as an aligned text table.

    ``certified`` ({method: {claimed, certified}}, `report.reproduction.certificate_counts`)
    adds the samples at which each method's answer is certified, out of ``n``;
    unbounded (+inf) and infeasible (NaN) samples are counted in columns of their own.
    """
    def f(x: float | None, digits: int = 4) -> str:
        return "—" if x is None else f"{x:.{digits}f}"

    certified = certified or {}
    rows = []
    for name, s in summary.items():
        unb, inf = int(s.get("unbounded") or 0), int(s.get("infeasible") or 0)
        values = [f(s["min"]), f(s["mean"]), f(s["max"]), f(s["t_at_min"], 3)]
        if s["min"] is None and unb:
            values = ["+inf", "+inf", "+inf", "—"] if not inf else values
        c = certified.get(name)
        rows.append([name, *values, "—" if c is None else f"{c['certified']}/{n}",
                     str(unb), str(inf)])
    return _table(rows, ["metric", "min", "mean", "max", "t_at_min [s]", "certified",
                         "unbounded", "infeasible"])


def task_header(scenario: Any, samples: int) -> str:
    """``name: S samples, planar (d = 3), N arms``."""
    space = "planar (d = 3)" if scenario.d == 3 else "spatial (d = 6)"
    return f"{scenario.name}: {samples} samples, {space}, {len(scenario.arms)} arms"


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


def cmd_study(args: argparse.Namespace) -> int:
    """`allocator study`: every metric along the trajectory, three files and a table."""
    scenario = load(args)
    from .report.files import output_dir

    if args.metrics is not None:
        from .study import study_plan

        study_plan(args.metrics, "--metrics")  # checked before any work
    out = output_dir(args.out, Path("out") / scenario.name)  # before any work
    _check_rate(scenario, args.rate)
    from .report.reproduction import certificate_counts, write_study
    from .study import run_study

    result = run_study(scenario, rate=args.rate, metrics=args.metrics, progress=True,
                       engine=args.engine)
    write_study(result, out, scenario)
    print(task_header(scenario, len(result.t)))
    summary = result.summary()
    print(summary_table(summary, certificate_counts(result), len(result.t)))
    for name, s in summary.items():
        if s.get("gap_not_reached"):
            print(f"{name}: the global search stopped short of its gap at "
                  f"{s['gap_not_reached']} samples (status gap_not_reached, not certified)")
    for mode, worst in (result.failure or {}).items():
        if worst["worst_arm"] is not None:
            lam = worst["min_lambda"]
            where = (f"min λ* {lam:.4f}" if lam is not None else  # None: infeasible or +inf
                     "unbounded (nothing limits the load)" if worst.get("status") == "unbounded"
                     else "infeasible")
            print(f"worst single failure ({mode}): {worst['worst_arm']}, {where} at t = "
                  f"{worst['t_at_min']:.3f} s; the task "
                  f"{'survives' if worst['survives'] else 'does NOT survive'}")
    written = [out / n for n in ("timeseries.csv", "summary.json", "capability.png",
                                 "certificates.png") if (out / n).is_file()]
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def cmd_examples(args: argparse.Namespace) -> int:
    """`allocator examples`: the bundled scenarios, one line each."""
    from .scene.examples import SWEEP_SUFFIX, describe, examples

    found = examples()
    if not found:
        raise AllocatorError("no bundled scenarios found: reinstall the package")
    width = max(len(n) for n in found)
    for name, path in found.items():
        kind = "sweep   " if path.name.endswith(SWEEP_SUFFIX) else "scenario"
        print(f"{name:<{width}}  {kind}  {describe(path)}")
    print(f"run one by name from any directory: allocator study {next(iter(found))}")
    return 0


def _samples_until(scenario, t: float):
    """Samples from 0 to t (IK warm-started along the way, so the branch is the study's)."""
    import dataclasses

    import numpy as np

    from .arms.states import build_samples

    if not t >= 0 or t > scenario.trajectory.duration:
        raise ArgumentError("--t", f"must be in [0, {scenario.trajectory.duration}] s for "
                            f"{scenario.path or scenario.name}, got {t}")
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
    from .errors import SolverNotFound
    from .solvers.dispatch import installed_solvers

    if args.method != "all" and args.method not in known:
        raise ArgumentError("--method", f"unknown method {args.method!r}; methods are: "
                            f"all, {', '.join(known)}")
    if args.method == "all" and args.detail not in known:
        raise ArgumentError("--detail", f"unknown method {args.detail!r}; methods are: "
                            f"{', '.join(known)}")
    if args.solver is None:
        args.solver = "highs"
    else:
        from .methods.registry import METHODS

        method = METHODS[args.method]
        if not method.uses_solver:
            raise ArgumentError("--solver", f"method {args.method!r} uses no LP solver "
                                f"(it is {method.kind_text}); drop --solver {args.solver}")
        lp = installed_solvers("LP")
        if args.solver not in lp:
            raise SolverNotFound(args.solver, lp)
    return tuple(known) if args.method == "all" else (args.method,)


def cmd_solve(args: argparse.Namespace) -> int:
    """`allocator solve`: every method at one instant, with its allocation."""
    scenario = load(args)
    from .methods.registry import METHODS, certify_method, evaluate

    methods = _solve_methods(args, tuple(METHODS))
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
    print(f"{scenario.name} at t = {sample.t:.4f} s, "
          f"{'planar (d = 3)' if sample.d == 3 else 'spatial (d = 6)'} (LP solver {args.solver})")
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


def _statistic(v: float | None) -> str:
    """A statistic over the finite values: "—" where there were none."""
    return "—" if v is None else f"{v:.6f}"


def cmd_compare(args: argparse.Namespace) -> int:
    """`allocator compare`: every method on every installed solver."""
    scenario = load(args)
    from .report.files import output_dir, staged_dir, write_csv, write_json

    out = output_dir(args.out, Path("out") / scenario.name)  # before any work
    _check_rate(scenario, args.rate)
    import numpy as np

    from .arms.states import build_samples
    from .methods.compare import compare

    samples = build_samples(scenario, rate=args.rate, progress=True)
    n = len(samples)
    result = compare(samples)
    summary = {m: mc.summary(n) for m, mc in result.items()}
    rows = []
    for m, s in summary.items():
        differs = s["outcome_mismatches"]
        for solver, v in s["solvers"].items():
            rows.append([m, solver, _statistic(v["min"]), _statistic(v["mean"]),
                         str(v["unbounded"]), str(v["infeasible"]),
                         f"{s['max_disagreement']:.1e}"
                         + (f" (outcome differs at {differs})" if differs else ""),
                         f"{v['ms_per_sample']:.3f}"])
    print(task_header(scenario, n))
    print(_table(rows, ["method", "solver", "min", "mean", "unbounded", "infeasible",
                        "max disagreement", "ms/sample"]))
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
    scenario = load(args)
    from .report.files import output_dir, staged_dir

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
        raise ArgumentError("--t/--samples/--starts/--baseline", "only apply to --goal posture")
    if args.goal != "min-time" and args.intervals is not None:
        raise ArgumentError("--intervals", "only applies to --goal min-time")
    from .design.goals import GOALS, design

    if args.goal not in GOALS:
        raise ArgumentError("--goal", f"unknown goal {args.goal!r}"
                            + suggest(args.goal, list(GOALS), "goals are"))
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
    scenario = load(args)  # read the input before importing MuJoCo
    _check_rate(scenario, args.rate)
    from .check.validate import ALLOCATIONS, validate

    report = validate(scenario, samples=args.samples, rate=args.rate,
                      allocation=ALLOCATIONS[args.allocation])
    print(report.summary())
    return 0 if report.passed else 1


def cmd_simulate(args: argparse.Namespace) -> int:
    """`allocator simulate`: the team in closed loop in MuJoCo along the trajectory."""
    scenario = load(args)  # read the input before importing MuJoCo
    from .report.files import output_dir

    out = output_dir(args.out, Path("out") / scenario.name)  # before any work
    _check_rate(scenario, args.rate)
    from .check.simulate import (
        DEFAULT_STEP,
        check_method,
        check_scale,
        check_step,
        parse_gains,
        parse_number,
        simulate,
    )

    check_method(args.method)
    scale = check_scale(parse_number(args.scale_limits, "--scale-limits"))
    step = DEFAULT_STEP if args.step is None else check_step(parse_number(args.step, "--step"))
    gains = parse_gains(args.gains) if args.gains is not None else None
    result = simulate(scenario, method=args.method, scale=scale, gains=gains, rate=args.rate,
                      step=step)
    from .report.simulation import write_simulation

    files = write_simulation(result, out)
    print(result.summary())
    print("wrote " + ", ".join(str(p) for p in files))
    return 0


def cmd_draw(args: argparse.Namespace) -> int:
    """`allocator draw`: the team at one instant, with an allocation and joint utilisation."""
    scenario = load(args)
    from .report.draw import write_draw

    out = Path(args.out or Path("out") / scenario.name / "draw.png")
    frame = write_draw(scenario, out, t=args.t, method=args.method)
    print(f"{scenario.name} at t = {frame.t:.4f} s: " + ", ".join(
        f"{m} = {v:.4f}" for m, v in frame.metrics.items()))
    print(f"wrote {out}")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    """`allocator animate`: the team along the trajectory, with K0, K1, λ* below."""
    scenario = load(args)
    from .arms.states import check_rate
    from .scene.scenario import sample_count

    check_rate(args.rate)
    rate = min(10.0, scenario.trajectory.sample_rate) if args.rate is None else args.rate
    frames = sample_count(scenario.trajectory.duration, rate)
    if frames > MAX_FRAMES:
        raise ArgumentError("--rate", f"{rate:g} Hz over {scenario.trajectory.duration:g} s is "
                            f"{frames} frames, more than the cap of {MAX_FRAMES}; lower --rate")
    _check_rate(scenario, args.rate)
    from .report.animate import write_animation

    out = Path(args.out or Path("out") / scenario.name / "animation.gif")
    n = write_animation(scenario, out, fps=args.fps, rate=args.rate, method=args.method)
    print(f"wrote {out} ({n} frames)")
    return 0


def cmd_polytope(args: argparse.Namespace) -> int:
    """`allocator polytope`: the team's wrench polytope with the task ray and λ*."""
    scenario = load(args)
    from .report.draw import write_polytope

    out = Path(args.out or Path("out") / scenario.name / "polytope.png")
    tp = write_polytope(scenario, out, t=args.t)
    lam = tp.exit_scale
    exit_ = (f"the task ray leaves it at λ* = {lam:.6f}" if math.isfinite(lam) else
             "the task needs no wrench here (h_o^d = 0): nothing limits the load, λ* = inf"
             if lam > 0 else "the task ray misses it: the task is infeasible here (λ* = NaN)")
    print(f"{scenario.name}: {tp.summary()}; {exit_}")
    print(f"wrote {out}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """`allocator sweep`: one study per point of a design space, on Dask."""
    import signal

    from .report.files import output_dir
    from .scene.examples import SWEEP_SUFFIX, resolve

    path = resolve(args.sweep if args.sweep.endswith(".toml") or Path(args.sweep).exists()
                   else args.sweep + SWEEP_SUFFIX)
    from .sweep import load_sweep, run_sweep

    spec = load_sweep(path)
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
    print(f"{path.name}: {len(result.rows)} points ({counts}); "
          f"{result.computed} computed now")
    print("wrote " + ", ".join(str(p) for p in result.files))
    return 0


SCENARIO_HELP = "scenario TOML file, or the name of a bundled one (allocator examples)"


def _scenario_command(sub: Any, name: str, help: str, run: Command) -> argparse.ArgumentParser:
    """A subcommand that reads a scenario (its first argument), run by ``run``."""
    p = sub.add_parser(name, help=help, description=help)
    p.add_argument("scenario", help=SCENARIO_HELP)
    add_set_flag(p)
    p.set_defaults(run=run)
    return p


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = _Parser(prog="allocator", description=(
        "Task capability and load distribution for teams of arms carrying one object."))
    p.add_argument("--version", action="version", version=f"allocator {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = _scenario_command(sub, "study", "every metric along a scenario's trajectory", cmd_study)
    s.add_argument("--out", help="output directory (default: out/<scenario name>)")
    s.add_argument("--rate", type=_rate, help="sample rate [Hz] (default: the scenario's)")
    s.add_argument("--engine", default="fast", choices=("fast", "reference"),
                   help="fast (default): LP data built once, warm-started; reference: one "
                   "program per method per sample")
    s.add_argument("--metrics", help="comma-separated metrics to compute (default: all), "
                   "e.g. K0,lambda_opt; 'failure' adds the single-arm failure columns "
                   "(lambda_release_<arm>, lambda_limp_<arm>)")

    so = _scenario_command(sub, "solve", "every method at one instant, with its allocation, "
                           "and whether each answer is certified", cmd_solve)
    so.add_argument("--t", type=_number, required=True, help="time [s]")
    so.add_argument("--method", default="all", help="one method, or all (default)")
    so.add_argument("--detail", default="lambda_opt",
                    help="method whose allocation is printed when --method is all")
    so.add_argument("--solver", help="LP backend of the LP methods (default highs); an "
                    "error with a method that uses none")

    c = _scenario_command(sub, "compare", "every method on every installed solver", cmd_compare)
    c.add_argument("--out", help="output directory (default: out/<scenario name>)")
    c.add_argument("--rate", type=_rate, help="sample rate [Hz] (default: the scenario's)")

    de = _scenario_command(sub, "design", "optimise grasps, period, posture or the fastest "
                           "motion along the path (min-time); write the new scenario and a "
                           "before/after summary", cmd_design)
    de.add_argument("--goal", required=True,  # checked against design.goals.GOALS when run
                    help="grasp: grasp points on the object; period: the shortest period "
                    "(highest speed) the team carries; posture: redundant arms' postures; "
                    "min-time: the fastest time law along the path")
    de.add_argument("--metric", default="lambda", choices=("lambda", "K1"),
                    help="capability to design for: λ* (default) or the paper's K1")
    de.add_argument("--out", help="output directory (default: out/<scenario name>)")
    de.add_argument("--t", type=_number, help="posture: design at this instant [s] "
                    "(default: the worst instant of the study)")
    de.add_argument("--samples", type=_count("--samples"), help="posture: number of design "
                    "samples along the trajectory (default 1)")
    de.add_argument("--starts", type=_count("--starts"), help="posture: IPOPT starts "
                    "(default 4)")
    de.add_argument("--baseline", type=_count("--baseline"), help="posture: random postures "
                    "of the brute-force baseline (default 0: none)")
    de.add_argument("--intervals", type=_count("--intervals"), help="min-time: intervals of "
                    "the path grid (default 200)")

    v = _scenario_command(sub, "validate", "check the plan's accelerations in MuJoCo",
                          cmd_validate)
    v.add_argument("--samples", type=_count("--samples"), default=5,
                   help="samples checked (default 5)")
    v.add_argument("--rate", type=_rate, help="sample rate [Hz] (default: the scenario's)")
    v.add_argument("--allocation", default="qp", choices=("qp", "lp", "lstsq"),
                   help="torques from P5's QP (default), P5's LP, or minimum-norm wrenches")

    si = _scenario_command(sub, "simulate", "the team in closed loop in MuJoCo: feed-forward "
                           "allocation + joint PD, clipped to the limits", cmd_simulate)
    si.add_argument("--method", default="P5_qp", help="feed-forward allocation: P5_qp "
                    "(default, P5's torque-minimal QP) or a method (K1, lambda_opt, …)")
    si.add_argument("--scale-limits", default="1", dest="scale_limits",
                    help="torque limits × S (default 1)")
    si.add_argument("--gains", help="joint PD gains KP,KD [N·m/rad, N·m·s/rad] "
                    "(default 20,0.5)")
    si.add_argument("--rate", type=_rate, help="plan sample rate [Hz] (default: the "
                    "scenario's)")
    si.add_argument("--step", help="largest integrator step [s] (default 0.002)")
    si.add_argument("--out", help="output directory (default: out/<scenario name>)")

    dr = _scenario_command(sub, "draw", "the arms, the object and an allocation at one "
                           "instant", cmd_draw)
    dr.add_argument("--t", type=_number, help="time [s] (default: the worst instant of K1)")
    dr.add_argument("--method", default="lambda_opt",
                    help="method whose allocation is drawn (default lambda_opt, λ*)")
    dr.add_argument("--out", help="PNG file (default: out/<scenario name>/draw.png)")

    an = _scenario_command(sub, "animate", "the team along the trajectory, K0, K1 and λ* "
                           "below", cmd_animate)
    an.add_argument("--out", help=".gif (Pillow) or .mp4 (ffmpeg) file "
                    "(default: out/<scenario name>/animation.gif)")
    an.add_argument("--fps", type=_count("--fps"), default=10,
                    help="frames per second (default 10)")
    an.add_argument("--rate", type=_rate, help="samples drawn per second of trajectory "
                    f"[Hz] (default 10; at most {MAX_FRAMES} frames in all)")
    an.add_argument("--method", default="lambda_opt",
                    help="method whose allocation is drawn (default lambda_opt, λ*)")

    po = _scenario_command(sub, "polytope", "the team's wrench polytope, the task ray and λ*",
                           cmd_polytope)
    po.add_argument("--t", type=_number, help="time [s] (default: the worst instant of K1)")
    po.add_argument("--out", help="PNG file (default: out/<scenario name>/polytope.png)")

    sw = sub.add_parser("sweep", help="one study per point of a design space (Dask)")
    sw.add_argument("sweep", help="sweep TOML file, or the name of a bundled one")
    sw.add_argument("--out", help="output directory (default: out/<sweep file name>)")
    sw.add_argument("--workers", type=_count("--workers"), help="worker processes of a local "
                    "Dask cluster (default: one per core; 0: in-process, without Dask)")
    sw.add_argument("--scheduler", help="a running Dask scheduler: tcp://HOST:PORT or a "
                    "scheduler file")
    sw.add_argument("--resume", action="store_true",
                    help="keep the finished points of an interrupted run; compute the rest")
    sw.set_defaults(run=cmd_sweep)

    r = sub.add_parser("reproduce", help="regenerate docs/reproduction.md from the paper study")
    r.add_argument("scenario", nargs="?", default="problems/paper_omx4.toml",
                   help="the paper's scenario (default: problems/paper_omx4.toml, or the "
                   "bundled paper_omx4)")
    r.add_argument("--out", default="docs/reproduction.md",
                   help="the report's Markdown file (default: docs/reproduction.md)")
    r.set_defaults(run=cmd_reproduce)

    e = sub.add_parser("examples", help="list the bundled scenarios, one line each")
    e.set_defaults(run=cmd_examples)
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

    from .progress import activity

    held = _Warnings()
    try:
        args = build_parser().parse_args(argv)
    except AllocatorError as e:
        print(f"allocator: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread
        previous = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = held.show
            # sweep reports its own points; every other command reports through one activity
            with activity(args.command, enabled=args.command not in ("sweep", "examples")):
                code = int(args.run(args))
                sys.stdout.flush()  # a reader that left shows here, not at exit
        held.flush()
        return code
    except AllocatorError as e:
        message = " ".join(str(e).split())  # one line, whatever the message holds
        print(f"allocator: error: {message}{held.suffix()}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader left (`allocator examples | head`): stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        return 141  # 128 + SIGPIPE, as a shell reports it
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
