"""Scenarios back to TOML: the inverse of :func:`allocator.scene.scenario.load_scenario`.

``load_scenario(write_scenario(s, path))`` gives a scenario equal to ``s`` (all
numbers written exactly, URDF paths relative to the new file's folder, or as
``package://example-robot-data/robots/…`` for that package's models). Only
keys the loader reads are written: a box object is written as ``box`` (its
inertia follows from it), a circle's rate as ``angular_rate``.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ..errors import ScenarioError
from .scenario import ArmSpec, Scenario, TrajectorySpec


def _floats(v: np.ndarray | tuple | list) -> list[float]:
    return [float(x) for x in np.asarray(v, float).ravel()]


def _spline_trajectory(tr: TrajectorySpec) -> dict[str, Any]:
    assert tr.times is not None and tr.positions is not None
    out: dict[str, Any] = {"kind": tr.kind}
    if tr.kind == "waypoints":
        out |= {"times": _floats(tr.times), "positions": [_floats(p) for p in tr.positions],
                "boundary": tr.boundary}
        if tr.quaternions is not None:
            out["quaternions"] = [_floats(q) for q in tr.quaternions]
        else:
            out["rpy_deg"] = _floats(tr.rpy_deg)
    else:
        out |= {"file": tr.poses_file or "poses.csv", "smoothing": float(tr.smoothing),
                "rpy_deg": _floats(tr.rpy_deg)}
    if tr.time_law == "table":
        out |= {"time_law": "table", "time_law_table": tr.law_file or "time_law.csv"}
    return out | {"sample_rate": float(tr.sample_rate), "plane": tr.plane}


def poses_csv(tr: TrajectorySpec) -> str:
    """A recorded motion as CSV text: the header t,x,y,z[,qw,qx,qy,qz], rows in exact reprs."""
    assert tr.times is not None and tr.positions is not None
    cols = [tr.times[:, None], tr.positions] + ([tr.quaternions] if tr.quaternions is not None
                                                else [])
    data = np.hstack(cols)
    head = "t,x,y,z" + (",qw,qx,qy,qz" if tr.quaternions is not None else "")
    return head + "\n" + "".join(",".join(repr(float(x)) for x in row) + "\n" for row in data)


def _trajectory(tr: TrajectorySpec) -> dict[str, Any]:
    if tr.spline:
        return _spline_trajectory(tr)
    out: dict[str, Any] = {"kind": tr.kind}
    if tr.kind == "circle":
        out |= {"centre": _floats(tr.centre), "radius": float(tr.radius),
                "angular_rate": float(tr.angular_rate), "plane": tr.plane,
                "phase": float(tr.phase)}
        if tr.time_law == "table":
            out["time_law"] = "table"
    else:
        out |= {"start": _floats(tr.start), "end": _floats(tr.end), "time_law": tr.time_law}
    if tr.time_law == "table":
        out["time_law_table"] = tr.law_file or "time_law.csv"
    out |= {"duration": float(tr.duration), "sample_rate": float(tr.sample_rate),
            "rpy_deg": _floats(tr.rpy_deg), "angular_velocity": _floats(tr.angular_velocity)}
    return out


PACKAGES = ("example-robot-data",)  # written as package://<name>/<path> when the URDF is theirs


def _urdf(path: Path, base_dir: Path | None) -> str:
    posix = Path(path).as_posix()
    for package in PACKAGES:
        mark = f"/{package}/robots/"
        if mark in posix:
            return f"package://{package}/robots/" + posix.split(mark, 1)[1]
    if base_dir is None:
        return str(path)
    try:
        return Path(os.path.relpath(path, base_dir.resolve())).as_posix()
    except ValueError:  # another drive (Windows): keep it absolute
        return str(path)


def _arm(a: ArmSpec, base_dir: Path | None) -> dict[str, Any]:
    placement: dict[str, Any] = {"position": _floats(a.position),
                                 "rpy_deg": _floats(a.base_rpy_deg)}
    if a.placement_joint is not None:
        placement = {"joint": a.placement_joint} | placement
    tl = None if a.torque_limit is None else np.asarray(a.torque_limit, float)
    out: dict[str, Any] = {
        "name": a.name, "urdf": _urdf(Path(a.urdf), base_dir), "ee_frame": a.ee_frame,
        "locked_joints": {j: float(v) for j, v in a.locked_joints.items()},
        "placement": placement,
        "grasp": {"point": _floats(a.grasp_point), "rpy_deg": _floats(a.grasp_rpy_deg),
                  **_contact(a.contact)},
        "damping": bool(a.damping),
    }
    if tl is not None:  # without it, the URDF's effort
        out["torque_limit"] = float(tl) if tl.ndim == 0 else _floats(tl)  # [N·m]
    if a.ik_seed is not None:
        out["ik_seed"] = _floats(a.ik_seed)  # [rad]
    if a.massless_links:
        out["massless_links"] = list(a.massless_links)
    if a.holding_links:
        out["holding_links"] = list(a.holding_links)
    if a.torque_range is not None:
        out["torque_range"] = [_floats(p) for p in np.asarray(a.torque_range, float)]  # [N·m]
    if a.no_load_speed is not None:
        w0 = np.asarray(a.no_load_speed, float)
        out["torque_speed"] = {"no_load_speed": float(w0) if w0.ndim == 0 else _floats(w0)}
    if isinstance(a.velocity_limit, str):
        out["velocity_limit"] = a.velocity_limit  # "urdf"
    elif a.velocity_limit is not None:
        vl = np.asarray(a.velocity_limit, float)
        out["velocity_limit"] = float(vl) if vl.ndim == 0 else _floats(vl)  # [rad/s]
    return out


def _contact(c: Any) -> dict[str, Any]:
    """A grasp's contact keys (nothing for a weld); the normal as read (unit)."""
    if c is None:
        return {}
    out: dict[str, Any] = {"contact": c.kind, "mu": float(c.mu), "normal": _floats(c.normal)}
    if np.isfinite(c.normal_force_max):
        out["normal_force_max"] = float(c.normal_force_max)  # [N]
    if c.kind == "soft":
        out["torsion"] = float(c.torsion)  # [m]
    if c.cone_sides != 8:
        out["cone_sides"] = int(c.cone_sides)
    return out


