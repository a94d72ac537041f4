"""The fast arm states (`build_samples`, `iter_samples`) against the reference tracker.

Fast and reference must give the same samples to 1e-12 and the same errors and
warnings; the chunks of `iter_samples` must concatenate to `build_samples`.

The reference's IK stops at ‖log6‖ < IK_TOL = 1e-11; the fast IK at 1e-14. Where
the reference stops early (at 100 Hz, where each sample takes a few LM steps)
its q is up to ~1e-10 from the limit the fast path reaches, so there the two are
compared with the reference run to convergence (IK_TOL = 1e-14), and the
shipped reference is held within its own tolerance.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pinocchio as pin
import pytest

from allocator.arms import model, stream
from allocator.arms.batched import MappedArm, log3, wrap_into_limits
from allocator.arms.states import build_samples, grasp_targets, load_arms
from allocator.arms.stream import _hermite, iter_samples
from allocator.errors import AllocatorError, ScenarioError
from allocator.scene.scenario import load_scenario
from allocator.scene.trajectory import object_motion

from .problems import ROOT

FILES = sorted((ROOT / "tests" / "bad_scenarios").glob("*.toml"))  # the corpus

FIELDS = ("q", "dq", "ddq", "jacobians", "tau_bias")
G = np.array([0.0, 0.0, -9.8067])  # [m/s²]


def _short(scenario, duration, rate):
    traj = dataclasses.replace(scenario.trajectory, duration=duration, sample_rate=rate)
    return dataclasses.replace(scenario, trajectory=traj)


# Two computations of the same states by different code (batched Newton and adam/CasADi's
# dynamics against Pinocchio's, converged to IK_TOL): their rounding differs, in another
# order of the same products; entries reach ~10 N·m, so 1e-11 is ~100 ulp of them (the
# largest gap measured here, 1.2e-13 at 1 kHz).
CROSS_TOL = 1e-11


def _gap(a, b) -> float:
    """Largest |a − b| over every per-arm array and the shared arrays of two Samples."""
    gaps = [np.abs(x - y).max() for f in FIELDS for x, y in zip(getattr(a, f), getattr(b, f))]
    gaps += [np.abs(getattr(a, f) - getattr(b, f)).max()
             for f in ("t", "wrench_object", "grasp_offsets")]
    return float(max(gaps))


def _concat(chunks):
    first = chunks[0]
    cat = {f: tuple(np.concatenate([getattr(c, f)[i] for c in chunks])
                    for i in range(first.n_arms)) for f in FIELDS}
    return dataclasses.replace(
        first, t=np.concatenate([c.t for c in chunks]),
        wrench_object=np.concatenate([c.wrench_object for c in chunks]),
        grasp_offsets=np.concatenate([c.grasp_offsets for c in chunks]), **cat)


@pytest.fixture()
def no_redo(monkeypatch):
    """Fail if the fast path hands a chunk to the reference tracker."""
    def refuse(*args, **kwargs):
        raise AssertionError("the fast path fell back to the reference tracker")

    monkeypatch.setattr(stream, "_track_from", refuse)


def _converged_reference(s, arms):
    """The reference tracker with its IK run to ‖log6‖ < 1e-14 instead of 1e-11."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(model, "IK_TOL", 1e-14)
        return build_samples(s, arms=arms, engine="reference")


@pytest.fixture(scope="module")
def paper_pair(paper_scenario):
    s = _short(paper_scenario, 3.0, 100.0)
    arms = load_arms(s)
    return s, arms, _converged_reference(s, arms)


def test_fast_equals_reference_on_the_paper(paper_pair, no_redo):
    s, arms, ref = paper_pair
    fast = build_samples(s, arms=arms)
    assert len(fast) == len(ref) == 301
    assert _gap(fast, ref) < CROSS_TOL
    assert max(np.abs(dq).max() for dq in fast.dq) > 1e-2  # the arms do move
    shipped = build_samples(s, arms=arms, engine="reference")
    gap_q = max(np.abs(a - b).max() for a, b in zip(shipped.q, fast.q))
    assert gap_q < 1e-9  # the shipped reference: within what IK_TOL = 1e-11 leaves


def test_fast_equals_reference_at_1khz(paper_scenario, no_redo):
    """At 1 kHz the anchors are 100 samples apart: all the rest is batched Newton."""
    s = _short(paper_scenario, 0.5, 1000.0)
    arms = load_arms(s)
    fast = build_samples(s, arms=arms)
    assert _gap(fast, _converged_reference(s, arms)) < CROSS_TOL
    shipped = build_samples(s, arms=arms, engine="reference")
    gaps = np.max([np.abs(a - b).max(axis=1) for a, b in zip(shipped.q, fast.q)], axis=0)
    assert gaps[0] < 1e-9 and gaps[1:].max() < 1e-12  # only the LM from the seed stops early


