"""The object's motion: pose, twist and acceleration of its CoM at every sample.

All arrays are in world axes. Exact derivatives, no finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..errors import ScenarioError
from ..spatial import skew
from .scenario import TrajectorySpec, rpy_matrix, sample_count
from .time_law import law_at

_PLANE_AXES = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2)}


@dataclass(frozen=True)
class ObjectMotion:
    """The object's CoM motion over S samples.

    Attributes:
        t: (S,) [s].
        position: (S, 3) [m].
        rotation: (S, 3, 3), object frame to world.
        velocity, accel: (S, 3) [m/s], [m/s²].
        omega, omega_dot: (S, 3) ω [rad/s] and ω̇ [rad/s²].
    """

    t: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray


class ObjectState(NamedTuple):
    """The object's CoM state at one instant, world axes: one sample of an `ObjectMotion`.

    position (3,) [m]; rotation (3, 3) object frame to world; velocity (3,) [m/s];
    accel (3,) [m/s²]; omega (3,) ω [rad/s]; omega_dot (3,) ω̇ [rad/s²].
    """

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray

    @classmethod
    def from_motion(cls, motion: ObjectMotion, k: int) -> ObjectState:
        """Sample k of an `ObjectMotion`."""
        return cls(position=motion.position[k], rotation=motion.rotation[k],
                   velocity=motion.velocity[k], accel=motion.accel[k], omega=motion.omega[k],
                   omega_dot=motion.omega_dot[k])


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


def object_motion(spec: TrajectorySpec, rate: float | None = None,
                  times: np.ndarray | None = None) -> ObjectMotion:
    """Sample the trajectory at ``rate`` [Hz] (default: the spec's sample rate).

    ``times`` [s], if given, are the instants instead (e.g. a time law's grid points).
    """
    t = sample_times(spec.duration, rate or spec.sample_rate) if times is None else \
        np.asarray(times, float)
    return motion_at(spec, t)


def motion_at(spec: TrajectorySpec, t: np.ndarray) -> ObjectMotion:
    """The object's motion at the times ``t`` (S,) [s], e.g. one chunk of `sample_times`.

    R(t) = exp(S(ω t)) R_0 with ω the constant angular velocity, by Rodrigues'
    formula at every sample at once; a tabulated time law by `table_motion`.
    """
    t = np.asarray(t, float)
    if spec.time_law == "table":
        return table_motion(spec, t)
    if spec.spline:
        return spline_motion(spec, t)
    if spec.kind == "circle":
        p, v, a = _circle(spec, t)
    else:
        p, v, a = _line(spec, t)
    omega = np.broadcast_to(spec.angular_velocity, (t.size, 3)).copy()
    omega_dot = np.zeros_like(omega)
    R0 = rpy_matrix(spec.rpy_deg)
    w = np.asarray(spec.angular_velocity, float)
    rotation = _expm_so3_batch(w[None, :] * t[:, None]) @ R0
    return ObjectMotion(t, p, rotation, v, a, omega, omega_dot)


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


# --- the path and tabulated time laws ----------------------------------------------------


@dataclass(frozen=True)
class PathPoints:
    """The object's path x(s) at points s, with derivatives in s (world axes).

    The path parameter s is the angle swept [rad] on a circle (in the direction of
    its ``angular_rate``), the distance travelled [m] on a line, and the time of the
    given poses [s] on waypoints and poses. With a time law s(t): v = x′ṡ,
    a = x′s̈ + x″ṡ², ω = ω′ṡ, ω̇ = ω′s̈ + ω″ṡ² (ω″ = 0 on a circle and a line, whose
    object turns about a fixed axis).

    Attributes:
        s: (K,) [rad, m or s].
        position: (K, 3) x(s) [m]. rotation: (K, 3, 3), object frame to world.
        d1, d2: (K, 3) x′, x″ [m per unit s, per unit s²].
        omega1, omega2: (K, 3) ω′, ω″ [rad per unit s, per unit s²].
    """

    s: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    omega1: np.ndarray
    omega2: np.ndarray


def path_length(spec: TrajectorySpec) -> float:
    """L, the end of the path parameter: the circle's angle |ω| T [rad], the line's length [m].

    For a tabulated time law, the table's last s.
    """
    if spec.time_law == "table" and spec.law is not None:
        return float(spec.law[-1, 0])
    if spec.spline:  # the path parameter is the poses' own time
        assert spec.times is not None
        return float(spec.times[-1])
    if spec.kind == "circle":
        return abs(spec.angular_rate) * spec.duration
    return float(np.linalg.norm(np.asarray(spec.end) - np.asarray(spec.start)))


def path_points(spec: TrajectorySpec, s: np.ndarray) -> PathPoints:
    """x(s), x′(s), x″(s), R(s) and ω′ at the path parameters ``s`` (see `PathPoints`)."""
    s = np.asarray(s, float)
    if spec.spline:  # x(s) is the poses' motion at time s
        m = spline_motion(spec, s)
        return PathPoints(s, m.position, m.rotation, m.velocity, m.accel, m.omega,
                          m.omega_dot)
    R0 = rpy_matrix(spec.rpy_deg)
    if spec.kind == "circle":
        i, j = _PLANE_AXES[spec.plane]
        sign, r = (1.0 if spec.angular_rate >= 0 else -1.0), spec.radius
        th = sign * s + spec.phase
        p = np.tile(spec.centre, (s.size, 1))
        d1, d2 = np.zeros_like(p), np.zeros_like(p)
        p[:, i] += r * np.cos(th)
        p[:, j] += r * np.sin(th)
        d1[:, i], d1[:, j] = -sign * r * np.sin(th), sign * r * np.cos(th)
        d2[:, i], d2[:, j] = -r * np.cos(th), -r * np.sin(th)
        rate = abs(spec.angular_rate)
        w1 = np.asarray(spec.angular_velocity, float) / rate if rate else np.zeros(3)
    else:
        delta = np.asarray(spec.end, float) - np.asarray(spec.start, float)
        e = delta / np.linalg.norm(delta)
        p = spec.start + np.outer(s, e)
        d1, d2 = np.tile(e, (s.size, 1)), np.zeros((s.size, 3))
        w1 = np.zeros(3)  # a line's object keeps its orientation along a tabulated law
    rotation = np.stack([_expm_so3(w1 * sk) @ R0 for sk in s])
    return PathPoints(s, p, rotation, d1, d2, np.tile(w1, (s.size, 1)), np.zeros((s.size, 3)))


def table_motion(spec: TrajectorySpec, t: np.ndarray) -> ObjectMotion:
    """The object's motion at times t under the spec's tabulated time law."""
    if spec.law is None:
        raise ScenarioError("", "trajectory.time_law_table", "a table time law needs its table")
    s, sd, sdd = law_at(spec.law, t)
    pp = path_points(spec, s)
    return ObjectMotion(np.asarray(t, float), pp.position, pp.rotation, pp.d1 * sd[:, None],
                        pp.d1 * sdd[:, None] + pp.d2 * (sd**2)[:, None],
                        pp.omega1 * sd[:, None],
                        pp.omega1 * sdd[:, None] + pp.omega2 * (sd**2)[:, None])


# --- the user's path: waypoints and recorded poses ------------------------------------------


def spline_motion(spec: TrajectorySpec, t: np.ndarray) -> ObjectMotion:
    """The motion through the spec's poses (`allocator.scene.waypoints`), by C² splines.

    Positions: scipy's cubic ``make_interp_spline`` (``rest``: zero velocity at both ends;
    ``natural``: zero acceleration), or its ``make_smoothing_spline`` per coordinate where
    ``smoothing`` > 0. Orientations: scipy's ``RotationSpline``, whose angular rate and
    acceleration are in the object's frame: ω = R ω_body, ω̇ = R ω̇_body (the term
    ω × ω vanishes). v, a, ω, ω̇ are the splines' exact derivatives.
    """
    from scipy.interpolate import make_interp_spline, make_smoothing_spline

    assert spec.times is not None and spec.positions is not None
    t = np.clip(np.asarray(t, float), spec.times[0], spec.times[-1])
    if spec.smoothing > 0:
        fits = [make_smoothing_spline(spec.times, spec.positions[:, c], lam=spec.smoothing)
                for c in range(3)]
        p, v, a = (np.stack([f(t, nu) for f in fits], axis=1) for nu in range(3))
    else:
        zero = np.zeros(3)
        bc = ([(1, zero)], [(1, zero)]) if spec.boundary == "rest" else "natural"
        fit = make_interp_spline(spec.times, spec.positions, k=3, bc_type=bc)
        p, v, a = fit(t), fit(t, 1), fit(t, 2)
    if spec.quaternions is None:
        R = np.broadcast_to(rpy_matrix(spec.rpy_deg), (t.size, 3, 3)).copy()
        omega = np.zeros((t.size, 3))
        return ObjectMotion(t, p, R, v, a, omega, omega.copy())
    from scipy.spatial.transform import Rotation, RotationSpline

    rs = RotationSpline(spec.times, Rotation.from_quat(np.roll(spec.quaternions, -1, axis=1)))
    R = rs(t).as_matrix().reshape(t.size, 3, 3)
    w_body = np.asarray(rs(t, 1)).reshape(t.size, 3)
    wd_body = np.asarray(rs(t, 2)).reshape(t.size, 3)
    return ObjectMotion(t, p, R, v, a, (R @ w_body[:, :, None])[:, :, 0],
                        (R @ wd_body[:, :, None])[:, :, 0])
