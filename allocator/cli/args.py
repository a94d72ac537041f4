"""The command line's arguments: number types with their caps, the scenario loader, --set."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from ..errors import ArgumentError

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
    from ..scene.examples import scenario_file

    path = scenario_file(args.scenario)  # a missing file is reported before numpy is loaded
    from ..scene.keys import edit_scenario

    # ``--set KEY=VALUE`` edits, with the key paths and checks of a sweep's axes
    return edit_scenario(path, getattr(args, "set", None), rate=getattr(args, "rate", None))


def default_out(args: argparse.Namespace, scenario: Any) -> Path:
    """``out/<scenario name>``, where a command writes without ``--out``.

    A run with ``--set`` edits the scenario, so its files are not the plain scenario's:
    they go to ``out/<name>-set-<8 hex digits>``, the digits a hash of the settings in
    their order (the same settings, the same folder), and never overwrite the plain run's.
    """
    settings = list(getattr(args, "set", None) or [])
    if not settings:
        return Path("out") / scenario.name
    import hashlib

    digest = hashlib.sha256("\n".join(settings).encode()).hexdigest()[:8]
    return Path("out") / f"{scenario.name}-set-{digest}"


def _check_rate(scenario, rate: float | None) -> None:
    """A ``--rate`` override, checked before any work: finite, > 0, 2 … MAX_SAMPLES samples."""
    from ..arms.states import check_rate
    from ..scene.scenario import check_sample_grid

    check_rate(rate)
    if rate is not None:
        check_sample_grid(scenario.trajectory.duration, rate, scenario.path, "--rate")


def add_set_flag(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable): edit the scenario by key path, as a sweep's axes do."""
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="set a scenario key before the run, e.g. object.mass=2.5 or "
                        "'arms.*.torque_limit=1.2' (repeatable; key paths as in sweeps); "
                        "without --out the run writes to out/<name>-set-<hash>")
