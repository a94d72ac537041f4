"""`allocator simulate`: the team in closed loop in MuJoCo (allocator/check/simulate.py).

The default tests run a quarter of the paper circle (2.5 s) on a coarse plan (20 Hz) and
a 5 ms step; the slow ones run the whole circle (10 s, two cycles) at the scenario's
100 Hz with the default 2 ms step, and check the step's convergence.

Cases (FORMULATIONS.md, P9):
- nominal limits: λ* ≥ 2.67 everywhere, P5's torque-minimal allocation within limits;
- limits × 0.8 (BAND): λ* ≥ 1.98 certified at every sample, K1 < 1 at some (min 0.67),
  K1's own allocation reaching 1.40 × τ_max;
- limits × 0.45 (SHORT): λ* < 1 at some samples (min 0.76): no allocation carries it.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from allocator.arms.model import ArmModel
from allocator.arms.states import build_samples
from allocator.check.model import build_model
from allocator.check.simulate import (
    DEFAULT_METHOD,
    Gains,
    SimulationResult,
    _Plan,
    _Team,
    check_method,
    feed_forward,
    methods,
    parse_gains,
    scale_limits,
    simulate,
)
from allocator.check.validate import forward, joint_torques, p5_qp_allocation, set_state
from allocator.errors import ScenarioError
from allocator.methods import series
from allocator.report.files import read_csv
from allocator.scene.scenario import load_scenario
from allocator.scene.trajectory import object_motion

from .problems import PAPER, ROOT

MM = 1e-3  # [m]
BAND = 0.8  # torque-limit scale: λ* ≥ 1 certified everywhere, K1 < 1 somewhere
SHORT = 0.45  # torque-limit scale: λ* < 1 somewhere
CONVERGENCE = 1e-7  # [m] largest change of the peak position error when the step halves
QUICK = dict(rate=20.0, step=0.005)  # the default tests' plan rate [Hz] and step [s]


@functools.cache
def paper(duration: float | None = 2.5):
    s = load_scenario(PAPER)
    if duration is None:
        return s
    return dataclasses.replace(s, trajectory=dataclasses.replace(s.trajectory,
                                                                 duration=duration))


@functools.cache
def run(method: str, scale: float, duration: float | None = 2.5, rate: float = 20.0,
        step: float = 0.005) -> SimulationResult:
    return simulate(paper(duration), method, scale, rate=rate, step=step)


@functools.cache
def certified(scale: float, duration: float | None = 2.5, rate: float = 20.0):
    return series(build_samples(scale_limits(paper(duration), scale), rate),
                  ["K1", "lambda_opt"])


# --- the physics ----------------------------------------------------------------------------

def test_rigid_accelerations_are_validates_refined_solve():
    """The loop's q̈ (rigid welds, one solve) = `validate`'s refined MuJoCo solve = the plan."""
    sc = paper()
    arms = tuple(ArmModel(a) for a in sc.arms)
    team = build_model(sc, arms)
    plan = build_samples(sc, 20.0, arms)
    motion = object_motion(sc.trajectory, 20.0)
    z = np.zeros((2, 1, 1))
    sim = _Team(team, _Plan(t=np.zeros(2), ref=z[0], coefficients=z, tau=z[0],
                            tau_coefficients=z), Gains(), [a.drive for a in arms])
    for k in (3, 31):
        tau = joint_torques(plan[k], p5_qp_allocation(plan[k]))
        q, dq = tuple(x[k] for x in plan.q), tuple(x[k] for x in plan.dq)
        set_state(team, sim.data, q, dq, motion, k)
        a = sim.accel(np.concatenate(tau))
        set_state(team, sim.data, q, dq, motion, k)
        ref = forward(team, sim.data, tau)
        o = team.object_dof
        scale = np.linalg.norm(np.concatenate([x[k] for x in plan.ddq]))
        joints = np.concatenate([a[v] for v in team.dof_adr])
        assert np.linalg.norm(joints - np.concatenate(ref.ddq)) < 1e-8 * scale
        assert np.linalg.norm(joints - np.concatenate([x[k] for x in plan.ddq])) < 1e-7 * scale
        assert np.linalg.norm(a[o:o + 3] - ref.object_accel) < 1e-9
        assert np.linalg.norm(a[o:o + 3] - motion.accel[k]) < 1e-7 * np.linalg.norm(
            motion.accel[k])


def test_hermite_plan_interpolates_its_samples_and_rates():
    """q^d, q̇^d hit the samples; the slope of q^d at the ends is q̇ (finite differences)."""
    t = np.array([0.0, 0.2, 0.5])
    rng = np.random.default_rng(3)
    q, dq, ddq, tau = (rng.normal(size=(3, 2)) for _ in range(4))
    p = _Plan.build(t, q, dq, ddq, tau)
    e = 1e-7
    for k in (0, 1):
        dt = t[k + 1] - t[k]
        assert np.allclose(p.at(k, 1.0)[0], np.hstack([q[k + 1], dq[k + 1]]), atol=1e-13)
        assert np.allclose(p.at(k, 1e-300)[0], np.hstack([q[k], dq[k]]), atol=1e-13)
        assert np.allclose(p.at(k, 1.0)[1], tau[k + 1], atol=1e-13)
        for s, rate in ((0.0, np.hstack([dq[k], ddq[k]])),
                        (1.0, np.hstack([dq[k + 1], ddq[k + 1]]))):
            lo, hi = max(s - e, 1e-300), min(s + e, 1.0)
            fd = (p.at(k, hi)[0] - p.at(k, lo)[0]) / ((hi - lo) * dt)
            assert np.allclose(fd, rate, atol=1e-5)
    # the feed-forward's spline is exact for a cubic in t (not-a-knot, five samples)
    t = np.array([0.0, 0.1, 0.25, 0.3, 0.6])
    cubic = np.stack([1 - 2 * t + 3 * t**3, 0.5 * t**2 - t**3], axis=1)
    p = _Plan.build(t, cubic, cubic, cubic, cubic)
    for k, s in ((0, 0.3), (2, 0.5), (3, 0.9)):
        x = t[k] + s * (t[k + 1] - t[k])
        assert np.allclose(p.at(k, s)[1], [1 - 2 * x + 3 * x**3, 0.5 * x**2 - x**3], atol=1e-12)


def test_outputs_are_consistent():
    r = run(DEFAULT_METHOD, BAND)
    k1 = run("K1", BAND)
    for x in (r, k1):
        assert np.all(x.utilisation_after <= 1.0 + 1e-12)
        free = x.utilisation_before <= 1.0
        assert np.array_equal(x.utilisation_after[free], x.utilisation_before[free])
        assert np.array_equal(x.saturated > 0, (x.utilisation_before > 1 + 1e-9).any(axis=1))
        assert x.position_error[0] == 0.0 and x.t.size == 51
        assert x.weld_gap.max() < 1e-6  # the integration stays on the grasps (to 1 µm)
    assert k1.saturated.sum() > 0 and k1.saturated_time > 0


# --- done means -----------------------------------------------------------------------------

def test_nominal_p5_tracks_within_a_millimetre():
    r = run(DEFAULT_METHOD, 1.0)
    assert r.peak_position_error < 1 * MM
    assert r.saturated.sum() == 0 and r.saturated_time == 0.0
    assert r.peak_utilisation <= 1.0


def test_band_p5_tracks_and_k1_saturates():
    """λ* ≥ 1 certified everywhere, K1 < 1 somewhere: P5 tracks unsaturated, K1 saturates."""
    c = certified(BAND)
    assert c["lambda_opt"].certified.all() and c["lambda_opt"].value.min() >= 1
    assert (c["K1"].value < 1).any() and c["K1"].worst_utilisation.max() > 1
    p5, k1 = run(DEFAULT_METHOD, BAND), run("K1", BAND)
    assert p5.peak_position_error < 1 * MM
    assert p5.saturated.sum() == 0 and p5.saturated_time == 0.0
    assert p5.peak_utilisation <= 1 + 1e-9
    assert k1.saturated.sum() > 0 and k1.saturated_time > 0
    assert k1.feedforward_utilisation.max() > 1  # by construction: its own allocation
    # K1's run loses the path at these gains (measured 1.76 mm; P5 5 nm)
    assert k1.peak_position_error > 1 * MM
    assert k1.peak_position_error > 100 * p5.peak_position_error


@pytest.mark.parametrize("method", [DEFAULT_METHOD, "K1", pytest.param("lambda_opt", marks=(
    pytest.mark.slow)), pytest.param("u_opt", marks=pytest.mark.slow)])
def test_short_of_capability_fails_to_track(method):
    """λ* < 1 somewhere: no allocation exists, and no method's run follows the path."""
    lam = certified(SHORT)["lambda_opt"].value
    assert np.nanmin(lam) < 1
    r = run(method, SHORT)
    assert r.peak_position_error > 10 * MM
    assert r.saturated_time > 0


