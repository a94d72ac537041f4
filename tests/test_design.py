"""The design programs on a reduced paper problem.

Each matches or beats its brute-force baseline, the numeric pipeline confirms each
optimum, and the two time-scaling methods agree.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from allocator.arms.states import build_samples, load_arms, task_rows
from allocator.arms.symbolic import symbolic_arm
from allocator.design.goals import design
from allocator.design.grasp.optimise import evaluate_grasp, grid_search, optimise_grasps
from allocator.design.grasp.variables import grasp_design
from allocator.design.nlp import (
    arm_sample_function,
    condition_frobenius,
    conditioning_rows,
    motion_parameters,
    object_wrenches,
)
from allocator.design.period import (
    min_capability,
    shortest_period,
    shortest_period_nlp,
    time_scaled,
)
from allocator.design.samples import capability_series, cycle_scenario, distinct_samples
from allocator.errors import AllocatorError, Infeasible
from allocator.scene.scenario import TrajectorySpec, load_scenario, rpy_matrix
from allocator.scene.trajectory import object_motion

PER_CYCLE = 10  # design samples per cycle of the reduced problem
FREE = ("arm1", "arm2")  # arms whose grasps move

# Tolerances, one table: IPOPT's optimum against the numeric pipeline at the same grasp
# (IK to 1e-11, HiGHS LPs), and the bisection's relative bracket.
TOL = {"nlp_vs_numeric": 1e-6, "beats_grid": 1e-9, "period_rel": 1e-5, "residual": 1e-9}


@pytest.fixture(scope="module")
def reduced(paper_scenario):
    """The paper's scenario over one cycle at 4 Hz (21 samples): cheap full trajectories."""
    tr = dataclasses.replace(paper_scenario.trajectory, duration=5.0, sample_rate=4.0)
    return dataclasses.replace(paper_scenario, trajectory=tr)


@pytest.fixture(scope="module")
def grasp_grid(reduced):
    d = grasp_design(reduced, FREE)
    return grid_search(cycle_scenario(reduced, PER_CYCLE), d, points=5)


# --- the pieces -------------------------------------------------------------------------


def test_grasp_edges_of_the_paper(paper_scenario):
    d = grasp_design(paper_scenario)
    assert [(e.name, e.normal_axis, e.side, e.slide_axes) for e in d.edges] == [
        ("arm1", 0, 1.0, (2,)), ("arm2", 2, -1.0, (0,)), ("arm3", 0, -1.0, (2,)),
        ("arm4", 2, 1.0, (0,))]
    assert np.allclose(d.bounds()[1], [0.075, 0.1, 0.075, 0.1])
    assert np.array_equal(d.of(paper_scenario), np.zeros(4))
    moved = d.apply(paper_scenario, [0.01, -0.02, 0.03, -0.04])
    assert np.allclose(moved.arms[1].grasp_point, [-0.02, 0.0, -0.075])
    assert np.array_equal(d.of(moved), [0.01, -0.02, 0.03, -0.04])


@pytest.mark.parametrize("point, rpy, why", [([0.05, 0.0, 0.0], [0, 180, 0], "not on a face"),
                                              ([0.1, 0.0, 0.075], [0, 135, 0], "on a corner")])
def test_grasp_off_an_edge_is_refused(paper_scenario, point, rpy, why):
    arms = list(paper_scenario.arms)
    arms[0] = dataclasses.replace(arms[0], grasp_point=np.array(point),
                                  grasp_rpy_deg=np.array(rpy, float))
    with pytest.raises(AllocatorError, match=why):
        grasp_design(dataclasses.replace(paper_scenario, arms=tuple(arms)), ("arm1",))


def test_a_corner_grasp_belongs_to_the_face_it_approaches(paper_scenario):
    """A corner grasp is on the face the gripper approaches.

    arm1 approaches along −x (grasp rpy pitch 180°): at the corner (0.1, 0.075) it holds
    the right edge and slides along z.
    """
    arms = list(paper_scenario.arms)
    arms[0] = dataclasses.replace(arms[0], grasp_point=np.array([0.1, 0.0, 0.075]))
    e = grasp_design(dataclasses.replace(paper_scenario, arms=tuple(arms)), ("arm1",)).edges[0]
    assert (e.normal_axis, e.side, e.slide_axes) == (0, 1.0, (2,))


