"""The constraint blocks: what each program stacks, filled alike on both engines.

- Every entry that changes from sample to sample is one a block lists (`dynamic`): a warm
  engine's sparsity pattern, fixed before the first sample, covers every sample.
- A chunk of samples filled at once holds, instance by instance, the program the
  reference engine builds from that one sample.
- The torque block takes per-sample asymmetric ranges: lo ≤ τ' + Jᵀh ≤ hi is the
  symmetric range ±(hi − lo)/2 about τ' − (hi + lo)/2, so λ* must equal that of the
  shifted problem; P5's u* with a range is checked against its own definition by
  bisection (feasible just above, infeasible just below).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from allocator.errors import AllocatorError, SolverFailed
from allocator.programs import joint, load
from allocator.programs.blocks import Torque
from allocator.programs.stacked import Team, closed_forms, stack, team_of
from allocator.solvers.dispatch import solve

from .problems import random_trajectory

PROGRAMS = {
    "P0": joint.P0Data, "P1": joint.P1Data, "P2": joint.P2Data,
    "P2_free": lambda team, size: joint.P2Data(team, size, alpha_nonneg=False),
    "P3_free": joint.P3Data, "P4": load.P4Data, "P5": load.P5Data,
}


def _filled(build, samples, k=None):
    team, st = team_of(samples), stack(samples)
    if k is not None:  # sample k alone
        st = st.rows(slice(k, k + 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        cf = closed_forms(st, team)
    lp = build(team, len(st))
    lp.fill(st, cf)
    return lp


@pytest.mark.parametrize("name", list(PROGRAMS))
@pytest.mark.parametrize("d", [3, 6])
def test_only_the_listed_entries_change_from_sample_to_sample(name, d):
    samples = random_trajectory(3, 3, d, 12)
    lp = _filled(PROGRAMS[name], samples)
    changed = np.flatnonzero(np.any(lp.A2 != lp.A2[:1], axis=0))
    assert changed.size > 0  # the samples differ, so do some entries
    assert set(changed) <= set(lp.dynamic()), name
    assert lp.pattern.reshape(-1)[changed].all()


@pytest.mark.parametrize("name", ["P2", "P3_free", "P4", "P5"])
def test_a_chunk_holds_each_samples_own_program(name):
    samples = random_trajectory(5, 3, 6, 6)
    lp = _filled(PROGRAMS[name], samples)
    one = PROGRAMS[name](team_of(samples), 1)
    for k in range(len(samples)):
        ref = _filled(PROGRAMS[name], samples, k)
        np.testing.assert_array_equal(lp.A[k], ref.A[0])
        np.testing.assert_array_equal(lp.bl[k], ref.bl[0])
        np.testing.assert_array_equal(lp.bu[k], ref.bu[0])
    assert one.m == lp.m and one.n == lp.n


def _ranged(samples, seed):
    """Per-sample, per-joint ranges lo < 0 < hi of different widths on each side."""
    rng = np.random.default_rng(seed)
    team, st = team_of(samples), stack(samples)
    S, J = len(st), team.n_total
    lo = -team.tau_max * rng.uniform(0.4, 1.6, (S, J))
    hi = team.tau_max * rng.uniform(0.4, 1.6, (S, J))
    return team, st, lo, hi


@pytest.mark.parametrize("d", [3, 6])
def test_an_asymmetric_range_is_the_symmetric_one_about_its_middle(d):
    samples = random_trajectory(11, 3, d, 8)
    team, st, lo, hi = _ranged(samples, 1)
    ranged = load.P4Data(team, len(st))
    ranged.fill(dataclasses.replace(st, tau_lower=lo, tau_upper=hi))
    lam, lam_shifted = [], []
    for k in range(len(st)):
        mid, half = (hi[k] + lo[k]) / 2, (hi[k] - lo[k]) / 2
        one = dataclasses.replace(st.rows(slice(k, k + 1)), bias=st.bias[k:k + 1] - mid)
        sym = load.P4Data(dataclasses.replace(team, tau_max=half), 1)
        sym.fill(one)
        lam.append(solve(ranged.program(k), "highs").value)
        lam_shifted.append(solve(sym.program(), "highs").value)
    np.testing.assert_allclose(lam, lam_shifted, rtol=1e-8)
    plain = load.P4Data(team, len(st))
    plain.fill(st)
    lam_plain = [solve(plain.program(k), "highs").value for k in range(len(st))]
    assert not np.allclose(lam, lam_plain, rtol=1e-3)  # the range matters


def test_a_ranged_u_star_is_the_least_feasible_scale():
    samples = random_trajectory(13, 3, 3, 5)
    team, st, lo, hi = _ranged(samples, 2)
    lp = load.P5Data(team, len(st))
    lp.fill(dataclasses.replace(st, tau_lower=lo, tau_upper=hi))
    u_col = int(lp.column("u")[0])
    for k in range(len(st)):
        sol = solve(lp.program(k), "highs")
        u = sol.value
        T, bias = lp.block(Torque).torque_map(lp, k)
        tau = bias + T @ sol.x
        assert np.all(tau <= u * hi[k] + 1e-7) and np.all(tau >= u * lo[k] - 1e-7)
        for scale, feasible in ((1 + 1e-4, True), (1 - 1e-4, False)):
            fixed = lp.program(k)
            lb, ub = fixed.lb.copy(), fixed.ub.copy()
            lb[u_col] = ub[u_col] = scale * u
            prog = dataclasses.replace(fixed, lb=lb, ub=ub)
            if feasible:
                assert solve(prog, "highs").value == pytest.approx(scale * u)
            else:
                with pytest.raises(SolverFailed) as e:
                    solve(prog, "highs")
                assert e.value.outcome == "infeasible"


def test_a_symmetric_range_given_per_sample_changes_nothing():
    samples = random_trajectory(17, 2, 6, 4)
    team, st = team_of(samples), stack(samples)
    S = len(st)
    for build in (load.P4Data, load.P5Data):
        a, b = build(team, S), build(team, S)
        a.fill(st)
        b.fill(dataclasses.replace(st, tau_lower=np.tile(-team.tau_max, (S, 1)),
                                   tau_upper=np.tile(team.tau_max, (S, 1))))
        np.testing.assert_array_equal(a.A, b.A)
        np.testing.assert_array_equal(a.bl, b.bl)
        np.testing.assert_array_equal(a.bu, b.bu)


def test_an_unknown_variable_is_named():
    team = Team.of([np.ones(3)], 3)
    with pytest.raises(AllocatorError, match="no variable 'q'"):
        load.P4Data(team, 1).column("q")


@pytest.mark.parametrize("d", [3, 6])
def test_p3_fixed_moment_rows_are_the_torques_of_its_point(d):
    """P3′'s torque rows at a fixed moment: τ' + k_i J_iᵀ h_o^d + J_iᵀ (0, α_i μ₀ + Σ w_iq E_q).

    At random (k, α, w) and a random hull (μ₀, E) the rows' value must be the joint torques
    written out from the samples, within the rows' bounds ±τ_max − τ' (the cell LP's
    numbers, `methods.consistent.layout.stack`, are these rows).
    """
    samples = random_trajectory(seed=11, n_arms=3, d=d, S=5)
    team, st = team_of(samples), stack(samples)
    lp = joint.P3FixedMoment(team, size=len(st))
    rng = np.random.default_rng(2)
    S, N = len(st), team.n_arms
    mu0, E = rng.normal(size=(S, 3)), rng.normal(size=(S, 2, 3))
    colk, cola, colw, lower, upper = lp.torque_rows(st, mu0, E)
    k, alpha, w = rng.uniform(0, 1, (S, N)), rng.uniform(0, 1, (S, N)), rng.normal(size=(S, N, 2))
    arm = team.arm_of_joint
    rows = colk * k[:, arm] + cola * alpha[:, arm] + np.einsum("sjq,sjq->sj", colw, w[:, arm])
    for s in range(S):
        for i in range(N):
            J = samples.jacobians[i][s]
            moment = alpha[s, i] * mu0[s] + w[s, i] @ E[s]  # (3,) world axes
            h = k[s, i] * samples.wrench_object[s]
            if d == 3:
                h = h + np.array([0.0, 0.0, moment[1]])
            else:
                h = h + np.concatenate([np.zeros(3), moment])
            np.testing.assert_allclose(rows[s, arm == i], J.T @ h, atol=1e-12)
    np.testing.assert_allclose(upper, team.tau_max - st.bias, atol=1e-14)
    np.testing.assert_allclose(lower, -team.tau_max - st.bias, atol=1e-14)
