"""The subcommands: each parses nothing, calls the library once and prints (`cmd_*`)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import AllocatorError, ArgumentError, suggest
from .args import MAX_FRAMES, _check_rate, default_out, load
from .tables import (
    _table,
    clearance_line,
    slip_lines,
    summary_table,
    task_header,
    unchecked_line,
)


def cmd_study(args: argparse.Namespace) -> int:
    """`allocator study`: every metric along the trajectory, three files and a table."""
    scenario = load(args)
    from ..report.files import output_dir

    if args.metrics is not None:
        from ..study import study_plan

        study_plan(args.metrics, "--metrics")  # checked before any work
    out = output_dir(args.out, default_out(args, scenario))  # before any work
    _check_rate(scenario, args.rate)
    from ..report.reproduction import certificate_counts, write_study
    from ..study import cone_summary, run_study

    if args.html:
        from ..report.page import check_page

        check_page(scenario, args.rate)  # before any work
    result = run_study(scenario, rate=args.rate, metrics=args.metrics, progress=True,
                       engine=args.engine)
    header = task_header(scenario, len(result.t))
    write_study(result, out, scenario, header if args.html else None)
    print(header)
    if result.clearance is not None and clearance_line(result.clearance):
        print(clearance_line(result.clearance))  # before any capability
    for line in (result.joint_speed or {}).get("lines", []):
        print(f"joint speed: {line}")
    summary = result.summary()
    print(summary_table(summary, certificate_counts(result), len(result.t)))
    for line in slip_lines(result.contacts):
        print(line)
    cones = cone_summary(result)
    if cones is not None and cones["cone"]["min"] is not None:
        print(f"lambda_opt takes the contacts' inscribed pyramid (an LP, a certified lower "
              f"bound): min {cones['pyramid']['min']:.4f}; the exact cones (Clarabel's SOCP, "
              f"column lambda_cone): min {cones['cone']['min']:.4f} at t = "
              f"{cones['cone']['t_at_min']:.2f} s, at most {cones['largest_gap']:.4f} above")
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
    if result.clearance is not None and unchecked_line(result.clearance):
        print(unchecked_line(result.clearance))
    written = [out / n for n in ("timeseries.csv", "summary.json", "capability.png",
                                 "certificates.png", "report.html")
               if (out / n).is_file() and (n != "report.html" or args.html)]
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def cmd_examples(args: argparse.Namespace) -> int:
    """`allocator examples`: the bundled scenarios, one line each."""
    from ..scene.examples import SWEEP_SUFFIX, describe, examples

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

    from ..arms.states import build_samples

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
    from ..errors import SolverNotFound
    from ..solvers.dispatch import installed_solvers

    if args.method != "all" and args.method not in known:
        raise ArgumentError("--method", f"unknown method {args.method!r}; methods are: "
                            f"all, {', '.join(known)}")
    if args.method == "all" and args.detail not in known:
        raise ArgumentError("--detail", f"unknown method {args.detail!r}; methods are: "
                            f"{', '.join(known)}")
    if args.solver is None:
        args.solver = "highs"
    else:
        from ..methods.registry import METHODS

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
    from ..methods.registry import METHODS, certify_method, evaluate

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
    claims = [(row[0], row[2]) for row in rows if row[4] == "yes" and row[5] == "no"]
    if claims:
        print("\nnot certified here: " + ", ".join(f"{name} (its own allocation loads a joint "
                                                 f"to {util}× its limit)" if float(util) > 1
                                                 else f"{name}" for name, util in claims)
              + ": the value is a claim, not a capability")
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
    from ..report.files import output_dir, staged_dir, write_csv, write_json

    out = output_dir(args.out, default_out(args, scenario))  # before any work
    _check_rate(scenario, args.rate)
    import numpy as np

    from ..arms.states import build_samples
    from ..methods.compare import compare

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
    from ..report.files import output_dir, staged_dir

    out = output_dir(args.out, default_out(args, scenario))  # before any work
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
    from ..design.goals import GOALS, design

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
    from ..errors import OutputError
    from ..report.files import output_dir
    from ..report.reproduction import write_reproduction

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
    from ..check.validate import ALLOCATIONS, validate

    report = validate(scenario, samples=args.samples, rate=args.rate,
                      allocation=ALLOCATIONS[args.allocation])
    print(report.summary())
    _welds_note(scenario)
    return 0 if report.passed else 1


def _welds_note(scenario: Any) -> None:
    """`validate` holds every grasp as a weld: say so where some grasp could slip."""
    slipping = [a.name for a in scenario.arms if a.contact is not None]
    if slipping:
        print(f"note: validate holds the grasps of {', '.join(slipping)} as welds (allocator "
              f"simulate runs them with MuJoCo's contacts): whether they slip is the certificates' "
              f"word (allocator study)")


def cmd_simulate(args: argparse.Namespace) -> int:
    """`allocator simulate`: the team in closed loop in MuJoCo along the trajectory.

    A scenario with grasps that can slip runs with MuJoCo's contacts
    (`allocator.check.contact_sim.simulate_contacts`) and prints the slip line too.
    """
    scenario = load(args)  # read the input before importing MuJoCo
    from ..report.files import output_dir

    contacts = any(a.contact is not None for a in scenario.arms)
    extra = {"--friction-margin": args.friction_margin, "--grip": args.grip}
    for flag, value in extra.items():
        if value is not None and not contacts:
            raise ArgumentError(flag, f"is for grasps that can slip; every grasp of "
                                      f"{scenario.name} is a weld")
    out = output_dir(args.out, default_out(args, scenario))  # before any work
    _check_rate(scenario, args.rate)
    from ..check.contact_sim import check_grip, check_margin, simulate_contacts
    from ..check.simulate import (
        DEFAULT_STEP,
        SimulationResult,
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
    result: SimulationResult
    if contacts:
        margin = _option(check_margin, args.friction_margin, "--friction-margin")
        grip = _option(check_grip, args.grip, "--grip")
        result = simulate_contacts(scenario, method=args.method, scale=scale, gains=gains,
                                   rate=args.rate, step=step, friction_margin=margin, grip=grip)
    else:
        result = simulate(scenario, method=args.method, scale=scale, gains=gains,
                          rate=args.rate, step=step)
    from ..report.simulation import write_simulation

    files = write_simulation(result, out)
    print(result.summary())
    print("wrote " + ", ".join(str(p) for p in files))
    return 0


def _option(check: Any, text: str | None, flag: str) -> float:
    """``text`` as a number checked by ``check`` (0 when not given); errors name ``flag``."""
    from ..check.simulate import parse_number
    from ..errors import ScenarioError

    if text is None:
        return 0.0
    try:
        return float(check(parse_number(text, flag)))
    except ScenarioError as e:
        raise ScenarioError("", flag, e.why) from e


def cmd_draw(args: argparse.Namespace) -> int:
    """`allocator draw`: the team at one instant, with an allocation and joint utilisation."""
    scenario = load(args)
    from ..report.draw import write_draw

    out = Path(args.out or default_out(args, scenario) / "draw.png")
    frame = write_draw(scenario, out, t=args.t, method=args.method)
    print(f"{scenario.name} at t = {frame.t:.4f} s: " + ", ".join(
        f"{m} = {v:.4f}" for m, v in frame.metrics.items()))
    print(f"wrote {out}")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    """`allocator animate`: the team along the trajectory, with K0, K1, λ* below."""
    scenario = load(args)
    from ..arms.states import check_rate
    from ..scene.scenario import sample_count

    check_rate(args.rate)
    rate = min(10.0, scenario.trajectory.sample_rate) if args.rate is None else args.rate
    frames = sample_count(scenario.trajectory.duration, rate)
    if frames > MAX_FRAMES:
        raise ArgumentError("--rate", f"{rate:g} Hz over {scenario.trajectory.duration:g} s is "
                            f"{frames} frames, more than the cap of {MAX_FRAMES}; lower --rate")
    _check_rate(scenario, args.rate)
    from ..report.animate import write_animation

    out = Path(args.out or default_out(args, scenario) / "animation.gif")
    n = write_animation(scenario, out, fps=args.fps, rate=args.rate, method=args.method)
    print(f"wrote {out} ({n} frames)")
    return 0


def cmd_polytope(args: argparse.Namespace) -> int:
    """`allocator polytope`: the team's wrench polytope with the task ray and λ*."""
    scenario = load(args)
    from ..report.draw import write_polytope

    out = Path(args.out or default_out(args, scenario) / "polytope.png")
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

    from ..report.files import output_dir
    from ..scene.examples import SWEEP_SUFFIX, resolve

    path = resolve(args.sweep if args.sweep.endswith(".toml") or Path(args.sweep).exists()
                   else args.sweep + SWEEP_SUFFIX)
    from ..sweep import load_sweep, run_sweep

    spec = load_sweep(path)
    out = output_dir(args.out, Path("out") / Path(args.sweep).stem)  # before any work
    if args.html:
        from ..sweep.page import check_atlas

        check_atlas(spec)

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
    files = list(result.files)
    if args.html:
        from ..sweep.page import write_atlas

        files.append(write_atlas(spec, out))
    print("wrote " + ", ".join(str(p) for p in files))
    return 0
