"""Every command as a newcomer meets it: progress, honest tables, one-line errors,
physical ranges, examples by name, a fast start, and a front door of 30 names.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from allocator.cli import main

from .problems import PAPER, PROBLEMS, ROOT

LINE = PROBLEMS / "paper_omx4_line.toml"
ENV = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("allocator: error: ") and "Traceback" not in err[0]
    return err[0]


# --- 1. long commands report progress, also in a pipe -----------------------------------

def test_activity_line_says_done_total_elapsed_and_estimate():
    from allocator.progress import Activity

    now = [0.0]
    stream = io.StringIO()
    act = Activity("design", stream, bar=False, clock=lambda: now[0], quiet=3.0, every=5.0)
    act.report()
    now[0] = 8.0
    act.report()
    assert stream.getvalue() == ""  # quiet at first, and until a loop counts
    with act.stage(200, "arm states") as tick:
        now[0] = 10.0
        tick(50)
        act.report()
    now[0] = 12.0
    act.report()  # between two loops, briefly: silent
    now[0] = 16.0
    act.report()  # no loop counting for long: the time so far
    lines = stream.getvalue().splitlines()
    assert lines == ["allocator: design: arm states 25 % (50/200), 10 s, about 6 s left",
                     "allocator: design: working, 16 s"]


def test_nested_loops_show_every_count_and_the_outer_estimate():
    from allocator.progress import Activity

    now = [0.0]
    act = Activity("design", io.StringIO(), bar=False, clock=lambda: now[0])
    with act.stage(25, "grasp grid") as outer:
        now[0] = 10.0
        outer(10)  # 10 of 25 in 10 s: 15 s left
        with act.stage(96, "arm states") as inner:
            inner(48)
            assert act.line() == ("design: grasp grid 40 % (10/25), 10 s, about 15 s left"
                                  " › arm states 50 % (48/96)")
        assert act.line() == "design: grasp grid 40 % (10/25), 10 s, about 15 s left"
    with act.stage(3, "design (search, checks)", phases=True) as phase:
        phase(1)  # phases of unequal length: counted, no estimate from them
        with act.stage(4, "IPOPT starts") as inner:
            now[0] = 14.0
            inner(1)
            assert act.line() == ("design: design (search, checks) 33 % (1/3) › "
                                  "IPOPT starts 25 % (1/4), 14 s, about 12 s left")


def test_library_loops_report_to_the_commands_activity():
    from allocator.progress import _ACTIVE, Activity, progress_bar

    act = Activity("study", io.StringIO(), bar=False)
    token = _ACTIVE.set(act)
    try:
        with progress_bar(10, "P3′", enabled=False) as tick:  # not asked to draw: still counted
            tick(4)
            assert act.stages[-1].done == 4 and "P3′ 40 % (4/10)" in act.line()
    finally:
        _ACTIVE.reset(token)
    assert not act.stages


@pytest.mark.slow  # ~10 s: a real design in a pipe
def test_design_shows_progress_in_a_pipe(tmp_path):
    # lines every 0.05 s: the design takes a few seconds, however fast its solves get
    env = dict(ENV, ALLOCATOR_PROGRESS_SECONDS="0.05")
    done = subprocess.run([sys.executable, "-m", "allocator.cli", "design", str(LINE), "--goal",
                           "min-time", "--intervals", "20", "--out", str(tmp_path)],
                          env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("allocator: design: ")]
    assert len(lines) >= 3, done.stderr
    assert any(re.search(r"\d+ % \(\d+/\d+\), \d+ s", ln) for ln in lines), lines


# --- 2. tables that say what is proven --------------------------------------------------

def test_study_table_has_certified_unbounded_and_infeasible_columns(tmp_path, capsys):
    assert main(["study", str(PAPER), "--rate", "5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "paper_omx4: 51 samples, planar (d = 3), 4 arms"
    head = out[1].split()
    assert head[-3:] == ["certified", "unbounded", "infeasible"]
    rows = {ln.split()[0]: ln.split() for ln in out[2:] if ln and ln.split()[0] in head + [
        "K0", "K1", "K_alpha_free", "K_alpha_beta", "lambda_opt", "K_beta_consistent"]}
    certs = json.loads((tmp_path / "summary.json").read_text())["certificates"]
    for m in ("K_alpha_free", "K_alpha_beta", "lambda_opt", "K_beta_consistent"):
        assert rows[m][-3] == f"{certs[m]['certified']}/51", (m, rows[m])
    assert rows["K_alpha_free"][-3] == "0/51"  # looks best, proven nowhere: now it says so


def test_summary_table_counts_unbounded_and_infeasible_apart():
    from allocator.cli import summary_table

    summary = {"lambda_opt": {"min": None, "mean": None, "max": None, "t_at_min": None,
                              "infeasible": 0, "unbounded": 7},
               "K0": {"min": 1.0, "mean": 1.5, "max": 2.0, "t_at_min": 0.1,
                      "infeasible": 2, "unbounded": 0}}
    lines = summary_table(summary, {"lambda_opt": {"claimed": 7, "certified": 7}}, 7).splitlines()
    lam, k0 = lines[1].split(), lines[2].split()
    assert lam == ["lambda_opt", "+inf", "+inf", "+inf", "—", "7/7", "7", "0"]
    assert k0[-3:] == ["—", "0", "2"]


def test_spatial_header_names_the_task_space():
    from allocator.cli import task_header
    from allocator.scene.scenario import load_scenario

    assert "spatial (d = 6), 2 arms" in task_header(load_scenario(
        PROBLEMS / "dual_panda_box.toml"), 3)


def test_solve_table_says_certified_or_not_per_method(capsys):
    assert main(["solve", str(PAPER), "--t", "0.45"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "planar (d = 3)" in out[0]
    table = out[1:out.index("")]
    assert table[0].split()[-2:] == ["claims", "certified"]
    verdicts = {ln.split()[0]: ln.split()[-2:] for ln in table[1:]}
    assert verdicts["lambda_opt"] == ["yes", "yes"]
    assert verdicts["K_alpha_free"] == ["yes", "no"]  # claims 2.56, certified nowhere
    from allocator.methods.registry import METHODS

    assert set(verdicts) == set(METHODS) and all(v[1] in ("yes", "no") for v in verdicts.values())


# --- 3. one line for every error; no output left behind ---------------------------------

@pytest.mark.parametrize("argv, fragment", [
    (["solve", str(PAPER)], "--t"),
    (["design", str(PAPER)], "--goal"),
    (["study", str(PAPER), "--engine", "fastest"], "--engine"),
    (["sweep", "x.toml", "--workers", "x"], "--workers"),
    (["solve", str(PAPER), "--t", "soon"], "--t"),
    (["study"], "scenario"),
    (["frobnicate"], "frobnicate"),
    ([], "COMMAND"),
    (["design", str(LINE), "--goal", "min-time", "--intervals", "3000000"], "--intervals"),
    (["design", str(PAPER), "--goal", "posture", "--starts", "0"], "--starts"),
    (["animate", str(PAPER), "--fps", "100000"], "--fps"),
])
def test_argument_mistakes_are_one_line_and_exit_2(argv, fragment, capsys):
    assert main(argv) == 2
    assert fragment in one_error_line(capsys)


def test_command_line_mistakes_are_argument_errors(capsys):
    from allocator.errors import ArgumentError

    assert main(["solve", str(PAPER), "--t", "1", "--method", "nope"]) == 2
    line = one_error_line(capsys)
    assert "--method: unknown method 'nope'" in line and "paper_omx4.toml" not in line
    with pytest.raises(ArgumentError):
        from allocator.cli import build_parser

        build_parser().parse_args(["solve", str(PAPER)])


def test_a_failed_picture_leaves_no_new_directory(tmp_path, capsys, monkeypatch):
    import allocator.report.draw as draw
    from allocator.errors import Unreachable

    def unreachable(*args, **kwargs):
        raise Unreachable("arm1", 1.0, 0.3)

    monkeypatch.setattr(draw, "frame_at", unreachable)
    monkeypatch.setattr(draw, "polytope_at", unreachable)
    for argv in (["draw", str(PAPER), "--out", str(tmp_path / "a" / "b" / "draw.png")],
                 ["polytope", str(PAPER), "--out", str(tmp_path / "c" / "d" / "p.png")],
                 ["animate", str(PAPER), "--rate", "1e5",
                  "--out", str(tmp_path / "e" / "f" / "a.gif")]):
        assert main(argv) == 2
        one_error_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_atomic_file_removes_the_directories_it_created(tmp_path):
    from allocator.report.files import atomic_path

    with pytest.raises(RuntimeError), atomic_path(tmp_path / "x" / "y" / "f.txt") as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert list(tmp_path.iterdir()) == []


# --- 4. physical ranges ------------------------------------------------------------------

def test_every_range_is_in_the_readme_key_table():
    from allocator.scene.ranges import RANGES

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("| key | type | unit | range | meaning |")
    table = text[start:text.index("\n\n", start)].replace("\\|", "|")
    cells = {r.split(" | ")[0].removeprefix("| "): r for r in table.splitlines()[2:]}
    shared = {"trajectory.period": "`[trajectory] angular_rate`",
              "trajectory.start": "`[trajectory] start`, `end`",
              "trajectory.end": "`[trajectory] start`, `end`",
              "trajectory.time_law_table.s_dot": "`[trajectory] time_law_table`",
              "trajectory.time_law_table.s_ddot": "`[trajectory] time_law_table`"}
    for key, rng in RANGES.items():
        table_part, _, rest = key.partition(".")
        cell = shared.get(key) or (f"`{rest}`" if table_part == "arms[]" else
                                   f"`[{table_part}] {rest}`" if rest else f"`{key}`")
        assert rng.text() in cells[cell], (key, rng.text())


@pytest.mark.parametrize("key, value, slip", [
    ("gravity", 9806.7, "did you write mm/s²?"),
    ("arms[1].torque_limit", 1500.0, None),
    ("arms[1].torque_limit", 2e5, "did you write N·mm?"),
    ("object.mass", 2e6, "did you write g?"),
    ("trajectory.radius", 50.0, None),
    ("trajectory.radius", 500.0, "did you write mm?"),
    ("trajectory.angular_rate", 720.0, "did you write deg/s?"),
    ("arms[0].locked_joints.joint1", 180.0, "did you write deg?"),
])
def test_out_of_range_names_value_range_and_slip(key, value, slip):
    from allocator.scene.ranges import out_of_range, range_of

    rng = range_of(key)
    inside = rng.lo <= abs(value) <= rng.hi
    why = out_of_range(key, value)
    assert (why is None) == inside
    if not inside:
        assert why.startswith(f"{value:.6g} {rng.unit} is outside the physical range "
                              f"{rng.text()}")
        assert (slip is None and "did you" not in why) or why.endswith(slip), why


def test_every_bundled_scenario_is_inside_every_range():
    from allocator.scene.scenario import load_scenario

    for path in PROBLEMS.glob("*.toml"):
        if not path.name.endswith(".sweep.toml"):
            load_scenario(path)


def test_a_line_time_law_must_end_on_the_line(tmp_path):
    from allocator.errors import ScenarioError
    from allocator.scene.scenario import load_scenario

    law = tmp_path / "law.csv"  # rest to rest over 0.1 m, the line's length, then 1 µm more
    law.write_text("0.0,0.0,1.0\n0.05,0.31622776601683794,-1.0\n0.1,0.0,0.0\n")
    text = LINE.read_text().replace('time_law = "quintic"', 'time_law = "table"\n'
                                    f'time_law_table = "{law}"').replace(
        "duration = 2.0 ", "# duration").replace('urdf = "robots/', f'urdf = "{PROBLEMS}/robots/')
    good = tmp_path / "good.toml"
    good.write_text(text)
    assert load_scenario(good).trajectory.duration > 0
    end = 0.100001  # [m] 1 µm past the line's end, the table itself consistent
    law.write_text(f"0.0,0.0,1.0\n0.05,{0.1 ** 0.5!r},{-0.1 / (2 * (end - 0.05))!r}\n"
                   f"{end!r},0.0,0.0\n")
    with pytest.raises(ScenarioError, match="must end exactly on its path"):
        load_scenario(good)


# --- 5. examples by name -----------------------------------------------------------------

def test_examples_lists_every_bundled_file(capsys):
    assert main(["examples"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = {p.name.removesuffix(".sweep.toml").removesuffix(".toml")
             for p in PROBLEMS.glob("*.toml")}
    assert {ln.split()[0] for ln in out[:-1]} == names and len(out) == len(names) + 1


def test_study_by_name_from_any_directory_and_a_file_wins(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["study", "paper_omx4", "--rate", "2", "--out", "by_name"]) == 0
    assert capsys.readouterr().out.startswith("paper_omx4: 21 samples")
    mine = PAPER.read_text().replace('name = "paper_omx4"', 'name = "mine"').replace(
        'urdf = "robots/', f'urdf = "{PROBLEMS}/robots/')
    (tmp_path / "paper_omx4.toml").write_text(mine)
    assert main(["study", "paper_omx4.toml", "--rate", "2", "--out", "file"]) == 0
    assert capsys.readouterr().out.startswith("mine: 21 samples")


def test_a_missing_scenario_names_the_bundled_ones(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["study", "paper_omx5"]) == 2
    assert "paper_omx4" in one_error_line(capsys)


@pytest.mark.slow  # builds a wheel: ~30 s
def test_the_wheel_carries_the_bundled_scenarios(tmp_path):
    import zipfile

    src = tmp_path / "src"  # a copy: the build writes build/ and *.egg-info beside its input
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", "out", "build", "*.egg-info", "__pycache__", ".*_cache"))
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w",
                           str(tmp_path / "wheel"), str(src)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {done.stderr.strip().splitlines()[-1:]}")
    (wheel,) = (tmp_path / "wheel").glob("allocator-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for p in PROBLEMS.rglob("*"):
        if p.is_file():
            assert f"allocator/problems/{p.relative_to(PROBLEMS).as_posix()}" in names, p


# --- 6. start fast -----------------------------------------------------------------------

HEAVY = ("pinocchio", "casadi", "adam", "mujoco", "dask", "matplotlib", "cvxpy", "numpy")


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["study", "no_such.toml"],
                                  ["solve", "no_such.toml", "--t", "1"]])
def test_help_version_and_a_missing_file_import_nothing_heavy(argv):
    code = (f"import sys\nfrom allocator.cli import main\ntry:\n    main({argv!r})\n"
            f"except SystemExit:\n    pass\nprint('HEAVY', *sorted(m for m in {HEAVY!r} "
            "if m in sys.modules), file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    (line,) = [ln for ln in done.stderr.splitlines() if ln.startswith("HEAVY")]
    assert line == "HEAVY", line


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    from allocator import __version__

    assert capsys.readouterr().out.strip() == f"allocator {__version__}"


# --- the smaller things ------------------------------------------------------------------

def test_help_texts_name_min_time_goal_and_reproduce_arguments():
    from allocator.cli import build_parser
    from allocator.design.goals import GOALS

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    design = sub.choices["design"]
    assert "min-time" in design.description
    goal = next(a for a in design._actions if a.dest == "goal")
    assert goal.help and all(f"{g}:" in goal.help for g in GOALS)  # every registered goal
    for a in sub.choices["reproduce"]._actions:
        assert a.help, a.dest


@pytest.mark.parametrize("scenario", [PAPER, PROBLEMS / "dual_panda_box.toml"],
                         ids=["planar", "spatial"])
def test_draw_legend_does_not_hide_the_x_label(scenario):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from allocator.report.draw import force_scale, frame_at, team_figure
    from allocator.scene.scenario import load_scenario

    frame = frame_at(load_scenario(scenario), 0.45, "lambda_opt")
    fig = team_figure(frame, force_scale([frame]), scenario.stem)  # draw.png's figure
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    (ax,) = [a for a in fig.axes if a.get_legend() is not None]
    legend, label = ax.get_legend().get_window_extent(r), ax.xaxis.get_tightbbox(r)
    plt.close(fig)
    assert legend.y1 <= label.y0 + 0.5  # wholly below the label and tick labels


def test_front_door_has_at_most_30_names_from_one_table():
    import allocator

    assert len(allocator.__all__) <= 30
    assert sorted(allocator.__all__) == sorted([*allocator._HOME, *allocator._EAGER])
    for name in allocator.__all__:
        assert getattr(allocator, name) is not None, name
    import allocator.design.period  # noqa: F401  (the subpackage does not shadow the command)

    assert callable(allocator.design) and allocator.design.__name__ == "design"
    with pytest.raises(AttributeError):
        allocator.coordinate_section  # noqa: B018  (an internal: through its subpackage)


def test_a_reader_that_leaves_early_gets_no_traceback():
    """`allocator examples | head -1`: the pipe closes early; no traceback, exit 141."""
    import subprocess

    cmd = f"{sys.executable} -m allocator.cli examples | head -1"
    r = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True,
                       cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.stdout.count("\n") == 1
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr, r.stderr