def test_fast_equals_reference_on_six_joint_spatial_arms(no_redo):
    """dual_panda_box with panda_joint7 locked at its seed: 6-D batched Newton IK."""
    pytest.importorskip("adam")
    s = _short(load_scenario(ROOT / "problems" / "dual_panda_box.toml"), 0.3, 100.0)
    arms = []
    for a in s.arms:
        locked = {**a.locked_joints, "panda_joint7": float(a.ik_seed[6])}
        arms.append(dataclasses.replace(a, locked_joints=locked, ik_seed=np.asarray(a.ik_seed[:6]),
                                        torque_limit=np.asarray(a.torque_limit[:6])))
    s = dataclasses.replace(s, arms=tuple(arms))
    models = load_arms(s)
    assert [m.n for m in models] == [6, 6] and s.d == 6
    fast = build_samples(s, arms=models)
    assert _gap(fast, _converged_reference(s, models)) < CROSS_TOL
    assert _gap(_concat(list(iter_samples(s, chunk=8, arms=models))), fast) < 1e-12
    assert max(np.abs(dq).max() for dq in fast.dq) > 1e-2


@pytest.mark.slow  # ~5-10 s: the posture rules' symbolic build (shared with the reference)
@pytest.mark.parametrize("name", ["dual_panda_box", "tri_panda_tray"])
def test_redundant_arms_are_on_the_posture_rule(name, no_redo):
    """Pandas (7 DoF): the fast q solves the rule's KKT conditions (q − q_ref = Jᵀμ at the
    grasp pose) to 1e-12; the reference's LM with a null-space pull stops when its null
    step is below 1e-10, so the two agree to ~1e-10 in q.
    """
    pytest.importorskip("adam")
    from allocator.arms.states import posture_rule_of

    s = _short(load_scenario(ROOT / "problems" / f"{name}.toml"), 0.3, 100.0)
    arms = load_arms(s)
    fast = build_samples(s, arms=arms)
    ref = build_samples(s, arms=arms, engine="reference")
    motion = object_motion(s.trajectory)
    for i, arm in enumerate(arms):
        rule = posture_rule_of(arm)
        q_ref = np.asarray(arm.spec.ik_seed, float)
        for k in range(0, len(fast), 5):
            q = fast.q[i][k]
            J = np.asarray(rule.jacobian(q))
            mu = np.linalg.lstsq(J.T, q - q_ref, rcond=None)[0]
            assert np.abs(q - q_ref - J.T @ mu).max() < 1e-12
            target = grasp_targets(arm, motion, k)[0]
            assert np.linalg.norm(pin.log6(arm.grasp_pose_in_world(q).actInv(target)).vector) \
                < 1e-12
        assert np.abs(fast.q[i] - ref.q[i]).max() < 1e-9
        for f in ("dq", "ddq", "jacobians", "tau_bias"):
            a, b = getattr(fast, f)[i], getattr(ref, f)[i]
            assert np.abs(a - b).max() < 1e-8 * max(1.0, np.abs(b).max())
    chunks = list(iter_samples(s, chunk=4, arms=arms))
    assert _gap(_concat(chunks), fast) < 1e-12


def test_fk_of_fast_ik_is_the_target(paper_pair):
    s, arms, _ = paper_pair
    fast = build_samples(s, arms=arms)
    motion = object_motion(s.trajectory)
    for i, arm in enumerate(arms):
        for k in range(0, len(fast), 7):
            target = grasp_targets(arm, motion, k)[0]
            reached = arm.grasp_pose_in_world(fast.q[i][k])
            assert np.linalg.norm(pin.log6(reached.actInv(target)).vector) < 1e-9


def test_fast_rates_match_finite_differences(paper_scenario, no_redo):
    h = 1e-3  # [s]
    S = build_samples(_short(paper_scenario, 0.4, 1.0 / h))
    for q, dq, ddq in zip(S.q, S.dq, S.ddq):
        dq_fd = (q[2:] - q[:-2]) / (2 * h)
        ddq_fd = (q[2:] - 2 * q[1:-1] + q[:-2]) / h**2
        assert np.max(np.abs(dq_fd - dq[1:-1])) < 1e-6 * max(1.0, np.abs(dq).max())
        assert np.max(np.abs(ddq_fd - ddq[1:-1])) < 1e-4 * max(1.0, np.abs(ddq).max())
        assert np.abs(dq).max() > 1e-2


