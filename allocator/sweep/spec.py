"""The sweep file: a scenario, the metrics, and the axes of the design space.

A sweep file is TOML (every key is documented in the README, section "Sweeps")::

    scenario = "paper_omx4.toml"   # relative to the sweep file
    metrics = ["K1", "lambda_opt"] # default: every metric of the study
    rate = 10.0                    # [Hz], optional: overrides trajectory.sample_rate
    mode = "grid"                  # "grid" (default), "zip" or "random"
    samples = 100                  # mode = "random": number of points
    seed = 1                       # mode = "random": generator seed (default 0)
    batch = 4                      # optional: points per Dask task (default: automatic)

    [[axes]]
    key = "object.mass"            # a key path into the scenario's TOML
    values = [1.0, 2.0, 3.0]       # or start, stop, num (linspace, end point included)

A key path is dotted keys of the scenario's TOML, with ``[i]`` for a list entry
(``arms.arm1.grasp.point[2]``). Under ``arms`` the next part names an arm (``arm1``),
every arm (``*``) or an index (``arms[0]``). A key must exist in the scenario file;
anything wrong raises :class:`~allocator.errors.ScenarioError` naming the sweep file
and the key, with a "did you mean" for a misspelt one.

A sweep's points (`Points`) are made when read, a batch at a time, by their position:
loading a sweep of 10⁶ points checks them (no two the same) in one pass and keeps
8 bytes per point while it does, and nothing after.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError, suggest
from ..scene.keys import (
    Step,
    Value,
    assign,
    get_path,
    normal,
    parse_key,
    read_toml,
    resolve_key,
    same_kind,
    set_key,
    spread,
)

MODES = ("grid", "zip", "random")
MAX_POINTS = 1_000_000  # largest sweep accepted
TABLE_LAYOUT = 4  # the table's columns (outputs.columns); parts of another layout are not reused
TOP_KEYS = ("scenario", "metrics", "rate", "mode", "samples", "seed", "batch", "axes")
AXIS_KEYS = ("key", "values", "start", "stop", "num")

__all__ = ["Axis", "Point", "SweepSpec", "get_path", "load_sweep", "parse_key", "parse_sweep",
           "resolve_key", "set_key"]


@dataclass(frozen=True)
class Axis:
    """One axis: a key path and its values (``start``/``stop`` bound a random draw)."""

    key: str
    values: tuple[Value, ...]
    paths: tuple[tuple[Step, ...], ...]  # the concrete paths it sets (several for ``arms.*``)
    start: float | None = None
    stop: float | None = None


@dataclass(frozen=True)
class Point:
    """One point of the sweep: its position in the sweep, a stable id and its values."""

    index: int
    id: str  # 12 hex digits of a hash of the values (same values, same id)
    values: tuple[tuple[str, Value], ...]  # (axis key, value), in the axes' order

    def as_dict(self) -> dict[str, Value]:
        """{axis key: value}."""
        return dict(self.values)


@dataclass(frozen=True)
class SweepSpec:
    """A loaded sweep file. ``scenario_data`` is the scenario's TOML as read."""

    path: str
    scenario_path: str
    scenario_data: dict[str, Any]
    metrics: tuple[str, ...]
    axes: tuple[Axis, ...]
    points: Sequence[Point]  # `Points`: made when read, a batch at a time
    mode: str = "grid"
    rate: float | None = None  # [Hz]
    samples: int | None = None
    seed: int = 0
    batch: int | None = None
    files: tuple[tuple[str, str], ...] = ()  # (path, SHA-256) of every file a point reads

    @property
    def base_dir(self) -> Path:
        """The scenario file's directory: relative URDF paths start there."""
        return Path(self.scenario_path).parent

    def definition(self) -> dict[str, Any]:
        """The sweep as plain JSON data (written to ``sweep.json``)."""
        return {"sweep": self.path, "scenario": self.scenario_path,
                "metrics": list(self.metrics), "rate": self.rate, "mode": self.mode,
                "samples": self.samples, "seed": self.seed if self.mode == "random" else None,
                "n_points": len(self.points),
                "axes": [{"key": a.key, "values": list(a.values)} if self.mode != "random"
                         else {"key": a.key, "start": a.start, "stop": a.stop}
                         for a in self.axes]}

    def fingerprint(self) -> str:
        """A hash of everything that decides the table: resumed parts must match it."""
        blob = json.dumps({"scenario": self.scenario_data, "metrics": self.metrics,
                           "rate": self.rate, "points": points_digest(self.points),
                           "files": self.files, "table": TABLE_LAYOUT},
                          sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def known_metrics() -> tuple[str, ...]:
    """Every headline metric the study reports (`allocator.study.known_metrics`)."""
    from ..study import known_metrics as study_metrics

    return study_metrics()


def _fail(path: str, key: str, why: str) -> ScenarioError:
    return ScenarioError(path, key, why)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file and the scenario it names. Raises `ScenarioError`."""
    path = Path(path)
    data = read_toml(path, lambda why: _fail(str(path), "", why))
    return parse_sweep(data, base_dir=path.parent, path=str(path))


def _number(path: str, key: str, v: Any, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _fail(path, key, f"must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v) or (positive and v <= 0):
        raise _fail(path, key, f"must be a finite number{' > 0' if positive else ''}, got {v}")
    return v


def _integer(path: str, key: str, v: Any, least: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < least:
        raise _fail(path, key, f"must be an integer >= {least}, got {v!r}")
    return v


def parse_sweep(data: dict[str, Any], base_dir: str | Path = ".", path: str = "") -> SweepSpec:
    """Check a sweep already read into a dict (see :func:`load_sweep`)."""
    from ..scene.scenario import load_scenario

    for k in data:
        if k not in TOP_KEYS:
            raise _fail(path, k, "unknown key" + suggest(k, list(TOP_KEYS)))
    if "scenario" not in data:
        raise _fail(path, "scenario", "missing (the scenario file, relative to this file)")
    if not isinstance(data["scenario"], str):
        raise _fail(path, "scenario", f"must be a file name, got {data['scenario']!r}")
    scenario_path = Path(base_dir) / data["scenario"]
    scenario_data = read_toml(scenario_path, lambda why: _fail(path, "scenario", why))
    base = load_scenario(scenario_path)  # the base scenario itself must be valid

    known = list(known_metrics())
    metrics_raw = data.get("metrics", known)
    if not isinstance(metrics_raw, list) or not metrics_raw or \
            not all(isinstance(m, str) for m in metrics_raw):
        raise _fail(path, "metrics", "must be a non-empty list of metric names")
    for i, m in enumerate(metrics_raw):
        if m not in known:
            raise _fail(path, f"metrics[{i}]", f"unknown metric '{m}'" + suggest(m, known))
        if m in metrics_raw[:i]:
            raise _fail(path, f"metrics[{i}]", f"'{m}' is listed twice")
    rate = _number(path, "rate", data["rate"], positive=True) if "rate" in data else None
    mode = data.get("mode", "grid")
    if mode not in MODES:
        raise _fail(path, "mode", f"must be one of {', '.join(MODES)}, got {mode!r}")
    samples = seed = None
    if mode == "random":
        if "samples" not in data:
            raise _fail(path, "samples", "missing (number of points of mode = \"random\")")
        samples = _integer(path, "samples", data["samples"], 1)
        seed = _integer(path, "seed", data.get("seed", 0), 0)
    else:
        for k in ("samples", "seed"):
            if k in data:
                raise _fail(path, k, f"only applies to mode = \"random\", not {mode!r}")
    batch = _integer(path, "batch", data["batch"], 1) if "batch" in data else None

    axes_raw = data.get("axes")
    if not isinstance(axes_raw, list) or not axes_raw or \
            not all(isinstance(a, dict) for a in axes_raw):
        raise _fail(path, "axes", "must be a non-empty array of tables ([[axes]])")
    sizes = [len(a["values"]) if isinstance(a.get("values"), list) else
             a["num"] if isinstance(a.get("num"), int) and not isinstance(a["num"], bool)
             else 1 for a in axes_raw]
    if mode == "grid" and math.prod(sizes) > MAX_POINTS:  # before any axis is built
        raise _fail(path, "axes", f"the grid has {math.prod(sizes)} points, more than "
                    f"{MAX_POINTS}")
    axes = tuple(_axis(path, f"axes[{i}]", a, scenario_data, mode)
                 for i, a in enumerate(axes_raw))
    keys = [a.key for a in axes]
    for i, k in enumerate(keys):
        if k in keys[:i]:
            raise _fail(path, f"axes[{i}].key", f"'{k}' is swept twice")
    targets = [(i, p) for i, a in enumerate(axes) for p in a.paths]
    for j, (i, p) in enumerate(targets):
        for i2, p2 in targets[:j]:
            if i2 != i and (p[:len(p2)] == p2 or p2[:len(p)] == p):
                raise _fail(path, f"axes[{i}].key", f"sets the same scenario key as "
                            f"axes[{i2}] ('{axes[i2].key}')")
    for i, a in enumerate(axes):
        _check_effect(path, f"axes[{i}]", a, scenario_data, scenario_path, rate)
    points = _points(path, axes, mode, samples, seed or 0)
    files = tuple((str(f), file_digest(f)) for f in
                  read_files(base, axes, scenario_path.parent))
    return SweepSpec(path=path, scenario_path=str(scenario_path), scenario_data=scenario_data,
                     metrics=tuple(metrics_raw), axes=axes, points=points, mode=mode,
                     rate=rate, samples=samples, seed=seed or 0, batch=batch, files=files)


def read_files(scenario: Any, axes: tuple[Axis, ...] = (), base_dir: Path = Path(".")
               ) -> list[Path]:
    """Every file the points of a sweep read: URDFs, their meshes, time-law tables.

    Those of the base scenario, and every existing file an axis of strings names
    (relative to the scenario's directory), in a stable order.
    """
    found: list[Path] = []
    for arm in scenario.arms:
        found.append(Path(arm.urdf))
        found.extend(mesh_files(Path(arm.urdf)))
    if scenario.trajectory.law_file:
        found.append(base_dir / scenario.trajectory.law_file)
    if scenario.trajectory.poses_file:
        found.append(base_dir / scenario.trajectory.poses_file)
    for a in axes:
        for v in a.values:
            if isinstance(v, str) and v and (base_dir / v).is_file():
                found.append(base_dir / v)
                if v.lower().endswith(".urdf"):
                    found.extend(mesh_files(base_dir / v))
    out: dict[str, Path] = {}
    for f in found:
        out.setdefault(str(f.resolve()), f.resolve())
    return [out[k] for k in sorted(out)]


def mesh_files(urdf: Path) -> list[Path]:
    """The mesh files a URDF names that exist (relative to it, or ``package://`` found above it)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError):
        return []
    out: list[Path] = []
    for el in root.iter("mesh"):
        name = el.get("filename", "")
        if name.startswith("package://"):
            pkg, _, rest = name[len("package://"):].partition("/")
            cands = [d / rest for d in urdf.resolve().parents if d.name == pkg]
        elif name.startswith("file://"):
            cands = [Path(name[len("file://"):])]
        else:
            cands = [urdf.parent / name]
        out.extend(c for c in cands if c.is_file())
    return out


def file_digest(path: Path) -> str:
    """SHA-256 of a file's content ("missing" if it cannot be read)."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return "missing"


def study_inputs(scenario: Any, rate: float | None) -> Any:
    """Everything of a loaded scenario that the study reads, as plain data.

    The sweep's ``rate`` replaces ``trajectory.sample_rate`` (the study samples at it).
    """
    import dataclasses

    def plain(x: Any) -> Any:
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if isinstance(x, np.ndarray):
            return [x.shape, x.tolist()]
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, dict):
            return {str(k): plain(v) for k, v in sorted(x.items())}
        if isinstance(x, Path):
            return str(x)
        return x

    out = plain(scenario)
    out.pop("path", None)
    if rate is not None:
        out["trajectory"]["sample_rate"] = rate
    return out


def _check_effect(path: str, where: str, axis: Axis, scenario_data: dict[str, Any],
                  scenario_path: Path, rate: float | None) -> None:
    """An axis must change what the study reads: one that the sweep overrides is an error.

    The scenario is loaded at two of the axis' values (start and stop of a random axis)
    and what its study reads (`study_inputs`, the sweep's rate applied) compared. Values
    the loader refuses are left to the points, which record the error.
    """
    from ..errors import AllocatorError
    from ..scene.scenario import parse_scenario

    if rate is not None and any(p[:2] == (("key", "trajectory"), ("key", "sample_rate"))
                                for p in axis.paths):
        raise _fail(path, f"{where}.key", f"'{axis.key}' is overridden by the sweep's rate = "
                    f"{rate:g} Hz: every point would be studied at {rate:g} Hz; drop rate "
                    "or this axis")
    first = json.dumps(axis.values[0])
    other = next((json.dumps(v) for v in axis.values[1:] if json.dumps(v) != first), None)
    values = [first] if other is None else [first, other]
    if axis.start is not None and axis.stop is not None:
        values = [json.dumps(axis.start), json.dumps(axis.stop)]
    if len(values) < 2 or values[0] == values[1]:
        return
    seen = []
    for v in values:
        data = copy.deepcopy(scenario_data)
        for p in axis.paths:
            assign(data, p, json.loads(v))
        try:
            sc = parse_scenario(data, base_dir=scenario_path.parent, path=str(scenario_path))
        except AllocatorError:
            return
        seen.append(study_inputs(sc, rate))
    if seen[0] == seen[1]:
        raise _fail(path, f"{where}.key", f"'{axis.key}' does not change the study: its "
                    f"values {values[0]} and {values[1]} give the same inputs (a key the "
                    "study does not read, or one the sweep overrides)")


def _axis(path: str, where: str, a: dict[str, Any], scenario: dict[str, Any],
          mode: str) -> Axis:
    for k in a:
        if k not in AXIS_KEYS:
            raise _fail(path, f"{where}.{k}", "unknown key" + suggest(k, list(AXIS_KEYS)))
    if not isinstance(a.get("key"), str):
        raise _fail(path, f"{where}.key", "missing (a scenario key path such as object.mass)")
    key = a["key"]
    try:
        paths = tuple(resolve_key(scenario, key))
    except ValueError as e:
        raise _fail(path, f"{where}.key", f"'{key}': {e}") from None
    old = get_path(scenario, paths[0])
    has_values = "values" in a
    has_range = any(k in a for k in ("start", "stop", "num"))
    if has_values == has_range:
        raise _fail(path, where, "give either values or start, stop" +
                    ("" if mode == "random" else ", num"))
    start = stop = None
    if has_values:
        raw = a["values"]
        if not isinstance(raw, list) or not raw:
            raise _fail(path, f"{where}.values", "must be a non-empty list")
        if len(raw) > MAX_POINTS:
            raise _fail(path, f"{where}.values", f"has {len(raw)} values, more than "
                        f"{MAX_POINTS} (the most points a sweep has)")
        raw = [spread(key, old, v) for v in raw]  # a number fits a per-joint list
        for i, v in enumerate(raw):
            if not same_kind(old, v):
                raise _fail(path, f"{where}.values[{i}]",
                            f"{v!r} does not fit '{key}', whose scenario value is {old!r}")
        values = tuple(normal(v) for v in raw)
    else:
        for k in ("start", "stop") + (() if mode == "random" else ("num",)):
            if k not in a:
                raise _fail(path, f"{where}.{k}", "missing")
        if mode == "random" and "num" in a:
            raise _fail(path, f"{where}.num", "does not apply to mode = \"random\" "
                        "(set samples)")
        start = _number(path, f"{where}.start", a["start"])
        stop = _number(path, f"{where}.stop", a["stop"])
        if not same_kind(old, 0.0):
            raise _fail(path, f"{where}.key", f"'{key}' holds {old!r}; start/stop need a "
                        "number")
        num = _integer(path, f"{where}.num", a["num"], 1) if mode != "random" else 2
        if num > MAX_POINTS:
            raise _fail(path, f"{where}.num", f"must be <= {MAX_POINTS} (the most points a "
                        f"sweep has), got {num}")
        if num == 1 and start != stop:
            raise _fail(path, f"{where}.num", f"num = 1 gives one value, but start = {start:g} "
                        f"and stop = {stop:g} differ; give num >= 2, or values = [{start:g}]")
        values = tuple(float(x) for x in np.linspace(start, stop, num))
    if mode == "random":
        if has_values:
            if not all(isinstance(v, float) for v in values):
                raise _fail(path, f"{where}.values", "mode = \"random\" draws numbers: "
                            "give numbers")
            start, stop = min(values), max(values)  # type: ignore[type-var,assignment]
    return Axis(key=key, values=values, paths=paths, start=start, stop=stop)


def point_id(values: tuple[tuple[str, Value], ...]) -> str:
    """12 hex digits of the SHA-256 of the values as canonical JSON."""
    blob = json.dumps([[k, v] for k, v in values], separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def point_count(path: str, axes: tuple[Axis, ...], mode: str, samples: int | None) -> int:
    """How many points the sweep has; more than `MAX_POINTS` (or axes that do not fit) raise.

    Counted from the axes' lengths alone, so a cap is never reached by allocating.
    """
    if mode == "grid":
        n = math.prod(len(a.values) for a in axes)
        if n > MAX_POINTS:
            raise _fail(path, "axes", f"the grid has {n} points, more than {MAX_POINTS}")
        return n
    if mode == "zip":
        lengths = {a.key: len(a.values) for a in axes}
        if len(set(lengths.values())) > 1:
            raise _fail(path, "axes", "mode = \"zip\" needs axes of one length, got " +
                        ", ".join(f"{k}: {n}" for k, n in lengths.items()))
        n = next(iter(lengths.values()))
        if n > MAX_POINTS:
            raise _fail(path, "axes", f"mode = \"zip\" has {n} points, more than {MAX_POINTS}")
        return n
    if samples is None:
        raise _fail(path, "samples", "missing (number of points of mode = \"random\")")
    if samples > MAX_POINTS:
        raise _fail(path, "samples", f"must be <= {MAX_POINTS}, got {samples}")
    return samples


CHUNK = 1024  # points made at a time when the points are read in order


class Points(Sequence[Point]):
    """A sweep's points, made when read: the i-th point costs the same for every i.

    Grid points are the product of the axes in their order (the last axis fastest), zip
    points the axes' i-th values, random points row i of ``rng.uniform(low, high,
    (n, axes))`` of `numpy.random.default_rng(seed)` (reached with ``advance``, so a
    batch costs what it holds). Nothing of size n is kept.
    """

    def __init__(self, axes: tuple[Axis, ...], mode: str, n: int, seed: int = 0) -> None:
        self.axes, self.mode, self.n, self.seed = axes, mode, n, seed
        self.keys = tuple(a.key for a in axes)
        self.shape = tuple(len(a.values) for a in axes)
        self._digest: str | None = None

    def __len__(self) -> int:
        return self.n

    def rows(self, start: int, stop: int) -> list[tuple[Value, ...]]:
        """The values of points ``start`` to ``stop - 1``."""
        start, stop = max(0, start), min(self.n, stop)
        if stop <= start:
            return []
        if self.mode == "random":
            rng = np.random.default_rng(self.seed)
            rng.bit_generator.advance(start * len(self.axes))  # type: ignore[attr-defined]
            low = np.array([a.start for a in self.axes], dtype=float)
            high = np.array([a.stop for a in self.axes], dtype=float)
            draws = rng.uniform(low, high, size=(stop - start, len(self.axes)))
            return [tuple(float(x) for x in r) for r in draws]
        at = np.arange(start, stop)
        idx = np.unravel_index(at, self.shape) if self.mode == "grid" else \
            [at] * len(self.axes)
        cols = [[a.values[int(k)] for k in ix] for a, ix in zip(self.axes, idx)]
        return list(zip(*cols))

    def batch(self, start: int, stop: int) -> list[Point]:
        """Points ``start`` to ``stop - 1``."""
        out = []
        for i, r in enumerate(self.rows(start, stop), start=max(0, start)):
            values = tuple(zip(self.keys, r))
            out.append(Point(index=i, id=point_id(values), values=values))
        return out

    def batches(self, size: int | None = None) -> Iterator[list[Point]]:
        """Every point in order, ``size`` (default `CHUNK`) at a time."""
        size = size or CHUNK
        for start in range(0, self.n, size):
            yield self.batch(start, start + size)

    def __iter__(self) -> Iterator[Point]:
        for b in self.batches():
            yield from b

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            start, stop, step = i.indices(self.n)
            if step == 1:
                return self.batch(start, stop)
            return [self[k] for k in range(start, stop, step)]
        if not -self.n <= i < self.n:
            raise IndexError(i)
        return self.batch(i % self.n, i % self.n + 1)[0]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Sequence) or len(other) != len(self):
            return False
        if isinstance(other, Points):
            return points_digest(self) == points_digest(other)
        return all(a == b for a, b in zip(self, other))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Points({self.n} points, mode {self.mode!r})"


def points_digest(points: Sequence[Point]) -> str:
    """A hash of the points' ids in order, read a batch at a time (cached on `Points`)."""
    if isinstance(points, Points) and points._digest is not None:
        return points._digest
    h = hashlib.sha256()
    for p in points:
        h.update(p.id.encode())
    if isinstance(points, Points):
        points._digest = h.hexdigest()
    return h.hexdigest()


def _points(path: str, axes: tuple[Axis, ...], mode: str, samples: int | None,
            seed: int) -> Points:
    """The points, checked: no two the same. One pass over them, 8 bytes per point kept."""
    n = point_count(path, axes, mode, samples)  # the cap, before any point exists
    points = Points(axes, mode, n, seed)
    ids = np.empty(n, dtype=np.uint64)  # the 48-bit ids as numbers
    h = hashlib.sha256()
    for b in points.batches():
        for p in b:
            ids[p.index] = int(p.id, 16)
            h.update(p.id.encode())
    points._digest = h.hexdigest()
    order = np.argsort(ids, kind="stable")
    s = ids[order]
    dup = np.flatnonzero(s[1:] == s[:-1]) + 1
    if dup.size:
        j = int(order[dup].min())  # the first point that repeats an earlier one
        i = int(np.flatnonzero(ids == ids[j])[0])
        raise _fail(path, "axes", f"points {i} and {j} are the same point "
                    f"({points[j].as_dict()})")
    return points


def point_scenario_data(spec: SweepSpec, point: Point) -> dict[str, Any]:
    """The scenario's TOML data with the point's values set (and the sweep's rate)."""
    data = dict(spec.scenario_data)  # copied along the paths set, shared elsewhere
    by_key = point.as_dict()
    for a in spec.axes:
        for p in a.paths:
            node: Any = data
            for _, step in p[:-1]:
                node[step] = dict(node[step]) if isinstance(node[step], dict) else \
                    list(node[step])
                node = node[step]
            node[p[-1][1]] = copy.deepcopy(by_key[a.key])
    return data
