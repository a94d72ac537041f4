"""Random admissible postures: the screen for IPOPT's starts, and the brute-force baseline.

Each arm draws postures within its joint limits, puts them on the anchor grasp
pose by IK with the pull and keeps those whose rule stays admissible along the
design path (`posture_pool`, with `posture.pipeline.arm_admissible`). The posture
design (:mod:`allocator.design.posture.design`) screens combinations of the arms' pooled
postures by the numeric pipeline for its IPOPT starts (`screen_postures`); the
brute-force baseline keeps the best of independent random draws (`brute_force`).
"""

from __future__ import annotations

from dataclasses import dataclass
from time import perf_counter

import numpy as np

from ...arms.posture import RuleStates
from ...errors import AllocatorError
from .pipeline import PostureCase, PostureEvaluation, admissible, arm_admissible, follow_arm


def posture_pool(case: PostureCase, count: int, rng: np.random.Generator,
                 tries: int = 50) -> list[list[RuleStates]]:
    """Per arm, ``count`` random admissible postures followed along the design samples.

    Each arm draws q uniformly within its joint limits, takes IK with the pull
    from it to the anchor pose, and keeps that self-motion posture (as its q_ref)
    if the rule from there stays within the joint position and velocity limits
    with curvature ≥ MIN_CURVATURE along the path; at most ``tries`` draws per
    kept posture.

    Raises:
        AllocatorError: an arm found no admissible posture in its draws.
    """
    pools: list[list[RuleStates]] = []
    t = float(case.times[0])
    for i, arm in enumerate(case.arms):
        kept: list[RuleStates] = []
        for _ in range(tries * count):
            if len(kept) == count:
                break
            q0 = rng.uniform(arm.lower, arm.upper)
            try:
                q = arm.inverse_kinematics(case.targets[0][i][0], q0, t=t, q_reference=q0)
                st = follow_arm(case, i, q)
            except AllocatorError:
                continue
            if arm_admissible(case, i, st):
                kept.append(st)
        if not kept:
            raise AllocatorError(f"arm '{arm.name}': no admissible posture in {tries * count} "
                                 f"random draws")
        pools.append(kept)
    return pools


def random_postures(case: PostureCase, count: int, rng: np.random.Generator
                    ) -> list[list[RuleStates]]:
    """``count`` random admissible designs, each arm drawn independently (`posture_pool`)."""
    return [list(c) for c in zip(*posture_pool(case, count, rng), strict=False)]


def screen_postures(case: PostureCase, pool_size: int, combinations: int, rng: np.random.Generator,
            sweeps: int = 2) -> list[PostureEvaluation]:
    """Admissible designs from a pool of ``pool_size`` postures per arm, best min λ* first.

    The arms' pooled postures are combined at random (``combinations`` of them, or
    all if there are fewer); then, from the best combination, coordinate sweeps
    try every pooled posture of one arm with the others held (``sweeps`` passes),
    which finds the rare branch one arm needs while the others keep theirs.
    """
    pools = posture_pool(case, pool_size, rng)
    sizes = [len(p) for p in pools]
    total = int(np.prod(sizes))
    picks = [np.unravel_index(int(f), sizes) for f in
             (range(total) if total <= combinations else
              rng.choice(total, size=combinations, replace=False))]
    seen: dict[tuple[int, ...], PostureEvaluation | None] = {}

    def score(idx: tuple[int, ...]) -> float:
        if idx not in seen:
            seen[idx] = admissible(case, [pools[i][k] for i, k in enumerate(idx)])
        ev = seen[idx]
        return -np.inf if ev is None else ev.worst

    best = max((tuple(int(k) for k in idx) for idx in picks), key=score)
    for _ in range(sweeps):
        for i in range(len(pools)):
            best = max((best[:i] + (k,) + best[i + 1:] for k in range(sizes[i])), key=score)
    return sorted((ev for ev in seen.values() if ev is not None), key=lambda ev: -ev.worst)


@dataclass(frozen=True)
class Baseline:
    """Brute force: the numeric pipeline at random self-motion postures.

    Attributes:
        best: the largest min_s λ*_s found. q_ref: the postures (ik_seed) that gave it.
        values: (M,) min_s λ*_s per drawn design, NaN where P4 failed.
        runtime: [s].
    """

    best: float
    q_ref: tuple[np.ndarray, ...]
    values: np.ndarray
    runtime: float


def brute_force(case: PostureCase, count: int, seed: int = 1) -> Baseline:
    """The best of ``count`` random admissible designs (`random_postures`), numerically.

    Raises:
        AllocatorError: no design could be evaluated.
    """
    t0 = perf_counter()
    designs = random_postures(case, count, np.random.default_rng(seed))
    values, best, best_ref = np.full(len(designs), np.nan), -np.inf, None
    for m, states in enumerate(designs):
        ev = admissible(case, states)
        if ev is not None:
            values[m] = ev.worst
            if ev.worst > best:
                best, best_ref = ev.worst, tuple(a.q[0] for a in states)
    if best_ref is None:
        raise AllocatorError(f"no random design of {count} could be evaluated")
    return Baseline(float(best), best_ref, values, perf_counter() - t0)