def test_arm_sample_constraints_vanish_on_the_numeric_states(reduced):
    """The NLP's constraints are the numeric pipeline's equations.

    IK, J q̇ = v and J q̈ + J̇ q̇ = a hold at the pipeline's states, and τ', J, r equal
    its numbers.
    """
    sc = cycle_scenario(reduced, PER_CYCLE)
    S = build_samples(sc)
    P = motion_parameters(object_motion(sc.trajectory))
    for i, (arm, spec) in enumerate(zip(load_arms(sc), sc.arms, strict=True)):
        f = arm_sample_function(symbolic_arm(arm, sc.gravity), task_rows(sc))
        grasp = np.concatenate([spec.grasp_point, rpy_matrix(spec.grasp_rpy_deg).ravel("F")])
        for k in range(len(S)):
            x = np.concatenate([S.q[i][k], S.dq[i][k], S.ddq[i][k]])
            e, tau, J, r = (np.array(v).ravel() for v in f(x, grasp, P[:, k]))
            assert np.abs(e).max() < TOL["residual"]
            assert np.allclose(tau, S.tau_bias[i][k], atol=1e-10)
            assert np.allclose(J, S.jacobians[i][k].ravel("F"), atol=1e-12)
            assert np.allclose(r, S.grasp_offsets[k, i], atol=1e-15)
        # and a perturbed state violates them
        x[0] += 1e-3
        assert np.abs(np.array(f(x, grasp, P[:, -1])[0])).max() > 1e-5


def test_conditioning_rows_state_the_frobenius_condition_number():
    import casadi as cs

    rng = np.random.default_rng(3)
    Jsym = cs.SX.sym("J", 3, 3)
    rows = cs.Function("rows", [Jsym], [conditioning_rows(Jsym, 20.0)])
    inside = 0
    for _ in range(300):
        J = rng.normal(size=(3, 3)) @ np.diag(rng.uniform(0.01, 1, 3))
        ok = bool(np.all(np.array(rows(J)) >= 0))
        assert ok == (condition_frobenius(J) <= 20.0)
        inside += ok
    assert 10 < inside < 290  # both sides of the bound were tried


def test_time_scaling_keeps_the_path_and_scales_the_rates(reduced):
    sc = cycle_scenario(reduced, PER_CYCLE)
    fast = time_scaled(sc, 1.25)  # κ = 4
    m0, m1 = object_motion(sc.trajectory), object_motion(fast.trajectory)
    assert m0.t.size == m1.t.size
    assert np.allclose(m1.position, m0.position, atol=1e-15)
    assert np.allclose(m1.velocity, 4 * m0.velocity) and np.allclose(m1.accel, 16 * m0.accel)
    h0, h1 = object_wrenches(sc, m0), object_wrenches(fast, m1)
    h_g = object_wrenches(sc, dataclasses.replace(m0, accel=0 * m0.accel))
    assert np.allclose(h1, h_g + 16 * (h0 - h_g))
    S0, S1 = build_samples(sc), build_samples(fast)
    assert np.allclose(S1.q[0], S0.q[0]) and np.allclose(S1.dq[0], 4 * S0.dq[0])


# --- grasp placement ----------------------------------------------------------------------


