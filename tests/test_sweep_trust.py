"""Sweeps that can be trusted: points against hand-edited scenarios, and every input class.

- a point's row equals ``allocator study`` of the same scenario edited by hand (TOML text
  written here, never through the key-path code), for every kind of key path;
- ``--set KEY=VALUE`` on every scenario command hands the command that same scenario;
- caps before allocation, start/stop/num = 1, axes the sweep overrides, the fingerprint
  over file contents, infeasible points in best/worst, scheduler problems, corrupt parts,
  BOM and CRLF, the reason of every NaN statistic.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from allocator.cli import main
from allocator.errors import ScenarioError, SelfSupportWarning
from allocator.scene.scenario import load_scenario
from allocator.sweep import load_sweep, parse_sweep, read_table, run_sweep
from allocator.sweep.outputs import summary
from allocator.sweep.run import evaluate_point, failed_row
from allocator.sweep.spec import study_inputs

ROOT = Path(__file__).resolve().parent.parent
URDF = (ROOT / "problems" / "robots" / "open_manipulator_x.urdf").resolve()

# The paper team over 1 s, as text. Fields are the values the tests edit by hand.
TEXT = """\
name = "short_paper"
task_space = "planar"
gravity = [0.0, 0.0, {g_z}]

[object]
mass = {mass}
box = [0.2, 0.02, {box_z}]

[trajectory]
kind = "circle"
centre = [0.35, 0.0, 0.35]
radius = {radius}
angular_rate = 1.2566370614359172
plane = "xz"
duration = 1.0
sample_rate = {sample_rate}

[[arms]]
name = "arm1"
urdf = "{urdf}"
ee_frame = "end_effector_link"
locked_joints = {{ joint1 = 0.0, gripper_left_joint = 0.0, gripper_right_joint = 0.0 }}
placement = {{ joint = "joint2", position = [0.7, 0.0, {pos1_z}], rpy_deg = [0.0, 180.0, 0.0] }}
grasp = {{ point = [0.1, 0.0, 0.0], rpy_deg = [0.0, 180.0, 0.0] }}
torque_limit = {tl1}
damping = true
ik_seed = [0.19, 1.17, -1.36]

[[arms]]
name = "arm2"
urdf = "{urdf}"
ee_frame = "end_effector_link"
locked_joints = {{ joint1 = 0.0, gripper_left_joint = 0.0, gripper_right_joint = 0.0 }}
placement = {{ joint = "joint2", position = [0.35, 0.0, 0.0], rpy_deg = [0.0, -90.0, 0.0] }}
grasp = {{ point = [0.0, 0.0, -0.075], rpy_deg = [0.0, -90.0, 0.0] }}
torque_limit = {tl2}
damping = true
ik_seed = [0.84, 0.42, -1.26]

[[arms]]
name = "arm3"
urdf = "{urdf}"
ee_frame = "end_effector_link"
locked_joints = {{ joint1 = 0.0, gripper_left_joint = 0.0, gripper_right_joint = 0.0 }}
placement = {{ joint = "joint2", position = [0.0, 0.0, 0.35], rpy_deg = [0.0, 0.0, 0.0] }}
grasp = {{ point = [-0.1, 0.0, 0.0], rpy_deg = [0.0, 0.0, 0.0] }}
torque_limit = {tl3}
damping = true
ik_seed = [0.59, 0.25, -0.84]

[[arms]]
name = "arm4"
urdf = "{urdf}"
ee_frame = "end_effector_link"
locked_joints = {{ joint1 = 0.0, gripper_left_joint = 0.0, gripper_right_joint = 0.0 }}
placement = {{ joint = "joint2", position = [0.35, 0.0, 0.7], rpy_deg = [0.0, 90.0, 0.0] }}
grasp = {{ point = [{gp4_x}, 0.0, 0.075], rpy_deg = [0.0, 90.0, 0.0] }}
torque_limit = {tl4}
damping = true
ik_seed = [0.19, 0.42, -0.61]
"""
BASE = {"mass": "2.0", "g_z": "-9.8067", "box_z": "0.15", "radius": "0.05", "sample_rate": "100.0",
        "pos1_z": "0.35", "tl1": "1.0", "tl2": "1.0", "tl3": "1.0", "tl4": "1.0",
        "gp4_x": "0.0", "urdf": str(URDF)}
METRICS = ("K0", "K1", "lambda_opt")


def scenario_text(**edits: str) -> str:
    """The scenario's text with some values replaced, as one edits a file by hand."""
    return TEXT.format(**(BASE | edits))


