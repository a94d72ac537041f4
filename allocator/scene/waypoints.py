"""The user's own path: waypoints in the scenario, or poses recorded in a CSV file.

``kind = "waypoints"``: poses the object passes through at given times::

    times = [0.0, 1.5, 3.0]                       # [s], strictly increasing, first 0
    positions = [[0.5, 0, 0.3], [0.55, 0.05, 0.35], [0.5, 0.1, 0.4]]   # [m]
    rpy_deg = [[0, 0, 0], [0, 0, 20], [0, 10, 40]]  # or quaternions = [[w, x, y, z], ...]
    boundary = "rest"                             # or "natural"

``kind = "poses"``: a recorded motion, ``file`` a CSV (relative to the scenario) with a
header row naming the columns ``t,x,y,z`` and optionally ``qw,qx,qy,qz``, at any rate;
its times are shifted to start at 0. ``smoothing`` = λ [s³] fits the positions by the
smoothing spline minimising Σ_k ‖p_k − p(t_k)‖² + λ ∫ ‖p̈‖² dt (scipy's
``make_smoothing_spline``, per coordinate); 0 interpolates exactly.

Positions follow a C² cubic spline in time (scipy's ``make_interp_spline``; ``rest``: zero
velocity at both ends, ``natural``: zero acceleration), orientations scipy's C²
``RotationSpline`` (its own end conditions; ``boundary`` concerns the positions).
Without orientations the object keeps ``rpy_deg`` (one triple) throughout. The
derivatives are the splines' own (`allocator.scene.trajectory`).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ScenarioError
from .ranges import out_of_range
from .reader import _kind, _Reader, _to_float

if TYPE_CHECKING:
    from .scenario import TrajectorySpec

QUAT_TOL = 1e-6  # |‖q‖ − 1| normalised silently; beyond, refused
BOUNDARIES = ("rest", "natural")
POSE_COLUMNS = ("t", "x", "y", "z")
QUAT_COLUMNS = ("qw", "qx", "qy", "qz")


def _rows(r: _Reader, name: str, width: int, count: int | None) -> np.ndarray:
    """A list of ``count`` lists of ``width`` finite numbers, as (count, width)."""
    raw = r.raw(name)
    if not isinstance(raw, list) or not raw:
        raise r.fail(name, f"must be a list of [{', '.join(['…'] * width)}] rows, "
                           f"got {_kind(raw)}")
    if count is not None and len(raw) != count:
        raise r.fail(name, f"has {len(raw)} rows, times has {count}; give one row per time")
    out = np.empty((len(raw), width))
    for k, row in enumerate(raw):
        if not isinstance(row, list) or len(row) != width:
            raise r.fail(name, f"row {k + 1} must be a list of {width} numbers, got {row!r}")
        for j, x in enumerate(row):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or \
                    not math.isfinite(_to_float(x)):
                raise r.fail(name, f"row {k + 1} entry {j + 1} must be a finite number, "
                                   f"got {x!r}")
            out[k, j] = _to_float(x)
    big = divmod(int(np.argmax(np.abs(out))), width)
    r.in_range(name, float(out[big]), f"[{big[0]}][{big[1]}]")
    return out


def check_times(times: np.ndarray, fail: Any, what: str) -> None:
    """At least two times, strictly increasing, the first 0 (``fail(why)`` raises)."""
    if times.size < 2:
        raise fail(f"{what} needs at least two poses, got {times.size}")
    dt = np.diff(times)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        same = "repeats" if dt[k] == 0 else "goes back to"
        raise fail(f"{what}: time {k + 2} ({times[k + 1]:g} s) {same} the time before it "
                   f"({times[k]:g} s); times must increase strictly")
    if times[0] != 0:
        raise fail(f"{what} must start at t = 0, got {times[0]:g} s")


def unit_quaternions(q: np.ndarray, fail: Any, what: str) -> np.ndarray:
    """Rows w, x, y, z normalised (within `QUAT_TOL` of norm 1, else ``fail``)."""
    norm = np.linalg.norm(q, axis=1)
    bad = np.abs(norm - 1.0) > QUAT_TOL
    if np.any(bad):
        k = int(np.argmax(bad))
        raise fail(f"{what} row {k + 1}: quaternion {q[k].tolist()} has norm {norm[k]:.6g}; "
                   f"a rotation's is 1 (within {QUAT_TOL:g})")
    return q / norm[:, None]


def rpy_quaternions(rpy_deg: np.ndarray) -> np.ndarray:
    """(K, 4) w, x, y, z of roll-pitch-yaw rows [deg] (R = Rz Ry Rx, as `rpy_matrix`)."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_quat()
    return np.roll(xyzw, 1, axis=1)


