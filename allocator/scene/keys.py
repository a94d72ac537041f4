"""Key paths into a scenario's TOML, and scenarios edited by them (``--set KEY=VALUE``).

A key path is dotted keys of the scenario's TOML, with ``[i]`` for a list entry
(``arms.arm1.grasp.point[2]``). Under ``arms`` the next part names an arm (``arm1``),
every arm (``*``) or an index (``arms[0]``). A key must exist in the scenario file and
a value must have the kind of the value it replaces (a number for a number, a list of
as many entries for a list, …); anything wrong raises `ScenarioError` naming the key,
with a "did you mean" for a misspelt one.

The one parser of key paths: sweep axes (`allocator.sweep.spec`) and every command's
``--set`` (`edit_scenario`) go through `resolve_key`, `check_value` and `assign`.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import ScenarioError, suggest

Value = float | bool | str | list[Any]
Step = tuple[str, Any]  # ("key", name) | ("index", i): one step of a concrete key path


def read_toml(path: Path, fail: Any) -> dict[str, Any]:
    """A TOML file: UTF-8 with or without a byte-order mark, LF or CRLF line ends.

    ``fail(why)`` makes the exception raised for a missing, unreadable or malformed file.
    """
    try:
        if path.is_dir():
            raise fail("is a directory, not a TOML file")
        raw = path.read_bytes()
    except FileNotFoundError:
        raise fail(f"file not found: {path}") from None
    except OSError as e:
        raise fail(f"cannot read {path}: {e.strerror or e}") from e
    try:
        text = raw.decode("utf-8-sig").replace("\r\n", "\n")
    except UnicodeDecodeError as e:
        raise fail(f"{path} is not UTF-8 text: {e}") from e
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise fail(f"malformed TOML in {path}: {e}") from e
    except RecursionError:
        raise fail(f"malformed TOML in {path}: nested too deep to read") from None



_PART = re.compile(r"(\*|[A-Za-z0-9_-]+)((?:\[\d+\])*)$")


def parse_key(key: str) -> list[tuple[str, Any]]:
    """``arms.arm1.grasp.point[2]`` → [("key", "arms"), ("key", "arm1"), …, ("index", 2)].

    Raises ValueError if it is not a key path.
    """
    steps: list[tuple[str, Any]] = []
    if not key:
        raise ValueError("empty key path")
    for part in key.split("."):
        m = _PART.match(part)
        if not m:
            raise ValueError(f"'{part}' is not a key (letters, digits, '_', '-', '*', "
                             f"then [index]s)")
        steps.append(("key", m.group(1)))
        steps.extend(("index", int(i)) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return steps


def resolve_key(data: Any, key: str) -> list[tuple[Step, ...]]:
    """The concrete paths of a key path in ``data``. Raises ValueError with a suggestion."""
    steps = parse_key(key)
    paths: list[tuple[Step, ...]] = [()]
    node_of: dict[tuple[Step, ...], Any] = {(): data}
    shown = ""
    for kind, name in steps:
        new: list[tuple[Step, ...]] = []
        for p in paths:
            node = node_of[p]
            if kind == "index":
                if not isinstance(node, list):
                    raise ValueError(f"'{shown}' is not a list, so [{name}] does not apply")
                if name >= len(node):
                    raise ValueError(f"'{shown}' has {len(node)} entries, no [{name}]")
                q = p + (("index", name),)
                new.append(q)
                node_of[q] = node[name]
            elif isinstance(node, list) and node and all(isinstance(x, dict) for x in node):
                arm_names = [str(x.get("name", "")) for x in node]
                picks = range(len(node)) if name == "*" else \
                    [arm_names.index(name)] if name in arm_names else []
                if not picks:
                    raise ValueError(f"'{shown}' has no entry named '{name}'"
                                     + suggest(name, arm_names + ["*"]))
                for j in picks:
                    q = p + (("index", j),)
                    new.append(q)
                    node_of[q] = node[j]
            elif isinstance(node, dict):
                if name not in node:
                    where = f"'{shown}'" if shown else "the scenario"
                    raise ValueError(f"{where} has no key '{name}'"
                                     + suggest(name, [str(k) for k in node]))
                q = p + (("key", name),)
                new.append(q)
                node_of[q] = node[name]
            else:
                raise ValueError(f"'{shown}' is a value, it has no key '{name}'")
        paths = new
        shown = f"{shown}.{name}" if kind == "key" and shown else \
            (name if kind == "key" else f"{shown}[{name}]")
    for p in paths:
        if isinstance(node_of[p], dict) or (isinstance(node_of[p], list) and node_of[p]
                                            and isinstance(node_of[p][0], dict)):
            raise ValueError(f"'{key}' is a table; sweep one of its keys")
    return paths


def get_path(data: Any, path: tuple[Step, ...]) -> Any:
    """The value at a concrete path."""
    for _, name in path:
        data = data[name]
    return data


def set_key(data: dict[str, Any], key: str, value: Value) -> dict[str, Any]:
    """A deep copy of a scenario's TOML data with ``key`` (a key path) set to ``value``.

    Raises ValueError if ``key`` does not exist in ``data``.
    """
    out = copy.deepcopy(data)
    for p in resolve_key(out, key):
        assign(out, p, value)
    return out


def assign(data: Any, path: tuple[Step, ...], value: Value) -> None:
    """Set the value at a concrete path (a copy of ``value``)."""
    node = get_path(data, path[:-1])
    node[path[-1][1]] = copy.deepcopy(value)


# Keys where one number stands for every joint (`allocator.scene.scenario.ArmSpec`): a
# number set where the file holds the per-joint list fits it, every entry taking it.
PER_JOINT = frozenset({"torque_limit", "velocity_limit", "no_load_speed"})
PER_JOINT_PAIRS = frozenset({"torque_range"})  # one [lower, upper] fits the list of pairs


def spread(key: str, old: Any, v: Any) -> Any:
    """``v``, or one value as the per-joint list ``old`` of a `PER_JOINT` key, every entry it.

    For a `PER_JOINT_PAIRS` key the one value is a pair (``[l, u]`` or ``[[l, u]]``).
    """
    name = re.split(r"[.\[]", key.rsplit(".", 1)[-1])[0]
    if name in PER_JOINT_PAIRS and isinstance(old, list) and old and all(
            _numbers(p, 2) for p in old):
        pair = v[0] if isinstance(v, list) and len(v) == 1 and isinstance(v[0], list) else v
        return [[float(x) for x in pair]] * len(old) if _numbers(pair, 2) else v
    number = isinstance(v, (int, float)) and not isinstance(v, bool)
    joints = isinstance(old, list) and bool(old) and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in old)
    return [float(v)] * len(old) if number and joints and name in PER_JOINT else v


def _numbers(v: Any, n: int) -> bool:
    """Whether ``v`` is a list of ``n`` numbers."""
    return isinstance(v, list) and len(v) == n and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)


def same_kind(old: Any, v: Any) -> bool:
    """Whether ``v`` may replace ``old``: the same kind, lists of one length entry by entry."""
    if isinstance(old, bool) or isinstance(v, bool):
        return isinstance(old, bool) and isinstance(v, bool)
    if isinstance(old, (int, float)):
        return isinstance(v, (int, float))
    if isinstance(old, str):
        return isinstance(v, str)
    if isinstance(old, list):
        return isinstance(v, list) and len(v) == len(old) and all(
            same_kind(a, b) for a, b in zip(old, v))
    return False


def normal(v: Any) -> Value:
    """Numbers as floats, so that 2 and 2.0 are one value (one id, one column type)."""
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    return [normal(x) for x in v]




def check_value(key: str, old: Any, v: Any) -> Value:
    """``v`` as the value of ``key`` (scenario value ``old``); ValueError if it does not fit.

    A number fits the per-joint list of a `PER_JOINT` key (`spread`).
    """
    v = spread(key, old, v)
    if not same_kind(old, v):
        raise ValueError(f"{v!r} does not fit '{key}', whose scenario value is {old!r}")
    return normal(v) if not isinstance(old, int) or isinstance(old, bool) else v


def parse_setting(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` → (key, value); ValueError without ``=``.

    VALUE is read as a TOML value (``2.5``, ``[0.1, 0, 0]``, ``true``, ``"x"``), or as a
    bare string if it is not one.
    """
    key, eq, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not eq or not key:
        raise ValueError(f"'{text}' is not KEY=VALUE (e.g. object.mass=2.5)")
    if not raw:
        raise ValueError(f"'{key}=' has no value")
    try:
        return key, tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return key, raw


