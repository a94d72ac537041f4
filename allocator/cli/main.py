"""The `allocator` command line. Thin: it parses, calls the library, prints.

Every :class:`AllocatorError`, a command-line mistake (:class:`ArgumentError`)
included, becomes one readable line on stderr and exit code 2. Nothing heavy is
imported before a command needs it, so ``--help``, ``--version`` and a missing
file answer at once (``bench/bench_startup.py``). Every command reads its
scenario through :func:`load` and runs inside one progress :func:`activity`.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from typing import Any

from .. import __version__
from ..errors import AllocatorError
from .args import MAX_FRAMES, Command, _count, _number, _Parser, _rate, add_set_flag
from .commands import (
    cmd_animate,
    cmd_compare,
    cmd_design,
    cmd_draw,
    cmd_examples,
    cmd_polytope,
    cmd_reproduce,
    cmd_simulate,
    cmd_solve,
    cmd_study,
    cmd_sweep,
    cmd_validate,
)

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

    for name, help, page in (
            ("study", "every metric along a scenario's trajectory", False),
            ("report", "the study and one HTML page to open offline: capability, "
                       "utilisation, certificates, the team on a time slider, failures, "
                       "the polytope", True)):
        s = _scenario_command(sub, name, help, cmd_study)
        s.add_argument("--out", help="output directory (default: out/<scenario name>)")
        s.add_argument("--rate", type=_rate, help="sample rate [Hz] (default: the scenario's)")
        s.add_argument("--engine", default="fast", choices=("fast", "reference"),
                       help="fast (default): LP data built once, warm-started; reference: one "
                       "program per method per sample")
        s.add_argument("--metrics", help="comma-separated metrics to compute (default: all), "
                       "e.g. K0,lambda_opt; 'failure' adds the single-arm failure columns "
                       "(lambda_release_<arm>, lambda_limp_<arm>)")
        if page:
            s.set_defaults(html=True)
        else:
            s.add_argument("--html", action="store_true", help="also write report.html "
                           "(what `allocator report` writes)")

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
    si.add_argument("--step", help="largest integrator step [s] (default 0.002; with "
                    "contacts at most 0.00025)")
    si.add_argument("--friction-margin", dest="friction_margin", help="contacts only: plan "
                    "the feed-forward on cones narrowed to μ (1 − M) (default 0)")
    si.add_argument("--grip", help="contacts only: the feed-forward presses every contact "
                    "with at least F [N] (default 0)")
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
    sw.add_argument("--html", action="store_true", help="also write atlas.html: the atlas "
                    "as a page to open offline, a click showing a point's numbers")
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

    from ..progress import activity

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

