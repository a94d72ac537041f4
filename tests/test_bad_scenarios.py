"""The corpus of broken scenarios in tests/bad_scenarios/, each with its expected error.

Each file names, in its ``# expect: Class: fragment`` line, the error it must produce.

The library must raise that :class:`AllocatorError` subclass with the fragment in
its message; the CLI must print exactly one line, exit with code 2, print no
traceback and leave no output behind.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from allocator import errors
from allocator.arms.states import build_samples, load_arms
from allocator.cli import main
from allocator.errors import AllocatorError, ConditioningWarning, SingularConfiguration, Unreachable
from allocator.scene.scenario import load_scenario, parse_scenario
from allocator.study import run_study

from .problems import PAPER

CORPUS = Path(__file__).resolve().parent / "bad_scenarios"
FILES = sorted(CORPUS.glob("*.toml"))
RATE = 5.0  # [Hz]: the expected times in the corpus are at this rate


def expectation(path: Path) -> tuple[type[AllocatorError], str]:
    """(error class, message fragment) from the file's ``# expect:`` line."""
    for line in path.read_bytes().decode("utf-8", "replace").splitlines():
        if line.startswith("# expect:"):
            name, _, fragment = line.removeprefix("# expect:").strip().partition(": ")
            return getattr(errors, name), fragment
    raise AssertionError(f"{path.name} has no '# expect:' line")