def apply_settings(data: dict[str, Any], settings: Sequence[str], path: str = "",
                   flag: str = "--set") -> dict[str, Any]:
    """A deep copy of ``data`` with every ``KEY=VALUE`` set, each checked as a sweep axis is.

    Raises `ScenarioError` (key ``--set KEY``) for a malformed setting, a key not in the
    scenario, a value of the wrong kind, or two settings of one scenario key.
    """
    out = copy.deepcopy(data)
    done: list[tuple[str, tuple[Step, ...]]] = []
    for text in settings:
        try:
            key, value = parse_setting(text)
        except ValueError as e:
            raise ScenarioError(path, flag, str(e)) from None
        where = f"{flag} {key}"
        try:
            paths = resolve_key(out, key)
            values = [check_value(key, get_path(out, p), value) for p in paths]
        except ValueError as e:
            raise ScenarioError(path, where, str(e)) from None
        for p in paths:
            for other, q in done:
                if p[:len(q)] == q or q[:len(p)] == p:
                    raise ScenarioError(path, where, f"sets the same scenario key as "
                                        f"{flag} {other}")
        for p, v in zip(paths, values):
            assign(out, p, v)
        done.extend((key, p) for p in paths)
    return out


SAMPLE_RATE = (("key", "trajectory"), ("key", "sample_rate"))  # the path a rate overrides


def edit_scenario(path: str | Path, settings: Sequence[str] | None = None,
                  rate: float | None = None) -> Any:
    """`allocator.scene.scenario.load_scenario` of ``path`` with ``--set`` settings applied.

    The file is read as the loader reads it (UTF-8 with or without a BOM, LF or CRLF),
    the settings applied by `apply_settings`, and the result goes through the loader's
    checks (`parse_scenario`), relative paths starting at the file's directory. With a
    command's ``rate`` (``--rate``), setting ``trajectory.sample_rate`` is an error: the
    rate would override it.
    """
    from .scenario import load_scenario, parse_scenario

    if not settings:
        return load_scenario(path)
    path = Path(path)
    if not path.is_file():
        load_scenario(path)  # its error: missing file, a directory, …
    data = read_toml(path, lambda why: ScenarioError(str(path), "", why))
    edited = apply_settings(data, settings, str(path))
    if rate is not None:
        for text in settings:
            key = parse_setting(text)[0]
            if any(p == SAMPLE_RATE for p in resolve_key(data, key)):
                raise ScenarioError(str(path), f"--set {key}", f"is overridden by --rate "
                                    f"{rate:g}: the run samples at {rate:g} Hz; drop one")
    return parse_scenario(edited, base_dir=path.parent, path=str(path))


