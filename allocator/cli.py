"""The `allocator` command line. Thin: it parses, calls the library, prints.

Every :class:`AllocatorError` becomes one readable line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Callable, Sequence

from .errors import AllocatorError

Command = Callable[[argparse.Namespace], int]


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*header)] + [fmt.format(*r) for r in rows])


def summary_table(summary: dict[str, dict[str, float | None]]) -> str:
    def f(x: float | None, digits: int = 4) -> str:
        return "—" if x is None else f"{x:.{digits}f}"

    rows = [[n, f(s["min"]), f(s["mean"]), f(s["max"]), f(s["t_at_min"], 3)]
            for n, s in summary.items()]
    return _table(rows, ["metric", "min", "mean", "max", "t_at_min [s]"])


def cmd_study(args: argparse.Namespace) -> int:
    from .report import write_study
    from .scenario import load_scenario
    from .study import run_study

    scenario = load_scenario(args.scenario)
    result = run_study(scenario, rate=args.rate)
    out = Path(args.out or Path("out") / scenario.name)
    write_study(result, out, scenario)
    print(f"{scenario.name}: {len(result.t)} samples, {scenario.d}-D task, "
          f"{len(scenario.arms)} arms")
    print(summary_table(result.summary()))
    print(f"wrote {out / 'timeseries.csv'}, {out / 'summary.json'}, {out / 'capability.png'}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .report import write_reproduction

    path = write_reproduction(args.scenario, args.out)
    print(f"wrote {path}")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from .mujoco_check import validate
    from .scenario import load_scenario

    report = validate(load_scenario(args.scenario), samples=args.samples, rate=args.rate)
    print(report.summary())
    return 0 if report.passed else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="allocator", description=(
        "Task capability and load distribution for teams of arms carrying one object."))
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("study", help="every metric along a scenario's trajectory")
    s.add_argument("scenario", help="scenario TOML file")
    s.add_argument("--out", help="output directory (default: out/<scenario name>)")
    s.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    s.set_defaults(run=cmd_study)

    v = sub.add_parser("validate", help="check the plan's accelerations in MuJoCo")
    v.add_argument("scenario", help="scenario TOML file")
    v.add_argument("--samples", type=int, default=5, help="samples checked (default 5)")
    v.add_argument("--rate", type=float, help="sample rate [Hz] (default: the scenario's)")
    v.set_defaults(run=cmd_validate)

    r = sub.add_parser("reproduce", help="regenerate docs/reproduction.md from the paper study")
    r.add_argument("scenario", nargs="?", default="problems/paper_omx4.toml")
    r.add_argument("--out", default="docs/reproduction.md")
    r.set_defaults(run=cmd_reproduce)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            return int(args.run(args))
    except AllocatorError as e:
        print(f"allocator: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("allocator: interrupted; no output was left half-written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
