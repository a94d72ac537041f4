"""Wrench algebra in the task space: grasp matrices, moments, the object's wrench.

Planar task space is the world x–z plane with wrench ``(f_x, f_z, t_y)``;
spatial is ``(f, t)``. ``(r × f)_y = r_z f_x − r_x f_z``.
"""

from __future__ import annotations

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """S(v), the 3×3 matrix with S(v) w = v × w."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def grasp_matrix(r: np.ndarray, d: int) -> np.ndarray:
    """G_i = [[I, 0], [S(r_i), I]] restricted to the task space, shape (d, d).

    Maps the wrench arm i applies at its grasp point to the wrench about the CoM.
    """
    if d == 6:
        G = np.eye(6)
        G[3:, :3] = skew(r)
        return G
    if d == 3:
        return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [r[2], -r[0], 1.0]])
    raise ValueError(f"task dimension must be 3 or 6, got {d}")


def force_part(h: np.ndarray) -> np.ndarray:
    """The force of a task wrench as a 3-vector in world axes [N]."""
    h = np.asarray(h)
    if h.shape[-1] == 6:
        return h[..., :3]
    f = np.zeros(h.shape[:-1] + (3,))
    f[..., 0], f[..., 2] = h[..., 0], h[..., 1]
    return f


def moment_wrench(t: np.ndarray, d: int) -> np.ndarray:
    """The pure moment t (3-vector, world axes) as a task wrench (0, t), shape (..., d)."""
    t = np.asarray(t)
    if d == 6:
        return np.concatenate([np.zeros(t.shape[:-1] + (3,)), t], axis=-1)
    out = np.zeros(t.shape[:-1] + (3,))
    out[..., 2] = t[..., 1]
    return out


def object_wrench(
    mass: float,
    inertia_world: np.ndarray,
    accel: np.ndarray,
    omega: np.ndarray,
    omega_dot: np.ndarray,
    gravity: np.ndarray,
    d: int,
) -> np.ndarray:
    """h_o^d by Newton–Euler about the CoM (paper Eq. 2), shape (..., d).

    f = m (a − g), t = I ω̇ + ω × I ω, with I the inertia in world axes.

    Args:
        mass: [kg].
        inertia_world: (..., 3, 3) [kg·m²] about the CoM, world axes.
        accel: (..., 3) CoM acceleration [m/s²].
        omega: (..., 3) angular velocity [rad/s].
        omega_dot: (..., 3) angular acceleration ω̇ [rad/s²].
        gravity: (3,) [m/s²].
        d: 3 or 6.
    """
    f = mass * (np.asarray(accel) - np.asarray(gravity))
    Iw = np.einsum("...ij,...j->...i", inertia_world, omega)
    t = np.einsum("...ij,...j->...i", inertia_world, omega_dot) + np.cross(omega, Iw)
    if d == 6:
        return np.concatenate([f, t], axis=-1)
    return np.stack([f[..., 0], f[..., 2], t[..., 1]], axis=-1)


def net_wrench(grasp_offsets: np.ndarray, wrenches: np.ndarray) -> np.ndarray:
    """Σ_i G_i h_i = Σ_i (f_i, t_i + r_i × f_i), the net wrench about the CoM.

    Args:
        grasp_offsets: (..., N, 3) r_i [m], world axes.
        wrenches: (..., N, d) h_i [N, N·m].

    Returns:
        (..., d).
    """
    wrenches = np.asarray(wrenches, float)
    moments = np.cross(grasp_offsets, force_part(wrenches))  # (..., N, 3) [N·m]
    return (wrenches + moment_wrench(moments, wrenches.shape[-1])).sum(axis=-2)