def scenario_dict(scenario: Scenario, base_dir: Path | str | None = None) -> dict[str, Any]:
    """The scenario as the plain dict that ``parse_scenario`` reads.

    Args:
        scenario: any scenario.
        base_dir: folder the file will live in; URDF paths are written relative
            to it (None: absolute).
    """
    base = None if base_dir is None else Path(base_dir)
    obj: dict[str, Any] = {"mass": float(scenario.object.mass)}  # [kg]
    if scenario.object.size is not None:
        obj["box"] = _floats(scenario.object.size)  # [m]
    else:
        obj["inertia"] = [_floats(row) for row in scenario.object.inertia]  # [kg·m²]
    return {
        "name": scenario.name, "task_space": scenario.task_space,
        "gravity": _floats(scenario.gravity),  # [m/s²]
        "object": obj, "trajectory": _trajectory(scenario.trajectory),
        "arms": [_arm(a, base) for a in scenario.arms],
    }


_ITEM = r'(?:[-+0-9.eE]+|[-+]?inf|nan|"[^"\\\n\[\],]*")'
_ARRAY = re.compile(r"\[\n((?:[ ]+" + _ITEM + r",\n)+)[ ]*\]")


def _one_line_arrays(text: str) -> str:
    """tomli_w writes every array over several lines; put arrays of scalars on one."""
    return _ARRAY.sub(lambda m: "[" + ", ".join(
        item.strip().rstrip(",") for item in m.group(1).splitlines()) + "]", text)


def scenario_toml(scenario: Scenario, base_dir: Path | str | None = None,
                  header: str = "") -> str:
    """The scenario as TOML text (``header`` lines become leading comments)."""
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comment + _one_line_arrays(tomli_w.dumps(scenario_dict(scenario, base_dir)))


def write_scenario(scenario: Scenario, path: Path | str, header: str = "") -> Path:
    """Write the scenario to ``path`` (folders created); URDFs relative to its folder.

    Raises:
        ScenarioError: the file cannot be written.
    """
    path = Path(path)
    tr = scenario.trajectory
    if tr.time_law == "table":  # the table goes beside the file, named after it
        tr = dataclasses.replace(tr, law_file=f"{path.stem}_time_law.csv")
        scenario = dataclasses.replace(scenario, trajectory=tr)
    if tr.kind == "poses":  # so do the poses
        tr = dataclasses.replace(tr, poses_file=f"{path.stem}_poses.csv")
        scenario = dataclasses.replace(scenario, trajectory=tr)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if tr.time_law == "table" and tr.law is not None:
            (path.parent / tr.law_file).write_text(law_csv(tr.law), encoding="utf-8")
        if tr.kind == "poses":
            (path.parent / tr.poses_file).write_text(poses_csv(tr), encoding="utf-8")
        path.write_text(scenario_toml(scenario, path.parent, header), encoding="utf-8")
    except OSError as e:
        raise ScenarioError(str(path), "", f"cannot write: {e}") from e
    return path


def law_csv(law: np.ndarray) -> str:
    """A tabulated time law as CSV text: a header comment, then rows s, ṡ, s̈ (exact reprs)."""
    head = ("# s [rad or m], ds/dt [per s], d2s/dt2 [per s^2], constant on [s_k, s_k+1]\n")
    return head + "".join(f"{float(a)!r},{float(b)!r},{float(c)!r}\n" for a, b, c in law)
