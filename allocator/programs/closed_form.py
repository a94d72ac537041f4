"""Closed forms of the paper's programs P0 (K0) and P1 (K1), vectorised over samples.

P0: k_i = max k s.t. |τ'_i + k J_iᵀ h_o^d| ≤ τ_max,i, k ≥ 0; K0 = Σ k_i.
P1: k_i = max k s.t. |τ'_i + k J_iᵀ h_o^d + α_i J_iᵀ h_Δ| ≤ τ_max,i, k ≥ 0,
    with h_Δ = (0, −t_Δ), t_Δ = Δ × f_o, Δ = Σ β_i r_i; K1 = Σ k_i.

A one-dimensional LP max k s.t. |b + k a| ≤ τ, k ≥ 0 has the closed form
k = min over joints with a_j ≠ 0 of (τ_j − sign(a_j) b_j) / |a_j| when that is at
least every joint's lower end (see `scale_limit`); it is +inf when every a_j = 0,
and infeasible (NaN, flagged by the study) when no k ≥ 0 satisfies every joint.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..sample import Samples
from ..spatial import force_part, moment_wrench

RATE_EPS = 1e-12  # |a_j| below which a joint does not limit k [N·m]
SELF_SUPPORT_SLACK = 1e-12  # |τ'_ij| ≤ τ_max,ij (1 + this): an arm at its limit moves itself


def scale_limit(bias: np.ndarray, rate: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
    """Max k ≥ 0 with |bias + k·rate| ≤ tau_max, over the last axis (`Rates`, one segment).

    Each joint allows an interval of k; for rate_j ≠ 0 it is
    [(−τ_j − sign(a_j) b_j)/|a_j|, (τ_j − sign(a_j) b_j)/|a_j|], and for rate_j = 0
    all k or none (|b_j| ≤ τ_j). The program is feasible iff the upper end
    k_hi = min_j upper_j is at least k_lo = max(0, max_j lower_j); then k = k_hi.
    The feasible set can exclude k = 0 (an arm that cannot move itself alone
    may be helped by the task wrench), so k = 0 is never assumed feasible.

    Args:
        bias: (..., n) [N·m].
        rate: (..., n) [N·m per unit k].
        tau_max: (n,) [N·m].

    Returns:
        (...,) the largest k; +inf if unbounded; NaN where no k ≥ 0 is feasible.
    """
    bias, rate = np.broadcast_arrays(np.asarray(bias, float), np.asarray(rate, float))
    n = bias.shape[-1]
    k = Rates(rate.reshape(-1, n)).limit(bias.reshape(-1, n), np.asarray(tau_max, float),
                                         np.zeros(1, dtype=np.intp))
    return k.reshape(bias.shape[:-1])


class Rates:
    """The 1-D LP max k ≥ 0 s.t. |b + k a| ≤ τ per joint, over joint segments: the one closed form.

    The parts that depend on the rate a only are computed once (P0 and P1 share them);
    `limit` then takes the bias. `scale_limit` (one segment, any leading axes) and the
    stacked closed forms (`programs.stacked.closed_forms`, one segment per arm) both use it.
    """

    def __init__(self, rate: np.ndarray) -> None:
        absr = np.abs(rate)
        self.active = absr > RATE_EPS
        self.all_active = bool(self.active.all())
        self.inv = 1.0 / (absr if self.all_active else np.where(self.active, absr, 1.0))
        self.sign = np.sign(rate)

    def limit(self, bias: np.ndarray, tau_max: np.ndarray, starts: np.ndarray,
              quiet: bool = False) -> np.ndarray:
        """Largest k per segment for ``bias`` (S, n) [N·m], limits ``tau_max`` (n,) [N·m].

        ``starts``: the first joint of each segment (an arm). Joint j allows k in
        [(−τ_j − sign(a_j) b_j)/|a_j|, (τ_j − sign(a_j) b_j)/|a_j|] (all k or none where
        a_j = 0); k is the upper end if the segment's interval meets k ≥ 0, +inf if no
        joint limits it, NaN where no k ≥ 0 is feasible. ``quiet``: the caller has silenced
        numpy's warnings already.
        """
        shifted = self.sign * bias
        if quiet:
            upper = (tau_max - shifted) * self.inv
            lower = (-tau_max - shifted) * self.inv
        else:
            with np.errstate(over="ignore", invalid="ignore"):  # absurd inputs: ±inf
                upper = (tau_max - shifted) * self.inv
                lower = (-tau_max - shifted) * self.inv
        if not self.all_active:
            upper = np.where(self.active, upper, np.inf)
            lower = np.where(self.active, lower, -np.inf)
        k_hi = np.minimum.reduceat(upper, starts, axis=1)
        k_lo = np.maximum(np.maximum.reduceat(lower, starts, axis=1), 0.0)
        feasible = k_hi >= k_lo
        if not self.all_active:
            idle = ~self.active & ~joints_self_supporting(bias, tau_max)
            feasible &= ~np.logical_or.reduceat(idle, starts, axis=1)
        return np.where(feasible, k_hi, np.nan)


def torque_rates(samples: Samples, wrench: np.ndarray) -> list[np.ndarray]:
    """J_iᵀ w per arm, shape (S, n_i), for a wrench w of shape (S, d) or (S, N, d)."""
    out = []
    for i, J in enumerate(samples.jacobians):
        w = wrench[:, i] if wrench.ndim == 3 else wrench
        out.append(np.einsum("sdn,sd->sn", J, w))
    return out


def self_supporting(samples: Samples) -> np.ndarray:
    """Whether arm i can move itself, |τ'_i| ≤ τ_max,i, at every sample: (S, N) bool.

    P0–P3′ measure the share of the task an arm can add to its own motion; where
    the arm cannot even move itself they are infeasible (FORMULATIONS.md, P0), so
    their k_i is NaN there, never 0 and never a value the task wrench props up.
    """
    return np.stack([np.all(joints_self_supporting(b, tm), axis=1)
                     for b, tm in zip(samples.tau_bias, samples.tau_max)], axis=1)


def joints_self_supporting(bias: np.ndarray, tau_max: np.ndarray) -> np.ndarray:
    """Per joint, whether the arm's own motion fits its limit: |τ'| ≤ τ_max (1 + slack).

    The one test of self-support (`SELF_SUPPORT_SLACK`); `self_supporting` reduces it per
    arm, the stacked engine over its stacked joints, `SelfSupport` reports its ratio.
    """
    return np.abs(bias) <= tau_max * (1 + SELF_SUPPORT_SLACK)


def capability_p0(samples: Samples) -> np.ndarray:
    """k_i of P0 at every sample, shape (S, N); NaN where arm i cannot move itself."""
    rates = torque_rates(samples, samples.wrench_object)
    k = np.stack([scale_limit(b, a, tm) for b, a, tm in
                  zip(samples.tau_bias, rates, samples.tau_max)], axis=1)
    return np.where(self_supporting(samples), k, np.nan)


def disturbance_moment(samples: Samples, beta: np.ndarray) -> np.ndarray:
    """t_Δ = (Σ β_i r_i) × f_o, shape (S, 3) [N·m], world axes."""
    delta = np.einsum("sn,sni->si", beta, samples.grasp_offsets)
    return np.cross(delta, force_part(samples.wrench_object))


def capability_p1(samples: Samples, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """k_i of P1 at every sample for coefficients α, β of shape (S, N); returns (S, N).

    NaN where arm i cannot move itself (see `self_supporting`).
    """
    h_delta = moment_wrench(-disturbance_moment(samples, beta), samples.d)
    rate = torque_rates(samples, samples.wrench_object)
    counter = torque_rates(samples, h_delta)
    k = np.stack([scale_limit(b + alpha[:, [i]] * c, a, tm) for i, (b, a, c, tm) in
                  enumerate(zip(samples.tau_bias, rate, counter, samples.tau_max))], axis=1)
    return np.where(self_supporting(samples), k, np.nan)


# --- named α/β rules -----------------------------------------------------------------

def _proportional(k0: np.ndarray) -> np.ndarray:
    """β_i = k_i / Σ_j k_j; uniform where Σk = 0; NaN read as 0.

    Where some k_i are +inf (J_iᵀ h_o^d = 0: nothing limits arm i's share), β is the
    limit of k_i / Σ_j k_j as those grow: the unlimited arms share equally, the others
    get 0, so that β always sums to 1 (huge finite stand-ins for inf would overflow Σk
    and give β = 0).
    """
    k0 = np.asarray(k0, float)
    if np.isfinite(k0.sum()):  # no NaN, no inf (the usual case): the plain ratio, no masks
        total = k0.sum(axis=1, keepdims=True)
        positive = total > 0
        return np.where(positive, k0 / np.where(positive, total, 1.0), 1.0 / k0.shape[1])
    k0 = np.nan_to_num(k0, nan=0.0, posinf=np.inf)
    unlimited = np.isposinf(k0)
    n_unlimited = unlimited.sum(axis=1, keepdims=True)
    finite = np.where(unlimited, 0.0, k0)
    total = finite.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        beta = np.where(total > 0, finite / total, 1.0 / k0.shape[1])
        return np.where(n_unlimited > 0, unlimited / np.maximum(n_unlimited, 1), beta)


def _uniform(k0: np.ndarray) -> np.ndarray:
    return np.full_like(k0, 1.0 / k0.shape[1])


BETA_RULES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "prop": _proportional,  # β_i = k_i / K0 from P0: capability-proportional (default)
    "uniform": _uniform,  # β_i = 1/N
}


@dataclass(frozen=True)
class Rule:
    """A named α/β rule: β from P0's k by ``beta``; α is ``"beta"`` (α = β) or ``"uniform"``."""

    name: str
    beta: str
    alpha: str
    doc: str


RULES: dict[str, Rule] = {r.name: r for r in (
    Rule("prop", "prop", "beta", "β ∝ k from P0 and α = β (the default K1)"),
    Rule("prop_alpha_uniform", "prop", "uniform", "β ∝ k from P0, α uniform"),
    Rule("uniform", "uniform", "uniform", "β uniform and α uniform (= α = β)"),
)}
DEFAULT_RULE = "prop"


def rule_coefficients(rule: str, k0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(α, β), each (S, N), of a named rule, from P0's k of shape (S, N)."""
    r = RULES[rule]
    beta = BETA_RULES[r.beta](k0)
    alpha = beta if r.alpha == "beta" else _uniform(k0)
    return alpha, beta


def capability_k1(samples: Samples, rule: str = DEFAULT_RULE,
                  k0: np.ndarray | None = None) -> np.ndarray:
    """k_i of P1 under a named rule, shape (S, N)."""
    k0 = capability_p0(samples) if k0 is None else k0
    alpha, beta = rule_coefficients(rule, k0)
    return capability_p1(samples, alpha, beta)


@dataclass(frozen=True)
class SelfSupport:
    """Where each arm cannot move itself, reduced to one number per arm and sample.

    Attributes:
        t: (S,) [s]. arm_names: per arm.
        ratio: (S, N) max_j |τ'_ij| / τ_max,ij (> 1: arm i cannot move itself).
        joint: (S, N) that joint j. need, limit: (S, N) its |τ'_ij| and τ_max,ij [N·m].
    """

    t: np.ndarray
    arm_names: tuple[str, ...]
    ratio: np.ndarray
    joint: np.ndarray
    need: np.ndarray
    limit: np.ndarray

    @classmethod
    def of(cls, samples: Samples) -> SelfSupport:
        """The reduction of ``samples``."""
        cols = []
        for bias, tau_max in zip(samples.tau_bias, samples.tau_max):
            over = np.abs(bias) / tau_max  # (S, n_i)
            j = np.argmax(over, axis=1)
            rows = np.arange(len(samples))
            cols.append((over[rows, j], j, np.abs(bias[rows, j]), tau_max[j]))
        ratio, joint, need, limit = (np.stack(c, axis=1) for c in zip(*cols))
        return cls(np.asarray(samples.t), tuple(samples.arm_names), ratio, joint, need, limit)

    @classmethod
    def concatenate(cls, parts: list[SelfSupport]) -> SelfSupport:
        """The reductions of consecutive chunks, as one."""
        return cls(np.concatenate([p.t for p in parts]), parts[0].arm_names,
                   *(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("ratio", "joint", "need", "limit")))

    def cannot_move_itself(self) -> bool:
        """Whether some arm cannot move itself at some sample."""
        return bool(np.any(self.ratio > 1 + SELF_SUPPORT_SLACK))

    def report(self, joint_names: Sequence[Sequence[str]] | None = None) -> list[str]:
        """One line per arm that cannot move itself somewhere: the joint, the span, the need.

        Those samples are infeasible for the per-arm programs (P0–P3′); the team
        programs (P4, P5) are computed as usual and their certificates decide the task.
        ``joint_names`` (per arm, its free joints' URDF names) names the joint; without
        them it is given by its index among the arm's free joints.
        """
        lines = []
        S = self.t.size
        for i, name in enumerate(self.arm_names):
            bad = self.ratio[:, i] > 1 + SELF_SUPPORT_SLACK
            if not bad.any():
                continue
            k = int(np.argmax(self.ratio[:, i]))
            idx = np.flatnonzero(bad)
            lines.append(
                f"arm '{name}' cannot move itself at {idx.size} of {S} samples "
                f"(t in [{self.t[idx[0]]:.4f}, {self.t[idx[-1]]:.4f}] s; worst: joint "
                f"{self._joint(joint_names, i, int(self.joint[k, i]))} needs |τ'| = "
                f"{self.need[k, i]:.4g} N·m > τ_max = "
                f"{self.limit[k, i]:.4g} N·m at t = {self.t[k]:.4f} s): the per-arm programs "
                "(K0, K1, P2, P3, P3′) are infeasible there; λ* and u* decide the task")
        return lines

    @staticmethod
    def _joint(names: Sequence[Sequence[str]] | None, arm: int, j: int) -> str:
        return f"'{names[arm][j]}'" if names is not None else f"{j} (of the free joints)"


def self_support_report(samples: Samples) -> list[str]:
    """`SelfSupport.report` of ``samples``."""
    return SelfSupport.of(samples).report()
