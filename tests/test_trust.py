"""Wrong input never becomes a wrong number; a run never leaves a mixed set of files.

The physical checks of the scenario (gravity in the task plane, realisable
inertia, the sample grid), massless links dropping exactly their own mass, the
progress lines without tqdm, and the outputs staged and moved in together.
"""

from __future__ import annotations

import dataclasses
import io
import os
import signal
import stat
import tomllib

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator.arms.model import ArmModel
from allocator.cli import main
from allocator.errors import OutputError, ScenarioError
from allocator.progress import ProgressLines, progress_bar
from allocator.report.files import output_dir, staged_dir, write_text
from allocator.scene.scenario import MAX_SAMPLES, load_scenario, parse_scenario, sample_count
from allocator.scene.trajectory import object_motion, sample_times

from .problems import PAPER

RATE = 5.0  # [Hz]


def _paper_data() -> dict:
    data = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    for a in data["arms"]:
        a["urdf"] = str(PAPER.parent / a["urdf"])
    return data


# --- the sample grid ------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(duration=st.floats(1e-3, 1e3), rate=st.floats(1e-2, 1e3))
def test_grid_never_passes_the_end_and_keeps_its_period(duration, rate):
    n = sample_count(duration, rate)
    if n > MAX_SAMPLES:
        return
    t = sample_times(duration, rate)
    assert t.size == n and t[0] == 0.0
    assert t[-1] <= duration  # never past the trajectory's end
    assert t[-1] + 1 / rate > duration * (1 - 1e-9)  # truncated by less than one period
    if n > 2:
        assert np.allclose(np.diff(t[:-1]), 1 / rate, rtol=1e-9, atol=0)


def test_grid_ends_exactly_at_a_whole_number_of_periods():
    t = sample_times(10.0, 100.0)
    assert t.size == 1001 and t[-1] == 10.0
    assert sample_times(0.3, 10.0)[-1] == pytest.approx(0.3)  # 0.3 · 10 = 2.9999999999999996


@pytest.mark.parametrize("law", ["cubic", "quintic"])
def test_rest_to_rest_line_has_no_sample_after_it_stopped(law):
    """1.3 s at 2 Hz: samples 0, 0.5, 1.0 s (the old grid added 1.5 s, past the end).

    The acceleration at every sample is the time law's, d²/dt² of start + u(t/T) Δ.
    """
    data = _paper_data()
    data["trajectory"] = {"kind": "line", "start": [0.35, 0.0, 0.35],
                          "end": [0.37, 0.0, 0.36], "time_law": law,
                          "duration": 1.3, "sample_rate": 2.0}
    spec = parse_scenario(data).trajectory
    m = object_motion(spec)
    assert m.t.tolist() == [0.0, 0.5, 1.0]
    T, s = 1.3, m.t / 1.3
    ddu = (6 - 12 * s) / T**2 if law == "cubic" else (60 * s - 180 * s**2 + 120 * s**3) / T**2
    assert np.allclose(m.accel, np.outer(ddu, [0.02, 0.0, 0.01]), rtol=1e-12, atol=1e-15)


# --- gravity, motion and inertia must be physical ------------------------------------

@settings(max_examples=60, deadline=None)
@given(gy=st.floats(-20, 20).filter(lambda x: abs(x) > 1e-6))
def test_planar_refuses_gravity_with_a_y_component(gy):
    data = _paper_data()
    data["gravity"] = [0.0, gy, -9.81]
    with pytest.raises(ScenarioError, match="gravity: .* has a y component"):
        parse_scenario(data)


def test_planar_weight_is_the_one_in_the_plane():
    """The accepted planar gravity gives the object wrench m (a − g) in (f_x, f_z)."""
    from allocator.arms.states import build_samples

    s = load_scenario(PAPER)
    samples = build_samples(s, rate=RATE)
    m = s.object.mass
    motion = object_motion(s.trajectory, RATE)
    expected = m * (motion.accel - s.gravity)[:, [0, 2]]
    assert np.allclose(samples.wrench_object[:, :2], expected, rtol=1e-12, atol=1e-12)


def _rigid_inertia(points: np.ndarray, masses: np.ndarray) -> np.ndarray:
    """Σ m (|r|² I − r rᵀ) about the points' centre of mass [kg·m²]."""
    r = points - (masses[:, None] * points).sum(0) / masses.sum()
    return sum(m * (x @ x * np.eye(3) - np.outer(x, x)) for m, x in zip(masses, r, strict=True))


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(4, 12))
def test_every_rigid_body_inertia_is_accepted(seed, n):
    rng = np.random.default_rng(seed)
    inertia = _rigid_inertia(rng.normal(size=(n, 3)) * rng.uniform(0.01, 1, 3),
                             rng.uniform(0.1, 2, n))
    if np.linalg.eigvalsh(inertia).min() < 1e-6 * np.abs(inertia).max():
        return  # (near) collinear points: not positive definite, refused for that reason
    data = _paper_data()
    data["object"] = {"mass": 2.0, "inertia": inertia.tolist()}
    assert np.array_equal(parse_scenario(data).object.inertia, inertia)