def test_corpus_covers_every_input_error():
    assert len(FILES) >= 30
    expected = [expectation(p) for p in FILES]
    assert all(issubclass(c, AllocatorError) and f for c, f in expected)
    kinds = {c.__name__ for c, _ in expected}
    assert kinds >= {"ScenarioError", "FrameNotFound", "JointNotFound", "Unreachable",
                     "JointLimitViolated", "SingularConfiguration"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_library_raises_the_expected_error(path):
    cls, fragment = expectation(path)
    with pytest.raises(AllocatorError) as e:
        scenario = load_scenario(path)
        samples = build_samples(scenario, rate=RATE)
        run_study(scenario, samples=samples)
    assert isinstance(e.value, cls), f"{type(e.value).__name__}: {e.value}"
    assert fragment in str(e.value)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_cli_prints_one_line_and_exits_2(path, tmp_path, capfd):
    _, fragment = expectation(path)
    out = tmp_path / "out"
    code = main(["study", str(path), "--out", str(out), "--rate", str(RATE)])
    captured = capfd.readouterr()  # file descriptors too: native code may print
    lines = captured.err.splitlines()
    assert code == 2
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("allocator: error: ") and fragment in lines[0]
    assert "Traceback" not in captured.err and captured.out == ""
    assert not out.exists() and not any(tmp_path.iterdir())
    assert not list(CORPUS.rglob("*.part"))


@pytest.mark.parametrize("rate", ["0", "-5", "nan", "inf"])
def test_cli_rejects_a_bad_rate(rate, tmp_path, capfd):
    out = tmp_path / "out"
    assert main(["study", str(PAPER), "--out", str(out), f"--rate={rate}"]) == 2
    err = capfd.readouterr().err.splitlines()
    assert len(err) == 1 and "rate: must be a finite number > 0 [Hz]" in err[0]
    assert not out.exists()


# --- the numbers in the messages are the right ones ---------------------------------

REACH_WRIST = math.hypot(0.024, 0.128) + 0.124  # joint2 → wrist (joint4) at full stretch [m]
WRIST_TO_GRASP = 0.126  # joint4 → end_effector_link [m]


def test_unreachable_says_by_how_much():
    """Unreachable's distance is the shortfall of the reach.

    Arm 1 at x = 0.9 m: its wrist must be 0.9 − (0.4 + 0.1 + 0.126) m from joint2 at
    t = 0, more than the reach.
    """
    with pytest.raises(Unreachable) as e:
        build_samples(load_scenario(CORPUS / "out_of_reach_at_start.toml"), rate=RATE)
    wrist_needed = 0.9 - (0.35 + 0.05 + 0.1 + WRIST_TO_GRASP)
    assert e.value.arm == "arm1" and e.value.t == 0.0
    assert e.value.distance == pytest.approx(wrist_needed - REACH_WRIST, abs=1e-5)


def test_unreachable_mid_trajectory_is_the_first_sample_out_of_reach():
    s = load_scenario(CORPUS / "out_of_reach.toml")
    with pytest.raises(Unreachable) as e:
        build_samples(s, rate=RATE)
    t = np.arange(0, e.value.t + 1e-9, 1 / RATE)
    th = s.trajectory.angular_rate * t
    wrist = np.stack([0.35 + 0.05 * np.cos(th) + 0.1 + WRIST_TO_GRASP, 0.35 + 0.05 * np.sin(th)])
    gap = np.hypot(0.86 - wrist[0], 0.35 - wrist[1]) - REACH_WRIST  # [m]
    assert np.all(gap[:-1] < 0) and gap[-1] > 0  # reachable until the failing sample
    assert e.value.distance == pytest.approx(gap[-1], abs=1e-5)


@pytest.mark.parametrize("name", ["singular_stretched", "near_singular"])
def test_singular_reports_the_condition_number(name):
    s = load_scenario(CORPUS / f"{name}.toml")
    arm = load_arms(s)[0]
    with pytest.raises(SingularConfiguration) as e:
        build_samples(s, rate=RATE)
    J = arm.jacobian_in_world(np.array(s.arms[0].ik_seed))[[0, 2, 4]]
    sv = np.linalg.svd(J, compute_uv=False)  # numpy's, not the arm model's condition number
    assert e.value.t == 0.0 and e.value.arm == "arm3"
    assert e.value.condition > 1e6 and not math.isnan(e.value.condition)
    if name == "near_singular":  # σ_min well above rounding: the ratio is reproducible
        assert sv[-1] > 1e-12 * sv[0]
        assert e.value.condition == pytest.approx(sv[0] / sv[-1], rel=1e-6)
    else:  # stretched: rank 2, σ_min is rounding noise, so the ratio is only huge
        assert sv[-1] < 1e-14 * sv[0]
        assert e.value.condition > 1e14


def _stretched_but(eps: float) -> dict:
    """near_singular.toml with arm 3 bent ``eps`` rad short of stretched."""
    data = tomllib.loads((CORPUS / "near_singular.toml").read_text())
    a = math.atan2(0.128, 0.024)
    data["arms"][0]["ik_seed"] = [a, -a - eps, eps]
    s0 = parse_scenario(data, base_dir=CORPUS)
    arm = load_arms(s0)[0]
    pose = arm.grasp_pose_in_world(np.array(data["arms"][0]["ik_seed"]))
    com = (pose.translation + pose.rotation @ np.array([0.1, 0.0, 0.0])).tolist()
    data["trajectory"]["start"] = data["trajectory"]["end"] = com
    return data


def test_ill_conditioned_gives_one_warning_with_its_condition_number():
    """Bent 1e-2 rad short of stretched, cond J ≈ 3e3: usable, one warning, finite numbers."""
    s = parse_scenario(_stretched_but(1e-2), base_dir=CORPUS)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        samples = build_samples(s, rate=RATE)
    cond = [w for w in caught if issubclass(w.category, ConditioningWarning)]
    assert len(cond) == 1 and "arm3" in str(cond[0].message)
    assert "condition number up to 3.4" in str(cond[0].message)
    assert all(np.all(np.isfinite(x)) for x in (*samples.tau_bias, *samples.jacobians))


# --- second round: the corpus is large, good inputs work, the CLI's own inputs -------

GOOD = sorted((CORPUS / "good").glob("*.toml"))


def test_corpus_has_at_least_120_cases():
    assert len(FILES) + len(CLI_CASES) >= 120
    assert len(GOOD) >= 8


def _twin(path: Path) -> Path:
    for line in path.read_bytes().decode("utf-8-sig").splitlines():
        if line.startswith("# twin:"):
            return PAPER.parent.parent / line.removeprefix("# twin:").strip()
    raise AssertionError(f"{path.name} has no '# twin:' line")


@pytest.fixture(scope="module")
def paper_twin():
    s = load_scenario(PAPER)
    samples = build_samples(s, rate=RATE)
    return samples, run_study(s, samples=samples, metrics=("K0", "K1"))


@pytest.mark.parametrize("path", GOOD, ids=lambda p: p.stem)
def test_good_input_gives_the_numbers_of_its_plain_twin(path, paper_twin):
    """BOM, CRLF, respelt URDFs, integers, -0.0, odd names: the paper's numbers, bit for bit."""
    assert _twin(path) == PAPER
    twin_samples, twin = paper_twin
    s = load_scenario(path)
    samples = build_samples(s, rate=RATE)
    result = run_study(s, samples=samples, metrics=("K0", "K1"))
    # the batched engine evaluates the arms through adam's own URDF reader, whose floats
    # may differ from Pinocchio's in the last bits for a respelt file: 1e-9 there, and
    # bit for bit on the reference path, which reads every file through Pinocchio only
    for name in ("K0", "K1", "k0_arm1", "k1_arm4"):
        np.testing.assert_allclose(result.columns[name], twin.columns[name], rtol=1e-9,
                                   atol=1e-9, err_msg=name)
    for a, b in zip((*samples.tau_bias, *samples.q), (*twin_samples.tau_bias, *twin_samples.q),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    ref = build_samples(s, rate=RATE, engine="reference")
    twin_ref = build_samples(load_scenario(PAPER), rate=RATE, engine="reference")
    for a, b in zip((*ref.tau_bias, *ref.q), (*twin_ref.tau_bias, *twin_ref.q), strict=True):
        assert np.array_equal(a, b)


def _short(path: Path, tmp_path: Path) -> Path:
    """``path`` over 1 s (6 samples at 5 Hz), URDF paths absolute, bytes otherwise kept."""
    data = path.read_bytes()
    robots = (PAPER.parent / "robots").as_posix().encode()
    data_dir = f'urdf = "{path.parent.as_posix()}/data/'.encode()
    data = data.replace(b"duration = 10.0 ", b"duration = 1.0 ").replace(
        b"../../../problems/robots", robots).replace(b'urdf = "data/', data_dir)
    out = tmp_path / path.name
    out.write_bytes(data)
    return out


@pytest.mark.parametrize("stem", ["bom_crlf", "name_mathtext", "urdf_reformatted"])
def test_good_input_runs_through_the_cli(stem, tmp_path, capfd):
    short = _short(CORPUS / "good" / f"{stem}.toml", tmp_path)
    out = tmp_path / "out"
    assert main(["study", str(short), "--out", str(out), "--rate", str(RATE)]) == 0
    captured = capfd.readouterr()
    assert captured.err == "", captured.err
    assert {p.name for p in out.iterdir()} >= {"timeseries.csv", "summary.json",
                                               "capability.png"}


def _unwritable(tmp: Path) -> str:
    d = tmp / "locked"
    d.mkdir()
    d.chmod(0o500)
    return str(d / "sub")


CLI_CASES = {  # id: (argv with {tmp} and {paper}, fragment of the one stderr line)
    "solve_unknown_method": (["solve", "{paper}", "--t", "0", "--method", "K9"],
                             "--method: unknown method 'K9'; methods are: all, K0"),
    "solve_unknown_detail": (["solve", "{paper}", "--t", "0", "--detail", "nope"],
                             "--detail: unknown method 'nope'"),
    "solve_solver_closed_form": (["solve", "{paper}", "--t", "0", "--method", "K1",
                                  "--solver", "highs"],
                                 "--solver: method 'K1' uses no LP solver (it is a closed form)"),
    "solve_solver_global": (["solve", "{paper}", "--t", "0", "--method", "K_beta_consistent",
                             "--solver", "highs"],
                            "uses no LP solver (it is a global search over its own LPs)"),
    "solve_unknown_solver": (["solve", "{paper}", "--t", "0", "--method", "lambda_opt",
                              "--solver", "gurobi9"], "solver 'gurobi9' is not available"),
    "solve_t_past_end": (["solve", "{paper}", "--t", "11"], "--t: must be in [0, 10.0] s"),
    "study_out_empty": (["study", "{paper}", "--out", ""], "--out: must name a directory"),
    "study_out_blank": (["study", "{paper}", "--out", "  "], "--out: must name a directory"),
    "study_out_name_too_long": (["study", "{paper}", "--out", "{tmp}/" + "x" * 300],
                                "bytes long; at most"),
    "study_out_is_a_file": (["study", "{paper}", "--out", "{paper}"],
                            "exists and is not a directory"),
    "study_out_under_a_file": (["study", "{paper}", "--out", "{paper}/sub"],
                               "is not a directory"),
    "study_out_unwritable": (["study", "{paper}", "--out", "{unwritable}"],
                             "permission denied"),
    "study_rate_one_sample": (["study", "{paper}", "--rate", "0.05"],
                              "--rate: 0.05 Hz over 10 s gives 1 sample"),
    "study_rate_over_cap": (["study", "{paper}", "--rate", "60000"],
                            "more than the cap of 200,000"),
    "study_scenario_is_a_directory": (["study", "{corpus}"], "is a directory, not a scenario"),
    "study_scenario_missing": (["study", "{tmp}/none.toml"], "file not found"),
    "compare_out_empty": (["compare", "{paper}", "--out", ""], "--out: must name a directory"),
    "compare_rate_one_sample": (["compare", "{paper}", "--rate", "0.01"], "gives 1 sample"),
    "design_out_empty": (["design", "{paper}", "--goal", "grasp", "--out", ""],
                         "--out: must name a directory"),
    "validate_scenario_missing": (["validate", "{tmp}/none.toml"], "file not found"),
    "reproduce_out_empty": (["reproduce", "{paper}", "--out", ""], "--out: must name a file"),
    "reproduce_out_a_directory": (["reproduce", "{paper}", "--out", "{tmp}"],
                                  "--out: must name a file"),
    "reproduce_out_under_a_file": (["reproduce", "{paper}", "--out", "{paper}/r.md"],
                                   "is not a directory"),
}


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_cli_refuses_its_own_bad_arguments_before_any_work(case, tmp_path, capfd, monkeypatch):
    import os

    import allocator.arms.states as states
    import allocator.study as study

    argv, fragment = CLI_CASES[case]
    if "{unwritable}" in " ".join(argv) and os.geteuid() == 0:
        pytest.skip("root may write anywhere")

    def no_work(*args, **kwargs):
        raise AssertionError("the computation started before the input was checked")

    if "--out" in argv or "--rate" in argv:
        monkeypatch.setattr(study, "run_study", no_work)
        monkeypatch.setattr(states, "build_samples", no_work)
    monkeypatch.chdir(tmp_path)  # a default out/ would land here
    subs = {"{tmp}": str(tmp_path), "{paper}": str(PAPER), "{corpus}": str(CORPUS)}
    if "{unwritable}" in " ".join(argv):
        subs["{unwritable}"] = _unwritable(tmp_path)
    for k, v in subs.items():
        argv = [a.replace(k, v) for a in argv]
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(argv)
    captured = capfd.readouterr()
    lines = captured.err.splitlines()
    assert code == 2, captured.err
    assert len(lines) == 1 and lines[0].startswith("allocator: error: "), captured.err
    assert fragment in lines[0]
    assert "Traceback" not in captured.err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing created


def test_a_warning_then_an_error_is_one_line(tmp_path, capfd, monkeypatch):
    import allocator.study as study

    def warn_then_fail(*args, **kwargs):
        warnings.warn("arm 'arm1': something odd", ConditioningWarning, stacklevel=2)
        np.float64(1.0) / np.float64(0.0)  # a numpy RuntimeWarning too
        raise errors.Infeasible("no feasible point")

    monkeypatch.setattr(study, "run_study", warn_then_fail)
    out = tmp_path / "out"
    assert main(["study", str(PAPER), "--out", str(out)]) == 2
    lines = capfd.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("allocator: error: no feasible point (after 2 warnings, the "
                               "first: arm 'arm1': something odd)")
    assert not out.exists()


def test_warnings_of_a_run_that_succeeds_come_after_it_once_each(tmp_path, capfd, monkeypatch):
    import allocator.study as study

    real = study.run_study

    def warn_twice(*args, **kwargs):
        for _ in range(3):
            warnings.warn("arm 'arm2': ill-conditioned", ConditioningWarning, stacklevel=2)
        return real(*args, **kwargs)

    monkeypatch.setattr(study, "run_study", warn_twice)
    short = _short(CORPUS / "good" / "crlf.toml", tmp_path)
    assert main(["study", str(short), "--out", str(tmp_path / "out"), "--rate", "5"]) == 0
    err = capfd.readouterr().err.splitlines()
    assert err == ["allocator: warning: arm 'arm2': ill-conditioned"]
