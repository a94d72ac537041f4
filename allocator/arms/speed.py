"""Joint speed limits: where some |q̇_j| exceeds its limit, no split of the load is feasible.

No allocation of the load changes q̇, which the path and the grasps fix. The limit is each
arm's ``velocity_limit`` (default its URDF's ``velocity``; a joint without one is not
limited), with a relative slack `SPEED_SLACK`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene.scenario import Scenario
from .cache import cached_arms
from .model import ArmModel
from .states import build_samples

SPEED_SLACK = 1e-9  # |q̇| ≤ limit (1 + this)


@dataclass(frozen=True)
class JointSpeed:
    """Where the path needs a joint faster than its limit.

    Attributes:
        t: (S,) [s]. over: (S,) bool, some joint is over its limit.
        worst: per arm and joint over its limit somewhere: (arm, joint, first t [s],
            largest |q̇| [rad/s], limit [rad/s], samples over).
    """

    t: np.ndarray
    over: np.ndarray
    worst: tuple[tuple[str, str, float, float, float, int], ...]

    def lines(self) -> list[str]:
        """One message per joint over its limit."""
        return [f"arm '{arm}' joint '{joint}' needs |q̇| = {peak:.4g} rad/s > its limit "
                f"{limit:.4g} rad/s at {n} samples from t = {t0:.4f} s: no split of the load "
                f"is feasible there (status joint_speed)"
                for arm, joint, t0, peak, limit, n in self.worst]

    def summary(self) -> dict[str, object]:
        """Samples over a limit and, per joint, where and by how much."""
        return {"samples": int(self.over.sum()),
                "joints": [{"arm": a, "joint": j, "t_first": t0, "max_speed": peak,
                            "limit": limit, "samples": n}
                           for a, j, t0, peak, limit, n in self.worst]}


def joint_speed(arms: tuple[ArmModel, ...], t: np.ndarray,
                dq: tuple[np.ndarray, ...]) -> JointSpeed:
    """`JointSpeed` of joint rates ``dq`` (one (S, n_i) per arm) at the samples ``t``."""
    t = np.asarray(t, float)
    over = np.zeros(t.size, bool)
    worst = []
    for arm, rates in zip(arms, dq, strict=True):
        limit = np.asarray(arm.velocity_max, float)
        fast = np.abs(rates) > limit * (1 + SPEED_SLACK)
        over |= fast.any(axis=1)
        for j in np.flatnonzero(fast.any(axis=0)):
            k = int(np.argmax(fast[:, j]))
            worst.append((arm.name, arm.joint_names[j], float(t[k]),
                          float(np.abs(rates[:, j]).max()), float(limit[j]),
                          int(fast[:, j].sum())))
    return JointSpeed(t, over, tuple(worst))


def speed_ratio(scenario: Scenario) -> float:
    """The largest |q̇_j| / v_j over the scenario's samples and joints (≤ 1: within limits)."""
    S = build_samples(scenario)
    ratios = [np.max(np.abs(dq) / np.asarray(a.velocity_max, float))
              for a, dq in zip(cached_arms(scenario), S.dq, strict=True)]
    return float(max(ratios, default=0.0))
