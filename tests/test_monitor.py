"""The online monitor gives the reference path's metrics (build_pX + solve, closed forms)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from allocator import programs as pr
from allocator.errors import AllocatorError, SolverFailed, SolverNotFound
from allocator.fast.monitor import CapabilityMonitor
from allocator.methods.registry import METHODS
from allocator.programs.certify import certify_wrenches
from allocator.programs.closed_form import capability_k1, capability_p0, capability_p1
from allocator.sample import Sample
from allocator.scene.trajectory import ObjectState, object_motion
from allocator.solvers.dispatch import solve
from allocator.spatial import grasp_matrix

from .problems import random_team_sample

TOL = {  # one table: what is compared, and to what
    "closed_form": 1e-12,  # k_i of P0/P1 against programs.closed_form (same formula)
    "lp": 1e-6,  # K_alpha, λ*, u* against the reference (HiGHS on programs.build_pX)
    "feasibility": 1e-7,  # constraints of the monitor's own solutions
    "ik": 1e-8,  # q from the monitor's warm-started IK against states.build_samples [rad]
}
STRIDE = 5  # reference LPs at every 5th sample of the paper trajectory
BACKENDS = ["daqp", "highs"]  # the monitor's LP engines (batch.make_engine)
PROPERTY = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def reference(sample: Sample) -> dict[str, float]:
    """K_alpha, λ*, u* by the reference path: the programs as data, solved by HiGHS."""
    return {"K_alpha": solve(pr.build_p2(sample)).objective,
            "lambda_opt": solve(pr.build_p4(sample)).objective,
            "u_opt": solve(pr.build_p5_lp(sample)).objective}


def reference_outcomes(sample: Sample) -> dict[str, tuple[float, str]]:
    """The registry's (value, outcome) of K_alpha, λ*, u*.

    NaN infeasible, +inf unbounded; K_alpha infeasible where an arm cannot move itself.
    """
    out = {}
    for name in ("K_alpha", "lambda_opt", "u_opt"):
        r = METHODS[name].evaluate(sample)
        out[name] = (float(r.value), r.outcome)
    return out


def same_value(a: float, b: float, tol: float) -> bool:
    """Equal to tol (relative to max(1, |b|)), or both NaN, or both the same infinity."""
    if np.isnan(b) or np.isinf(b):
        return bool(np.isnan(a)) if np.isnan(b) else a == b
    return close(a, b, tol)


def close(a: float, b: float, tol: float) -> bool:
    return abs(a - b) <= tol * max(1.0, abs(b))


@pytest.fixture(scope="module")
def ticks(paper_samples):
    """The monitor run over every sample of the paper trajectory, in order (warm starts)."""
    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d, paper_samples.arm_names)
    return [mon.tick(paper_samples[k]) for k in range(len(paper_samples))]


@pytest.fixture(scope="module")
def references(paper_samples):
    return {k: reference(paper_samples[k]) for k in range(0, len(paper_samples), STRIDE)}


def test_closed_forms_equal_capability(paper_samples, ticks):
    k0, k1 = capability_p0(paper_samples), capability_k1(paper_samples)
    np.testing.assert_allclose([m.k0 for m in ticks], k0, rtol=TOL["closed_form"], atol=0)
    np.testing.assert_allclose([m.k1 for m in ticks], k1, rtol=TOL["closed_form"], atol=0)
    np.testing.assert_allclose([m.K0 for m in ticks], k0.sum(axis=1), rtol=TOL["closed_form"])
    np.testing.assert_allclose([m.K1 for m in ticks], k1.sum(axis=1), rtol=TOL["closed_form"])


def test_lps_equal_reference(ticks, references):
    for k, ref in references.items():
        for name, value in ref.items():
            assert close(getattr(ticks[k], name), value, TOL["lp"]), (k, name)


def test_p2_solution_is_p1_at_its_alpha(paper_samples, ticks):
    """At P2's optimum k_i is arm i's P1 value at the optimal α (α ≥ 0, Σα = 1)."""
    alpha = np.array([m.alpha_opt for m in ticks])
    beta = np.array([m.beta for m in ticks])
    assert alpha.min() >= -TOL["feasibility"]
    np.testing.assert_allclose(alpha.sum(axis=1), 1.0, atol=TOL["feasibility"])
    k1 = capability_p1(paper_samples, alpha, beta)
    np.testing.assert_allclose([m.k_alpha for m in ticks], k1, atol=TOL["lp"])
    assert all(m.K_alpha >= m.K1 - TOL["lp"] for m in ticks)  # P2 ≥ K1 with α = β


def test_allocations_are_evaluated_honestly(paper_samples, ticks):
    """u*'s allocation has worst utilisation u*, and agrees with certify.certify_wrenches."""
    for step in range(0, len(paper_samples), STRIDE):
        m, s = ticks[step], paper_samples[step]
        a = m.allocation
        assert close(a.worst_utilisation, m.u_opt, TOL["feasibility"])
        assert a.residual <= TOL["feasibility"] * max(1.0, np.linalg.norm(s.wrench_object))
        assert a.certified == (m.u_opt <= 1.0)
        for alloc, value, claim in ((a, m.u_opt, m.u_opt <= 1.0),
                                    (m.allocation_lambda, m.lambda_opt, None)):
            cert = certify_wrenches(pr.as_samples(s), alloc.wrenches[None], np.array([value]),
                                    claimed=None if claim is None else np.array([claim]))[0]
            np.testing.assert_allclose(alloc.utilisation, cert.utilisation, rtol=1e-12)
            for mine, theirs in zip(alloc.torques, cert.torques, strict=True):
                np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-15)
            assert abs(alloc.residual - cert.residual) <= 1e-12
            assert (alloc.claimed, alloc.certified) == (cert.claimed, cert.certified)
        lam = m.allocation_lambda
        assert lam.certified == (m.lambda_opt >= 1.0)  # self-supporting arms: λ* ≥ 1 certifies
        if m.lambda_opt >= 1.0:
            assert lam.worst_utilisation <= 1.0 + TOL["feasibility"]


