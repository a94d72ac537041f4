"""Grasps that can slip: each arm's contact with the object, as arrays for the programs.

A grasp is a weld (``rigid``: any force and moment), a Coulomb point contact (``point``: a
force only, f_n = n·f ≥ 0 along the inward normal n, ‖f_t‖ ≤ μ f_n, f_n ≤ f_max) or a soft
finger (``soft``: a point contact plus a moment about the normal, |m_n| ≤ γ f_n, γ the
``torsion`` [m]). `ContactModel` holds what does not change along the run (per arm), and
`Contacts` adds the normals in world axes at each sample (they turn with the object).

The programs read them through `allocator.programs.contact`: in the plane the cone is two
rays and every program stays an LP; in space the LPs take the pyramid of ``cone_sides``
faces inscribed in the cone (a certified lower bound of the cone's capability), and every
certificate checks the exact cone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

KINDS = ("rigid", "point", "soft")


@dataclass(frozen=True)
class ContactModel:
    """Per arm, the kind of its contact and its constants.

    Attributes:
        kind: per arm, one of `KINDS`.
        mu: (N,) μ_i [-] (0 for a weld).
        normal_force_max: (N,) f_max,i [N], inf: no grip bound.
        torsion: (N,) γ_i [m], |m_n| ≤ γ f_n of a soft contact (0 otherwise).
        cone_sides: faces of the pyramid inscribed in each cone in space (the LPs').
        normal_force_min: (N,) a least grip f_min,i ≤ n·f [N] the programs ask for, or
            None (0: a contact may carry nothing). No scenario key sets it: the closed
            loop with contacts (`allocator.check.contact_sim`) plans its feed-forward
            with one.
    """

    kind: tuple[str, ...]
    mu: np.ndarray
    normal_force_max: np.ndarray
    torsion: np.ndarray
    cone_sides: int = 8
    normal_force_min: np.ndarray | None = None

    @property
    def any(self) -> bool:
        """Whether some grasp is not a weld."""
        return any(k != "rigid" for k in self.kind)

    def subset(self, keep: Sequence[int]) -> ContactModel:
        """The arms ``keep`` only (the survivors of a failure)."""
        keep = list(keep)
        return ContactModel(kind=tuple(self.kind[i] for i in keep), mu=self.mu[keep],
                            normal_force_max=self.normal_force_max[keep],
                            torsion=self.torsion[keep], cone_sides=self.cone_sides,
                            normal_force_min=None if self.normal_force_min is None else
                            self.normal_force_min[keep])


@dataclass(frozen=True)
class Contacts:
    """The contacts along a run: the model and each grasp's contact frame in world axes.

    Attributes:
        model: the constants.
        frames: (S, N, 3, 3) per grasp the rows n_i, t1_i, t2_i in world axes at each sample:
            the inward unit normal and two unit tangents, R(t) times the object frame's
            (`contact_frame`), so that they turn with the object; (N, 3, 3) at one instant.
    """

    model: ContactModel
    frames: np.ndarray

    @property
    def normals(self) -> np.ndarray:
        """(S, N, 3) (or (N, 3)) the inward normals n_i."""
        return self.frames[..., 0, :]

    def at(self, k: int) -> Contacts:
        """The instant k."""
        return Contacts(self.model, self.frames[k])

    def rows(self, sl: slice) -> Contacts:
        """The samples ``sl``."""
        return Contacts(self.model, self.frames[sl])

    def subset(self, keep: Sequence[int]) -> Contacts:
        """The arms ``keep`` only."""
        keep = list(keep)
        return Contacts(self.model.subset(keep), self.frames[..., keep, :, :])

    def stacked(self) -> Contacts:
        """One instant as a run of one sample (frames (1, N, 3, 3))."""
        return self if self.frames.ndim == 4 else Contacts(self.model, self.frames[None])


def contact_frame(normal: np.ndarray) -> np.ndarray:
    """(3, 3) rows n, t1, t2 (right-handed) from an inward normal in the object frame."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    e = np.eye(3)[int(np.argmin(np.abs(n)))]
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1)
    return np.array([n, t1, np.cross(n, t1)])


def world_frames(rotation: np.ndarray, frames_object: np.ndarray) -> np.ndarray:
    """R(t) applied to each grasp's frame: (S, N, 3, 3) from R (S, 3, 3) and (N, 3, 3)."""
    return np.einsum("sij,nkj->snki", rotation, frames_object)