@pytest.fixture(scope="module")
def base_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("base") / "short.toml"
    path.write_text(scenario_text())
    return path


def study_summary(path: Path, out: Path, *extra: str) -> dict:
    """``allocator study`` of a file at 5 Hz: its summary.json."""
    assert main(["study", str(path), "--rate", "5", "--metrics", ",".join(METRICS),
                 "--out", str(out), *extra]) == 0
    return json.loads((out / "summary.json").read_text())


# Each kind of key path: the axis, two values, and the hand edit of the text for each.
KINDS = {
    "object.mass": ("object.mass", [1.4, 2.6], lambda v: {"mass": repr(v)}),
    "top-level list entry": ("gravity[2]", [-9.0, -10.5], lambda v: {"g_z": repr(v)}),
    "arms.*": ("arms.*.torque_limit", [0.9, 1.25],
               lambda v: {f"tl{i}": repr(v) for i in (1, 2, 3, 4)}),
    "arms[i]": ("arms[2].torque_limit", [0.8, 1.3], lambda v: {"tl3": repr(v)}),
    "arms.name nested inline table": ("arms.arm4.grasp.point[0]", [-0.02, 0.03],
                                      lambda v: {"gp4_x": repr(v)}),
    "arm placement (kinematics change)": ("arms.arm1.placement.position[2]", [0.345, 0.355],
                                          lambda v: {"pos1_z": repr(v)}),
    "trajectory": ("trajectory.radius", [0.045, 0.055], lambda v: {"radius": repr(v)}),
}


@pytest.mark.parametrize("kind", list(KINDS))
def test_a_row_equals_the_study_of_the_scenario_edited_by_hand(kind, base_file, tmp_path):
    key, values, edit = KINDS[kind]
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{base_file}"\nmetrics = {json.dumps(list(METRICS))}\n'
                     f'rate = 5.0\n[[axes]]\nkey = "{key}"\nvalues = {values}\n')
    res = run_sweep(load_sweep(sweep), tmp_path / "out", workers=0)
    seen = []
    for v, row in zip(values, res.rows, strict=True):
        hand = tmp_path / f"hand_{v}.toml"
        hand.write_text(scenario_text(**edit(v)))
        want = study_summary(hand, tmp_path / f"study_{v}")["metrics"]
        assert row["status"] == "ok", row["error"]
        for m in METRICS:
            assert row[f"{m}_min"] == want[m]["min"], (kind, v, m)
            assert row[f"{m}_mean"] == want[m]["mean"], (kind, v, m)
            assert row[f"{m}_t_at_min"] == want[m]["t_at_min"], (kind, v, m)
        seen.append([want[m]["mean"] for m in METRICS])
    assert seen[0] != seen[1]  # the edit matters: the value really reached the study


def test_study_with_set_is_the_study_of_the_file_edited_by_hand(base_file, tmp_path):
    got = study_summary(base_file, tmp_path / "set", "--set", "object.mass=2.5",
                        "--set", "arms.*.torque_limit=1.2")
    hand = tmp_path / "hand.toml"
    hand.write_text(scenario_text(mass="2.5", tl1="1.2", tl2="1.2", tl3="1.2", tl4="1.2"))
    want = study_summary(hand, tmp_path / "hand")
    assert got["metrics"] == want["metrics"]
    assert got["metrics"] != study_summary(base_file, tmp_path / "base")["metrics"]


class Handed(BaseException):
    """Raised by the spy: the command received its scenario."""


