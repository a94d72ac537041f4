"""P6: the fastest rest-to-rest motion along the path, against toppra, CasADi and the study."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from allocator.arms.states import build_samples, load_arms
from allocator.design.min_time import (
    lambda_series,
    min_time,
    nominal_allocation,
    path_dynamics,
    path_grid,
    reachability,
    rule_reachability,
    transcription,
    with_time_law,
)
from allocator.errors import ScenarioError
from allocator.programs.certify import certify_wrenches
from allocator.programs.closed_form import capability_k1
from allocator.programs.min_time import stage_arrays
from allocator.scene.scenario import ObjectSpec, load_scenario, rpy_matrix
from allocator.scene.time_law import law_at, law_times
from allocator.scene.trajectory import path_points
from allocator.scene.write import write_scenario
from allocator.spatial import grasp_matrix, object_wrench

from .problems import ROOT

LINE = ROOT / "problems" / "paper_omx4_line.toml"


@pytest.fixture(scope="module")
def line():
    return load_scenario(LINE)


def _undamped(sc):
    return dataclasses.replace(sc, arms=tuple(dataclasses.replace(a, damping=False)
                                              for a in sc.arms))


def test_path_dynamics_reproduce_the_study_at_the_reference_law(paper_scenario):
    """At ṡ = ω, s̈ = 0 the stage coefficients give the study's h_o^d, τ'_i and J_i exactly."""
    sc = paper_scenario
    w = sc.trajectory.angular_rate
    K = 40
    dyn = path_dynamics(sc, path_grid(sc, K))
    S = dyn.samples(np.full(K + 1, abs(w)), np.zeros(K + 1))
    ref = build_samples(sc, times=dyn.s / abs(w))
    np.testing.assert_allclose(S.wrench_object, ref.wrench_object, atol=1e-10)
    for a, b in zip(S.tau_bias, ref.tau_bias, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-10)
    for a, b in zip(S.jacobians, ref.jacobians, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_path_dynamics_are_affine_in_the_time_law(line):
    """Any (ṡ, s̈): the stage coefficients equal the study under a law with those values."""
    dyn = path_dynamics(line, path_grid(line, 20))
    rng = np.random.default_rng(3)
    sd = rng.uniform(0.05, 0.5, 21)
    sdd = rng.uniform(-2, 2, 21)
    S = dyn.samples(sd, sdd)
    arm = load_arms(line)[0]  # τ'_1 by RNEA at q̇ = q′ṡ, q̈ = q′s̈ + q″ṡ²
    for k in range(0, 21, 5):
        q, q1, q2 = dyn.q[0][k], dyn.dq_ds[0][k], dyn.ddq_ds[0][k]
        tau = arm.bias_torque(q, q1 * sd[k], q1 * sdd[k] + q2 * sd[k] ** 2, line.gravity)
        np.testing.assert_allclose(S.tau_bias[0][k], tau, atol=1e-12)
    pp = path_points(line.trajectory, dyn.s)
    h = object_wrench(line.object.mass, line.object.inertia, pp.d1 * sdd[:, None] +
                      pp.d2 * sd[:, None] ** 2, np.zeros((21, 3)), np.zeros((21, 3)),
                      line.gravity, 3)
    np.testing.assert_allclose(S.wrench_object, h, atol=1e-12)


@pytest.mark.parametrize("scale", [1.0, 0.8])
def test_stage_rows_are_the_team_dynamics_at_both_ends(line, scale):
    """P6's rows on blocks, at random (s̈, ṡ², h): balance and torques as the samples give them.

    At an interval's start the state is (u, x), at its end (u, x + 2Δu); the rows' values
    must be Σ G_i h_i − h_o^d + w_g and τ'_i + J_iᵀ h_i − g_i of `PathDynamics.samples`
    (written independently by RNEA's coefficients and `grasp_matrix`), the bounds the
    drives' range (here with a torque–speed line read at a speed profile) minus g_i.
    """
    sc = dataclasses.replace(line, arms=tuple(dataclasses.replace(
        a, damping=False, no_load_speed=3.0) for a in line.arms))
    dyn = path_dynamics(sc, path_grid(sc, 12))
    K, d, N = dyn.s.size - 1, dyn.d, dyn.n_arms
    dyn = dataclasses.replace(dyn, speed=np.linspace(0.1, 0.6, K + 1))
    arr = stage_arrays(dyn, scale)
    rng = np.random.default_rng(5)
    u, x = rng.uniform(-1, 1, K), rng.uniform(0.05, 0.4, K)
    h = rng.normal(size=(K, 2, N, d))
    z = np.column_stack([u, x, h.reshape(K, -1)])
    val = np.einsum("kmn,kn->km", arr.A, z)
    step = np.diff(dyn.s)
    lower, upper = dyn.torque_range(scale)
    J = sum(t.size for t in dyn.tau_max)
    g = np.concatenate(dyn.tau_static, axis=1)
    for end, (pts, xe) in enumerate(((np.arange(K), x), (np.arange(1, K + 1), x + 2 * step * u))):
        S = dyn.samples(np.sqrt(xe), u, damping=False, points=pts)
        G = [np.hstack([grasp_matrix(r, d) for r in S.grasp_offsets[k]]) for k in range(K)]
        net = np.stack([G[k] @ h[k, end].reshape(-1) for k in range(K)]) - S.wrench_object
        rows = slice(end * d, end * d + d)
        np.testing.assert_allclose(val[:, rows] - arr.lo[:, rows], net, atol=1e-12)
        np.testing.assert_array_equal(arr.lo[:, rows], arr.hi[:, rows])
        # the samples' rows are about the drives' middle c, divided by σ (`allocator.drives`)
        tau = np.concatenate([S.tau_scale[i] * (S.tau_bias[i] + np.einsum(
            "kdn,kd->kn", S.jacobians[i], h[:, end, i])) + S.tau_centre[i]
            for i in range(N)], axis=1)
        rows = slice(2 * d + end * J, 2 * d + (end + 1) * J)
        np.testing.assert_allclose(val[:, rows] + g[pts], tau, atol=1e-12)
        np.testing.assert_allclose(arr.hi[:, rows] + g[pts], upper[pts], atol=1e-13)
        np.testing.assert_allclose(arr.lo[:, rows] + g[pts], lower[pts], atol=1e-13)
    assert upper.ndim == 2 and np.ptp(upper, axis=0).max() > 0  # the bounds do vary


def _one_arm(line):
    """Arm 3 alone with a light plate, damping off: a problem toppra can state."""
    arm = dataclasses.replace(line.arms[2], damping=False, torque_limit=2.0)
    obj = ObjectSpec(0.3, line.object.inertia * 0.15, line.object.size)
    return dataclasses.replace(line, arms=(arm,), object=obj)


def test_one_arm_equals_toppra(line):
    """N = 1: our reachability = toppra's joint-torque TOPP-RA on the same dynamics, to 1 %.

    toppra's inverse dynamics are built independently: q from IK at the grid points,
    its spline's q′, q″, and the object's wrench from the grasp frame's forward
    kinematics (not from the path), h_1 = G_1^{−1} h_o^d.
    """
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    sc = _one_arm(line)
    K = 20
    s = path_grid(sc, K)
    ours = reachability(path_dynamics(sc, s)).duration
    arm = load_arms(sc)[0]
    pp = path_points(sc.trajectory, s)
    Rg = rpy_matrix(arm.spec.grasp_rpy_deg)
    q, qs = np.asarray(arm.spec.ik_seed, float), []
    for k in range(s.size):
        r = pp.rotation[k] @ arm.spec.grasp_point
        q = arm.inverse_kinematics(pin.SE3(pp.rotation[k] @ Rg, pp.position[k] + r), q)
        qs.append(q)
    Rb, obj = arm.rotation_base_to_world, sc.object

    def inv_dyn(q, qd, qdd):
        m, d = arm.model, arm.data
        pin.forwardKinematics(m, d, q, qd, qdd)
        pin.updateFramePlacements(m, d)
        v = pin.getFrameVelocity(m, d, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        a = pin.getFrameClassicalAcceleration(m, d, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        Ro = Rb @ d.oMf[arm.frame_id].rotation @ Rg.T
        w, al = Rb @ v.angular, Rb @ a.angular
        r = Ro @ arm.spec.grasp_point
        a_o = Rb @ a.linear - np.cross(al, r) - np.cross(w, np.cross(w, r))
        h_o = object_wrench(obj.mass, Ro @ obj.inertia @ Ro.T, a_o, w, al, sc.gravity, 3)
        h_1 = np.linalg.solve(grasp_matrix(r, 3), h_o)
        return arm.bias_torque(q, qd, qdd, sc.gravity) + \
            arm.jacobian_in_world(q)[[0, 2, 4]].T @ h_1

    tm = arm.tau_max
    cons = constraint.JointTorqueConstraint(
        inv_dyn, np.vstack([-tm, tm]).T, np.zeros(arm.n),
        discretization_scheme=constraint.DiscretizationType.Interpolation)
    inst = algo.TOPPRA([cons], ta.SplineInterpolator(s, np.array(qs)), gridpoints=s,
                       parametrizer="ParametrizeConstAccel")
    theirs = inst.compute_trajectory(0, 0).duration
    assert ours == pytest.approx(theirs, rel=0.01)


def test_transcription_equals_reachability_without_damping(line):
    sc = _undamped(line)
    dyn = path_dynamics(sc, path_grid(sc, 30))
    assert not dyn.damped
    ra = reachability(dyn)
    nlp = transcription(dyn, ra, damping=True)  # no damping in the model: the same problem
    assert nlp.duration == pytest.approx(ra.duration, rel=2e-3)
    # the NLP's law satisfies the stage rows: λ* ≥ 1 at the grid points with its own (ṡ, s̈)
    lam = lambda_series(dyn.samples(nlp.sd, np.append(nlp.u, nlp.u[-1])))
    assert np.nanmin(lam) >= 1 - 1e-5


def test_damping_slows_the_motion(line):
    dyn = path_dynamics(line, path_grid(line, 30))
    assert dyn.damped
    free = reachability(dyn)
    damped = transcription(dyn, free)
    assert damped.duration > free.duration
    for end in (0, 1):  # both ends of every interval within the limits, damping included
        pts = np.arange(30) + end
        x = damped.x[pts]
        S = dyn.samples(np.sqrt(x), damped.u, points=pts)
        assert np.nanmin(lambda_series(S)) >= 1 - 1e-5


def test_grid_refinement_converges(line):
    sc = _undamped(line)
    T = [reachability(path_dynamics(sc, path_grid(sc, K))).duration for K in (20, 40, 80)]
    assert abs(T[2] - T[1]) < abs(T[1] - T[0])
    assert abs(T[2] - T[1]) < 0.01 * T[2]


def _uniform_best(dyn, line, n=60):
    """The shortest quintic (the line's own law) duration with λ* ≥ 1 at the grid points."""
    L = dyn.s[-1]
    u = dyn.s / L

    def ok(T):
        sigma = np.interp(u, *_quintic_inverse())
        sd = (30 * sigma**2 - 60 * sigma**3 + 30 * sigma**4) * L / T
        sdd = (60 * sigma - 180 * sigma**2 + 120 * sigma**3) * L / T**2
        return np.nanmin(lambda_series(dyn.samples(sd, sdd))) >= 1

    lo, hi = 0.01, 10.0
    for _ in range(n):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def _quintic_inverse():
    sig = np.linspace(0, 1, 2001)
    return 10 * sig**3 - 15 * sig**4 + 6 * sig**5, sig


def test_min_time_is_never_slower_than_the_uniformly_scaled_law(line):
    sc = _undamped(line)
    dyn = path_dynamics(sc, path_grid(sc, 40))
    assert reachability(dyn).duration <= _uniform_best(dyn, sc)


@pytest.mark.slow
def test_min_time_is_never_slower_than_goal_period(line):
    from allocator.design.period import shortest_period

    uniform = shortest_period(line, "lambda", per_cycle=101, coarse=None, rtol=1e-4).period
    result = min_time(line, intervals=100)
    assert result.duration <= uniform


def test_written_scenario_study_is_feasible_and_saturated(line, tmp_path):
    result = min_time(line, intervals=40)
    assert result.study_min >= 1 - 1e-6
    path = write_scenario(dataclasses.replace(result.scenario, name="line_fast"),
                          tmp_path / "line_fast.toml")
    back = load_scenario(path)
    np.testing.assert_array_equal(back.trajectory.law, result.law.table())
    assert back.trajectory.duration == pytest.approx(result.duration, rel=1e-12)
    # the study of the file read back just before each interval's end (where the greedy
    # pass saturates: s̈ = u_k, ṡ → ṡ_{k+1}) equals the solver's own λ* there, and is
    # within 1 % of 1 wherever the law rides its limit
    law = result.law
    ends = law.t[1:] - 1e-9 * np.diff(law.t)
    lam_study = lambda_series(build_samples(back, times=ends))
    dyn = path_dynamics(line, law.s)
    pts = np.arange(1, law.s.size)
    at_ends = dyn.samples(law.sd[1:], law.u, points=pts)
    np.testing.assert_allclose(lam_study[:-1], lambda_series(at_ends)[:-1], rtol=1e-5)
    own = lambda_series(dataclasses.replace(  # at the limits the solver used
        at_ends, tau_max=tuple(t * law.limit_scale for t in dyn.tau_max)))
    saturated = own <= 1 + 1e-4
    assert saturated.mean() > 0.5
    assert np.all(np.abs(lam_study[saturated] - 1) <= 0.01)
    S_all = build_samples(back)
    lam_all = lambda_series(S_all)
    assert np.nanmin(lam_all) >= 1 - 1e-6
    # and an allocation within every limit exists at every sample (P5, u* ≤ 1), certified,
    # also where an arm cannot move itself alone
    u, h = nominal_allocation(S_all)
    cert = certify_wrenches(S_all, h, u, claimed=u <= 1 + 1e-6)
    assert np.all(u <= 1 + 1e-6) and cert.certified.all()


def test_the_paper_rule_is_slower_and_holds_k1(paper_scenario):
    sc = paper_scenario
    K = 18
    dyn = path_dynamics(sc, path_grid(sc, K))
    k1_law = rule_reachability(dyn)
    lam_law = transcription(dyn, reachability(dyn))
    assert k1_law.duration > lam_law.duration
    for end in (0, 1):
        pts = np.arange(K) + end
        S = dyn.samples(np.sqrt(k1_law.x[pts]), k1_law.u, points=pts)
        assert np.all(capability_k1(S).sum(axis=1) >= 1 - 1e-9)


def test_table_law_is_exact_between_grid_points():
    law = np.array([[0.0, 0.0, 2.0], [1.0, 2.0, -1.0], [2.5, 1.0, -1.0 / 3.0],
                    [4.0, 0.0, 0.0]])
    tk = law_times(law)
    np.testing.assert_allclose(np.diff(tk), [1.0, 1.0, 3.0])
    t = np.linspace(0, tk[-1], 400)
    s, sd, sdd = law_at(law, t)
    ds = np.gradient(s, t)
    np.testing.assert_allclose(ds[1:-1], sd[1:-1], atol=0.02)
    assert s[-1] == pytest.approx(4.0) and sd[-1] == pytest.approx(0.0)


def test_bad_tables_are_refused_naming_the_key(line, tmp_path):
    law = np.array([[0.0, 0.0, 1.0], [0.05, 0.3162277660168379, -1.0], [0.1, 0.0, 0.0]])
    fast = dataclasses.replace(line, trajectory=dataclasses.replace(
        line.trajectory, time_law="table", law=law, duration=float(law_times(law)[-1])))
    path = write_scenario(fast, tmp_path / "ok.toml")
    assert load_scenario(path).trajectory.law.shape == (3, 3)
    csv = tmp_path / "ok_time_law.csv"
    good = csv.read_text()
    for text, why in (("0,0,1\n0.05,0.5,-1\n0.1,0,0\n", "does not follow"),
                      ("0,0,1\n0.05,-0.3,-1\n0.1,0,0\n", "≥ 0"),
                      ("0,0\n1,1\n", "3 columns"), ("0,0,x\n", "cannot read")):
        csv.write_text(text)
        with pytest.raises(ScenarioError, match="time_law_table") as e:
            load_scenario(path)
        assert why in str(e.value) and "\n" not in str(e.value)
    csv.write_text(good)
    path.write_text(re.sub(r"duration = .*", "duration = 9.0", path.read_text()))
    with pytest.raises(ScenarioError, match="trajectory.duration"):
        load_scenario(path)


def test_cli_refuses_intervals_for_other_goals(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "allocator.cli", "design", str(LINE), "--goal",
                          "period", "--intervals", "30", "--out", str(tmp_path / "x")],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2
    assert bad.stderr.startswith("allocator: error:") and bad.stderr.count("\n") == 1
    assert "--intervals" in bad.stderr and not (tmp_path / "x").exists()


@pytest.mark.slow
def test_cli_design_min_time(tmp_path):
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "allocator.cli", "design", str(LINE), "--goal",
                          "min-time", "--intervals", "30", "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    written = out / "paper_omx4_line_min-time.toml"
    assert written.exists() and (out / "paper_omx4_line_min-time_time_law.csv").exists()
    back = load_scenario(written)
    assert back.trajectory.time_law == "table" and back.trajectory.duration < 2.0


def test_with_time_law_keeps_the_sample_count(line):
    dyn = path_dynamics(_undamped(line), path_grid(line, 10))
    law = reachability(dyn)
    sc = with_time_law(line, law)
    n0 = round(line.trajectory.duration * line.trajectory.sample_rate)
    assert round(sc.trajectory.duration * sc.trajectory.sample_rate) == n0


def test_a_table_law_scales_like_any_time_law(line):
    """time_scaled on a table law: ṡ × κ, s̈ × κ², the same points of the path."""
    from allocator.design.period import time_scaled
    from allocator.scene.trajectory import object_motion

    law = reachability(path_dynamics(_undamped(line), path_grid(line, 10)))
    sc = with_time_law(line, law)
    slow = time_scaled(sc, 2 * sc.trajectory.duration)
    assert slow.trajectory.duration == pytest.approx(2 * sc.trajectory.duration)
    a, b = object_motion(sc.trajectory), object_motion(slow.trajectory)
    np.testing.assert_allclose(b.position, a.position, atol=1e-12)
    np.testing.assert_allclose(b.velocity, a.velocity / 2, atol=1e-12)
    np.testing.assert_allclose(b.accel, a.accel / 4, atol=1e-9)


def test_a_law_whose_study_dips_below_one_is_not_accepted(line, monkeypatch):
    """The check holds the written study to λ* ≥ 1 − 1e-6, not to a looser 1 − 1e-2.

    The study is made 0.5 % pessimistic (λ* × 0.995 at every sample): the law at the
    full torque limits then dips to ≈ 0.995, and min_time must tighten the limits
    until the (pessimistic) study holds, whatever a 0.5 % dip would look like.
    """
    from allocator.design import min_time as mt

    real = mt.study_values

    def pessimistic(*args, **kwargs):
        t, c = real(*args, **kwargs)
        return t, 0.995 * c

    monkeypatch.setattr(mt, "study_values", pessimistic)
    result = min_time(line, intervals=20)
    assert result.study_min >= 1 - 1e-6
    assert result.law.limit_scale < 1.0  # a margin was needed
    assert result.solves > 1
