"""Reading a TOML table key by key: typed values, units checked, the key path in every error.

`_Reader` wraps one table of a scenario file: each getter (``number``, ``vector``,
``string``, ``table`` …) checks the value's type and range and names the dotted key
(``arms[2].grasp.point``) in the `ScenarioError` it raises; `_finish` refuses the keys
a table holds that no getter asked for, with a "did you mean" where one is close.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

from ..errors import ScenarioError, close_match, suggest
from .ranges import out_of_range


class _Reader:
    """Reads one TOML table, tracking the dotted key for error messages."""

    def __init__(self, path: str, table: Any, where: str) -> None:
        self.path, self.where = path, where
        if not isinstance(table, dict):
            raise ScenarioError(path, where, f"must be a table, got {_kind(table)}")
        self.table = table
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        name = _show_key(name)
        return f"{self.where}.{name}" if self.where else name

    def fail(self, name: str, why: str) -> ScenarioError:
        return ScenarioError(self.path, self.key(name), why)

    def has(self, name: str) -> bool:
        return name in self.table

    def raw(self, name: str, default: Any = ...) -> Any:
        if name not in self.table:
            if default is ...:
                raise self.fail(name, "missing" + self._typo_of(name))
            return default
        self.used.add(name)
        return self.table[name]

    def _typo_of(self, name: str) -> str:
        close = close_match(name, [str(k) for k in self.table])
        return f" (is '{close}' a misspelling?)" if close else ""

    def number(self, name: str, default: Any = ..., positive: bool = False,
               nonnegative: bool = False) -> float:
        v = self.raw(name, default)
        if v is default and default is not ...:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(name, f"must be a number, got {_kind(v)}")
        v = _to_float(v)
        if not math.isfinite(v):
            raise self.fail(name, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.fail(name, f"must be > 0, got {v}")
        if nonnegative and v < 0:
            raise self.fail(name, f"must be >= 0, got {v}")
        self.in_range(name, v)
        return v

    def in_range(self, name: str, v: float, entry: str = "") -> None:
        """Refuse ``v`` outside the physical range of this key (`ranges.RANGES`)."""
        why = out_of_range(self.key(name), v)
        if why is not None:
            raise ScenarioError(self.path, self.key(name) + entry, why)

    def vector(self, name: str, n: int | None = 3, default: Any = ...) -> np.ndarray:
        v = self.raw(name, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, list):
            raise self.fail(name, f"must be a list of numbers, got {_kind(v)}")
        if n is not None and len(v) != n:
            raise self.fail(name, f"must have {n} entries, got {len(v)}")
        if n is None and not v:
            raise self.fail(name, "must not be empty")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.fail(name, f"must hold numbers only, got {_kind(x)}")
        a = np.array([_to_float(x) for x in v], dtype=float)
        if not np.all(np.isfinite(a)):
            raise self.fail(name, "must be finite (no nan or inf)")
        if a.size and self.key(name) == "gravity":
            with np.errstate(over="ignore"):  # |g| of huge entries is inf: out of range
                self.in_range(name, float(np.linalg.norm(a)))
        elif a.size:
            k = int(np.argmax(np.abs(a)))
            self.in_range(name, float(a[k]), f"[{k}]")
            k = int(np.argmin(np.abs(a)))
            self.in_range(name, float(a[k]), f"[{k}]")
        return a

    def string(self, name: str, default: Any = ..., choices: tuple[str, ...] = ()) -> str:
        v = self.raw(name, default)
        if not isinstance(v, str):
            raise self.fail(name, f"must be a string, got {_kind(v)}")
        if choices and v not in choices:
            raise self.fail(name, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def boolean(self, name: str, default: Any = ...) -> bool:
        v = self.raw(name, default)
        if not isinstance(v, bool):
            raise self.fail(name, f"must be true or false, got {_kind(v)}")
        return v

    def sub(self, name: str) -> _Reader:
        return _Reader(self.path, self.raw(name), self.key(name))

    def done(self) -> None:
        extra = sorted(set(self.table) - self.used)
        if extra:
            raise self.fail(extra[0], "unknown key" + _suggest(extra[0], self.known))

    known: tuple[str, ...] = ()


def _show_key(name: Any) -> str:
    """A key as TOML would spell it: bare if it can be, quoted otherwise."""
    name = str(name)
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


def _to_float(v: int | float) -> float:
    """float(v), with integers too large for a float read as inf (then refused as not finite)."""
    try:
        return float(v)
    except OverflowError:
        return math.inf if v > 0 else -math.inf


def _kind(v: Any) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(v), type(v).__name__
    )


def _suggest(name: str, known: tuple[str, ...]) -> str:
    return suggest(name, known, "known keys")


def _finish(reader: _Reader, known: tuple[str, ...]) -> None:
    reader.known = known
    reader.done()


def per_joint(r: _Reader, key: str) -> np.ndarray | float | None:
    """A limit > 0: one number for every joint, a list of one per joint, or None if absent."""
    raw = r.raw(key, default=None)
    if raw is None:
        return None
    if not isinstance(raw, list):
        return r.number(key, positive=True)
    values = r.vector(key, n=None)
    if np.any(values <= 0):
        raise r.fail(key, f"every entry must be > 0, got {values.tolist()}")
    return values


def names(r: _Reader, key: str) -> tuple[str, ...]:
    """A list of names (default empty)."""
    raw = r.raw(key, default=[])
    if not isinstance(raw, list) or not all(isinstance(x, str) and x for x in raw):
        raise r.fail(key, "must be a list of link names")
    return tuple(raw)


def torque_pairs(r: _Reader) -> np.ndarray | None:
    """``torque_range``: [[lower, upper], ...] per joint, or one pair, lower < upper [N·m].

    Returns (n, 2), (1, 2) for one pair, or None if absent.
    """
    raw = r.raw("torque_range", default=None)
    if raw is None:
        return None
    pairs = [raw] if isinstance(raw, list) and len(raw) == 2 and not any(
        isinstance(x, list) for x in raw) else raw
    if not isinstance(pairs, list) or not pairs or not all(
            isinstance(p, list) and len(p) == 2 for p in pairs):
        raise r.fail("torque_range", "must be [[lower, upper], ...] (one pair a joint) or one "
                                     "[lower, upper] for every joint [N·m]")
    out = np.empty((len(pairs), 2))
    for j, p in enumerate(pairs):
        for e, x in enumerate(p):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise r.fail("torque_range", f"entry {j} must hold two finite numbers, got {p!r}")
            out[j, e] = _to_float(x)
            r.in_range("torque_range", abs(out[j, e]), f"[{j}][{e}]")
        if not out[j, 0] < out[j, 1]:
            raise r.fail("torque_range", f"entry {j} must have lower < upper, got "
                                         f"[{out[j, 0]:g}, {out[j, 1]:g}]")
    return out