@PROPERTY
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.sampled_from([3, 6]),
       st.sampled_from(BACKENDS))
def test_random_instances_equal_reference(seed, n_arms, d, backend):
    """Unrelated instances one after the other: the warm start must never leak a wrong answer."""
    first = random_team_sample(seed, n_arms, d)
    mon = CapabilityMonitor(first.tau_max, d, backend=backend)
    for k in range(3):
        s = first if k == 0 else random_team_sample(seed + k, n_arms, d, first.tau_max)
        ref = reference_outcomes(s)  # where the reference finds no optimum, neither does the tick
        m = mon.tick(s)
        for name, (value, outcome) in ref.items():
            assert m.status[name] == outcome, (name, m.status[name], outcome)
            assert same_value(getattr(m, name), value, TOL["lp"]), (name, getattr(m, name),
                                                                     value)
        np.testing.assert_allclose(m.k0, capability_p0(pr.as_samples(s))[0],
                                   rtol=TOL["closed_form"])


def test_joint_and_object_ticks_match_samples(paper_scenario, paper_samples, ticks):
    """From joint states or from the object's state (IK warm-started), the same metrics."""
    mon = CapabilityMonitor.from_scenario(paper_scenario)
    motion = object_motion(paper_scenario.trajectory)
    for k in range(0, 120):
        obj = ObjectState.from_motion(motion, k)
        t = float(motion.t[k])
        by_object = mon.tick_object(obj, t)
        for q, q_ref in zip(mon.joint_states, paper_samples.q, strict=True):
            np.testing.assert_allclose(q, q_ref[k], atol=TOL["ik"])
        by_joints = mon.tick_joints([q[k] for q in paper_samples.q],
                                    [v[k] for v in paper_samples.dq],
                                    [a[k] for a in paper_samples.ddq], obj, t)
        for m in (by_object, by_joints):
            for name in ("K0", "K1", "K_alpha", "lambda_opt", "u_opt"):
                assert close(getattr(m, name), getattr(ticks[k], name), TOL["lp"])


