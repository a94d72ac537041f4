"""The figures of README.md and bench/README.md, generated from bench/results/*.json.

    python bench/render.py            # rewrite every marked region from its JSON file
    python bench/render.py --check    # exit 1, listing each region that differs

A marked region is ``<!-- bench:FILE:KEY -->text<!-- /bench -->`` (or
``<!-- bench:FILE:KEY|FMT -->``). FILE names ``bench/results/FILE.json``; KEY is looked
up in that file's ``"figures"`` (a pre-formatted string, inserted as it is), else as a
dotted path into the JSON (``ratio.median``, list items by index), formatted with the
format spec FMT (default ``.3g``); ``*1e6:.3g`` scales first (seconds shown in µs).
A missing file or key is an error, never a blank. Units and words stay outside the
marker.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
READMES = (ROOT / "README.md", HERE / "README.md")
REGION = re.compile(r"<!-- bench:(?P<file>[A-Za-z0-9_.-]+):(?P<key>[^|>]+?)"
                    r"(?:\|(?P<fmt>[^\s>]*))? -->(?P<text>.*?)<!-- /bench -->", re.DOTALL)


class FigureError(Exception):
    """A marker names a file or key that the results do not have."""


def lookup(data: dict[str, Any], key: str) -> Any:
    """``data["figures"][key]`` if there, else the value at the dotted path ``key``."""
    figures = data.get("figures", {})
    if key in figures:
        return figures[key]
    node: Any = data
    parts = key.split(".")
    while parts:
        if isinstance(node, dict):  # the longest run of parts that is a key ("p99.9")
            for n in range(len(parts), 0, -1):
                if ".".join(parts[:n]) in node:
                    node, parts = node[".".join(parts[:n])], parts[n:]
                    break
            else:
                raise FigureError(f"no {key!r} (at {parts[0]!r})")
        elif (isinstance(node, list) and parts[0].lstrip("-").isdigit()
              and -len(node) <= int(parts[0]) < len(node)):
            node, parts = node[int(parts[0])], parts[1:]
        else:
            raise FigureError(f"no {key!r} (at {parts[0]!r})")
    return node


def figure(results: Path, file: str, key: str, fmt: str | None) -> str:
    """The text of one region."""
    path = results / f"{file}.json"
    if not path.is_file():
        raise FigureError(f"no results file {path}")
    value = lookup(json.loads(path.read_text()), key)
    if isinstance(value, str):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FigureError(f"{file}:{key} is {type(value).__name__}, not a number or a string")
    scale, spec = 1.0, fmt or ".3g"
    if spec.startswith("*"):  # "*1e6:.3g": seconds shown in µs
        factor, _, spec = spec[1:].partition(":")
        scale, spec = float(factor), spec or ".3g"
    try:
        return format(value * scale if scale != 1.0 else value, spec)
    except ValueError as e:
        raise FigureError(f"{file}:{key}: format {spec!r} does not fit {value!r} ({e})") from e


def render(text: str, results: Path, where: str = "") -> tuple[str, list[str]]:
    """(the text with every region filled in, the problems found)."""
    problems: list[str] = []

    def fill(m: re.Match[str]) -> str:
        try:
            new = figure(results, m["file"], m["key"], m["fmt"])
        except FigureError as e:
            line = text.count("\n", 0, m.start()) + 1
            problems.append(f"{where}:{line}: {e}")
            return m.group(0)
        head = m.group(0)[:m.start("text") - m.start()]
        return f"{head}{new}<!-- /bench -->"

    return REGION.sub(fill, text), problems


def differences(results: Path, files: tuple[Path, ...] = READMES) -> list[str]:
    """Every region whose text is not what its JSON gives, and every broken marker."""
    out: list[str] = []
    for path in files:
        text = path.read_text()
        new, problems = render(text, results, path.name)
        out += problems
        for old_m, new_m in zip(REGION.finditer(text), REGION.finditer(new), strict=True):
            if old_m["text"] != new_m["text"]:
                line = text.count("\n", 0, old_m.start()) + 1
                out.append(f"{path.name}:{line}: {old_m['file']}:{old_m['key']} "
                           f"says {old_m['text']!r}, its JSON {new_m['text']!r}")
    return out


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or, with --check, compare) the regions of both READMEs."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 on a difference")
    ap.add_argument("--results", type=Path, default=HERE / "results",
                    help="the results directory (default: bench/results)")
    args = ap.parse_args(argv)
    if args.check:
        diffs = differences(args.results)
        for d in diffs:
            print(d)
        return 1 if diffs else 0
    bad = []
    for path in READMES:
        text = path.read_text()
        new, problems = render(text, args.results, path.name)
        bad += problems
        if not problems and new != text:
            path.write_text(new)
            print(f"rewrote {path}")
    for p in bad:
        print(p, file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