COMMANDS = {
    "study": ["--rate", "5"], "solve": ["--t", "0.2"], "compare": ["--rate", "5"],
    "design": ["--goal", "grasp"], "draw": ["--t", "0.2"], "animate": ["--rate", "5"],
    "polytope": ["--t", "0.2"], "validate": ["--rate", "5"], "simulate": ["--rate", "5"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_command_takes_set_and_gets_the_hand_edited_scenario(command, base_file,
                                                                   tmp_path, monkeypatch):
    import allocator.cli.commands as cli  # where the commands look `load` up

    seen = []
    real = cli.load

    def spy(args):
        seen.append(real(args))
        raise Handed

    monkeypatch.setattr(cli, "load", spy)
    with pytest.raises(Handed):
        main([command, str(base_file), *COMMANDS[command], "--set", "object.mass=2.5",
              "--set", "arms[1].grasp.point[2]=-0.07", "--set", "arms.*.torque_limit=1.2"])
    hand = tmp_path / "hand.toml"
    hand.write_text(scenario_text(mass="2.5", tl1="1.2", tl2="1.2", tl3="1.2", tl4="1.2")
                    .replace("point = [0.0, 0.0, -0.075]", "point = [0.0, 0.0, -0.07]"))
    assert study_inputs(seen[0], None) == study_inputs(load_scenario(hand), None)
    assert study_inputs(seen[0], None) != study_inputs(load_scenario(base_file), None)


@pytest.mark.parametrize("setting, says", [
    ("object.mas=2", "did you mean 'mass'"),
    ("arms.*.torque_limit=[1, 2]", "does not fit"),
    ("object.mass", "is not KEY=VALUE"),
    ("arms.arm9.torque_limit=1", "no entry named 'arm9'"),
])
def test_bad_set_is_one_line_naming_the_key(setting, says, base_file, tmp_path, capsys):
    for command in ("study", "solve", "polytope"):
        assert main([command, str(base_file), "--set", setting,
                     "--out" if command == "study" else "--t",
                     str(tmp_path / "o") if command == "study" else "0.2"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("allocator: error:") and says in err[0]
    assert not (tmp_path / "o").exists()


def test_set_sample_rate_with_rate_is_an_error(base_file, tmp_path, capsys):
    assert main(["study", str(base_file), "--rate", "5", "--set",
                 "trajectory.sample_rate=40", "--out", str(tmp_path / "o")]) == 2
    assert "overridden by --rate" in capsys.readouterr().err


# -- caps, start/stop/num, axes the study would not see ---------------------------------

def spec(base: Path, body: str):
    return parse_sweep(__import__("tomllib").loads(f'scenario = "{base}"\n' + body),
                       path="s.toml")


def test_every_mode_is_capped_before_anything_is_allocated(base_file):
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match="1000000000 points, more than 1000000"):
        spec(base_file, '[[axes]]\nkey="object.mass"\nstart=1.0\nstop=2.0\nnum=1000000000\n')
    with pytest.raises(ScenarioError, match=r"axes\[0\]\.num.*1000000"):  # zip, 2·10⁶
        spec(base_file, 'mode="zip"\n[[axes]]\nkey="object.mass"\nstart=1.0\nstop=2.0\n'
             'num=2000000\n[[axes]]\nkey="arms.*.torque_limit"\nstart=1.0\nstop=2.0\n'
             'num=2000000\n')
    with pytest.raises(ScenarioError, match="the grid has 1000000000000 points"):
        spec(base_file, '[[axes]]\nkey="object.mass"\nstart=1.0\nstop=2.0\nnum=1000000\n'
             '[[axes]]\nkey="arms.*.torque_limit"\nstart=1.0\nstop=2.0\nnum=1000000\n')
    with pytest.raises(ScenarioError, match="samples: must be <= 1000000"):
        spec(base_file, 'mode="random"\nsamples=1000000000\n[[axes]]\nkey="object.mass"\n'
             'start=1.0\nstop=2.0\n')
    assert time.perf_counter() - t0 < 5.0  # refused from the counts, not after building


def test_num_one_needs_start_equal_to_stop(base_file):
    with pytest.raises(ScenarioError, match=r"axes\[0\]\.num.*start = 1 and stop = 3 differ"):
        spec(base_file, '[[axes]]\nkey="object.mass"\nstart=1.0\nstop=3.0\nnum=1\n')
    one = spec(base_file, '[[axes]]\nkey="object.mass"\nstart=2.0\nstop=2.0\nnum=1\n')
    assert [p.as_dict() for p in one.points] == [{"object.mass": 2.0}]


def test_an_axis_the_sweep_overrides_is_an_error(base_file):
    with pytest.raises(ScenarioError, match=r"axes\[0\]\.key.*overridden by the sweep's rate"):
        spec(base_file, 'rate=5.0\n[[axes]]\nkey="trajectory.sample_rate"\n'
             'values=[10.0, 40.0]\n')
    ok = spec(base_file, '[[axes]]\nkey="trajectory.sample_rate"\nvalues=[10.0, 40.0]\n')
    assert len(ok.points) == 2  # without rate, the axis is the sample rate


# -- resume: the fingerprint over every file a point reads; corrupt parts --------------

def test_resume_refuses_stored_points_after_a_urdf_changed(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_bytes(URDF.read_bytes())
    scn = tmp_path / "scn.toml"
    scn.write_text(scenario_text(urdf=str(urdf)))
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{scn}"\nmetrics=["K0"]\nrate=5.0\n[[axes]]\n'
                     'key="object.mass"\nvalues=[1.0, 2.0]\n')
    run_sweep(load_sweep(sweep), tmp_path / "out", workers=0)
    assert run_sweep(load_sweep(sweep), tmp_path / "out", workers=0,
                     resume=True).computed == 0  # unchanged: nothing to compute
    text = urdf.read_text()
    i = text.index('<mass value="')
    urdf.write_text(text[:i] + '<mass value="0.25"/><!-- ' + text[i:i + 3] + ' -->'
                    + text[text.index("/>", i) + 2:])  # one link heavier: other numbers
    with pytest.raises(ScenarioError, match="another sweep"):
        run_sweep(load_sweep(sweep), tmp_path / "out", workers=0, resume=True)


def test_resume_over_a_corrupt_part_recomputes_its_points(base_file, tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{base_file}"\nmetrics=["K0"]\nrate=5.0\nbatch=1\n'
                     '[[axes]]\nkey="object.mass"\nvalues=[1.0, 2.0, 3.0]\n')
    fresh = run_sweep(load_sweep(sweep), tmp_path / "out", workers=0)
    parts = sorted((tmp_path / "out" / "sweep.parts").glob("part-*.parquet"))
    parts[1].write_bytes(parts[1].read_bytes()[:40])  # truncated
    with pytest.warns(UserWarning, match="cannot be read"):
        again = run_sweep(load_sweep(sweep), tmp_path / "out", workers=0, resume=True)
    assert again.computed == 1
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in fresh.rows]
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in again.rows] == strip
    assert main(["sweep", str(sweep), "--workers", "0", "--resume", "--out",
                 str(tmp_path / "out")]) == 0


# -- best and worst with infeasible points ----------------------------------------------

def test_worst_point_is_an_infeasible_one_and_best_is_feasible(base_file):
    sp = spec(base_file, 'metrics=["K1"]\n[[axes]]\nkey="object.mass"\n'
              'values=[1.0, 2.0, 3.0, 4.0]\n')
    nan = float("nan")
    rows = [failed_row(sp, p, "ok", "") | {"K1_min": v, "K1_infeasible": n}
            for p, v, n in zip(sp.points, [1.2, nan, 0.9, nan], [0, 3, 0, 5])]
    got = summary(sp, rows)["metrics"]["K1"]
    assert got["best"]["values"] == {"object.mass": 1.0}
    assert got["worst"]["values"] == {"object.mass": 4.0}  # the most infeasible samples
    assert got["infeasible_points"] == 2


# -- scheduler problems: one line each ---------------------------------------------------

@pytest.mark.parametrize("what", ["empty", "text file", "json without address",
                                  "directory", "unknown scheme", "unreachable"])
def test_every_scheduler_problem_is_one_line(what, base_file, tmp_path, capsys, monkeypatch):
    import allocator.sweep.run as run

    monkeypatch.setattr(run, "SCHEDULER_TIMEOUT", "1s")
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{base_file}"\nmetrics=["K0"]\nrate=5.0\n[[axes]]\n'
                     'key="object.mass"\nvalues=[1.0, 2.0]\n')
    (tmp_path / "notes.txt").write_text("not a scheduler\n")
    (tmp_path / "other.json").write_text('{"workers": {}}')
    value, says = {
        "empty": ("", "is empty"),
        "text file": (str(tmp_path / "notes.txt"), "is not a Dask scheduler file"),
        "json without address": (str(tmp_path / "other.json"), "has no \"address\""),
        "directory": (str(tmp_path), "is a directory"),
        "unknown scheme": ("foo://127.0.0.1:8786", "unknown scheme 'foo://'"),
        "unreachable": ("tcp://127.0.0.1:9", "cannot reach the Dask scheduler"),
    }[what]
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--scheduler", value, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("allocator: error:") and says in err[0], err
    assert not out.exists()


