"""The spatial scenarios: two Pandas carrying a box, three Pandas lifting a tray (d = 6).

Checks that the files load (URDFs from example-robot-data), that the arms reach
every grasp within their joint limits, that the joint states are the rigid grasp
(FK = target, J q̇ = twist, J q̈ + J̇ q̇ = acceleration), that the object wrench is
Newton–Euler's, and that the study (K0/K1 and the joint programs) and the CLI
(study, compare) run on them.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator.arms.states import build_samples, grasp_targets, load_arms, task_rows
from allocator.cli import main
from allocator.programs.closed_form import capability_k1, capability_p0
from allocator.programs.joint import as_samples
from allocator.programs.load import build_p4, build_p5_lp
from allocator.scene.models import example_robot_data_file
from allocator.scene.trajectory import object_motion
from allocator.solvers.dispatch import solve
from allocator.study import run_study

from .problems import ROOT, SPATIAL, load_spatial, point_contact_sample

PACKAGE = "package://example-robot-data/robots/"
RATE = 10.0  # [Hz], a reduced sample rate for the tests

# Tolerances, one table: (quantity, absolute tolerance)
TOL = {
    "pose": 1e-9,  # FK(IK) against the grasp target [m, rad]
    "twist": 1e-9,  # J q̇ − v [m/s, rad/s]
    "accel": 1e-6,  # J q̈ + J̇ q̇ − a, J̇ q̇ by central differences of J [m/s², rad/s²]
    "wrench": 1e-9,  # h_o^d against m (a − g), 0 [N, N·m]
    "lp": 1e-7,  # λ*, u* between solvers; equality residuals [N, N·m]
}
FD_STEP = 1e-6  # [s] along q̇ for J̇ q̇


@pytest.fixture(scope="module", params=sorted(SPATIAL))
def spatial(request):
    scenario = load_spatial(request.param)
    return scenario, build_samples(scenario, rate=RATE)


@pytest.fixture(scope="module")
def spatial_study(spatial):
    scenario, samples = spatial
    return run_study(scenario, samples=samples)


@pytest.mark.parametrize("name", sorted(SPATIAL))
def test_file_names_the_package_urdf(name):
    """The files name their URDF as package://example-robot-data/..., which resolves."""
    text = (ROOT / "problems" / f"{name}.toml").read_text(encoding="utf-8")
    assert f'urdf = "{PACKAGE}panda_description/urdf/panda.urdf"' in text
    for arm in load_spatial(name).arms:
        assert arm.urdf == example_robot_data_file("panda_description/urdf/panda.urdf")


@pytest.mark.parametrize("name", sorted(SPATIAL))
def test_scenario_shape(name):
    s = load_spatial(name)
    assert s.task_space == "spatial" and s.d == 6
    assert len(s.arms) == SPATIAL[name]
    for arm in load_arms(s):
        assert arm.n == 7  # redundant: the posture rule matters
        assert arm.spec.ik_seed is not None and len(arm.spec.ik_seed) == 7
        # torque limits are the URDF's effort limits
        np.testing.assert_array_equal(arm.tau_max, arm.model.effortLimit)


def test_rigid_grasp(spatial):
    """FK(q) is the grasp target, J q̇ the grasp twist and J q̈ + J̇ q̇ its acceleration."""
    scenario, samples = spatial
    motion = object_motion(scenario.trajectory, RATE)
    rows = list(task_rows(scenario))
    for i, arm in enumerate(load_arms(scenario)):
        for k in range(0, len(samples), 4):
            q, dq, ddq = samples.q[i][k], samples.dq[i][k], samples.ddq[i][k]
            pose, twist, accel, r = grasp_targets(arm, motion, k)
            reached = arm.grasp_pose_in_world(q)
            assert np.abs(reached.translation - pose.translation).max() < TOL["pose"]
            assert np.abs(reached.rotation - pose.rotation).max() < TOL["pose"]
            J = arm.jacobian_in_world(q)
            np.testing.assert_allclose(J[rows], samples.jacobians[i][k], atol=1e-12)
            assert np.abs(J @ dq - twist).max() < TOL["twist"]
            Jdot_dq = (arm.jacobian_in_world(q + FD_STEP * dq)
                       - arm.jacobian_in_world(q - FD_STEP * dq)) @ dq / (2 * FD_STEP)
            assert np.abs(J @ ddq + Jdot_dq - accel).max() < TOL["accel"]
            np.testing.assert_allclose(samples.grasp_offsets[k, i], r, atol=1e-12)
            assert np.all(q >= arm.lower - 1e-9) and np.all(q <= arm.upper + 1e-9)


def test_object_wrench_is_newton_euler(spatial):
    """The objects only translate: h_o^d = (m (a − g), 0)."""
    scenario, samples = spatial
    motion = object_motion(scenario.trajectory, RATE)
    f = scenario.object.mass * (motion.accel - scenario.gravity)
    assert np.abs(samples.wrench_object[:, :3] - f).max() < TOL["wrench"]
    assert np.abs(samples.wrench_object[:, 3:]).max() < TOL["wrench"]


def one_dim_lp(bias: np.ndarray, rate: np.ndarray, tau_max: np.ndarray) -> float:
    """Max k ≥ 0 s.t. −τ_max ≤ bias + k rate ≤ τ_max, by scipy's linprog (rows written here)."""
    A = np.concatenate([rate, -rate])[:, None]
    b = np.concatenate([tau_max - bias, tau_max + bias])
    res = linprog([-1.0], A_ub=A, b_ub=b, bounds=[(0, None)], method="highs")
    assert res.status == 0, res.message
    return float(res.x[0])


