"""The corpus of broken scenarios in tests/bad_scenarios/, each with its expected error.

Each file names, in its ``# expect: Class: fragment`` line, the error it must produce.

The library must raise that :class:`AllocatorError` subclass with the fragment in
its message; the CLI must print exactly one line, exit with code 2, print no
traceback and leave no output behind.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import tomllib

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
    for line in path.read_text(encoding="utf-8").splitlines():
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
                     "JointLimitViolated", "SingularConfiguration", "Infeasible"}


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
