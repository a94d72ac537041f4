"""The user's own path: waypoints and recorded poses (`allocator.scene.waypoints`).

- The motion's derivatives are the splines' own: velocity and acceleration against central
  differences of the spline's positions, ω against differences of its rotations (the log
  of R(t + h) R(t − h)ᵀ), ω̇ against differences of ω; ``rest`` stops at both ends.
- A rotation spline through samples of a constant-rate rotation reproduces that rate.
- Convergence to a known path: waypoints every 0.025 s on the paper circle, a CSV of the same
  circle at 200 Hz, and a yawing box carried by two Pandas give K0, K1 and λ* within 1e-3
  of the analytic trajectory's away from the ends (1 s ≤ t ≤ 9 s on the paper's).
- Bad input is one `ScenarioError` naming the key (one CLI line, exit 2, nothing written).
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from scipy.spatial.transform import Rotation

from allocator import run_study
from allocator.cli import main
from allocator.design.period import time_scaled
from allocator.errors import ScenarioError
from allocator.scene.scenario import load_scenario, parse_scenario
from allocator.scene.trajectory import object_motion, path_points
from allocator.scene.write import write_scenario

from .problems import PROBLEMS

PAPER = PROBLEMS / "paper_omx4.toml"
DUAL = PROBLEMS / "dual_panda_box.toml"
METRICS = ["K0", "K1", "lambda_opt"]


def _data(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def _scenario(data: dict, name: str = "wp") -> object:
    return parse_scenario(data, PROBLEMS, str(PROBLEMS / f"{name}.toml"))


def _turning_waypoints(boundary: str = "rest") -> dict:
    data = _data(DUAL)
    data["trajectory"] = {
        "kind": "waypoints", "times": [0.0, 0.7, 1.5, 2.0],
        "positions": [[0.5, 0.0, 0.35], [0.53, 0.03, 0.38], [0.5, 0.05, 0.4], [0.47, 0.0, 0.36]],
        "rpy_deg": [[0, 0, 0], [0, 0, 12], [8, 0, 20], [0, 0, 0]],
        "boundary": boundary, "sample_rate": 50.0}
    return data


def _log_rate(R: np.ndarray, t: np.ndarray, h: float) -> np.ndarray:
    """ω (world) at t by the log of R(t + h) R(t − h)ᵀ over 2h."""
    return Rotation.from_matrix(R[2] @ R[0].T).as_rotvec() / (2 * h)


@pytest.mark.parametrize("boundary", ["rest", "natural"])
def test_the_derivatives_are_the_splines_own(boundary):
    tr = _scenario(_turning_waypoints(boundary)).trajectory
    h = 1e-5
    for t in (0.13, 0.71, 1.21, 1.77):  # not at a knot, where the third derivative jumps
        m = object_motion(tr, times=np.array([t - h, t, t + h]))
        np.testing.assert_allclose(m.velocity[1], (m.position[2] - m.position[0]) / (2 * h),
                                   atol=1e-7)
        np.testing.assert_allclose(m.accel[1], (m.velocity[2] - m.velocity[0]) / (2 * h),
                                   atol=1e-5)
        np.testing.assert_allclose(m.omega[1], _log_rate(m.rotation, t, h), atol=1e-7)
        np.testing.assert_allclose(m.omega_dot[1], (m.omega[2] - m.omega[0]) / (2 * h),
                                   atol=1e-5)
        assert np.abs(m.omega[1]).max() > 1e-2  # it turns
    ends = object_motion(tr, times=np.array([0.0, tr.duration]))
    if boundary == "rest":
        np.testing.assert_allclose(ends.velocity, 0.0, atol=1e-12)
    else:
        np.testing.assert_allclose(ends.accel, 0.0, atol=1e-12)
        assert np.abs(ends.velocity).max() > 1e-3
    # the spline passes through every waypoint
    at = object_motion(tr, times=tr.times)
    np.testing.assert_allclose(at.position, tr.positions, atol=1e-12)
    want = Rotation.from_quat(np.roll(tr.quaternions, -1, axis=1)).as_matrix()
    np.testing.assert_allclose(at.rotation, want, atol=1e-12)


def test_a_constant_rate_rotation_is_reproduced():
    w = np.array([0.3, -0.2, 0.5])  # [rad/s], world
    t = np.linspace(0.0, 4.0, 41)
    R0 = Rotation.from_euler("xyz", [10, 20, 30], degrees=True)
    q = np.roll((Rotation.from_rotvec(np.outer(t, w)) * R0).as_quat(), 1, axis=1)
    data = _data(DUAL)
    data["trajectory"] = {"kind": "waypoints", "times": t.tolist(),
                          "positions": [[0.5, 0.0, 0.35]] * t.size, "quaternions": q.tolist(),
                          "sample_rate": 50.0}
    m = object_motion(_scenario(data).trajectory)
    np.testing.assert_allclose(m.omega, np.broadcast_to(w, m.omega.shape), atol=1e-12)
    np.testing.assert_allclose(m.omega_dot, 0.0, atol=1e-10)


def _close_to(base, other, lo: float, hi: float, rate: float) -> None:
    a = run_study(base, rate=rate, metrics=METRICS)
    b = run_study(other, rate=rate, metrics=METRICS)
    mask = (a.t >= lo) & (a.t <= hi)
    assert mask.sum() > 5
    for c in METRICS:
        rel = np.abs(b.columns[c][mask] / a.columns[c][mask] - 1)
        assert rel.max() < 1e-3, (c, rel.max())


def test_waypoints_on_the_paper_circle_converge_to_it():
    base = load_scenario(PAPER)
    tr = base.trajectory
    tk = np.arange(0.0, tr.duration + 1e-9, 0.025)
    m = object_motion(tr, times=tk)
    data = _data(PAPER)
    data["trajectory"] = {"kind": "waypoints", "times": tk.tolist(),
                          "positions": m.position.tolist(), "boundary": "natural",
                          "sample_rate": tr.sample_rate}
    _close_to(base, _scenario(data), 1.0, 9.0, 20.0)


def test_a_csv_of_the_paper_circle_converges_to_it(tmp_path):
    base = load_scenario(PAPER)
    tr = base.trajectory
    tk = np.arange(0.0, tr.duration + 1e-9, 1 / 200)
    m = object_motion(tr, times=tk)
    rows = "\n".join(",".join(repr(float(x)) for x in (t, *p)) for t, p in zip(tk, m.position,
                                                                               strict=True))
    (tmp_path / "circle.csv").write_text("t,x,y,z\n" + rows + "\n")
    data = _data(PAPER)
    data["trajectory"] = {"kind": "poses", "file": "circle.csv",
                          "sample_rate": tr.sample_rate}
    _link_robots(data, tmp_path)
    other = parse_scenario(data, tmp_path, str(tmp_path / "poses.toml"))
    _close_to(base, other, 1.0, 9.0, 20.0)


def _link_robots(data: dict, where: Path) -> None:
    for arm in data["arms"]:
        if not arm["urdf"].startswith("package://"):
            arm["urdf"] = str((PROBLEMS / arm["urdf"]).resolve())


def test_a_yawing_spatial_team_converges_to_its_analytic_motion():
    data = _data(DUAL)
    data["trajectory"]["angular_velocity"] = [0.0, 0.0, 0.2]  # [rad/s] yaw
    base = _scenario(data, "yawing")
    tr = base.trajectory
    tk = np.arange(0.0, tr.duration + 1e-9, 0.02)
    m = object_motion(tr, times=tk)
    q = np.roll(Rotation.from_matrix(m.rotation).as_quat(), 1, axis=1)
    wp = copy.deepcopy(data)
    wp["trajectory"] = {"kind": "waypoints", "times": tk.tolist(),
                        "positions": m.position.tolist(), "quaternions": q.tolist(),
                        "boundary": "natural", "sample_rate": tr.sample_rate}
    _close_to(base, _scenario(wp), 0.2, tr.duration - 0.2, 50.0)


def test_min_time_path_points_are_the_motion_at_the_poses_time():
    tr = _scenario(_turning_waypoints()).trajectory
    s = np.array([0.1, 0.9, 1.6])
    pp = path_points(tr, s)
    m = object_motion(tr, times=s)
    np.testing.assert_allclose(pp.d1, m.velocity)
    np.testing.assert_allclose(pp.omega2, m.omega_dot)


def test_period_scales_the_times_and_writing_round_trips(tmp_path):
    sc = _scenario(_turning_waypoints())
    fast = time_scaled(sc, sc.trajectory.duration / 2)
    np.testing.assert_allclose(fast.trajectory.times, sc.trajectory.times / 2)
    a = object_motion(sc.trajectory)
    b = object_motion(fast.trajectory)
    np.testing.assert_allclose(b.position, a.position, atol=1e-12)  # same points of the path
    np.testing.assert_allclose(b.velocity, 2 * a.velocity, atol=1e-9)
    np.testing.assert_allclose(b.omega, 2 * a.omega, atol=1e-9)
    back = load_scenario(write_scenario(sc, tmp_path / "wp.toml"))
    for f in ("times", "positions"):
        np.testing.assert_array_equal(getattr(back.trajectory, f), getattr(sc.trajectory, f))
    # quaternions are normalised again when read: to the last bit
    np.testing.assert_allclose(back.trajectory.quaternions, sc.trajectory.quaternions,
                               atol=1e-15)


def test_poses_round_trip_through_their_csv(tmp_path):
    tk = np.linspace(0.0, 2.0, 21)
    q = np.roll(Rotation.from_euler("z", 10 * tk[:, None], degrees=True).as_quat(), 1, axis=1)
    rows = ["t,x,y,z,qw,qx,qy,qz"] + [
        ",".join(repr(float(x)) for x in (5.0 + t, 0.5 + 0.02 * np.sin(t), 0.01 * t, 0.35, *qk))
        for t, qk in zip(tk, q, strict=True)]
    (tmp_path / "rec.csv").write_text("\n".join(rows) + "\n")
    data = _data(DUAL)
    data["trajectory"] = {"kind": "poses", "file": "rec.csv", "smoothing": 1e-4,
                          "sample_rate": 20.0}
    sc = parse_scenario(data, tmp_path, str(tmp_path / "rec.toml"))
    assert sc.trajectory.times[0] == 0.0 and sc.trajectory.duration == pytest.approx(2.0)
    back = load_scenario(write_scenario(sc, tmp_path / "out" / "copy.toml"))
    assert back.trajectory.smoothing == 1e-4
    np.testing.assert_array_equal(back.trajectory.positions, sc.trajectory.positions)
    a, b = object_motion(sc.trajectory), object_motion(back.trajectory)
    np.testing.assert_array_equal(a.position, b.position)
    # smoothing fits, not interpolates: the spline leaves the recorded points
    at = object_motion(sc.trajectory, times=sc.trajectory.times)
    assert np.abs(at.position - sc.trajectory.positions).max() > 1e-6


BAD = [
    ({"times": [0.0, 1.0, 1.0]}, "trajectory.times", "repeats"),
    ({"times": [0.0, 2.0, 1.0]}, "trajectory.times", "goes back"),
    ({"times": [0.5, 1.0, 2.0]}, "trajectory.times", "start at t = 0"),
    ({"times": [0.0]}, "trajectory.times", "at least two"),
    ({"positions": [[0.5, 0, 0.35], [0.5, 0, 0.36]]}, "trajectory.positions", "has 2 rows"),
    ({"positions": [[0.5, 0, 0.35], [0.5, 0], [0.5, 0, 0.3]]}, "trajectory.positions",
     "row 2"),
    ({"quaternions": [[1, 0, 0, 0], [0.9, 0, 0, 0], [1, 0, 0, 0]]},
     "trajectory.quaternions", "norm 0.9"),
    ({"quaternions": [[1, 0, 0, 0]] * 3, "rpy_deg": [0, 0, 0]}, "trajectory.quaternions",
     "not both"),
    ({"boundary": "clamped"}, "trajectory.boundary", "rest"),
]


@pytest.mark.parametrize("change, key, why", BAD)
def test_bad_waypoints_name_the_key(change, key, why):
    data = _data(DUAL)
    data["trajectory"] = {"kind": "waypoints", "times": [0.0, 1.0, 2.0],
                          "positions": [[0.5, 0, 0.35], [0.52, 0, 0.36], [0.5, 0, 0.37]],
                          "sample_rate": 20.0} | change
    with pytest.raises(ScenarioError, match=why) as e:
        _scenario(data)
    assert e.value.key.startswith(key)


def test_a_quaternion_nearly_of_norm_one_is_normalised():
    data = _data(DUAL)
    data["trajectory"] = {"kind": "waypoints", "times": [0.0, 1.0],
                          "positions": [[0.5, 0, 0.35], [0.52, 0, 0.36]],
                          "quaternions": [[1 + 5e-7, 0, 0, 0], [1, 0, 0, 0]], "sample_rate": 20.0}
    q = _scenario(data).trajectory.quaternions
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)


@pytest.mark.parametrize("text, why", [
    (None, "cannot read"),
    ("", "empty"),
    ("t,x,y\n0,0.5,0\n1,0.5,0\n", "no column z"),
    ("t,x,y,z\n0,0.5,0,0.35\n1,0.5,,0.35\n", "line 3 column y: empty"),
    ("t,x,y,z\n0,0.5,0,0.35\n1,0.5,nan,0.35\n", "line 3 column y"),
    ("t,x,y,z\n0,0.5,0,0.35\n0,0.5,0,0.36\n", "repeats"),
    ("t,x,y,z,qw,qx\n0,0.5,0,0.35,1,0\n1,0.5,0,0.35,1,0\n", "only some of the columns"),
    ("t,x,y,z\n0,0.5,0,0.35\n", "at least two"),
])
def test_bad_pose_files_name_the_file(tmp_path, text, why):
    if text is not None:
        (tmp_path / "rec.csv").write_text(text)
    data = _data(DUAL)
    data["trajectory"] = {"kind": "poses", "file": "rec.csv", "sample_rate": 20.0}
    with pytest.raises(ScenarioError, match=why) as e:
        parse_scenario(data, tmp_path, str(tmp_path / "x.toml"))
    assert e.value.key == "trajectory.file"


def test_a_planar_path_must_stay_in_its_plane():
    data = _data(PAPER)
    data["trajectory"] = {"kind": "waypoints", "times": [0.0, 1.0, 2.0],
                          "positions": [[0.0, 0, 0.3], [0.01, 0.02, 0.3], [0.0, 0, 0.31]],
                          "sample_rate": 20.0}
    with pytest.raises(ScenarioError, match="row 2 is at y = 0.02") as e:
        _scenario(data)
    assert e.value.key == "trajectory.positions"
    data["trajectory"]["positions"][1][1] = 0.0
    data["trajectory"]["rpy_deg"] = [[0, 0, 0], [0, 10, 0], [0, 0, 5]]
    with pytest.raises(ScenarioError, match="row 3 turns about x or z") as e:
        _scenario(data)
    assert e.value.key == "trajectory.rpy_deg"


def test_the_cli_refuses_bad_waypoints_in_one_line(tmp_path, capsys):
    data = _data(DUAL)
    data["trajectory"] = {"kind": "waypoints", "times": [0.0, 1.0, 1.0],
                          "positions": [[0.5, 0, 0.35]] * 3, "sample_rate": 20.0}
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("allocator: error:") and "trajectory.times" in err[0]
    assert not out.exists()


def test_set_edits_a_waypoint(tmp_path):
    data = _turning_waypoints()
    path = tmp_path / "wp.toml"
    path.write_text(tomli_w.dumps(data))
    assert main(["study", str(path), "--rate", "10", "--metrics", "K0",
                 "--set", "trajectory.positions[1][2]=0.39", "--out", str(tmp_path / "o")]) == 0
    assert dataclasses.is_dataclass(load_scenario(path))


def test_the_bundled_recorded_circle_is_the_paper_circle_within_its_noise():
    """paper_omx4_poses: 0.1 mm of tracker noise, smoothed (λ = 1e-3 s³)."""
    _close_to_within(load_scenario(PAPER), load_scenario(PROBLEMS / "paper_omx4_poses.toml"),
                     1.0, 9.0, 20.0, 1e-2)
    exact = dataclasses.replace(load_scenario(PROBLEMS / "paper_omx4_poses.toml"))
    tr = dataclasses.replace(exact.trajectory, smoothing=0.0)
    noisy = run_study(dataclasses.replace(exact, trajectory=tr), rate=20.0,
                      metrics=["lambda_opt"])
    plain = run_study(load_scenario(PAPER), rate=20.0, metrics=["lambda_opt"])
    assert np.nanmax(np.abs(noisy.columns["lambda_opt"] / plain.columns["lambda_opt"] - 1)) > 0.1


def _close_to_within(base, other, lo, hi, rate, tol):
    a = run_study(base, rate=rate, metrics=METRICS)
    b = run_study(other, rate=rate, metrics=METRICS)
    mask = (a.t >= lo) & (a.t <= hi)
    for c in METRICS:
        assert np.abs(b.columns[c][mask] / a.columns[c][mask] - 1).max() < tol, c


def test_the_bundled_waypoints_pass_through_their_poses():
    sc = load_scenario(PROBLEMS / "dual_panda_waypoints.toml")
    tr = sc.trajectory
    at = object_motion(tr, times=tr.times)
    np.testing.assert_allclose(at.position, tr.positions, atol=1e-12)
    turns = Rotation.from_matrix(at.rotation).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(turns, [[0, 0, 0], [0, 0, 15], [0, 10, 15], [0, 0, 0]], atol=1e-9)
    res = run_study(sc, rate=10.0, metrics=["lambda_opt"])
    assert np.all(res.columns["certified_lambda_opt"] == 1)


def test_a_sweep_axis_moves_the_waypoint_times(tmp_path):
    from allocator.sweep import load_sweep, read_table, run_sweep

    (tmp_path / "wp.toml").write_text(tomli_w.dumps(_turning_waypoints()))
    (tmp_path / "s.toml").write_text(
        'scenario = "wp.toml"\nmetrics = ["lambda_opt"]\nrate = 10.0\n'
        '[[axes]]\nkey = "trajectory.times"\nvalues = [[0.0, 0.7, 1.5, 2.0], '
        '[0.0, 1.4, 3.0, 4.0]]\n')
    run_sweep(load_sweep(tmp_path / "s.toml"), tmp_path / "out", workers=0)
    rows = read_table(tmp_path / "out").to_pylist()
    assert [r["status"] for r in rows] == ["ok", "ok"]
    slow = run_study(time_scaled(_scenario(_turning_waypoints()), 4.0), rate=10.0,
                     metrics=["lambda_opt"])
    assert rows[1]["lambda_opt_min"] == pytest.approx(float(slow.columns["lambda_opt"].min()),
                                                      rel=1e-9)
    assert rows[1]["lambda_opt_min"] != rows[0]["lambda_opt_min"]  # the times matter


def test_mujoco_agrees_with_the_plan_on_a_waypoint_path():
    """MuJoCo as the judge: the spline's accelerations and the grasp wrenches, replayed."""
    from allocator.check.validate import validate

    report = validate(load_scenario(PROBLEMS / "dual_panda_waypoints.toml"), samples=4)
    assert report.max_relative <= report.tolerance


def test_min_time_on_recorded_poses_keeps_the_path_and_is_feasible():
    from allocator.design.min_time import min_time

    sc = load_scenario(PROBLEMS / "paper_omx4_poses.toml")
    res = min_time(sc, intervals=60)
    after = res.scenario
    assert after.trajectory.kind == "poses" and after.trajectory.time_law == "table"
    np.testing.assert_array_equal(after.trajectory.positions, sc.trajectory.positions)
    assert res.duration < sc.trajectory.duration
    study = run_study(after, metrics=["lambda_opt"])
    assert np.nanmin(study.columns["lambda_opt"]) >= 1 - 1e-6
    # the path is the poses' own: every point of the new motion lies on the old path
    moved = object_motion(after.trajectory, times=np.linspace(0.0, res.duration, 41)).position
    path = path_points(sc.trajectory, np.linspace(0.0, sc.trajectory.duration, 20001)).position
    gap = np.sqrt(((moved[:, None, :] - path[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    spacing = np.sqrt((np.diff(path, axis=0) ** 2).sum(axis=1)).max()  # ≈ 3e-5 m
    assert gap.max() <= spacing / 2 + 1e-9  # on the path, to the dense grid's resolution