# -- BOM and CRLF -------------------------------------------------------------------------

def test_bom_and_crlf_sweep_and_scenario_files_are_read(base_file, tmp_path):
    scn = tmp_path / "scn.toml"
    scn.write_bytes(b"\xef\xbb\xbf" + scenario_text().replace("\n", "\r\n").encode())
    body = ('metrics = ["K0"]\nrate = 5.0\n[[axes]]\nkey = "object.mass"\n'
            'values = [1.0, 2.0]\n')
    sweep = tmp_path / "s.toml"
    sweep.write_bytes(b"\xef\xbb\xbf" + (f'scenario = "{scn.name}"\n' + body)
                      .replace("\n", "\r\n").encode())
    plain = tmp_path / "p.toml"
    plain.write_text(f'scenario = "{base_file}"\n' + body)
    a = run_sweep(load_sweep(sweep), tmp_path / "a", workers=0)
    b = run_sweep(load_sweep(plain), tmp_path / "b", workers=0)
    assert a.counts == {"ok": 2}
    assert [r["K0_min"] for r in a.rows] == [r["K0_min"] for r in b.rows]


# -- a reason wherever a statistic is NaN -------------------------------------------------

def test_a_nan_statistic_has_its_reason_in_the_row(base_file, tmp_path):
    from allocator.study import run_study

    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{base_file}"\nmetrics=["K1", "lambda_opt"]\nrate=5.0\n'
                     '[[axes]]\nkey="arms.arm2.torque_limit"\nvalues=[0.2, 1.0]\n')
    res = run_sweep(load_sweep(sweep), tmp_path / "out", workers=0)
    low, ok = res.rows
    hand = tmp_path / "hand.toml"
    hand.write_text(scenario_text(tl2="0.2"))
    study = run_study(load_scenario(hand), rate=5.0)
    bad = np.isnan(study.columns["K1"])
    assert bad.any() and low["status"] == "ok" and np.isnan(low["K1_min"])
    assert low["K1_infeasible"] == int(bad.sum())
    first = float(study.t[int(np.argmax(bad))])
    assert low["K1_t_at_min"] == first
    assert f"K1: infeasible at {int(bad.sum())} of {bad.size} samples, first at " \
           f"t = {first:.4g} s (arm 'arm2' cannot move itself" in low["reason"]
    assert ok["reason"] == "" and ok["K1_infeasible"] == 0
    t = read_table(tmp_path / "out")
    assert t.column("reason").to_pylist() == [low["reason"], ""]