def test_failed_warm_solve_is_retried_cold(paper_samples):
    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d)
    mon.tick(paper_samples[0])

    class Failing:
        def update(self, **data):
            pass

        def solve(self):
            return np.zeros(mon.p4.data.n), 0.0, -4, {"iterations": 1}

    mon.p4._model = Failing()
    s = paper_samples[10]
    lam, _ = mon.lambda_opt(s)
    assert mon.p4.fallbacks == 1 and mon.p4._model is None  # settled by the cold HiGHS
    assert close(lam, reference(s)["lambda_opt"], TOL["lp"])
    assert close(mon.lambda_opt(paper_samples[11])[0],
                 reference(paper_samples[11])["lambda_opt"], TOL["lp"])


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_tick_is_nan_with_its_status_like_the_reference(backend):
    """One arm that cannot hold itself, with a task wrench it cannot use: P4 has no solution.

    The tick does not raise: λ* is NaN with status ``infeasible`` (the reference's
    outcome), u* is finite (P5 is always feasible) and above 1, nothing is certified.
    """
    s = Sample(wrench_object=np.array([0.0, 1.0, 0.0]), grasp_offsets=np.zeros((1, 3)),
               jacobians=(np.eye(3),), tau_bias=(np.array([0.0, 0.0, 3.0]),),
               tau_max=(np.ones(3),))
    with pytest.raises(SolverFailed) as e:
        solve(pr.build_p4(s))
    assert e.value.outcome == "infeasible"
    m = CapabilityMonitor(s.tau_max, 3, backend=backend).tick(s)
    assert np.isnan(m.lambda_opt) and m.status["lambda_opt"] == "infeasible"
    assert np.isnan(m.K_alpha) and m.status["K_alpha"] == "infeasible"
    assert m.status["u_opt"] == "optimal" and m.u_opt == pytest.approx(3.0, rel=1e-9)
    assert not m.allocation.certified and not m.allocation_lambda.certified
    lam, h = CapabilityMonitor(s.tau_max, 3, backend=backend).lambda_opt(s)
    assert np.isnan(lam) and np.isnan(h).all()


def test_bad_inputs_raise(paper_samples, paper_scenario):
    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d)
    s = paper_samples[0]
    with pytest.raises(AllocatorError, match="do not fit"):
        mon.tick_arrays(s.wrench_object, s.grasp_offsets[:3], s.jacobians[:3], s.tau_bias[:3])
    with pytest.raises(AllocatorError, match="from_scenario"):
        mon.tick_object(ObjectState.from_motion(object_motion(paper_scenario.trajectory), 0))
    with pytest.raises(AllocatorError, match="positive"):
        CapabilityMonitor((np.array([1.0, -1.0, 1.0]),), 3)
    with pytest.raises(AllocatorError, match="3 or 6"):
        CapabilityMonitor(paper_samples.tau_max, 4)
    with pytest.raises(SolverNotFound, match="daqp"):
        CapabilityMonitor(paper_samples.tau_max, 3, backend="simplex")


@pytest.mark.parametrize("backend", BACKENDS)
def test_reset_restarts_cold_with_the_same_answers(paper_samples, ticks, backend):
    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d, backend=backend)
    for k in (400, 0, 700):  # out of order, then reset between ticks
        mon.reset()
        m = mon.tick(paper_samples[k])
        assert close(m.lambda_opt, ticks[k].lambda_opt, TOL["lp"])
        assert close(m.u_opt, ticks[k].u_opt, TOL["lp"])


