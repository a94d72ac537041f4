"""The object's motion: pose, twist and acceleration of its CoM at every sample.

All arrays are in world axes. Exact derivatives, no finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..spatial import skew
from .scenario import TrajectorySpec, rpy_matrix, sample_count

_PLANE_AXES = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2)}


@dataclass(frozen=True)
class ObjectMotion:
    """The object's CoM motion over S samples.

    Attributes:
        t: (S,) [s].
        position: (S, 3) [m].
        rotation: (S, 3, 3), object frame to world.
        velocity, accel: (S, 3) [m/s], [m/s²].
        omega, alpha: (S, 3) [rad/s], [rad/s²].
    """

    t: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray


def sample_times(duration: float, rate: float) -> np.ndarray:
    """t_k = k / rate for k = 0 … S − 1, never past the duration [s].

    The grid is truncated (:func:`~allocator.scene.scenario.sample_count`): it keeps
    the period 1 / rate, so the last sample is the last multiple of the period
    within the duration, the end itself when duration · rate is whole.
    """
    t = np.arange(sample_count(duration, rate)) / rate
    if t.size:
        t[-1] = min(t[-1], duration)  # a rounding step past the end lands on it
    return t


def object_motion(spec: TrajectorySpec, rate: float | None = None) -> ObjectMotion:
    """Sample the trajectory at ``rate`` [Hz] (default: the spec's sample rate)."""
    return motion_at(spec, sample_times(spec.duration, rate or spec.sample_rate))


def motion_at(spec: TrajectorySpec, t: np.ndarray) -> ObjectMotion:
    """The object's motion at the times ``t`` (S,) [s], e.g. one chunk of `sample_times`.

    R(t) = exp(S(ω t)) R_0 with ω the constant angular velocity, by Rodrigues'
    formula at every sample at once.
    """
    t = np.asarray(t, float)
    if spec.kind == "circle":
        p, v, a = _circle(spec, t)
    else:
        p, v, a = _line(spec, t)
    omega = np.broadcast_to(spec.angular_velocity, (t.size, 3)).copy()
    alpha = np.zeros_like(omega)
    R0 = rpy_matrix(spec.rpy_deg)
    w = np.asarray(spec.angular_velocity, float)
    rotation = _expm_so3_batch(w[None, :] * t[:, None]) @ R0
    return ObjectMotion(t, p, rotation, v, a, omega, alpha)


def _circle(spec: TrajectorySpec, t: np.ndarray) -> tuple[np.ndarray, ...]:
    i, j = _PLANE_AXES[spec.plane]
    w, r = spec.angular_rate, spec.radius
    th = w * t + spec.phase
    p = np.tile(spec.centre, (t.size, 1))
    v, a = np.zeros_like(p), np.zeros_like(p)
    p[:, i] += r * np.cos(th)
    p[:, j] += r * np.sin(th)
    v[:, i], v[:, j] = -r * w * np.sin(th), r * w * np.cos(th)
    a[:, i], a[:, j] = -r * w**2 * np.cos(th), -r * w**2 * np.sin(th)
    return p, v, a


def _line(spec: TrajectorySpec, t: np.ndarray) -> tuple[np.ndarray, ...]:
    T = spec.duration
    s = np.clip(t / T, 0.0, 1.0)
    if spec.time_law == "quintic":  # rest-to-rest, zero acceleration at both ends
        u, du, ddu = 10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / T, \
            (60 * s - 180 * s**2 + 120 * s**3) / T**2
    else:  # cubic: rest-to-rest, zero velocity at both ends
        u, du, ddu = 3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / T, (6 - 12 * s) / T**2
    delta = np.asarray(spec.end) - np.asarray(spec.start)
    return (spec.start + np.outer(u, delta), np.outer(du, delta), np.outer(ddu, delta))


def _expm_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix exp(S(φ)) by Rodrigues' formula."""
    th = float(np.linalg.norm(phi))
    K = skew(phi)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def _expm_so3_batch(phi: np.ndarray) -> np.ndarray:
    """`_expm_so3` of each row of ``phi`` (S, 3): (S, 3, 3)."""
    th = np.linalg.norm(phi, axis=1)  # [rad]
    K = np.zeros((phi.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    small = th < 1e-12
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.0, (1 - np.cos(safe)) / safe**2)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)