def test_a_point_infeasible_at_some_samples_only_has_nan_worst_at_its_first_one(base_file,
                                                                              tmp_path):
    """arm1 at 0.4 N·m holds itself at t = 0 only: K0 and K1 are NaN from the second sample on.

    The reference is the study of the same scenario edited by hand: its worst is NaN (not
    the minimum of the finite samples), its time the first NaN sample's (not the last,
    not t[0], not the finite minimum's), and its count the number of NaN samples.
    """
    from allocator.study import run_study

    metrics = ("K0", "K1")
    sp = spec(base_file, f'metrics={json.dumps(list(metrics))}\nrate=5.0\n[[axes]]\n'
              'key="arms.arm1.torque_limit"\nvalues=[0.4]\n')
    row = evaluate_point(sp, sp.points[0])  # its warnings go to the row's error
    hand = tmp_path / "hand.toml"
    hand.write_text(scenario_text(tl1="0.4"))
    with pytest.warns(SelfSupportWarning):
        study = run_study(load_scenario(hand), rate=5.0, metrics=metrics)
    assert row["status"] == "ok", row["error"]
    for m in metrics:
        v = study.columns[m]
        bad = np.isnan(v)
        assert bad.any() and np.isfinite(v).any(), m  # infeasible at some samples only
        first = int(np.flatnonzero(bad)[0])
        # the readings a wrong rule would give all differ from the first NaN's time
        assert first > 0 and first != int(np.flatnonzero(bad)[-1]), m
        assert study.t[first] != study.t[int(np.nanargmin(v))], m
        assert np.isnan(row[f"{m}_min"]), (m, row[f"{m}_min"])
        assert row[f"{m}_t_at_min"] == float(study.t[first]), m
        assert row[f"{m}_infeasible"] == int(bad.sum()), m
        assert row[f"{m}_mean"] == pytest.approx(float(v[~bad].mean()), rel=1e-12), m
        assert f"{m}: infeasible at {int(bad.sum())} of {v.size} samples, first at " \
               f"t = {float(study.t[first]):.4g} s" in row["reason"], m