@pytest.mark.parametrize("metric", ["lambda", "K1"])
def test_grasp_nlp_beats_the_grid_and_the_pipeline_agrees(reduced, grasp_grid, metric):
    """IPOPT matches or beats the 5 × 5 grid, and the numeric pipeline agrees with it.

    IPOPT starts only from the scenario's grasp (no grid start); the grid is at the
    same samples; the numeric pipeline at IPOPT's grasp gives IPOPT's value.
    """
    r = optimise_grasps(reduced, FREE, metric, per_cycle=PER_CYCLE, grid=grasp_grid,
                        n_grid_starts=0, n_random=0, refine=0)
    grid_z, grid_best = grasp_grid.best(metric)
    assert np.isfinite(grid_best)
    assert r.value >= grid_best - TOL["beats_grid"]
    assert abs(r.value - r.value_numeric) <= TOL["nlp_vs_numeric"]
    assert r.value > r.value_before + 1e-3
    lo, hi = r.design.bounds()
    assert np.all(r.z >= lo - 1e-12) and np.all(r.z <= hi + 1e-12)
    # the optimised scenario reproduces IPOPT's joint angles at the design samples
    ev = evaluate_grasp(cycle_scenario(r.scenario, PER_CYCLE), r.design, r.z)
    for name, q in r.q.items():
        i = [a.name for a in reduced.arms].index(name)
        assert np.allclose(ev.samples.q[i], q, atol=1e-7)


def test_grasp_with_angles_beats_its_multistart_baseline(reduced):
    """With the grasp angle free too (2 variables, one arm), IPOPT beats a 7 × 7 grid."""
    d = grasp_design(reduced, ("arm2",), angle_max_deg=20.0)
    grid = grid_search(cycle_scenario(reduced, PER_CYCLE), d, points=7, metrics=("lambda",))
    r = optimise_grasps(reduced, ("arm2",), "lambda", per_cycle=PER_CYCLE, angle_max_deg=20.0,
                        grid=grid, n_grid_starts=1, n_random=1, refine=0)
    assert r.value >= grid.best("lambda")[1] - TOL["beats_grid"]
    assert abs(r.value - r.value_numeric) <= TOL["nlp_vs_numeric"]
    assert r.labels == ("arm2.x [m]", "arm2.θ [rad]")


# --- time scaling -------------------------------------------------------------------------


@pytest.mark.parametrize("metric", ["lambda", "K1"])
def test_period_bisection_and_casadi_agree(reduced, metric):
    b = shortest_period(reduced, metric, per_cycle=PER_CYCLE, rtol=1e-8, coarse=None)
    n = shortest_period_nlp(reduced, metric, per_cycle=PER_CYCLE)
    assert b.monotone
    assert abs(n.period - b.period) <= TOL["period_rel"] * b.period
    lo, hi = b.bracket
    sc = cycle_scenario(reduced, PER_CYCLE)
    assert min_capability(sc, hi, metric) >= 1 > min_capability(sc, lo, metric)
    assert abs(n.value_numeric - 1) < 1e-6  # the NLP's period is on the boundary


@pytest.fixture(scope="module")
def line(reduced):
    """The paper's arms carrying the plate 7 cm along a diagonal line, 11 samples."""
    tr = TrajectorySpec(kind="line", duration=2.0, sample_rate=5.0,
                        start=np.array([0.32, 0.0, 0.33]), end=np.array([0.38, 0.0, 0.37]))
    return dataclasses.replace(reduced, trajectory=tr)


def test_line_duration_bisection_and_casadi_agree(line):
    b = shortest_period(line, "lambda", per_cycle=11, rtol=1e-8, coarse=None)
    n = shortest_period_nlp(line, "lambda", per_cycle=11)
    assert b.monotone and b.period < 2.0
    assert abs(n.period - b.period) <= TOL["period_rel"] * b.period


def test_statically_infeasible_task_has_no_period(line):
    """K1 < 1 on this line even at rest: no speed is slow enough, and that is reported."""
    S = build_samples(time_scaled(line, 2.0e6))
    assert capability_series(S, "K1").min() < 1
    with pytest.raises(Infeasible, match="infeasible at any speed"):
        shortest_period(line, "K1", per_cycle=11, coarse=None)


def test_period_coarse_stage_does_not_change_the_answer(reduced):
    a = shortest_period(reduced, "lambda", per_cycle=2 * PER_CYCLE, coarse=None)
    b = shortest_period(reduced, "lambda", per_cycle=2 * PER_CYCLE, coarse=PER_CYCLE)
    assert abs(a.period - b.period) <= 2e-6 * a.period