def test_chunks_of_one_sample(paper_scenario, no_redo):
    s = _short(paper_scenario, 0.3, 100.0)
    arms = load_arms(s)
    chunks = list(iter_samples(s, chunk=1, arms=arms))
    assert len(chunks) == 31
    assert _gap(_concat(chunks), build_samples(s, arms=arms)) < 1e-12


@pytest.mark.parametrize("chunk", [7, 100, 301, 1000])
def test_chunks_concatenate_to_build_samples(paper_pair, chunk, no_redo):
    s, arms, ref = paper_pair
    chunks = list(iter_samples(s, chunk=chunk, arms=arms))
    assert all(len(c) == chunk for c in chunks[:-1]) and 1 <= len(chunks[-1]) <= chunk
    assert sum(len(c) for c in chunks) == 301
    assert _gap(_concat(chunks), ref) < CROSS_TOL


def test_iter_samples_checks_its_arguments_at_the_call(paper_scenario):
    with pytest.raises(ScenarioError, match="rate"):
        iter_samples(paper_scenario, rate=-1.0)
    with pytest.raises(ScenarioError, match="samples"):
        iter_samples(paper_scenario, rate=1e7)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(AllocatorError, match="chunk"):
            iter_samples(paper_scenario, chunk=bad)
    with pytest.raises(AllocatorError, match="engine"):
        build_samples(paper_scenario, engine="quick")