def read_waypoints(r: _Reader) -> dict[str, Any]:
    """The fields of a ``waypoints`` trajectory (module docstring), checked."""
    times = r.vector("times", n=None)
    check_times(times, lambda why: r.fail("times", why), "the waypoints")
    K = times.size
    positions = _rows(r, "positions", 3, K)
    if r.has("rpy_deg") and r.has("quaternions"):
        raise r.fail("quaternions", "give either rpy_deg or quaternions, not both")
    quats, rpy, key = None, np.zeros(3), ""
    if r.has("quaternions"):
        key = r.key("quaternions")
        quats = unit_quaternions(_rows(r, "quaternions", 4, K),
                                 lambda why: r.fail("quaternions", why), "quaternions")
    elif r.has("rpy_deg"):
        raw = r.raw("rpy_deg")
        if isinstance(raw, list) and raw and all(isinstance(x, list) for x in raw):
            quats, key = rpy_quaternions(_rows(r, "rpy_deg", 3, K)), r.key("rpy_deg")
        else:
            rpy = r.vector("rpy_deg")
    return dict(times=times, positions=positions, quaternions=quats, rpy_deg=rpy,
                boundary=r.string("boundary", default="rest", choices=BOUNDARIES),
                orientation_key=key)


def read_poses(r: _Reader, base_dir: Path) -> dict[str, Any]:
    """The fields of a ``poses`` trajectory: its CSV file read and checked."""
    name = r.string("file")
    smoothing = r.number("smoothing", default=0.0, nonnegative=True)
    times, positions, quats = read_pose_csv(base_dir / name, lambda why: r.fail("file", why),
                                            name)
    k = int(np.argmax(np.abs(positions)))
    why = out_of_range("trajectory.positions", float(positions.flat[k]))
    if why is not None:
        raise r.fail("file", f"{name!r} line {k // 3 + 2}: {why}")
    return dict(times=times, positions=positions, quaternions=quats,
                rpy_deg=r.vector("rpy_deg", default=np.zeros(3)), smoothing=smoothing,
                poses_file=name, boundary="natural", orientation_key=r.key("file"))


def read_pose_csv(path: Path, fail: Any, name: str
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(t shifted to start at 0, positions (K, 3), quaternions (K, 4) or None) of a CSV."""
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as e:
        raise fail(f"cannot read {name!r}: {e.strerror or type(e).__name__}") from None
    except UnicodeDecodeError:
        raise fail(f"{name!r} is not UTF-8 text") from None
    rows = [row for row in csv.reader(io.StringIO(text)) if row and not
            row[0].lstrip().startswith("#")]
    if not rows:
        raise fail(f"{name!r} is empty; it needs a header t,x,y,z[,qw,qx,qy,qz] and rows")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in POSE_COLUMNS if c not in header]
    if missing:
        raise fail(f"{name!r} has no column {', '.join(missing)} (its header is "
                   f"{','.join(header)}; needed t,x,y,z and optionally qw,qx,qy,qz)")
    has_q = [c in header for c in QUAT_COLUMNS]
    if any(has_q) and not all(has_q):
        raise fail(f"{name!r} has only some of the columns qw, qx, qy, qz")
    cols = list(POSE_COLUMNS) + (list(QUAT_COLUMNS) if all(has_q) else [])
    index = [header.index(c) for c in cols]
    data = np.empty((len(rows) - 1, len(cols)))
    for k, row in enumerate(rows[1:]):
        for j, (c, i) in enumerate(zip(cols, index, strict=True)):
            cell = row[i].strip() if i < len(row) else ""
            try:
                v = float(cell)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise fail(f"{name!r} line {k + 2} column {c}: "
                           f"{'empty' if not cell else repr(cell)} is not a finite number")
            data[k, j] = v
    t = data[:, 0] - (data[0, 0] if data.size else 0.0)
    check_times(t, fail, f"{name!r}")
    quats = None
    if all(has_q):
        quats = unit_quaternions(data[:, 4:8], fail, f"{name!r}")
    return t, data[:, 1:4].copy(), quats


def check_planar_path(path: str, tr: TrajectorySpec) -> None:
    """Waypoints or poses of a planar task: in its x–z plane, turning about y only."""
    key = "trajectory.file" if tr.kind == "poses" else "trajectory.positions"
    if tr.plane != "xz":
        raise ScenarioError(path, "trajectory.plane", f"'{tr.plane}' leaves the x–z plane of "
                            f"a planar task; use plane = \"xz\" or task_space = \"spatial\"")
    assert tr.positions is not None
    off = np.abs(tr.positions[:, 1] - tr.positions[0, 1]) > 1e-9
    if np.any(off):
        k = int(np.argmax(off))
        raise ScenarioError(path, key, f"row {k + 1} is at y = {tr.positions[k, 1]:g} m, "
                            f"the first at y = {tr.positions[0, 1]:g} m: it leaves the x–z "
                            f"plane of a planar task")
    if tr.quaternions is not None:
        w, x, y, z = tr.quaternions.T
        tilt = np.maximum(np.abs(x), np.abs(z)) > 1e-9  # a rotation about y: q = (c, 0, s, 0)
        if np.any(tilt):
            k = int(np.argmax(tilt))
            raise ScenarioError(path, tr.orientation_key or key,
                                f"row {k + 1} turns about x or z (quaternion "
                                f"{np.round(tr.quaternions[k], 6).tolist()}); a planar task "
                                f"turns about y only")