def test_point_data_leave_the_base_scenario_untouched(base_file):
    import copy

    from allocator.sweep.spec import point_scenario_data, set_key

    sp = spec(base_file, '[[axes]]\nkey="object.mass"\nvalues=[1.0, 2.0]\n[[axes]]\n'
              'key="arms.*.torque_limit"\nvalues=[0.9, 1.5]\n[[axes]]\n'
              'key="arms.arm2.grasp.point[2]"\nvalues=[-0.07]\n')
    before = copy.deepcopy(sp.scenario_data)
    for p in sp.points:
        want = sp.scenario_data
        for k, v in p.values:
            want = set_key(want, k, v)
        assert point_scenario_data(sp, p) == want
    assert sp.scenario_data == before


def table_line(tmp_path: Path) -> Path:
    """The paper team on its line scenario, run by a tabulated time law (a CSV beside it)."""
    import dataclasses

    from allocator.design.min_time import law_times
    from allocator.scene.write import write_scenario

    line = load_scenario(ROOT / "problems" / "paper_omx4_line.toml")
    law = np.array([[0.0, 0.0, 1.0], [0.05, 0.3162277660168379, -1.0], [0.1, 0.0, 0.0]])
    fast = dataclasses.replace(line, trajectory=dataclasses.replace(
        line.trajectory, time_law="table", law=law, duration=float(law_times(law)[-1])))
    return write_scenario(fast, tmp_path / "table.toml")


def test_time_law_csv_with_bom_and_crlf_is_read_and_its_content_fingerprinted(tmp_path):
    scn = table_line(tmp_path)
    csv = next(tmp_path.glob("*.csv"))
    plain = load_scenario(scn).trajectory.law
    csv.write_bytes(b"\xef\xbb\xbf" + csv.read_bytes().replace(b"\n", b"\r\n"))
    assert np.array_equal(load_scenario(scn).trajectory.law, plain)
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{scn.name}"\nmetrics=["K0"]\n[[axes]]\n'
                     'key="object.mass"\nvalues=[1.0, 2.0]\n')
    first = load_sweep(sweep)
    assert str(csv.resolve()) in dict(first.files)
    run_sweep(first, tmp_path / "out", workers=0)
    csv.write_bytes(csv.read_bytes() + b"# edited\r\n")  # the file's content changed
    with pytest.raises(ScenarioError, match="another sweep"):
        run_sweep(load_sweep(sweep), tmp_path / "out", workers=0, resume=True)