def test_study_k0_k1_equal_one_dimensional_lps_written_here(spatial, spatial_study):
    """K0 and K1 (rule prop: β_i = k_i/K0, α = β) at every 4th sample, by scipy's LP.

    P0: k_i = max k, |τ'_i + k J_iᵀ h_o^d| ≤ τ_max,i. P1 adds α_i J_iᵀ h_Δ to τ'_i with
    h_Δ = (0, −Δ × f_o), Δ = Σ β_i r_i (FORMULATIONS.md), computed here.
    """
    _, samples = spatial
    result = spatial_study
    assert result.columns["K0"].shape == (len(samples),)
    for k in range(0, len(samples), 4):
        s = samples[k]
        rates = [J.T @ s.wrench_object for J in s.jacobians]
        k0 = np.array([one_dim_lp(b, a, tm) for b, a, tm in zip(s.tau_bias, rates, s.tau_max)])
        beta = k0 / k0.sum()
        h_delta = np.r_[np.zeros(3), -np.cross(beta @ s.grasp_offsets, s.wrench_object[:3])]
        k1 = [one_dim_lp(b + beta[i] * J.T @ h_delta, a, tm) for i, (J, b, a, tm) in
              enumerate(zip(s.jacobians, s.tau_bias, rates, s.tau_max))]
        assert result.columns["K0"][k] == pytest.approx(k0.sum(), rel=1e-7)
        assert result.columns["K1"][k] == pytest.approx(sum(k1), rel=1e-7)


def test_study_lambda_and_u_agree_between_solvers(spatial, spatial_study):
    """P4 by HiGHS and Clarabel agree; λ* ≥ 1 exactly when u* ≤ 1; the study's λ* is HiGHS's."""
    _, samples = spatial
    result = spatial_study
    for k in (0, len(samples) // 2, len(samples) - 1):
        p4, p5 = build_p4(samples[k]), build_p5_lp(samples[k])
        lam = {sv: solve(p4, sv).objective for sv in ("highs", "clarabel")}
        u = solve(p5, "highs").objective
        assert abs(lam["highs"] - lam["clarabel"]) < TOL["lp"] * max(1.0, lam["highs"])
        assert result.columns["lambda_opt"][k] == pytest.approx(lam["highs"], rel=1e-6)
        # every arm moves itself, so λ* ≥ 1 exactly when u* ≤ 1 (FORMULATIONS.md)
        assert (lam["highs"] >= 1) == (u <= 1)
        sol = solve(p4, "highs")
        assert p4.max_violation(sol.x) < TOL["lp"]


def test_small_spatial_instance_by_hand():
    """Two bare wrench sources (J = I, τ' = 0) under a plate, d = 6: K0, K1, λ*, u* by hand.

    r_1 = (−0.1, 0, 0), r_2 = (0.3, 0, 0) [m]; |f| ≤ 1 [N], |t| ≤ 0.05 [N·m] per arm;
    h_o^d = (0, 0, 0.8, 0, 0.02, 0).
    K0: k_i = min(1/0.8, 0.05/0.02) = 1.25, K0 = 2.5.
    K1: β = α = (½, ½), Δ = (0.1, 0, 0), t_Δ = Δ × f_o = (0, −0.08, 0), h_Δ moment
    (0, 0.08, 0): |0.02 k + ½·0.08| ≤ 0.05 ⇒ k_i = 0.5, K1 = 1.
    λ*: f_1z + f_2z = 0.8 λ and t_1y + t_2y + 0.1 f_1z − 0.3 f_2z = 0.02 λ with
    |t_iy| ≤ 0.05 give 0.075 f_1z − 0.325 f_2z ≥ −0.1; the best is f_1z = 1,
    f_2z = 7/13: λ* = 25/13. No bias, so u* = 1/λ* = 13/25.
    """
    s = point_contact_sample(np.array([0, 0, 0.8, 0, 0.02, 0]), [[-0.1, 0, 0], [0.3, 0, 0]])
    s = dataclasses.replace(s, tau_max=tuple(np.r_[np.ones(3), np.full(3, 0.05)]
                                             for _ in range(2)))
    S = as_samples(s)
    k0 = capability_p0(S)[0]
    np.testing.assert_allclose(k0, [1.25, 1.25], rtol=1e-12)
    np.testing.assert_allclose(capability_k1(S, "prop")[0], [0.5, 0.5], rtol=1e-12)
    for solver in ("highs", "clarabel"):
        assert solve(build_p4(s), solver).objective == pytest.approx(25 / 13, rel=1e-7)
        assert solve(build_p5_lp(s), solver).objective == pytest.approx(13 / 25, rel=1e-7)
    h = solve(build_p4(s), "highs").part("h")
    np.testing.assert_allclose(h[:, 2], [1.0, 7 / 13], atol=1e-7)



@pytest.mark.parametrize("name", sorted(SPATIAL))
def test_cli_study(name, tmp_path, capsys):
    path = ROOT / "problems" / f"{name}.toml"
    assert main(["study", str(path), "--rate", "5", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert f"spatial (d = 6), {SPATIAL[name]} arms" in out
    assert (tmp_path / "out" / "summary.json").is_file()


@pytest.mark.parametrize("name", [
    "tri_panda_tray",
    "dual_panda_box",  # t_Δ ≈ 0 here: P2 is scaled by ‖t_Δ‖ so every backend agrees
])
def test_cli_compare(name, tmp_path, capsys):
    path = ROOT / "problems" / f"{name}.toml"
    assert main(["compare", str(path), "--rate", "2", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "lambda_opt" in out and (tmp_path / "out" / "compare.json").is_file()
    data = json.loads((tmp_path / "out" / "compare.json").read_text())
    for method, summary in data["methods"].items():
        assert summary["max_disagreement"] < 1e-6, method
