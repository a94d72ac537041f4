"""Every `allocator …` command shown in the README runs as written (exit 0, no traceback).

The commands run in a scratch directory holding the bundled `problems/`, so their
outputs never touch the checkout. Slow: together they take a few minutes.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```console\n(.*?)```", text, flags=re.S)
    return [line.strip() for b in blocks for line in b.splitlines()
            if line.strip().startswith("allocator ")]


def test_readme_shows_every_subcommand():
    from allocator.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    shown = {shlex.split(c, comments=True)[1] for c in readme_commands()}
    assert set(sub.choices) <= shown, sorted(set(sub.choices) - shown)


@pytest.mark.slow
@pytest.mark.parametrize("command", readme_commands())
def test_readme_command_runs(command, tmp_path):
    (tmp_path / "problems").symlink_to(ROOT / "problems")
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    args = shlex.split(command, comments=True)[1:]  # a shell line: its comment is no argument
    done = subprocess.run([sys.executable, "-m", "allocator.cli", *args], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    progress = re.compile(r"^[\w ]+: \d+/\d+ ")  # a progress line: "sweep: 2/16 points, …"
    # every line with text is ours (IPOPT may end a solve with an empty line on stderr)
    assert all(line.startswith("allocator: ") or progress.match(line)
               for line in done.stderr.splitlines() if line.strip()), done.stderr
