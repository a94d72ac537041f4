"""Scenario files: TOML in, typed frozen dataclasses out.

A scenario fixes everything about a study: the task space, gravity, the
object, its trajectory and the arms. Every key and its unit is documented in
the README. Any problem with a file raises :class:`ScenarioError` naming the
key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from .contact import KEYS as CONTACT_KEYS
from .contact import ContactSpec, read_contact
from .ranges import out_of_range
from .reader import _finish, _Reader, _show_key, _to_float, names, per_joint, torque_pairs
from .time_law import law_times
from .waypoints import check_planar_path, read_poses, read_waypoints

# Most samples a study may have: its time and memory grow with them (bench/
# bench_sample_cost.py, results/sample_cost.json, `cap`: build_samples + run_study, every
# method, per sample of the paper's four-arm scenario). A study streams its samples in
# chunks of 10 000 and holds its output columns once (`allocator.study._Joined`), and the
# CSV is written a block of rows at a time, so what grows is the columns themselves.
MAX_SAMPLES = 200_000
MAX_NAME_BYTES = 200  # a name is a directory name: NAME_MAX (255) less room for temporary names


@dataclass(frozen=True)
class ObjectSpec:
    """The carried rigid body. ``inertia`` is about the CoM in the object frame [kg·m²]."""

    mass: float  # [kg]
    inertia: np.ndarray  # (3, 3) [kg·m²]
    size: tuple[float, float, float] | None = None  # box (l_x, l_y, l_z) [m], if given


@dataclass(frozen=True)
class TrajectorySpec:
    """The object's CoM path and orientation.

    ``kind`` is ``"circle"`` (centre, radius, angular_rate, plane, phase) or
    ``"line"`` (start, end, time_law). The object keeps the orientation
    ``rpy_deg`` and turns at the constant ``angular_velocity``.

    ``time_law = "table"`` (either kind) runs the path by a tabulated law ``law``:
    rows (s_k, ṡ_k, s̈_k) on the path grid, s the angle swept [rad] (circle, in the
    direction of ``angular_rate``) or the distance travelled [m] (line), s̈_k the
    constant acceleration on [s_k, s_{k+1}] (see `allocator.scene.trajectory`).

    ``"waypoints"`` and ``"poses"`` (`allocator.scene.waypoints`): the object passes
    through ``positions`` (and ``quaternions``, else it keeps ``rpy_deg``) at ``times``,
    by C² splines; ``boundary`` ``rest`` or ``natural``; ``smoothing`` λ [s³] of a
    recorded motion, read from ``poses_file``.
    """

    kind: str
    duration: float  # [s]
    sample_rate: float  # [Hz]
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m]
    radius: float = 0.0  # [m]
    angular_rate: float = 0.0  # [rad/s]
    plane: str = "xz"
    phase: float = 0.0  # [rad]
    start: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m]
    end: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m]
    time_law: str = "quintic"  # line: quintic, cubic; circle: constant; both: table
    law: np.ndarray | None = None  # (K, 3) s, ṡ, s̈ of a "table" law [rad or m, /s, /s²]
    law_file: str = ""  # the CSV the table came from (name relative to the scenario)
    rpy_deg: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [deg]
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [rad/s]
    times: np.ndarray | None = None  # (K,) [s], waypoints and poses
    positions: np.ndarray | None = None  # (K, 3) [m]
    quaternions: np.ndarray | None = None  # (K, 4) w, x, y, z; None: the object keeps rpy_deg
    boundary: str = "rest"  # waypoints: "rest" (zero velocity at both ends) or "natural"
    smoothing: float = 0.0  # poses: λ [s³] of the positions' smoothing spline; 0 interpolates
    poses_file: str = ""  # the CSV the poses came from (name relative to the scenario)
    orientation_key: str = ""  # the key the orientations came from, for messages

    @property
    def spline(self) -> bool:
        """The path is the user's (waypoints or poses), followed by splines."""
        return self.kind in ("waypoints", "poses")


