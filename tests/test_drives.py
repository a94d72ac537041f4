"""Drives with asymmetric torque ranges and torque that falls with speed (`allocator.drives`).

The programs see a range as a symmetric one about its middle, with rows scaled where the
range changes with speed. These tests check that against LPs written here from the arms' own
τ', J and the per-sample bounds (scipy's HiGHS), and that a symmetric range changes nothing.
"""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator import load_scenario, run_study
from allocator.arms.states import build_samples, load_arms
from allocator.cli import main
from allocator.drives import Drive, arm_torques, torque_bounds, with_drives
from allocator.errors import ScenarioError
from allocator.programs.closed_form import disturbance_moment, rule_coefficients
from allocator.scene.keys import check_value
from allocator.scene.scenario import parse_scenario
from allocator.spatial import grasp_matrix, moment_wrench

from .problems import PROBLEMS, assert_engines_agree

PAPER = PROBLEMS / "paper_omx4.toml"
RATE = 20.0  # [Hz] 41 samples of the paper circle


def _arms(scenario, **kw):
    return dataclasses.replace(scenario, arms=tuple(dataclasses.replace(a, **kw)
                                                    for a in scenario.arms))


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER)


def test_a_symmetric_range_is_the_torque_limit_bit_for_bit(paper):
    base = run_study(paper, RATE)
    ranged = run_study(_arms(paper, torque_limit=None, torque_range=np.array([[-1.0, 1.0]])),
                       RATE)
    assert base.columns.keys() == ranged.columns.keys()
    for k, v in base.columns.items():
        np.testing.assert_array_equal(np.asarray(ranged.columns[k]), np.asarray(v), err_msg=k)


def test_bounds_follow_the_torque_speed_line():
    d = Drive(lower=np.array([-2.0, -1.0]), upper=np.array([1.0, 3.0]),
              no_load_speed=np.array([4.0, np.inf]))
    dq = np.array([[0.0, 9.0], [2.0, -9.0], [-1.0, 1.0], [6.0, 0.0], [-5.0, 0.0]])
    lo, up = d.bounds(dq)
    np.testing.assert_allclose(up[:, 0], [1.0, 0.5, 1.0, 0.0, 1.0])  # with the motion: falls
    np.testing.assert_allclose(lo[:, 0], [-2.0, -2.0, -1.5, -2.0, 0.0])  # against it: full
    np.testing.assert_array_equal(lo[:, 1], -1.0)  # ω₀ = inf: the range at rest
    np.testing.assert_array_equal(up[:, 1], 3.0)


def _speed_team(paper):
    return _arms(paper, torque_limit=None, torque_range=np.array([[-0.8, 1.3]]),
                 no_load_speed=2.5)


def test_the_joint_torques_come_back_from_the_drives_form(paper):
    sc = _speed_team(paper)
    arms = load_arms(sc)
    raw = build_samples(sc, RATE, arms=arms, drives=False)
    form = with_drives(raw, [a.drive for a in arms])
    rng = np.random.default_rng(3)
    for i in range(raw.n_arms):
        h = rng.normal(size=(len(raw), raw.d))
        tau = raw.tau_bias[i] + np.einsum("sdn,sd->sn", raw.jacobians[i], h)
        np.testing.assert_allclose(arm_torques(form, i, h), tau, rtol=1e-12, atol=1e-12)
        lo, up = arms[i].drive.bounds(raw.dq[i])
        flo, fup = torque_bounds(form, i)
        np.testing.assert_allclose(flo, lo, atol=1e-12)
        np.testing.assert_allclose(fup, up, atol=1e-12)
    assert np.ptp(np.concatenate(form.tau_scale)) > 0.1  # the speed moves the range


def _bounds(arms, raw):
    return [a.drive.bounds(dq) for a, dq in zip(arms, raw.dq, strict=True)]