def test_p5_falls_back_to_least_utilisation_where_its_qp_is_infeasible():
    plan = build_samples(scale_limits(paper(), SHORT), 20.0)
    ff = feed_forward(plan, DEFAULT_METHOD)
    u = series(plan, ["u_opt"])["u_opt"].value
    assert np.array_equal(ff.fallback, u > 1 + 1e-9)
    util = np.max(np.abs(np.hstack(ff.torques)) / np.concatenate(plan.tau_max), axis=1)
    assert np.allclose(util[ff.fallback], u[ff.fallback], rtol=1e-6)
    assert (util[~ff.fallback] <= 1 + 1e-7).all()


def test_feedback_helps():
    """Without PD the exact feed-forward drifts off the path; with it the error is 10× less."""
    open_loop = simulate(paper(1.0), DEFAULT_METHOD, 1.0, gains=Gains(kp=0, kd=0), **QUICK)
    closed = run(DEFAULT_METHOD, 1.0, 1.0)
    assert open_loop.peak_position_error > 10 * closed.peak_position_error
    half = open_loop.t.size // 2
    assert open_loop.position_error[half:].max() > 2 * open_loop.position_error[:half].max()


@pytest.mark.slow
def test_whole_circle_at_the_scenarios_rate():
    """The paper circle (10 s), 100 Hz, 2 ms: the figures the notebook and README quote."""
    p5 = run(DEFAULT_METHOD, 1.0, None, 100.0, 0.002)
    assert p5.peak_position_error < 1 * MM and p5.saturated.sum() == 0
    c = certified(BAND, None, 100.0)
    assert c["lambda_opt"].certified.all() and (c["K1"].value < 1).any()
    p5b, k1b = run(DEFAULT_METHOD, BAND, None, 100.0, 0.002), run("K1", BAND, None, 100.0, 0.002)
    assert p5b.peak_position_error < 1 * MM and p5b.saturated.sum() == 0
    assert k1b.saturated.sum() > 0 and k1b.peak_position_error > 1 * MM


