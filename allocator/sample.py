"""Array data shared by every program: one instant (`Sample`) or a whole run (`Samples`).

These are the inputs of the core. They hold no robot model and no file: any
library that produces Jacobians and bias torques can fill them.

Task space: planar ``d = 3`` (world x–z plane, wrench ``(f_x, f_z, t_y)``) or
spatial ``d = 6`` (wrench ``(f, t)``). Every quantity is in world axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .contacts import Contacts

PLANAR_ROWS = (0, 2, 4)  # x, z, ω_y of a 6-D world-aligned twist or wrench


@dataclass(frozen=True)
class Sample:
    """Everything the programs need at one instant.

    Attributes:
        wrench_object: h_o^d, shape (d,) [N, N·m], wrench the arms must apply
            to the object about its CoM.
        grasp_offsets: r_i, shape (N, 3) [m], grasp point minus CoM, world axes.
        jacobians: J_i, each (d, n_i), world-aligned grasp-frame Jacobian rows
            of the task space.
        tau_bias: τ'_i, each (n_i,) [N·m], torque arm i needs to move itself.
        tau_max: each (n_i,) [N·m], symmetric torque limits.
        t: time [s], for messages only.
        tau_centre, tau_scale: each (n_i,), as `Samples.tau_centre` and ``tau_scale`` at
            this instant, or empty.
        contacts: the grasps' contacts at this instant (`allocator.contacts.Contacts`,
            normals (N, 3)), or None: every grasp a weld.
    """

    wrench_object: np.ndarray
    grasp_offsets: np.ndarray
    jacobians: tuple[np.ndarray, ...]
    tau_bias: tuple[np.ndarray, ...]
    tau_max: tuple[np.ndarray, ...]
    t: float = 0.0
    tau_centre: tuple[np.ndarray, ...] = ()
    tau_scale: tuple[np.ndarray, ...] = ()
    contacts: Contacts | None = None

    @property
    def d(self) -> int:
        """Task-space dimension, 3 (planar) or 6 (spatial)."""
        return int(self.wrench_object.shape[0])

    @property
    def n_arms(self) -> int:
        """Number of arms N."""
        return len(self.jacobians)


@dataclass(frozen=True)
class Samples:
    """A whole trajectory, stacked over S samples.

    Attributes:
        t: shape (S,) [s].
        wrench_object: shape (S, d) [N, N·m].
        grasp_offsets: shape (S, N, 3) [m].
        jacobians: per arm, shape (S, d, n_i).
        tau_bias: per arm, shape (S, n_i) [N·m].
        tau_max: per arm, shape (n_i,) [N·m].
        arm_names: per arm.
        q, dq, ddq: per arm joint states, shape (S, n_i) [rad, rad/s, rad/s²],
            kept for checks; empty when the samples were not made from robots.
        tau_centre, tau_scale: per arm, shape (S, n_i): the middle c [N·m] of each joint's
            torque range and its row scale σ [-], where `allocator.drives.with_drives` wrote
            the samples for ranges that are not symmetric constants (then ``tau_bias`` is
            (τ' − c)/σ and ``jacobians`` are J/σ); empty otherwise.
        contacts: the grasps' contacts (`allocator.contacts.Contacts`), or None: every grasp
            a weld.
    """

    t: np.ndarray
    wrench_object: np.ndarray
    grasp_offsets: np.ndarray
    jacobians: tuple[np.ndarray, ...]
    tau_bias: tuple[np.ndarray, ...]
    tau_max: tuple[np.ndarray, ...]
    arm_names: tuple[str, ...]
    q: tuple[np.ndarray, ...] = field(default=())
    dq: tuple[np.ndarray, ...] = field(default=())
    ddq: tuple[np.ndarray, ...] = field(default=())
    tau_centre: tuple[np.ndarray, ...] = field(default=())
    tau_scale: tuple[np.ndarray, ...] = field(default=())
    contacts: Contacts | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def d(self) -> int:
        """Task-space dimension, 3 (planar) or 6 (spatial)."""
        return int(self.wrench_object.shape[1])

    @property
    def n_arms(self) -> int:
        """Number of arms N."""
        return len(self.jacobians)

    def __getitem__(self, k: int) -> Sample:
        return Sample(
            wrench_object=self.wrench_object[k],
            grasp_offsets=self.grasp_offsets[k],
            jacobians=tuple(J[k] for J in self.jacobians),
            tau_bias=tuple(b[k] for b in self.tau_bias),
            tau_max=self.tau_max,
            t=float(self.t[k]),
            tau_centre=tuple(c[k] for c in self.tau_centre),
            tau_scale=tuple(s[k] for s in self.tau_scale),
            contacts=None if self.contacts is None else self.contacts.at(k),
        )


TIE_TOL = 1e-9  # relative: values this close to a series' extreme are ties (`first_minimum`)


def first_minimum(values: np.ndarray, tol: float = TIE_TOL) -> int | None:
    """Index of the first sample at the minimum of a series, ties within ``tol``.

    The minimum is over the samples that are not NaN (±inf included: −inf is the
    smallest). A finite sample ``v`` ties with a finite minimum ``low`` where
    ``v ≤ low + tol·max(1, |low|)``; an infinite minimum ties only with itself. On a
    periodic trajectory every cycle repeats its minimum to a rounding, and the rounding
    must not pick the cycle: the first one is reported. None where every sample is NaN.

    Every "time at the minimum" the toolkit reports (the study's summary and table, a
    sweep's columns, the failure summary, the figures' worst instant) is this index.
    """
    v = np.asarray(values, float)
    seen = ~np.isnan(v)
    if not seen.any():
        return None
    low = float(v[seen].min())
    at = v == low if not np.isfinite(low) else seen & (v <= low + tol * max(1.0, abs(low)))
    return int(np.flatnonzero(at)[0])


def first_maximum(values: np.ndarray, tol: float = TIE_TOL) -> int | None:
    """Index of the first sample at the maximum of a series, ties within ``tol``.

    `first_minimum` of the negated series: NaN samples are left out, +inf is the largest.
    """
    return first_minimum(-np.asarray(values, float), tol)