@dataclass(frozen=True)
class ArmSpec:
    """One arm: its model, where it stands and how it holds the object."""

    name: str
    urdf: Path
    ee_frame: str
    locked_joints: dict[str, float]  # [rad] or [m]
    placement_joint: str | None  # None: ``position`` is the base origin
    position: np.ndarray  # (3,) [m] world
    base_rpy_deg: np.ndarray  # (3,) [deg], roll-pitch-yaw about fixed x, y, z
    grasp_point: np.ndarray  # (3,) [m], object frame, from the CoM
    grasp_rpy_deg: np.ndarray  # (3,) [deg], grasp frame in the object frame
    torque_limit: np.ndarray | float | None  # [N·m], scalar or per joint; None: URDF effort
    damping: bool = True
    ik_seed: np.ndarray | None = None  # [rad]
    massless_links: tuple[str, ...] = ()
    holding_links: tuple[str, ...] = ()  # links left out of the object's collision pairs
    velocity_limit: np.ndarray | float | str | None = None  # [rad/s] |q̇| per joint, or
    # "urdf" (the URDF's velocity); None: no speed limit
    torque_range: np.ndarray | None = None  # (n, 2) or (1, 2) [N·m] [lower, upper] per joint,
    # in place of torque_limit
    no_load_speed: np.ndarray | float | None = None  # [rad/s] ω₀ of `torque_speed`; None:
    # the torque does not fall with speed
    contact: ContactSpec | None = None  # the grasp's contact (`scene.contact`); None: a weld