@pytest.mark.slow
@pytest.mark.parametrize("method,scale", [(DEFAULT_METHOD, 1.0), ("K1", BAND)])
def test_halving_the_step_converges(method, scale):
    coarse = run(method, scale, None, 100.0, 0.002)
    fine = run(method, scale, None, 100.0, 0.001)
    assert abs(coarse.peak_position_error - fine.peak_position_error) < CONVERGENCE
    assert np.max(np.abs(coarse.position_error - fine.position_error)) < CONVERGENCE


# --- bad input ------------------------------------------------------------------------------

def test_bad_input_raises_the_projects_error():
    with pytest.raises(ScenarioError, match="unknown method 'nope'"):
        check_method("nope")
    assert methods()[0] == DEFAULT_METHOD and "K1" in methods()
    for scale in (0, -1.0, float("nan"), float("inf"), True):
        with pytest.raises(ScenarioError, match="scale"):
            scale_limits(paper(), scale)
    for text in ("1", "a,b", "1,2,3", "-1,1", "1,nan", "inf,1", ""):
        with pytest.raises(ScenarioError, match="--gains"):
            parse_gains(text)
    assert parse_gains("30, 0.25") == Gains(kp=30.0, kd=0.25)
    with pytest.raises(ScenarioError, match="step"):
        simulate(paper(0.1), step=0.0)
    with pytest.raises(ScenarioError, match="too long for the gains"):
        simulate(paper(0.1), rate=20.0, step=0.05)