def _lambda(raw, bounds, k, scale=False):
    """λ* (or u* with ``scale``) at sample k as an LP over x = [h_1 … h_N, λ]."""
    N, d = raw.n_arms, raw.d
    n = N * d + 1
    A_eq = np.zeros((d, n))
    for i in range(N):
        A_eq[:, i * d:(i + 1) * d] = grasp_matrix(raw.grasp_offsets[k, i], d)
    b_eq = np.zeros(d)
    if scale:
        b_eq = raw.wrench_object[k]
    else:
        A_eq[:, -1] = -raw.wrench_object[k]
    A_ub, b_ub = [], []
    for i in range(N):
        Jt = raw.jacobians[i][k].T
        lo, up = bounds[i][0][k], bounds[i][1][k]
        row = np.zeros((Jt.shape[0], n))
        row[:, i * d:(i + 1) * d] = Jt
        b = raw.tau_bias[i][k]
        if scale:  # u lo ≤ τ' + Jᵀh ≤ u up
            A_ub += [np.c_[row[:, :-1], -up], np.c_[-row[:, :-1], lo]]
            b_ub += [-b, b]
        else:
            A_ub += [row, -row]
            b_ub += [up - b, b - lo]
    c = np.zeros(n)
    c[-1] = 1.0 if scale else -1.0
    res = linprog(c, A_ub=np.vstack(A_ub), b_ub=np.concatenate(b_ub), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(None, None)] * (n - 1) + [(0, None)], method="highs")
    assert res.status == 0, res.message
    return res.x[-1]


def _k(bias, rate, lo, up):
    """Max k ≥ 0 with lo ≤ bias + k rate ≤ up (a 1-D LP)."""
    res = linprog([-1.0], A_ub=np.c_[np.r_[rate, -rate]], b_ub=np.r_[up - bias, bias - lo],
                  bounds=[(0, None)], method="highs")
    assert res.status == 0, res.message
    return res.x[0]


@pytest.mark.parametrize("speed", [False, True], ids=["asymmetric", "torque_speed"])
def test_capabilities_equal_independent_lps(paper, speed):
    sc = _speed_team(paper) if speed else _arms(paper, torque_limit=None,
                                                 torque_range=np.array([[-0.7, 1.4]]))
    arms = load_arms(sc)
    raw = build_samples(sc, RATE, arms=arms, drives=False)
    bounds = _bounds(arms, raw)
    out = run_study(sc, RATE, metrics="K0,K1,lambda_opt,u_opt")
    N, S = raw.n_arms, len(raw)
    k0 = np.array([[_k(raw.tau_bias[i][k], raw.jacobians[i][k].T @ raw.wrench_object[k],
                       bounds[i][0][k], bounds[i][1][k]) for i in range(N)] for k in range(S)])
    alpha, beta = rule_coefficients("prop", k0)
    t_delta = disturbance_moment(raw, beta)
    for k in range(S):
        for i in range(N):
            assert out.columns[f"k0_arm{i + 1}"][k] == pytest.approx(k0[k, i], rel=1e-9,
                                                                     abs=1e-9)
            h_delta = moment_wrench(-t_delta[k][None], raw.d)[0]
            Jt = raw.jacobians[i][k].T
            k1 = _k(raw.tau_bias[i][k] + alpha[k, i] * Jt @ h_delta, Jt @ raw.wrench_object[k],
                    bounds[i][0][k], bounds[i][1][k])
            assert out.columns[f"k1_arm{i + 1}"][k] == pytest.approx(k1, rel=1e-9, abs=1e-9)
        assert out.columns["lambda_opt"][k] == pytest.approx(_lambda(raw, bounds, k), rel=1e-9)
        # u* scales the range about 0 (not about its middle); 1e-8: the two solvers' optimality
        # tolerances on a minimum near 0.4
        assert out.columns["u_opt"][k] == pytest.approx(_lambda(raw, bounds, k, True), rel=1e-8)
    # and the speed costs capability: the same range at rest gives more
    if speed:
        rest = run_study(_arms(sc, no_load_speed=None), RATE, metrics="lambda_opt")
        assert np.all(rest.columns["lambda_opt"] >= out.columns["lambda_opt"] - 1e-12)
        assert np.any(rest.columns["lambda_opt"] > out.columns["lambda_opt"] * 1.01)


