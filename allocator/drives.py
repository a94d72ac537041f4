"""The joint drives' torque ranges, and the samples written so that every program keeps its form.

A drive gives joint j a torque range ``lower_j ≤ τ_j ≤ upper_j`` [N·m] (``torque_range``; a
``torque_limit`` τ is the range [−τ, τ]). With ``torque_speed`` the torque in the direction of
motion falls with the joint speed q̇_j [rad/s]:

    upper_j(q̇) = upper_j · max(0, 1 − q̇_j/ω₀,j)   where q̇_j > 0,
    lower_j(q̇) = lower_j · max(0, 1 + q̇_j/ω₀,j)   where q̇_j < 0,

and against the motion the full limit stays (the drive's torque–speed line, ω₀ its no-load
speed).

Every program is written for a symmetric range, |τ'_i + J_iᵀ h_i| ≤ τ_max,i. A range is one:
with the middle c = (upper + lower)/2 and the half-width r = (upper − lower)/2,

    lower ≤ τ' + Jᵀh ≤ upper   ⇔   |(τ' − c) + Jᵀh| ≤ r,

so `with_drives` moves τ' by c and sets τ_max = r. Where r changes from sample to sample (the
torque–speed line), the row of joint j at sample k is divided by σ_kj = r_kj / r̄_j, with r̄
the half-width at rest:

    |(τ' − c)/σ + (J/σ)ᵀ h| ≤ r̄,

the same set of h, so τ_max stays one constant per joint and every program, closed form,
certificate and polytope reads the samples unchanged. `Samples.tau_centre` and
`Samples.tau_scale` keep c and σ; `arm_torques` gives the joints' torques back.

A symmetric constant range leaves the samples as they were, bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import AllocatorError
from .sample import Samples


@dataclass(frozen=True)
class Drive:
    """One arm's joint drives.

    Attributes:
        lower, upper: (n,) [N·m] the torque range at rest, lower < upper.
        no_load_speed: (n,) [rad/s] ω₀ of the torque–speed line; inf: the torque does not fall
            with speed.
    """

    lower: np.ndarray
    upper: np.ndarray
    no_load_speed: np.ndarray

    @classmethod
    def symmetric(cls, tau_max: np.ndarray) -> Drive:
        """|τ_j| ≤ τ_max,j at every speed."""
        tm = np.asarray(tau_max, float)
        return cls(lower=-tm, upper=tm.copy(), no_load_speed=np.full(tm.shape, np.inf))

    @property
    def centre(self) -> np.ndarray:
        """C = (upper + lower)/2 [N·m], (n,)."""
        return 0.5 * (self.upper + self.lower)

    @property
    def half_range(self) -> np.ndarray:
        """r̄ = (upper − lower)/2 [N·m], (n,): the programs' τ_max."""
        return 0.5 * (self.upper - self.lower)

    @property
    def is_symmetric(self) -> bool:
        """Whether the range is [−τ, τ] at every speed (the samples stay as they are)."""
        return bool(np.all(self.lower == -self.upper) and self.speed_free)

    @property
    def speed_free(self) -> bool:
        """Whether no joint's torque falls with speed."""
        return bool(np.all(np.isinf(self.no_load_speed)))

    def bounds(self, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) [N·m] at joint speeds ``dq`` (…, n) [rad/s], each shaped like dq."""
        dq = np.asarray(dq, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            fall = np.where(np.isinf(self.no_load_speed), 0.0, dq / self.no_load_speed)
        up = np.where(fall > 0, self.upper * np.maximum(0.0, 1.0 - fall), self.upper)
        lo = np.where(fall < 0, self.lower * np.maximum(0.0, 1.0 + fall), self.lower)
        return np.broadcast_to(lo, dq.shape).copy(), np.broadcast_to(up, dq.shape).copy()


def with_drives(samples: Samples, drives: Sequence[Drive]) -> Samples:
    """``samples`` (τ' as the arms need it, any ``tau_max``) written for the drives' ranges.

    See the module docstring. A torque–speed line needs the joint speeds ``samples.dq``.

    Raises:
        AllocatorError: the number of drives is not the number of arms, or a torque–speed
            line without the joint speeds.
    """
    if len(drives) != samples.n_arms:
        raise AllocatorError(f"{len(drives)} drives for {samples.n_arms} arms")
    if all(d.is_symmetric for d in drives):
        return dataclasses.replace(samples, tau_max=tuple(d.upper.copy() for d in drives),
                                   tau_centre=(), tau_scale=())
    bias, jac, centre, scale = [], [], [], []
    for i, (d, b, J) in enumerate(zip(drives, samples.tau_bias, samples.jacobians,
                                      strict=True)):
        if d.speed_free:
            c = d.centre
            bias.append(b - c)
            jac.append(J)
            centre.append(np.broadcast_to(c, b.shape).copy())
            scale.append(np.ones(b.shape))
            continue
        if len(samples.dq) != samples.n_arms:
            raise AllocatorError(f"arm '{samples.arm_names[i]}': its torque falls with speed "
                                 f"(torque_speed) and the samples hold no joint speeds")
        lo, up = d.bounds(samples.dq[i])
        c = 0.5 * (up + lo)
        sigma = 0.5 * (up - lo) / d.half_range
        bias.append((b - c) / sigma)
        jac.append(J / sigma[:, None, :])
        centre.append(c)
        scale.append(sigma)
    return dataclasses.replace(samples, tau_bias=tuple(bias), jacobians=tuple(jac),
                               tau_max=tuple(d.half_range for d in drives),
                               tau_centre=tuple(centre), tau_scale=tuple(scale))


def team_drive(drives: Sequence[Drive]) -> Drive:
    """The arms' drives as one, their joints stacked."""
    return Drive(lower=np.concatenate([d.lower for d in drives]),
                 upper=np.concatenate([d.upper for d in drives]),
                 no_load_speed=np.concatenate([d.no_load_speed for d in drives]))


def stacked_form(drive: Drive, bias: np.ndarray, Jt: np.ndarray, dq: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked τ' (S, J) and Jᵀ (S, J, d) of a team (`team_drive`) in the drives' form.

    Returns (τ' − c)/σ, Jᵀ/σ and c/σ (`allocator.programs.stacked.Stacked.tau_centre`).
    ``dq`` (S, J) [rad/s] is needed where a torque falls with speed.

    Raises:
        AllocatorError: a torque–speed line and no ``dq``.
    """
    if drive.speed_free:
        c = np.broadcast_to(drive.centre, bias.shape)
        return bias - c, Jt, c.copy()
    if dq is None:
        raise AllocatorError("the drives' torque falls with speed (torque_speed): the joint "
                             "speeds q̇ are needed")
    lo, up = drive.bounds(dq)
    sigma = 0.5 * (up - lo) / drive.half_range
    c = 0.5 * (up + lo)
    return (bias - c) / sigma, Jt / sigma[..., None], c / sigma


def arm_torques(samples: Samples, arm: int, wrench: np.ndarray) -> np.ndarray:
    """Arm ``arm``'s joint torques τ' + Jᵀh [N·m], (S, n_i), for wrenches ``wrench`` (S, d).

    The torques the drives give, whatever form `with_drives` wrote the samples in.
    """
    tau = samples.tau_bias[arm] + np.einsum("sdn,sd->sn", samples.jacobians[arm], wrench)
    if not samples.tau_centre:
        return tau
    return tau * samples.tau_scale[arm] + samples.tau_centre[arm]


def range_use(tau: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """|τ − c| / r [-]: 1 at either end of the range [lower, upper], 0 in its middle c.

    |τ|/τ_max for a symmetric range (exactly: the factors 2 cancel).
    """
    return np.abs(2.0 * tau - (upper + lower)) / (upper - lower)


def torque_bounds(samples: Samples, arm: int) -> tuple[np.ndarray, np.ndarray]:
    """Arm ``arm``'s torque range (lower, upper) [N·m] at each sample, (S, n_i)."""
    S, tm = len(samples), samples.tau_max[arm]
    if not samples.tau_centre:
        return np.broadcast_to(-tm, (S, tm.size)).copy(), np.broadcast_to(tm, (S, tm.size)).copy()
    r = tm * samples.tau_scale[arm]
    return samples.tau_centre[arm] - r, samples.tau_centre[arm] + r