def _outcome(fn):
    """(error class and message or None, the warnings' messages) of fn()."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fn()
            err = None
        except AllocatorError as e:
            err = (type(e).__name__, str(e))
    return err, [str(w.message) for w in caught]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_bad_scenarios_fail_the_same_way(path):
    """Every scenario of the corpus that loads: same error (class and text) and warnings."""
    try:
        s = load_scenario(path)
    except AllocatorError:
        pytest.skip("fails at load, before any arm state")
    ref = _outcome(lambda: build_samples(s, rate=5.0, engine="reference"))
    assert _outcome(lambda: build_samples(s, rate=5.0)) == ref
    # in chunks the error comes from the chunk that holds it; the warning after the last
    streamed = _outcome(lambda: list(iter_samples(s, rate=5.0, chunk=2)))
    assert streamed[0] == ref[0]
    if ref[0] is None:
        assert streamed[1] == ref[1]


def test_errors_in_a_later_chunk_name_the_same_sample(paper_scenario):
    """A wider circle drives arm1's joint3 past its limit at t = 2.25 s, in the 10th chunk.

    (arm1 alone: with every arm, arm3 fails at t = 0 and the reference, which tracks
    arm by arm, reports arm1's later failure first; chunks go by time, then arm.)
    """
    traj = dataclasses.replace(paper_scenario.trajectory, radius=0.1, phase=np.pi, duration=2.5)
    s = dataclasses.replace(paper_scenario, trajectory=traj, arms=paper_scenario.arms[:1])
    ref = _outcome(lambda: build_samples(s, rate=20.0, engine="reference"))
    assert ref[0] is not None and ref[0][0] == "JointLimitViolated"
    assert "arm1" in ref[0][1] and "joint3" in ref[0][1] and "t = 2.2500 s" in ref[0][1]
    got = []

    def run():
        for c in iter_samples(s, rate=20.0, chunk=5):
            got.append(len(c))

    assert _outcome(run)[0] == ref[0]
    assert _outcome(lambda: build_samples(s, rate=20.0))[0] == ref[0]
    assert got == [5] * 9  # the chunks before the failing one came out


def test_mapped_arm_equals_pinocchio(paper_scenario, panda_spec):
    from allocator.arms.model import ArmModel

    rng = np.random.default_rng(4)
    for arm in [*load_arms(paper_scenario), ArmModel(panda_spec)]:
        m = MappedArm(arm, G)
        q = np.array([pin.randomConfiguration(arm.model) for _ in range(6)])
        dq, ddq = rng.normal(size=q.shape), rng.normal(size=q.shape)
        p, R, J = m.kinematics(q)
        tau = m.tau_bias(q, dq, ddq)
        drift = m.drift(q, dq)
        for k in range(len(q)):
            pose = arm.grasp_pose_in_world(q[k])
            assert np.allclose(p[k], pose.translation, atol=1e-13)
            assert np.allclose(R[k], pose.rotation, atol=1e-13)
            assert np.allclose(J[k], arm.jacobian_in_world(q[k]), atol=1e-13)
            assert np.allclose(tau[k], arm.bias_torque(q[k], dq[k], ddq[k], G), atol=1e-11)
            eps = 1e-6  # J̇ q̇ against central differences of J along q̇
            Jd = (arm.jacobian_in_world(q[k] + eps * dq[k])
                  - arm.jacobian_in_world(q[k] - eps * dq[k])) / (2 * eps)
            assert np.allclose(drift[k], Jd @ dq[k], atol=1e-7)


def test_log3_is_pinocchios():
    rng = np.random.default_rng(5)
    phi = rng.normal(size=(50, 3)) * np.r_[np.full(25, 1.0), np.full(25, 1e-9)][:, None]
    R = np.array([pin.exp3(v) for v in phi])
    assert np.allclose(log3(R), np.array([pin.log3(r) for r in R]), atol=1e-14, rtol=1e-12)
    assert np.allclose(log3(R), phi, atol=1e-14, rtol=1e-10)
    assert np.all(log3(np.broadcast_to(np.eye(3), (2, 3, 3)).copy()) == 0)


def test_wrap_into_limits_is_the_models(paper_scenario):
    arm = load_arms(paper_scenario)[0]
    rng = np.random.default_rng(6)
    q = rng.uniform(-9, 9, size=(200, arm.n))
    expected = np.array([arm._wrap_into_limits(x) for x in q])
    assert np.array_equal(wrap_into_limits(q, arm.lower, arm.upper), expected)
    assert not np.array_equal(expected, q)  # some were shifted


def test_hermite_is_exact_on_quintics():
    ta = np.array([0.0, 0.3, 0.5, 1.2])
    c = np.array([[0.2, -1.0], [1.5, 0.3], [-0.7, 2.0], [0.4, -0.9], [0.3, 0.1], [-0.2, 0.5]])

    def deriv(t, m):  # m-th derivative of q = Σ c_j t^j
        return sum(np.prod(range(j - m + 1, j + 1)) * np.outer(t ** (j - m), c[j])
                   for j in range(m, 6))

    t = np.linspace(0.0, 1.2, 37)
    got = _hermite(ta, deriv(ta, 0), deriv(ta, 1), deriv(ta, 2), t)
    assert np.allclose(got, deriv(t, 0), atol=1e-13)
    assert not np.allclose(_hermite(ta, deriv(ta, 0), deriv(ta, 1), 0 * deriv(ta, 2), t),
                           deriv(t, 0), atol=1e-6)  # q̈ matters


def test_condition_numbers_are_the_svds():
    """The screened cond (Frobenius bound below the warning's bound) keeps every decision."""
    from allocator.arms.model import WARN_CONDITION, _condition
    from allocator.arms.stream import _condition_and_pinv

    rng = np.random.default_rng(7)
    J = rng.normal(size=(300, 3, 3))
    J[::3, :, 2] = J[::3, :, 1] + 10.0 ** -rng.uniform(1, 8, size=100)[:, None]
    cond, pinv = _condition_and_pinv(J)
    exact = np.array([_condition(x) for x in J])
    above = exact > WARN_CONDITION
    assert 10 < above.sum() < 290
    assert np.allclose(cond[above], exact[above], rtol=1e-9)
    assert np.all(cond >= exact * (1 - 1e-12)) and np.all(cond[~above] <= WARN_CONDITION)
    assert int(np.argmax(cond)) == int(np.argmax(exact))
    assert np.allclose(pinv @ J, np.eye(3), atol=1e-6)


@pytest.mark.parametrize("how", ["no_backend", "disagrees"])
def test_without_the_symbolic_arm_the_reference_runs(paper_scenario, monkeypatch, how):
    """No adam (or a symbolic arm that differs from Pinocchio's): the reference's samples."""
    if how == "no_backend":
        def missing(*args, **kwargs):
            raise ImportError("adam is not installed")

        monkeypatch.setattr(stream, "MappedArm", missing)
    else:
        monkeypatch.setattr(MappedArm, "agrees_with", lambda *a, **k: False)
    s = _short(paper_scenario, 0.2, 100.0)
    arms = load_arms(s)
    assert _gap(build_samples(s, arms=arms), build_samples(s, arms=arms, engine="reference")) \
        == 0.0


def test_batched_rotations_are_rodrigues_per_sample():
    """The object's R(t) = exp(S(ω t)) R_0, now at every sample at once, is the per-sample one."""
    from allocator.scene.trajectory import _expm_so3, _expm_so3_batch

    rng = np.random.default_rng(8)
    phi = rng.normal(size=(40, 3)) * np.r_[np.full(20, 2.0), np.full(19, 1e-13), 0.0][:, None]
    batch = _expm_so3_batch(phi)
    # the same formula, its norms and products in another order: a few ulp of entries ≤ 1
    assert np.abs(batch - np.array([_expm_so3(p) for p in phi])).max() < 8 * np.finfo(float).eps
    assert np.allclose(batch[:20] @ batch[:20].transpose(0, 2, 1), np.eye(3), atol=1e-14)