def test_the_fast_and_reference_engines_agree_on_every_method(paper):
    assert_engines_agree(_speed_team(paper), 5.0)


def _data():
    return tomllib.loads(PAPER.read_text(encoding="utf-8"))


def _parse(data):
    return parse_scenario(data, PROBLEMS, str(PAPER))


@pytest.mark.parametrize("edit, words", [
    (lambda a: a.update(torque_range=[[-1.0, 1.0]]), "not both"),
    (lambda a: (a.pop("torque_limit"), a.update(torque_range=[[1.0, -1.0]])), "lower < upper"),
    (lambda a: (a.pop("torque_limit"), a.update(torque_range=[[-1.0]])), "[lower, upper]"),
    (lambda a: a.update(torque_speed={}), "no_load_speed"),
    (lambda a: a.update(torque_speed={"no_load_speed": -2.0}), "> 0"),
    (lambda a: a.update(torque_speed={"no_load_speed": 2.0, "stall": 1.0}), "stall"),
])
def test_bad_drives_are_errors_naming_the_key(edit, words):
    data = _data()
    edit(data["arms"][1])
    with pytest.raises(ScenarioError) as e:
        _parse(data)
    assert "arms[1]" in str(e.value) and words in str(e.value)


def test_pair_counts_and_a_speed_line_need_a_range_about_zero():
    data = _data()
    data["arms"][2].pop("torque_limit")
    data["arms"][2]["torque_range"] = [[-1.0, 1.0], [-1.0, 1.0]]
    with pytest.raises(ScenarioError, match=r"arms\[2\].torque_range.*2 pairs.*3 free joints"):
        load_arms(_parse(data))
    data["arms"][2]["torque_range"] = [[0.1, 1.0]]
    data["arms"][2]["torque_speed"] = {"no_load_speed": 3.0}
    with pytest.raises(ScenarioError, match=r"arms\[2\].torque_speed.*0 strictly inside"):
        load_arms(_parse(data))


def test_set_spreads_one_pair_over_every_joint():
    old = [[-1.0, 1.0]] * 4
    assert check_value("arms[0].torque_range", old, [-0.5, 2.0]) == [[-0.5, 2.0]] * 4
    assert check_value("arms[0].torque_range", old, [[-0.5, 2.0]]) == [[-0.5, 2.0]] * 4
    assert check_value("arms[0].torque_speed.no_load_speed", [3.0] * 4, 5) == [5.0] * 4


def test_the_cli_reads_ranges_and_speed_lines(tmp_path, capsys):
    data = _data()
    for a in data["arms"]:
        a.pop("torque_limit")
        a["torque_range"] = [[-0.8, 1.3]]
        a["torque_speed"] = {"no_load_speed": 2.5}
    import tomli_w

    path = tmp_path / "drives.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    (tmp_path / "robots").symlink_to(PROBLEMS / "robots")
    assert main(["study", str(path), "--rate", "10", "--metrics", "lambda_opt",
                 "--out", str(tmp_path / "out")]) == 0
    header = capsys.readouterr().out
    assert "torque range" in header and "no-load speed" in header, header
    rc = main(["study", str(path), "--rate", "10", "--metrics", "lambda_opt",
               "--set", "arms.*.torque_range=[0.5, 0.2]", "--out", str(tmp_path / "bad")])
    assert rc == 2
    assert "lower < upper" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_the_monitor_reads_the_drives_at_every_tick(paper):
    from allocator.fast.monitor import CapabilityMonitor
    from allocator.scene.trajectory import ObjectState, object_motion

    sc = _speed_team(paper)
    arms = load_arms(sc)
    samples = build_samples(sc, RATE, arms=arms)
    study = run_study(sc, RATE, metrics="K0,K1,lambda_opt,u_opt", samples=samples)
    mon = CapabilityMonitor.from_scenario(sc, arms)
    motion = object_motion(sc.trajectory, RATE)
    for k in range(0, len(samples), 4):
        m = mon.tick_joints([q[k] for q in samples.q], [v[k] for v in samples.dq],
                            [a[k] for a in samples.ddq], ObjectState.from_motion(motion, k),
                            float(samples.t[k]))
        assert m.lambda_opt == pytest.approx(study.columns["lambda_opt"][k], rel=1e-7)
        assert m.u_opt == pytest.approx(study.columns["u_opt"][k], rel=1e-7)
        assert m.K0 == pytest.approx(study.columns["K0"][k], rel=1e-9)
        again = mon.tick(samples[k])  # a sample already written for the drives
        assert again.lambda_opt == pytest.approx(m.lambda_opt, rel=1e-9)
    with pytest.raises(Exception, match="joint speeds"):
        raw = build_samples(sc, RATE, arms=arms, drives=False)
        mon.tick(raw[0])