def test_scaled_limits_scale_every_joint():
    s = scale_limits(paper(), 0.5)
    for a, b in zip(paper().arms, s.arms, strict=True):
        assert np.allclose(np.asarray(b.torque_limit), 0.5 * np.asarray(a.torque_limit))


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    from allocator.cli import main

    code = main(["simulate", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("args", [("--method", "nope"), ("--scale-limits", "0"),
                                  ("--scale-limits", "abc"), ("--gains", "1"),
                                  ("--gains=-1,2",), ("--step", "0"), ("--step", "1")])
def test_cli_bad_input_is_one_line_and_writes_nothing(args, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = _cli(capsys, str(PAPER), *args, "--rate", "20", "--out", str(out))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("allocator: error: ")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_writes_csv_and_png(tmp_path, capsys):
    short = tmp_path / "short.toml"
    text = PAPER.read_text().replace("duration = 10.0", "duration = 1.0").replace(
        'urdf = "robots/', f'urdf = "{ROOT / "problems" / "robots"}/')
    short.write_text(text)
    code, out, err = _cli(capsys, str(short), "--rate", "20", "--step", "0.005", "--method",
                          "K1", "--scale-limits", str(BAND), "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert "peak position error" in out and "saturated" in out
    table = read_csv(tmp_path / "o" / "simulate.csv")
    r = simulate(load_scenario(short), "K1", BAND, rate=20.0, step=0.005)
    assert np.array_equal(table["position_error"], r.position_error)
    assert np.array_equal(table["util_before_arm2"], r.utilisation_before[:, 1])
    assert np.array_equal(table["saturated_joints"], r.saturated)
    assert table["saturated_joints"].max() > 0
    png = (tmp_path / "o" / "simulate.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"{r.peak_position_error * 1e3:.4g} mm" in out


@pytest.mark.slow
def test_two_pandas_in_space_track():
    """Spatial welds (d = 6, redundant 7-joint arms): P5's run tracks, nothing saturates."""
    from .problems import load_spatial

    s = load_spatial("dual_panda_box")
    s = dataclasses.replace(s, trajectory=dataclasses.replace(s.trajectory, duration=1.0))
    r = simulate(s, DEFAULT_METHOD, rate=20.0)
    assert r.peak_position_error < 1e-2 * MM and r.saturated.sum() == 0
    assert r.weld_gap.max() < 1e-9 and r.peak_orientation_error < 1e-5


# --- the saturated time, counted independently -------------------------------------------
#
# saturated_time = the integrator step × the number of integrator steps whose start has a
# joint beyond its limit before clipping, |τ_j| > τ_max,j (1 + 1e-9). The references below
# write that definition out: τ_max from the scenario's limits × scale, and the torque of the
# law τ = τ_ff + K_p (q^d − q) + K_d (q̇^d − q̇) from the state each step starts from.

SATURATION_SHARE = 1e-9  # the module's stated tolerance (SATURATION_TOL)
FREE = 3  # free joints of each paper arm (joint2, joint3, joint4)


def _limits(scenario, scale: float) -> np.ndarray:
    """τ_max of every joint, arms stacked, at limits × ``scale`` [N·m]."""
    return np.concatenate([np.broadcast_to(np.asarray(a.torque_limit, float) * scale, (FREE,))
                           for a in scenario.arms])


def _instrumented(monkeypatch, scenario, method: str, scale: float, rate: float, step: float):
    """simulate, with every integrator step's start logged: (h, a joint saturated)."""
    import allocator.check.simulate as module

    tau_max, gains = _limits(scenario, scale), Gains()
    log: list[tuple[float, bool]] = []
    original = module._Team.step

    def step_logged(self, k, s0, ds, h):
        ref, tau_ff = self.plan.at(k, s0)
        n = tau_max.size
        q, dq = self.data.qpos[self.qadr], self.data.qvel[self.vadr]
        raw = tau_ff + gains.kp * (ref[:n] - q) + gains.kd * (ref[n:] - dq)  # the law
        log.append((h, bool(np.any(np.abs(raw) > tau_max * (1 + SATURATION_SHARE)))))
        return original(self, k, s0, ds, h)

    monkeypatch.setattr(module._Team, "step", step_logged)
    r = simulate(scenario, method, scale, rate=rate, step=step)
    n_sub = round(float(np.max(np.diff(r.t))) / r.step)
    assert len(log) == (r.t.size - 1) * n_sub  # every step was seen
    return r, log, n_sub


@pytest.mark.parametrize("case, method, scale, duration", [
    ("some", DEFAULT_METHOD, 0.7, 2.5),  # P5 short of its QP around t ≈ 1 s
    ("none", DEFAULT_METHOD, 1.0, 1.0),
    ("all", DEFAULT_METHOD, 0.05, 0.25),  # τ' alone is 10 × the limits
])
def test_saturated_time_counts_the_steps_that_start_saturated(monkeypatch, case, method,
                                                              scale, duration):
    from allocator.check.simulate import SATURATION_TOL

    assert SATURATION_TOL == SATURATION_SHARE
    r, log, n_sub = _instrumented(monkeypatch, paper(duration), method, scale, 20.0, 0.005)
    assert n_sub == 10  # steps between samples: the check is finer than the samples
    count = sum(sat for _, sat in log)
    assert r.saturated_time == pytest.approx(sum(h for h, sat in log if sat), rel=1e-12,
                                             abs=0.0)
    assert r.saturated_time == pytest.approx(r.step * count, rel=1e-9, abs=0.0)
    if case == "some":
        assert 0 < count < len(log)
        # not whole sample intervals: some interval has steps of both kinds
        per_interval = np.array([s for _, s in log]).reshape(-1, n_sub).sum(axis=1)
        assert ((per_interval > 0) & (per_interval < n_sub)).any()
    elif case == "none":
        assert count == 0 and r.saturated_time == 0.0
        assert r.peak_utilisation <= 1.0
    else:
        assert count == len(log)
        assert r.saturated_time == pytest.approx(r.t[-1] - r.t[0], rel=1e-9)
        assert r.saturated_time == pytest.approx(duration, rel=1e-9)


def test_saturated_time_from_the_published_samples_at_one_step_per_sample():
    """Step = sample period: each step starts at a sample, whose torque the run reports.

    Only the public outputs: saturated_time = step × the samples k < S − 1 whose worst
    utilisation before clipping, max_j |τ_j| / τ_max,j, exceeds 1 + 1e-9.
    """
    rate = 200.0  # [Hz]: one 5 ms step per sample interval
    r = simulate(paper(1.25), "K0", 1.0, rate=rate, step=1 / rate)
    assert round(float(np.max(np.diff(r.t))) / r.step) == 1
    assert r.step == pytest.approx(1 / rate, rel=1e-9)
    worst = r.utilisation_before.max(axis=1)[:-1]  # the last sample starts no step
    assert np.min(np.abs(worst - (1 + SATURATION_SHARE))) > 1e-9  # no start on the edge
    starts = int(np.sum(worst > 1 + SATURATION_SHARE))
    assert 0 < starts < worst.size
    assert r.saturated_time == pytest.approx(r.step * starts, rel=1e-9, abs=0.0)