def test_single_program_ticks_equal_the_full_tick(paper_samples, ticks):
    """`lambda_opt` (P4 filled straight from the Sample) and `k_alpha` alone give the same."""
    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d)
    for k in range(0, len(paper_samples), 25):
        lam, h = mon.lambda_opt(paper_samples[k])
        value, k_i, alpha = mon.k_alpha(paper_samples[k])
        assert close(lam, ticks[k].lambda_opt, TOL["lp"])
        assert close(value, ticks[k].K_alpha, TOL["lp"])
        w = ticks[k].allocation_lambda.wrenches
        if not np.allclose(h / lam, w, atol=1e-6):
            # a degenerate optimum (the circle's quarter points): both must be optimal
            smp = paper_samples[k]
            for H in (h, w * lam):
                net = sum(grasp_matrix(r, smp.d) @ x for r, x in zip(smp.grasp_offsets, H))
                assert np.allclose(net, lam * smp.wrench_object, atol=1e-8)
                assert max((np.abs(b + J.T @ x) / m).max() for b, J, x, m in
                           zip(smp.tau_bias, smp.jacobians, H, smp.tau_max)) <= 1 + 1e-7
    s = paper_samples[0]
    short = Sample(s.wrench_object, s.grasp_offsets, s.jacobians,
                   (s.tau_bias[0][:2],) + s.tau_bias[1:], s.tau_max)
    with pytest.raises(AllocatorError, match="do not fit"):
        mon.lambda_opt(short)
    with pytest.raises(AllocatorError, match="do not fit"):
        mon.k_alpha(short)


def test_the_tick_certificate_checks_the_object_balance(paper_samples):
    """Any allocation, balanced or not, is evaluated as certify.certify_wrenches evaluates it.

    The monitor's own allocations balance the object by construction, so a certificate
    that skipped the wrench residual would pass them all: here one that does not balance
    (1 mN off, within every torque limit) must not be certified.
    """
    from allocator.fast.stacked import stack_one

    rng = np.random.default_rng(7)
    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d)
    for k in (0, 300, 600):
        s = paper_samples[k]
        m = mon.tick(s)
        good = m.allocation.wrenches
        assert m.u_opt <= 1 and m.allocation.certified
        off = good + 1e-3 * rng.normal(size=good.shape)
        for h, balanced in ((good, True), (off, False)):
            a, b = mon.certify(stack_one(s), np.stack([h.reshape(-1)] * 2), (0.9, 1.5),
                               (True, True))
            ref = certify_wrenches(pr.as_samples(s), h[None], np.array([1.5]))[0]
            assert a.worst_utilisation <= 1.0 and ref.worst_utilisation <= 1.0
            assert a.residual == pytest.approx(ref.residual, rel=1e-9, abs=1e-15)
            assert a.certified == b.certified == ref.certified == balanced


def test_ticks_leave_no_reference_cycle_and_steady_restores_the_gc(paper_samples):
    """Inside `steady` the collector is off; ticks free everything by reference counting."""
    import gc

    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d)
    mon.tick(paper_samples[0])
    assert gc.isenabled()
    with mon.steady():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        for k in range(0, len(paper_samples), 10):
            mon.tick(paper_samples[k])
            mon.lambda_opt(paper_samples[k])
        assert gc.collect() == 0  # nothing the ticks allocated is left in a cycle
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_with_the_default_gc_ticks_keep_nothing_alive_and_never_start_a_full_pass(
        paper_samples):
    """Without `steady`, what a user gets by default: the GC only ever sees young objects.

    A tick keeps no tracked object alive (so nothing accumulates for the collector to
    scan), and over thousands of ticks no full (generation-2) collection starts.
    """
    import gc

    mon = CapabilityMonitor(paper_samples.tau_max, paper_samples.d)
    ticks = [paper_samples[k] for k in range(len(paper_samples))]
    for s in ticks:
        mon.tick(s)
    gc.collect()
    gc.disable()
    try:
        alive = len(gc.get_objects())
        for s in ticks:
            mon.tick(s)
        grown = len(gc.get_objects()) - alive
    finally:
        gc.enable()
    assert grown <= 2, grown  # the loop's own bookkeeping at most, not one per tick
    started: list[int] = []

    def on_gc(phase, info):
        if phase == "start":
            started.append(info["generation"])

    gc.collect()
    gc.callbacks.append(on_gc)
    try:
        for _ in range(3):
            for s in ticks:
                mon.tick(s)
    finally:
        gc.callbacks.remove(on_gc)
    assert 2 not in started