def test_a_scenario_with_drives_writes_back_as_it_was():
    from allocator.scene.write import scenario_dict

    data = _data()
    data["arms"][0].pop("torque_limit")
    data["arms"][0]["torque_range"] = [[-0.5, 1.5], [-1.0, 1.0], [-0.9, 1.1], [-1.0, 1.2]]
    data["arms"][1]["torque_speed"] = {"no_load_speed": [4.8, 4.0, 4.8, 5.0]}
    sc = _parse(data)
    again = parse_scenario(scenario_dict(sc, PROBLEMS), PROBLEMS, str(PAPER))
    np.testing.assert_array_equal(again.arms[0].torque_range, sc.arms[0].torque_range)
    np.testing.assert_array_equal(again.arms[1].no_load_speed, sc.arms[1].no_load_speed)
    assert again.arms[0].torque_limit is None


def test_simulate_clips_to_the_range_at_the_simulated_speed(paper):
    from allocator.check.simulate import simulate

    short = dataclasses.replace(paper, trajectory=dataclasses.replace(paper.trajectory,
                                                                      duration=1.0))
    servo = _arms(short, no_load_speed=2.0)  # [rad/s] slow enough to bind on the circle
    sim = simulate(servo, "lambda_opt", 1.0, rate=20.0, step=0.005)
    assert np.all(sim.utilisation_after <= 1.0 + 1e-12)  # the clip is the range at q̇
    plain = simulate(short, "lambda_opt", 1.0, rate=20.0, step=0.005)
    # the speed line leaves less torque: the same feed-forward uses more of it
    assert np.max(sim.feedforward_utilisation) > np.max(plain.feedforward_utilisation) * 1.05
    far = simulate(_arms(short, no_load_speed=1e4), "lambda_opt", 1.0, rate=20.0, step=0.005)
    np.testing.assert_allclose(far.position_error, plain.position_error, rtol=1e-3, atol=1e-9)


def test_min_time_holds_a_torque_speed_line_and_takes_longer():
    from allocator.design.min_time import lambda_series, min_time
    from allocator.design.path import path_dynamics

    line = load_scenario(PROBLEMS / "paper_omx4_line.toml")
    servo = _arms(line, no_load_speed=4.8)  # [rad/s] the servo's, binding on this line
    plain = min_time(line, intervals=40)
    slow = min_time(servo, intervals=40)
    assert slow.duration > 1.2 * plain.duration  # the line costs time
    assert slow.study_min >= 1 - 1e-6  # the written law's study, drives read at its speeds
    # at the grid points, independently: the law's own speeds, the drives' exact bounds
    dyn = path_dynamics(servo, slow.law.s)
    u = np.append(slow.law.u, slow.law.u[-1])
    samples = dyn.samples(slow.law.sd, u)
    assert samples.tau_centre  # written for the speed line
    lam = lambda_series(samples)
    assert np.nanmin(lam[1:-1]) >= 1 - 1e-6