@dataclass(frozen=True)
class Scenario:
    """A whole study. ``path`` is the file it came from (``""`` if built in code)."""

    name: str
    task_space: str  # "planar" (world x–z) or "spatial"
    gravity: np.ndarray  # (3,) [m/s²], world
    object: ObjectSpec
    trajectory: TrajectorySpec
    arms: tuple[ArmSpec, ...]
    path: str = ""

    @property
    def d(self) -> int:
        """Task-space dimension: 3 (planar) or 6 (spatial)."""
        return 3 if self.task_space == "planar" else 6


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file. Raises :class:`ScenarioError`.

    UTF-8, with or without a byte-order mark; LF or CRLF line ends. ``path`` may
    also name a bundled scenario (``"paper_omx4"``, see `examples`); a file that
    exists always wins.
    """
    from .examples import scenario_file

    path = scenario_file(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(str(path), "", "file not found") from None
    except OSError as e:
        raise ScenarioError(str(path), "", f"cannot read: {e.strerror or e}") from e
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError(str(path), "", f"not UTF-8 text: {e}") from e
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(str(path), "", f"malformed TOML: {e}") from e
    except RecursionError:
        raise ScenarioError(str(path), "", "malformed TOML: tables or arrays nested too "
                            "deep to read (thousands of levels)") from None
    return parse_scenario(data, base_dir=path.parent, path=str(path))


def parse_scenario(data: dict[str, Any], base_dir: Path | str = ".", path: str = "") -> Scenario:
    """Validate a scenario already read into a dict (see :func:`load_scenario`)."""
    top = _Reader(path, data, "")
    name = top.string("name", default=Path(path).stem if path else "scenario")
    if not name or name[0] == "." or any(c in name for c in '/\\') or \
            not name.isprintable():
        raise top.fail("name", f"must be a plain file name (it names the output directory), "
                               f"got {name!r}")
    if len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        raise top.fail("name", f"is {len(name.encode('utf-8', 'surrogatepass'))} bytes long; "
                               f"it names the output directory, at most {MAX_NAME_BYTES} bytes")
    task_space = top.string("task_space", choices=("planar", "spatial"))
    gravity = top.vector("gravity")
    obj = _object(top.sub("object"))
    traj = _trajectory(top.sub("trajectory"), Path(base_dir))
    check_sample_grid(traj.duration, traj.sample_rate, path, "trajectory.sample_rate")
    arms_raw = top.raw("arms")
    if not isinstance(arms_raw, list) or not arms_raw:
        raise top.fail("arms", "must be a non-empty array of tables ([[arms]])")
    arms = tuple(
        _arm(_Reader(path, a, f"arms[{i}]"), Path(base_dir), obj.size)
        for i, a in enumerate(arms_raw)
    )
    names = [a.name for a in arms]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ScenarioError(path, f"arms[{i}].name", f"duplicate arm name '{n}'")
    _finish(top, ("name", "task_space", "gravity", "object", "trajectory", "arms"))
    scenario = Scenario(name, task_space, gravity, obj, traj, arms, path)
    _check_grasps_on_object(scenario)
    _check_duplicate_arms(scenario)
    if task_space == "planar":
        _check_planar(scenario)
        for i, a in enumerate(arms):
            if a.contact is not None and abs(a.contact.normal[1]) > 1e-9:
                raise ScenarioError(path, f"arms[{i}].grasp.normal",
                                    f"a planar task's contact normal lies in the object's x–z "
                                    f"plane, got {a.contact.normal.round(6).tolist()}")
    return scenario


def sample_count(duration: float, rate: float) -> int:
    """S, the number of samples t_k = k / rate, k = 0 … S − 1, with t_k ≤ duration.

    The grid is truncated: it keeps the uniform period 1 / rate and ends at the
    last multiple of it within the duration (1e-9 relative slack for rounding),
    so no sample lies past the trajectory's end.
    """
    x = duration * rate
    if not math.isfinite(x):
        return 0 if math.isnan(x) else MAX_SAMPLES + 2
    return int(math.floor(x + 1e-9 * max(1.0, x))) + 1


def check_sample_grid(duration: float, rate: float, path: str = "",
                      key: str = "trajectory.sample_rate") -> int:
    """S for ``duration`` [s] at ``rate`` [Hz]; ScenarioError if S < 2 or S > MAX_SAMPLES."""
    n = sample_count(duration, rate)
    if n < 2:
        raise ScenarioError(path, key, f"{rate:g} Hz over {duration:g} s gives {n} sample; a "
                            f"study needs at least 2 (sample_rate >= 1 / duration = "
                            f"{1 / duration:.4g} Hz)")
    if n > MAX_SAMPLES:
        many = f"{n:,}" if math.isfinite(duration * rate) else "unboundedly many"
        raise ScenarioError(path, key, f"{rate:g} Hz over {duration:g} s gives {many} samples, "
                            f"more than the cap of {MAX_SAMPLES:,}; lower the rate or the "
                            f"duration")
    return n


def _check_duplicate_arms(s: Scenario) -> None:
    """Two arms with the same model, base and grasp are one arm counted twice."""
    seen: dict[tuple, int] = {}
    for i, a in enumerate(s.arms):
        key = (str(a.urdf), a.placement_joint, tuple(a.position.tolist()),
               tuple(a.base_rpy_deg.tolist()), tuple(a.grasp_point.tolist()))
        if key in seen:
            j = seen[key]
            raise ScenarioError(s.path, f"arms[{i}].placement",
                                f"arm '{a.name}' has the same model, base and grasp point as "
                                f"arm '{s.arms[j].name}' (arms[{j}]): one arm counted twice")
        seen[key] = i


def _check_planar(s: Scenario) -> None:
    """A planar (world x–z) study: gravity, motion and turning must stay in that plane.

    The planar programs keep the rows (f_x, f_z, t_y) only, so a force or motion
    along y, or a turn about x or z, would be dropped without a word.
    """
    g = s.gravity
    if abs(g[1]) > 1e-9 * max(1.0, float(np.linalg.norm(g))):
        raise ScenarioError(s.path, "gravity", f"{_fmt(g)} m/s² has a y component; a planar "
                            f"task is the world x–z plane, which would drop the part along y "
                            f"(the object's weight); use task_space = \"spatial\"")
    tr = s.trajectory
    if np.any(np.abs(tr.angular_velocity[[0, 2]]) > 0):
        raise ScenarioError(s.path, "trajectory.angular_velocity",
                            f"{_fmt(tr.angular_velocity)} rad/s turns about x or z; a planar "
                            f"task turns about y only")
    if tr.kind == "circle" and tr.plane != "xz":
        raise ScenarioError(s.path, "trajectory.plane", f"'{tr.plane}' leaves the x–z plane of "
                            f"a planar task; use plane = \"xz\" or task_space = \"spatial\"")
    if tr.spline:
        check_planar_path(s.path, tr)
    if tr.kind == "line" and tr.start[1] != tr.end[1]:
        raise ScenarioError(s.path, "trajectory.end", f"the line moves along y "
                            f"({tr.start[1]:g} → {tr.end[1]:g} m), out of a planar task's "
                            f"x–z plane")


def _object(r: _Reader) -> ObjectSpec:
    mass = r.number("mass", positive=True)
    size = None
    if r.has("box") and r.has("inertia"):
        raise r.fail("inertia", "give either box or inertia, not both")
    if r.has("box"):
        size_a = r.vector("box")
        if np.any(size_a <= 0):
            raise r.fail("box", f"every side must be > 0, got {size_a.tolist()}")
        lx, ly, lz = size_a
        with np.errstate(over="ignore"):
            inertia = mass / 12.0 * np.diag([ly**2 + lz**2, lx**2 + lz**2, lx**2 + ly**2])
        if not np.all(np.isfinite(inertia)):
            raise r.fail("box", f"gives an inertia too large for a float: mass {mass} kg, "
                                f"box {size_a.tolist()} m")
        size = (float(lx), float(ly), float(lz))
    elif r.has("inertia"):
        rows = r.raw("inertia")
        if not (isinstance(rows, list) and len(rows) == 3 and all(
                isinstance(x, list) and len(x) == 3 for x in rows)):
            raise r.fail("inertia", "must be a 3×3 list of lists [kg·m²]")
        if any(isinstance(x, bool) or not isinstance(x, (int, float)) for row in rows for x in row):
            raise r.fail("inertia", "must hold numbers only")
        inertia = np.array([[_to_float(x) for x in row] for row in rows], dtype=float)
        if not np.all(np.isfinite(inertia)):
            raise r.fail("inertia", "must be finite (no nan or inf)")
        r.in_range("inertia", float(inertia.flat[int(np.argmax(np.abs(inertia)))]))
        scale = float(np.abs(inertia).max())
        if scale == 0 or not np.allclose(inertia / scale, inertia.T / scale) or \
                np.linalg.eigvalsh(inertia / scale).min() <= 1e-12:
            raise r.fail("inertia", "must be symmetric positive definite")
        unit = np.linalg.eigvalsh(inertia / scale)  # ascending principal moments / scale
        if unit[0] + unit[1] < unit[2] * (1 - 1e-9):
            with np.errstate(over="ignore"):
                moments = unit * scale  # [kg·m²]
            raise r.fail("inertia", f"principal moments {_fmt(moments)} kg·m² are not those of "
                         f"a rigid body: the largest exceeds the sum of the other two "
                         f"(triangle inequality)")
    else:
        raise r.fail("box", "missing (give box or inertia)")
    _finish(r, ("mass", "box", "inertia"))
    return ObjectSpec(mass, inertia, size)


LAW_END_TOL = 1e-9  # relative mismatch accepted between a line's table's last s and its length
LAW_TOL = 1e-6  # relative mismatch accepted in a table's ṡ_{k+1}² = ṡ_k² + 2 s̈_k Δs_k


def _law_table(r: _Reader, base_dir: Path) -> tuple[np.ndarray, str]:
    """The (K, 3) table of s, ṡ, s̈ named by ``time_law_table``, checked."""
    name = r.string("time_law_table")
    path = base_dir / name
    try:
        text = path.read_bytes().decode("utf-8-sig")  # with or without a BOM; LF or CRLF
        data = np.loadtxt(text.splitlines(), delimiter=",", comments="#", ndmin=2)
    except (OSError, ValueError) as e:
        raise r.fail("time_law_table", f"cannot read {name!r} as CSV rows s, ṡ, s̈: "
                     f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    if data.shape[1] != 3 or data.shape[0] < 2:
        raise r.fail("time_law_table", f"{name!r} must have ≥ 2 rows of 3 columns s, ṡ, s̈, "
                     f"got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        raise r.fail("time_law_table", f"{name!r} holds a value that is not finite")
    s, v, u = data.T
    ds = np.diff(s)
    bad = [(ds <= 0, "s must increase strictly"), (v < 0, "ṡ must be ≥ 0"),
           ((v[:-1] == 0) & (v[1:] == 0), "ṡ must not be 0 at both ends of an interval")]
    for mask, why in bad:
        if np.any(mask):
            raise r.fail("time_law_table", f"{name!r} row {int(np.argmax(mask)) + 1}: {why}")
    for col, key, what in ((v, "s_dot", "ṡ"), (u, "s_ddot", "s̈")):
        k = int(np.argmax(np.abs(col)))
        slip = out_of_range(f"{r.key('time_law_table')}.{key}", float(col[k]))
        if slip is not None:
            raise r.fail("time_law_table", f"{name!r} row {k + 1}: {what} {slip}")
    gap = np.abs(v[1:]**2 - v[:-1]**2 - 2 * u[:-1] * ds)
    scale = np.maximum(v[1:]**2, v[:-1]**2).max() if v.any() else 1.0
    if np.any(gap > LAW_TOL * scale):
        k = int(np.argmax(gap))
        raise r.fail("time_law_table", f"{name!r} row {k + 1}: ṡ² does not follow from s̈ "
                     f"(ṡ_(k+1)² − ṡ_k² − 2 s̈_k Δs = {gap[k]:.3g})")
    return data, name


def _spline_trajectory(r: _Reader, kind: str, base_dir: Path) -> TrajectorySpec:
    """A ``waypoints`` or ``poses`` trajectory (`allocator.scene.waypoints`)."""
    fields = read_waypoints(r) if kind == "waypoints" else read_poses(r, base_dir)
    t_end = float(fields["times"][-1])
    # "given": the poses' own times; "table": the path run by a tabulated law s(t), s the
    # poses' time [s] (what `design --goal min-time` writes)
    time_law = r.string("time_law", default="given", choices=("given", "table"))
    law, law_file = _law_table(r, base_dir) if time_law == "table" else (None, "")
    if law is not None:
        if abs(law[-1, 0] - t_end) > LAW_END_TOL * t_end:
            raise r.fail("time_law_table", f"{law_file!r} ends at s = {law[-1, 0]:.6g} s, the "
                                           f"{kind} end at {t_end:.6g} s; a time law must end "
                                           f"exactly on its path")
        t_end = float(law_times(law)[-1])
    if r.has("duration") and abs(r.number("duration", positive=True) - t_end) > 1e-9 * t_end:
        raise r.fail("duration", f"is {r.number('duration')} s, the {kind} end at {t_end!r} s")
    r.used.add("duration")
    spec = TrajectorySpec(kind, duration=t_end, sample_rate=r.number("sample_rate",
                                                                       positive=True),
                          plane=r.string("plane", default="xz", choices=("xz", "xy", "yz")),
                          time_law=time_law, law=law, law_file=law_file, **fields)
    own = ("times", "positions", "rpy_deg", "quaternions", "boundary") if kind == "waypoints" \
        else ("file", "smoothing", "rpy_deg")
    _finish(r, ("kind", "duration", "sample_rate", "plane", "time_law", "time_law_table", *own))
    return spec


def _trajectory(r: _Reader, base_dir: Path = Path(".")) -> TrajectorySpec:
    kind = r.string("kind", choices=("circle", "line", "waypoints", "poses"))
    if kind in ("waypoints", "poses"):
        return _spline_trajectory(r, kind, base_dir)
    laws = ("constant", "table") if kind == "circle" else ("quintic", "cubic", "table")
    time_law = r.string("time_law", default=laws[0], choices=laws)
    law, law_file = _law_table(r, base_dir) if time_law == "table" else (None, "")
    if law is not None:
        t_end = float(law_times(law)[-1])
        if r.has("duration") and abs(r.number("duration", positive=True) - t_end) > \
                1e-6 * t_end:
            raise r.fail("duration", f"is {r.number('duration')} s, the time law table "
                                     f"takes {t_end!r} s")
        if law[0, 0] != 0:
            raise r.fail("time_law_table", f"{law_file!r} must start at s = 0")
        r.used.add("duration")
    common: dict[str, Any] = dict(
        duration=t_end if time_law == "table" else r.number("duration", positive=True),
        sample_rate=r.number("sample_rate", positive=True),
        rpy_deg=r.vector("rpy_deg", default=np.zeros(3)),
        angular_velocity=r.vector("angular_velocity", default=np.zeros(3)),
    )
    if kind == "circle":
        if r.has("angular_rate") and r.has("period"):
            raise r.fail("period", "give either angular_rate or period, not both")
        if r.has("period"):
            rate = 2 * math.pi / r.number("period", positive=True)
        else:
            rate = r.number("angular_rate")
        spec = TrajectorySpec(
            kind, centre=r.vector("centre"), radius=r.number("radius", positive=True),
            angular_rate=rate, plane=r.string("plane", default="xz", choices=("xz", "xy", "yz")),
            phase=r.number("phase", default=0.0), time_law=time_law, law=law,
            law_file=law_file, **common,
        )
        if time_law == "table" and spec.angular_rate == 0:
            raise r.fail("angular_rate", "must be ≠ 0 with a table time law (its sign is the "
                                         "direction of travel)")
        known: tuple[str, ...] = ("kind", "duration", "sample_rate", "rpy_deg",
                                  "angular_velocity", "centre",
                 "radius", "angular_rate", "period", "plane", "phase", "time_law",
                                  "time_law_table")
    else:
        spec = TrajectorySpec(
            kind, start=r.vector("start"), end=r.vector("end"), time_law=time_law, law=law,
            law_file=law_file, **common,
        )
        if time_law == "table" and np.any(spec.angular_velocity != 0):
            raise r.fail("angular_velocity", "must be zero on a line with a table time law")
        if law is not None:
            length = float(np.linalg.norm(spec.end - spec.start))  # [m]
            if abs(law[-1, 0] - length) > LAW_END_TOL * max(length, 1e-3):
                raise r.fail("time_law_table", f"{law_file!r} ends at s = {law[-1, 0]:.6g} m, "
                             f"the line from start to end is {length:.6g} m long "
                             f"({1e3 * (law[-1, 0] - length):+.3g} mm); a time law must end "
                             f"exactly on its path")
        known = ("kind", "duration", "sample_rate", "rpy_deg", "angular_velocity", "start",
                 "end", "time_law", "time_law_table")
    _finish(r, known)
    return spec


def _arm(r: _Reader, base_dir: Path, box: tuple[float, float, float] | None) -> ArmSpec:
    name = r.string("name")
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise r.fail("name", f"must be letters, digits, '_' or '-', got {name!r}")
    urdf = _urdf_path(r, base_dir)
    locked_raw = r.raw("locked_joints", default={})
    if not isinstance(locked_raw, dict):
        raise r.fail("locked_joints", "must be a table of joint name = value [rad]")
    locked = {}
    for j, v in locked_raw.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                not math.isfinite(_to_float(v)):
            raise ScenarioError(r.path, f"{r.key('locked_joints')}.{_show_key(j)}",
                                f"must be a finite number, got {v!r}")
        locked[j] = _to_float(v)
        why = out_of_range(f"{r.key('locked_joints')}.{_show_key(j)}", locked[j])
        if why is not None:
            raise ScenarioError(r.path, f"{r.key('locked_joints')}.{_show_key(j)}", why)
    p = r.sub("placement")
    placement_joint = p.string("joint", default=None) if p.has("joint") else None
    position = p.vector("position")
    base_rpy = p.vector("rpy_deg", default=np.zeros(3))
    _finish(p, ("joint", "position", "rpy_deg"))
    g = r.sub("grasp")
    grasp_point = g.vector("point")
    grasp_rpy = g.vector("rpy_deg", default=np.zeros(3))
    contact = read_contact(g, grasp_point, box)
    _finish(g, ("point", "rpy_deg", *CONTACT_KEYS))
    torque = per_joint(r, "torque_limit")  # None: each joint's URDF effort
    pairs = torque_pairs(r)
    if torque is not None and pairs is not None:
        raise r.fail("torque_range", "replaces torque_limit: give one of them, not both")
    no_load_speed = None
    if r.has("torque_speed"):
        ts = r.sub("torque_speed")
        no_load_speed = per_joint(ts, "no_load_speed")
        if no_load_speed is None:
            raise ts.fail("no_load_speed", "missing: the joint speed [rad/s] at which the "
                                           "drive's torque falls to 0")
        _finish(ts, ("no_load_speed",))
    velocity: np.ndarray | float | str | None
    if isinstance(r.raw("velocity_limit", default=None), str):  # each joint's URDF velocity
        velocity = r.string("velocity_limit", choices=("urdf",))
    else:
        velocity = per_joint(r, "velocity_limit")  # None: no speed limit
    seed = r.vector("ik_seed", n=None, default=None) if r.has("ik_seed") else None
    massless = r.raw("massless_links", default=[])
    if not isinstance(massless, list) or not all(isinstance(x, str) for x in massless):
        raise r.fail("massless_links", "must be a list of link names")
    spec = ArmSpec(
        name=name, urdf=urdf, ee_frame=r.string("ee_frame"), locked_joints=locked,
        placement_joint=placement_joint, position=position, base_rpy_deg=base_rpy,
        grasp_point=grasp_point, grasp_rpy_deg=grasp_rpy, torque_limit=torque,
        damping=r.boolean("damping", default=True), ik_seed=seed,
        massless_links=tuple(massless), holding_links=names(r, "holding_links"),
        velocity_limit=velocity, torque_range=pairs, no_load_speed=no_load_speed,
        contact=contact,
    )
    _finish(r, ("name", "urdf", "ee_frame", "locked_joints", "placement", "grasp",
                "torque_limit", "damping", "ik_seed", "massless_links", "holding_links",
                "velocity_limit", "torque_range", "torque_speed"))
    return spec


PACKAGE_PREFIX = "package://example-robot-data/robots/"


def _urdf_path(r: _Reader, base_dir: Path) -> Path:
    """The arm's URDF path.

    Relative to the scenario file, or ``package://example-robot-data/robots/…`` for
    a model shipped by that package.
    """
    urdf_text = r.string("urdf")
    if urdf_text.startswith("package://"):
        if not urdf_text.startswith(PACKAGE_PREFIX):
            raise r.fail("urdf", f"unknown package in {urdf_text!r}; only "
                         f"{PACKAGE_PREFIX}… is known")
        from ..errors import AllocatorError
        from .models import example_robot_data_file

        try:
            return example_robot_data_file(urdf_text[len(PACKAGE_PREFIX):])
        except AllocatorError as e:
            raise r.fail("urdf", str(e)) from e
    try:
        urdf = (base_dir / urdf_text).resolve()
        found = urdf.is_file()
    except (OSError, ValueError) as e:
        raise r.fail("urdf", f"not a usable path {urdf_text!r}: {e}") from e
    if not found:
        if urdf.is_dir():
            raise r.fail("urdf", f"{urdf} is a directory, not a URDF file")
        if urdf.exists():
            raise r.fail("urdf", f"{urdf} is not a regular file (a device, pipe or socket), "
                                 f"not a URDF file")
        raise r.fail("urdf", f"file not found: {urdf}")
    return urdf


def _check_grasps_on_object(s: Scenario) -> None:
    """A grasp point must lie on or inside the object's box (1 mm slack)."""
    if s.object.size is None:
        return
    half = np.array(s.object.size) / 2  # [m]
    for i, a in enumerate(s.arms):
        outside = np.abs(a.grasp_point) - half  # [m], > 0 outside along that axis
        if np.any(outside > 1e-3):
            raise ScenarioError(
                s.path, f"arms[{i}].grasp.point",
                f"arm '{a.name}' grasps {_fmt(a.grasp_point)} m, outside the object's box of "
                f"half-size {_fmt(half)} m by {outside.max():.4g} m",
            )


def _fmt(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def rpy_matrix(rpy_deg: np.ndarray) -> np.ndarray:
    """Rotation R = Rz(yaw) Ry(pitch) Rx(roll) from roll-pitch-yaw in degrees."""
    r, p, y = np.radians(rpy_deg)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


Transform = Callable[[Scenario], Scenario]
