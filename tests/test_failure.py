"""P7: the survivors' λ* when one arm fails, against independent formulations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linprog

from allocator.methods.failure import failure_study, failure_summary
from allocator.programs.failure import build_p7, drop_arm, limp_load
from allocator.programs.load import build_p4
from allocator.sample import Samples
from allocator.solvers.dispatch import solve
from allocator.spatial import grasp_matrix

EVERY = 50  # every 50th sample of the paper's 1001: 21 instants, fast


@pytest.fixture(scope="module")
def few(paper_samples) -> Samples:
    S = paper_samples
    k = np.arange(0, len(S), EVERY)
    return Samples(t=S.t[k], wrench_object=S.wrench_object[k], grasp_offsets=S.grasp_offsets[k],
                   jacobians=tuple(J[k] for J in S.jacobians),
                   tau_bias=tuple(b[k] for b in S.tau_bias), tau_max=S.tau_max,
                   arm_names=S.arm_names)


@pytest.fixture(scope="module")
def study(few):
    return failure_study(few)


def _linprog_p7(S: Samples, k: int, j: int, load: np.ndarray) -> float:
    """Max λ s.t. Σ_{i≠j} G_i h_i + G_j h_j = λ h_o^d, |τ'_i + J_iᵀ h_i| ≤ τ_max,i, by hand."""
    d, keep = S.d, [i for i in range(S.n_arms) if i != j]
    n = len(keep) * d + 1
    A_eq = np.zeros((d, n))
    for c, i in enumerate(keep):
        A_eq[:, c * d:(c + 1) * d] = grasp_matrix(S.grasp_offsets[k, i], d)
    A_eq[:, -1] = -S.wrench_object[k]
    b_eq = -grasp_matrix(S.grasp_offsets[k, j], d) @ load
    rows, rhs = [], []
    for c, i in enumerate(keep):
        J, b, tm = S.jacobians[i][k], S.tau_bias[i][k], S.tau_max[i]
        for sgn in (1.0, -1.0):
            R = np.zeros((J.shape[1], n))
            R[:, c * d:(c + 1) * d] = sgn * J.T
            rows.append(R)
            rhs.append(tm - sgn * b)
    cost = np.zeros(n)
    cost[-1] = -1.0
    res = linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(None, None)] * (n - 1) + [(0, None)], method="highs-ipm")
    assert res.status == 0
    return -res.fun


def test_release_equals_p4_on_the_reduced_team(few, study):
    for j, name in enumerate(few.arm_names):
        red = drop_arm(few, j)  # P4 of the reduced team, by another backend
        ref = np.array([solve(build_p4(red[k]), "clarabel").value for k in range(len(few))])
        via_p7 = np.array([solve(build_p7(few[k], j, "release"), "highs").value
                           for k in range(len(few))])
        np.testing.assert_allclose(study.columns[f"lambda_release_{name}"], ref, rtol=1e-6)
        np.testing.assert_allclose(via_p7, ref, rtol=1e-6)


def test_release_is_below_the_full_team(few, study):
    from allocator.fast.batch import batch_metrics

    lam_full = batch_metrics(few).lambda_opt
    for name in few.arm_names:
        assert np.all(study.columns[f"lambda_release_{name}"] <= lam_full * (1 + 1e-9))


def test_limp_load_makes_the_arm_torque_free(few):
    for j in range(few.n_arms):
        limp = limp_load(few, j)
        assert limp.defined.all() and limp.reason == ""
        tau = few.tau_bias[j] + np.einsum("sdn,sd->sn", few.jacobians[j], limp.wrench)
        np.testing.assert_allclose(tau, 0.0, atol=1e-10)


def test_limp_equals_a_hand_built_lp(few, study):
    for j, name in enumerate(few.arm_names):
        load = limp_load(few, j).wrench
        ref = np.array([_linprog_p7(few, k, j, load[k]) for k in range(len(few))])
        np.testing.assert_allclose(study.columns[f"lambda_limp_{name}"], ref, rtol=1e-6)
        via_program = [solve(build_p7(few[k], j, "limp", load[k]), "highs").value
                       for k in range(0, len(few), 5)]
        np.testing.assert_allclose(via_program, ref[::5], rtol=1e-6)


def test_certificates_balance_the_object_plus_the_failed_arm(few, study):
    for j, name in enumerate(few.arm_names):
        for mode in ("release", "limp"):
            cert = study.certifications[f"{mode}_{name}"]
            lam = study.columns[f"lambda_{mode}_{name}"]
            assert np.array_equal(cert.certified, lam >= 1 - 1e-9)  # the paper team survives
            load = np.zeros((len(few), few.d)) if mode == "release" else limp_load(few, j).wrench
            h = cert.wrenches  # survivors at scale 1
            keep = [i for i in range(few.n_arms) if i != j]
            net = sum(np.einsum("sab,sb->sa", np.stack([grasp_matrix(r, 3)
                                                       for r in few.grasp_offsets[:, i]]),
                                h[:, c]) for c, i in enumerate(keep))
            net = net + np.einsum("sab,sb->sa", np.stack([grasp_matrix(r, 3)
                                                          for r in few.grasp_offsets[:, j]]), load)
            np.testing.assert_allclose(net, few.wrench_object, atol=1e-7)
            assert np.all(cert.worst_utilisation <= 1 + 1e-6)


def test_a_failure_the_team_cannot_survive_is_reported(few):
    weak = dataclasses.replace(few, tau_max=tuple(0.3 * t for t in few.tau_max))
    summary = failure_summary(failure_study(weak))
    for mode in ("release", "limp"):
        assert summary[mode]["survives"] is False
        arms = summary[mode]["arms"].values()
        # None: P7 infeasible at some sample, worse than any λ* < 1
        rank = [(-np.inf if a["min_lambda"] is None else a["min_lambda"]) for a in arms]
        worst = summary[mode]["worst_arm"]
        lam = summary[mode]["arms"][worst]["min_lambda"]
        assert (-np.inf if lam is None else lam) == min(rank) < 1


def test_limp_is_refused_for_a_non_square_jacobian(few):
    S = few
    J = S.jacobians[0]
    extra = np.concatenate([J, J[:, :, :1]], axis=2)  # a 4th joint: J is 3×4
    odd = dataclasses.replace(
        S, jacobians=(extra,) + S.jacobians[1:],
        tau_bias=(np.concatenate([S.tau_bias[0], S.tau_bias[0][:, :1]], axis=1),) +
        S.tau_bias[1:], tau_max=(np.concatenate([S.tau_max[0], [1.0]]),) + S.tau_max[1:])
    limp = limp_load(odd, 0)
    assert not limp.defined.any() and "3×4" in limp.reason and "\n" not in limp.reason
    st = failure_study(odd)
    assert np.isnan(st.columns[f"lambda_limp_{S.arm_names[0]}"]).all()
    assert st.reasons[f"lambda_limp_{S.arm_names[0]}"] == limp.reason
    summary = failure_summary(st)
    assert summary["limp"]["arms"][S.arm_names[0]]["min_lambda"] is None
    assert summary["limp"]["worst_arm"] != S.arm_names[0]
