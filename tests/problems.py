"""Shared test instances: the project's scenario files and named random-instance factories.

Every test module takes its instances from here (no test module imports another one).
A factory is a pure function of its arguments: the same seed gives the same instance,
so a failing seed can be replayed. Units follow FORMULATIONS.md: J_i maps joint torques
to the grasp wrench h_i = (f, t) [N, N·m], τ' and τ_max are joint torques [N·m], the
grasp offsets r_i are [m]. In the plane (d = 3) the wrench is (f_x, f_z, t_y) and r_i
has no y part.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allocator.sample import Sample, Samples
from allocator.scene.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "problems"
PAPER = PROBLEMS / "paper_omx4.toml"
SPATIAL = {"dual_panda_box": 2, "tri_panda_tray": 3}  # spatial scenario -> number of arms


def load_spatial(name: str) -> Scenario:
    """The scenario ``problems/<name>.toml`` (URDFs as package://example-robot-data/...)."""
    return load_scenario(PROBLEMS / f"{name}.toml")


def _offsets(rng: np.random.Generator, shape: tuple[int, ...], d: int) -> np.ndarray:
    r = rng.uniform(-0.2, 0.2, (*shape, 3))  # [m]
    if d == 3:
        r[..., 1] = 0.0
    return r


def random_sample(seed: int, n_arms: int, d: int, load: float = 1.0,
                  bias: float = 0.6) -> Sample:
    """Random J_i (n_i ∈ {d, d+1, d+2} joints), τ' within ±bias·τ_max, offsets and h_o^d.

    ``load`` scales h_o^d ~ N(0, 1); ``bias`` > 1 makes some arms unable to hold
    themselves (P2 and P4 infeasible).
    """
    rng = np.random.default_rng(seed)
    n = [int(rng.integers(d, d + 3)) for _ in range(n_arms)]
    tau_max = tuple(rng.uniform(0.5, 2.0, k) for k in n)
    r = _offsets(rng, (n_arms,), d)
    return Sample(wrench_object=load * rng.normal(size=d), grasp_offsets=r,
                  jacobians=tuple(rng.normal(size=(d, k)) for k in n),
                  tau_bias=tuple(t * rng.uniform(-bias, bias, t.size) for t in tau_max),
                  tau_max=tau_max, t=float(seed))


def random_team_sample(seed: int, n_arms: int, d: int,
                       tau_max: tuple[np.ndarray, ...] | None = None) -> Sample:
    """Random J_i (n_i ≥ d joints, unequal), τ' within ±0.6 τ_max, grasp offsets and h_o^d.

    ``tau_max`` fixes the team (joints per arm and limits); by default it is drawn too.
    """
    rng = np.random.default_rng(seed)
    if tau_max is None:
        tau_max = tuple(rng.uniform(0.5, 2.0, int(rng.integers(d, d + 3)))
                        for _ in range(n_arms))
    n = [t.size for t in tau_max]
    r = _offsets(rng, (n_arms,), d)
    return Sample(wrench_object=rng.normal(size=d), grasp_offsets=r,
                  jacobians=tuple(rng.normal(size=(d, k)) for k in n),
                  tau_bias=tuple(t * rng.uniform(-0.6, 0.6, t.size) for t in tau_max),
                  tau_max=tau_max, t=float(seed))


def random_trajectory(seed: int, n_arms: int, d: int, S: int) -> Samples:
    """S random instances of one team (n_i ≥ d joints, unequal): J_i, τ', r_i, h_o^d."""
    rng = np.random.default_rng(seed)
    n = [int(rng.integers(d, d + 3)) for _ in range(n_arms)]
    tau_max = tuple(rng.uniform(0.5, 2.0, k) for k in n)
    r = _offsets(rng, (S, n_arms), d)
    return Samples(t=np.arange(S) * 0.01, wrench_object=rng.normal(size=(S, d)), grasp_offsets=r,
                   jacobians=tuple(rng.normal(size=(S, d, k)) for k in n),
                   tau_bias=tuple(t * rng.uniform(-0.6, 0.6, (S, t.size)) for t in tau_max),
                   tau_max=tau_max, arm_names=tuple(f"a{i}" for i in range(n_arms)))


def random_unit_limit_sample(seed: int, n_arms: int | None = None, d: int = 3) -> Sample:
    """A seeded instance with τ_max = 1: |τ'| < 0.3, a mostly vertical object force, r ≤ 0.2 m."""
    rng = np.random.default_rng(seed)
    N = n_arms or int(rng.integers(2, 5))
    n = 3 if d == 3 else 6
    J = tuple(rng.normal(0.0, 0.3, (d, n)) for _ in range(N))
    bias = tuple(rng.uniform(-0.3, 0.3, n) for _ in range(N))  # [N·m]
    h = np.concatenate([rng.normal(0.0, 1.0, d // 3), [2.0 + rng.uniform(0.0, 3.0)],
                        rng.normal(0.0, 0.2, d // 3 if d == 3 else 3)])
    r = rng.uniform(-0.2, 0.2, (N, 3))  # [m]
    if d == 3:
        r[:, 1] = 0.0
    return Sample(h, r, J, bias, tuple(np.ones(n) for _ in range(N)))


def random_arm_states(arm, count: int, seed: int):
    """Seeded (q, q̇, q̈) of an `ArmModel`: q uniform within its limits, q̇, q̈ standard normal."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(arm.lower, arm.upper), rng.normal(size=arm.n),
               rng.normal(size=arm.n))


def infeasible_dual_panda_shaped_sample() -> Sample:
    """A 2-arm, 7 + 7 joint, d = 6 instance whose P2 is infeasible (τ' beyond τ_max).

    Its P2 has the shape of the dual_panda_box scenario's P2: before the CasADi backend
    built a solver per call, solving it first made every later qpOASES solve of that
    shape fail ("Abnormal termination due to TQ factorisation").
    """
    return random_sample(8, 2, 6, bias=1.2)


def point_contact_sample(wrench_object: np.ndarray, grasp_offsets: np.ndarray,
                         tau_max: float = 1.0) -> Sample:
    """Arms that are bare wrench sources: J_i = I (τ_i = τ'_i + h_i), τ' = 0, τ_max = tau_max.

    A hand-computable instance: the torque limits are a box |h_i| ≤ tau_max on each
    grasp wrench [N, N·m], and d = len(wrench_object) (3 or 6).
    """
    h = np.asarray(wrench_object, float)
    r = np.asarray(grasp_offsets, float).reshape(-1, 3)
    eye = np.eye(h.size)
    return Sample(wrench_object=h, grasp_offsets=r, jacobians=tuple(eye for _ in r),
                  tau_bias=tuple(np.zeros(h.size) for _ in r),
                  tau_max=tuple(np.full(h.size, float(tau_max)) for _ in r), t=0.0)


def assert_engines_agree(scenario, rate: float):
    """The whole study on the fast and the reference engines: every float column agrees.

    Returns the two `StudyResult`s (fast, reference) for further checks.
    """
    from allocator.study import run_study

    fast = run_study(scenario, rate)
    ref = run_study(scenario, rate, engine="reference")
    for k, v in fast.columns.items():
        a = np.asarray(v)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(a, np.asarray(ref.columns[k]), rtol=1e-6, atol=1e-7,
                                       err_msg=k)
    return fast, ref