# --- the front door -----------------------------------------------------------------------


def test_design_writes_a_loadable_scenario_and_summary(reduced, tmp_path):
    r = design(reduced, "grasp", out=tmp_path, arms=("arm1",), per_cycle=PER_CYCLE,
               grid_points=5, n_random=0)
    toml = tmp_path / "paper_omx4_grasp.toml"
    again = load_scenario(toml)
    assert np.allclose(again.arms[0].grasp_point[2], r.details.z[0])
    assert np.array_equal(again.arms[1].grasp_point, reduced.arms[1].grasp_point)
    assert (tmp_path / "paper_omx4_grasp_summary.md").read_text().startswith("Design 'grasp'")
    assert r.numbers["after"]["min_lambda"] == pytest.approx(r.details.full_after["lambda"])
    assert r.numbers["after"]["min_lambda"] > r.numbers["before"]["min_lambda"]
    assert "min λ*" in r.summary()


def test_design_period_goal(reduced):
    r = design(reduced, "period", metric="K1", per_cycle=PER_CYCLE)
    T = r.details.period
    assert abs(r.numbers["details"]["period_nlp_s"] - T) <= TOL["period_rel"] * T
    assert r.after.trajectory.duration == pytest.approx(reduced.trajectory.duration * T / 5.0)


@pytest.mark.parametrize("goal, metric, why", [("shape", "lambda", "goal must be"),
                                                ("grasp", "K2", "metric must be"),
                                                ("posture", "K1", "maximises λ")])
def test_design_refuses_bad_requests(reduced, goal, metric, why):
    with pytest.raises(AllocatorError, match=why):
        design(reduced, goal, metric=metric)


def test_a_goal_is_one_entry_of_the_registry(reduced, monkeypatch):
    """A goal registered in `GOALS` alone is run by `design` and offered by the CLI."""
    from allocator.cli import build_parser
    from allocator.design.goals import GOALS, Goal, SummaryRow

    calls = []

    def run(scenario, metric, rule, options):
        calls.append((metric, rule, options))
        return dataclasses.replace(scenario, trajectory=dataclasses.replace(
            scenario.trajectory, duration=2 * scenario.trajectory.duration))

    toy = Goal(name="slower", doc="twice the duration", run=run, after=lambda s, d: d,
               summary=lambda s, d, m, r, c: ({"factor": 2.0},
                                              [SummaryRow("factor", "1", "2", "-")]),
               metrics=("K1",))
    monkeypatch.setitem(GOALS, "slower", toy)
    r = design(reduced, "slower", metric="K1", option=3)
    assert calls == [("K1", "prop", {"option": 3})]
    assert r.after.name == f"{reduced.name}_slower_K1"
    assert r.after.trajectory.duration == 2 * reduced.trajectory.duration
    assert r.rows[-1] == SummaryRow("factor", "1", "2", "-")
    assert r.numbers["details"] == {"factor": 2.0}
    lam = [row for row in r.rows if row.quantity == "min λ*"][0]  # two cycles, the same law
    assert lam.before == lam.after != "—"
    with pytest.raises(AllocatorError, match="slower design maximises K1"):
        design(reduced, "slower")
    assert build_parser().parse_args(["design", "x.toml", "--goal", "slower"]).goal == "slower"


def test_distinct_samples_hold_every_point_of_a_repeating_circle(reduced):
    one = distinct_samples(reduced)
    assert len(build_samples(one)) == 20
    full, cut = (capability_series(build_samples(s)) for s in (reduced, one))
    assert np.allclose(full[:20], cut, atol=1e-10) and np.isclose(full[20], full[0])
    line = dataclasses.replace(reduced, trajectory=dataclasses.replace(
        reduced.trajectory, sample_rate=4.1))  # 20.5 samples per period: not repeating
    assert distinct_samples(line) is line