@settings(max_examples=80, deadline=None)
@given(a=st.floats(0.01, 1), b=st.floats(0.01, 1), excess=st.floats(1e-6, 2),
       angles=st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_an_inertia_beyond_the_triangle_inequality_is_refused(a, b, excess, angles):
    from allocator.scene.scenario import rpy_matrix

    R = rpy_matrix(np.degrees(angles))
    inertia = R @ np.diag([a, b, (a + b) * (1 + excess)]) @ R.T
    data = _paper_data()
    data["object"] = {"mass": 2.0, "inertia": ((inertia + inertia.T) / 2).tolist()}
    with pytest.raises(ScenarioError, match="triangle inequality"):
        parse_scenario(data)


# --- massless links drop their own mass, nothing else ---------------------------------

def _total_mass(arm: ArmModel) -> float:
    return float(sum(i.mass for i in arm.model.inertias))  # [kg], universe included


@pytest.mark.parametrize("link, mass", [("link5", 1.4327573e-01), ("gripper_left_link", 1e-3),
                                        ("link3", 1.3850917e-01)])
def test_massless_link_drops_exactly_its_own_mass(link, mass):
    spec = load_scenario(PAPER).arms[0]
    full = ArmModel(spec)
    light = ArmModel(dataclasses.replace(spec, massless_links=(link,)))
    assert _total_mass(full) - _total_mass(light) == pytest.approx(mass, rel=1e-12)


def test_massless_link_without_inertia_is_refused_not_merged():
    spec = load_scenario(PAPER).arms[0]
    with pytest.raises(ScenarioError, match="'end_effector_link' .* has no <inertial> of its"):
        ArmModel(dataclasses.replace(spec, massless_links=("end_effector_link",)))


def test_the_model_mass_is_the_urdf_mass():
    """Sum of the URDF's <mass> values = the reduced model's total mass (nothing dropped)."""
    import xml.etree.ElementTree as ET

    spec = load_scenario(PAPER).arms[0]
    root = ET.parse(spec.urdf).getroot()
    urdf_mass = sum(float(m.get("value")) for m in root.iter("mass"))
    assert _total_mass(ArmModel(spec)) == pytest.approx(urdf_mass, rel=1e-12)
    assert pin.__version__  # the model above is Pinocchio's


# --- progress without tqdm --------------------------------------------------------------

class Clock:
    """A clock that moves ``step`` seconds each time it is read."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 0.0, step

    def __call__(self) -> float:  # noqa: D102
        self.now += self.step
        return self.now


def _run(total: int, step: float, tty: bool) -> list[str]:
    stream = io.StringIO()
    tick = ProgressLines(total, "arm states", stream, tty, Clock(step))
    for _ in range(total):
        tick(1)
    return stream.getvalue().splitlines()


def test_progress_without_a_tty_is_one_line_per_tenth():
    lines = _run(100, 1.0, tty=False)  # 100 s in all
    assert [line.split(": ")[2].split(" %")[0] for line in lines] == \
        [str(p) for p in range(10, 101, 10)]
    assert lines[0].startswith("allocator: arm states: 10 % (10/100), 10 s, about 90 s left")


def test_progress_on_a_tty_is_a_line_every_few_seconds():
    from allocator.progress import EVERY_SECONDS

    lines = _run(100, 1.0, tty=True)
    assert len(lines) == int(100 // EVERY_SECONDS)
    assert lines[-1].startswith("allocator: arm states: 100 % (100/100)")


def test_short_runs_print_no_progress():
    assert _run(1000, 1e-3, tty=False) == [] and _run(1000, 1e-3, tty=True) == []


def test_progress_bar_falls_back_to_lines_without_tqdm(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "tqdm", None)
    stream = io.StringIO()
    with progress_bar(20, "programs", stream=stream, clock=Clock(1.0)) as tick:
        for _ in range(20):
            tick(1)
    assert len(stream.getvalue().splitlines()) == 10
    with progress_bar(20, "programs", stream=stream, enabled=False, clock=Clock(1.0)) as tick:
        tick(20)
    assert len(stream.getvalue().splitlines()) == 10  # disabled: nothing more


# --- outputs: together or not at all -----------------------------------------------------

def test_output_dir_is_checked_and_nothing_created(tmp_path):
    assert output_dir(None, tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()
    (tmp_path / "f").write_text("x")
    for bad, why in (("", "empty"), (str(tmp_path / "f"), "not a directory"),
                     (str(tmp_path / "f" / "g"), "not a directory"),
                     (str(tmp_path / ("y" * 250)), "bytes long")):
        with pytest.raises(OutputError, match=why):
            output_dir(bad, "unused")


def test_staged_dir_moves_all_files_in_and_removes_stale_ones(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("a.csv", "b.png", "mine.txt"):
        (out / name).write_text("old")
    with staged_dir(out, ("a.csv", "b.png")) as stage:
        write_text(stage / "a.csv", "new")
    assert (out / "a.csv").read_text() == "new"
    assert not (out / "b.png").exists()  # the earlier run's, not written by this one
    assert (out / "mine.txt").read_text() == "old"  # not the run's: kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
    """A 1-s paper study and the outputs of one earlier run of it."""
    import shutil

    base = tmp_path_factory.mktemp("earlier")
    short = base / "short.toml"
    short.write_text(PAPER.read_text().replace("duration = 10.0 ", "duration = 1.0 ")
                     .replace('urdf = "robots/', f'urdf = "{PAPER.parent.as_posix()}/robots/'))
    out = base / "out"
    assert main(["study", str(short), "--out", str(out), "--rate", str(RATE)]) == 0
    return short, out, shutil.copytree


@pytest.mark.parametrize("when", ["csv", "png"])
def test_interrupt_while_writing_keeps_every_old_file(when, earlier_run, tmp_path, capfd,
                                                      monkeypatch):
    """Ctrl-C during the plots: the old CSV, JSON and PNGs all stay, none of the new."""
    import allocator.report.plots as plots
    import allocator.report.reproduction as report

    short, earlier, copytree = earlier_run
    out = tmp_path / "out"
    copytree(earlier, out)
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(old) >= {"timeseries.csv", "summary.json", "capability.png"}

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    if when == "csv":
        monkeypatch.setattr(report, "write_csv", interrupt)
    else:
        monkeypatch.setattr(plots, "save_figure", interrupt)
    capfd.readouterr()
    assert main(["study", str(short), "--out", str(out), "--rate", "10"]) == 130
    assert len(capfd.readouterr().err.splitlines()) == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_sigterm_is_handled_like_ctrl_c(tmp_path, capfd, monkeypatch):
    import allocator.report.reproduction as report

    real = report.write_csv

    def terminated(path, columns):
        real(path, columns)  # a whole file in the staging directory, then SIGTERM
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(report, "write_csv", terminated)
    short = tmp_path / "short.toml"
    short.write_text(PAPER.read_text().replace("duration = 10.0 ", "duration = 1.0 ")
                     .replace('urdf = "robots/', f'urdf = "{PAPER.parent.as_posix()}/robots/'))
    out = tmp_path / "out"
    assert main(["study", str(short), "--out", str(out), "--rate", str(RATE)]) == 143
    err = capfd.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("allocator: terminated (SIGTERM)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.toml"]  # no out, no .part
    assert signal.getsignal(signal.SIGTERM) is not None  # the handler is put back


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077])
def test_output_modes_follow_the_umask(mask, tmp_path):
    old = os.umask(mask)
    try:
        out = tmp_path / "out"
        with staged_dir(out, ("a.csv",)) as stage:
            write_text(stage / "a.csv", "x")
        write_text(out / "b.json", "y")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~mask
    for name in ("a.csv", "b.json"):
        assert stat.S_IMODE((out / name).stat().st_mode) == 0o666 & ~mask


# --- the CLI as a process ------------------------------------------------------------------

def _cli(*argv: str, cwd) -> tuple[int, str, str]:
    import subprocess
    import sys

    from .problems import ROOT

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "allocator.cli", *argv], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=120)
    return done.returncode, done.stdout, done.stderr


@pytest.mark.parametrize("argv, fragment", [
    (["study", "{corpus}/toml_deep_nesting.toml"], "nested too deep"),
    (["study", "{corpus}/urdf_mass_not_a_number.toml"], "<mass value='abc'>: not a number"),
    (["solve", str(PAPER), "--t", "0", "--method", "K9"], "--method: unknown method 'K9'"),
])
def test_cli_process_prints_one_line_and_exits_2(argv, fragment, tmp_path):
    from .problems import ROOT

    corpus = str(ROOT / "tests" / "bad_scenarios")
    code, out, err = _cli(*[a.replace("{corpus}", corpus) for a in argv], cwd=tmp_path)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("allocator: error: ") and \
        fragment in err, err
    assert list(tmp_path.iterdir()) == []


def test_validate_reads_its_input_before_importing_mujoco(tmp_path):
    import subprocess
    import sys

    from .problems import ROOT

    code = ("import sys; from allocator.cli import main; "
            "rc = main(['validate', 'none.toml']); print(rc, 'mujoco' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert done.stdout.split() == ["2", "False"]
    assert done.stderr.startswith("allocator: error: none.toml: file not found")
