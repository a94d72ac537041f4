"""A grasp's contact with the object: the keys of ``grasp`` beside its point and frame.

    grasp = { point = [0.1, 0.0, 0.0], rpy_deg = [0, 180, 0], contact = "point", mu = 0.6,
              normal_force_max = 30.0 }   # [-], [N]

- ``contact``: ``"rigid"`` (default, a weld), ``"point"`` (a Coulomb point contact: a force
  only, pushing along the inward normal, ‖f_t‖ ≤ μ f_n) or ``"soft"`` (a point contact and a
  moment about the normal, |m_n| ≤ ``torsion`` × f_n, ``torsion`` in m);
- ``mu`` > 0 (required but for a weld), ``normal_force_max`` [N] (optional: the grip's bound),
  ``torsion`` [m] (soft only), ``cone_sides`` (the pyramid's faces in space, 3 … 64, default 8);
- ``normal``: the inward normal in the object frame (optional: by default the inward normal
  of the box face that holds the point; an error if it lies on no face, or on an edge).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..contacts import KINDS, ContactModel, Contacts, contact_frame, world_frames
from .reader import _Reader

FACE_TOL = 1e-6  # [m] a point this close to a face of the box lies on it
CONE_SIDES = 8


@dataclass(frozen=True)
class ContactSpec:
    """One grasp's contact (module docstring); ``normal`` unit, object frame, inward."""

    kind: str
    mu: float
    normal: np.ndarray
    normal_force_max: float = math.inf
    torsion: float = 0.0
    cone_sides: int = CONE_SIDES


KEYS = ("contact", "mu", "normal_force_max", "torsion", "normal", "cone_sides")


def read_contact(g: _Reader, point: np.ndarray, box: tuple[float, float, float] | None
                 ) -> ContactSpec | None:
    """The contact of the grasp table ``g`` at ``point`` [m] (object frame); None: a weld."""
    kind = g.string("contact", default="rigid", choices=KINDS)
    if kind == "rigid":
        extra = [k for k in KEYS[1:] if g.has(k)]
        if extra:
            raise g.fail(extra[0], "is for a contact that can slip: set contact = \"point\" "
                                   "or \"soft\" (a rigid grasp is a weld)")
        return None
    mu = g.number("mu", positive=True)
    fmax = g.number("normal_force_max", positive=True) if g.has("normal_force_max") \
        else math.inf
    if kind == "soft":
        torsion = g.number("torsion", nonnegative=True)
    elif g.has("torsion"):
        raise g.fail("torsion", "is for a soft contact (contact = \"soft\")")
    else:
        torsion = 0.0
    sides = g.raw("cone_sides", default=CONE_SIDES)
    if isinstance(sides, bool) or not isinstance(sides, int) or not 3 <= sides <= 64:
        raise g.fail("cone_sides", f"must be a whole number in 3 … 64, got {sides!r}")
    if g.has("normal"):
        n = g.vector("normal")
        if not np.linalg.norm(n) > 0:
            raise g.fail("normal", "must not be zero")
        n = n / np.linalg.norm(n)
    else:
        n = _face_normal(g, point, box)
    return ContactSpec(kind=kind, mu=mu, normal=n, normal_force_max=fmax, torsion=torsion,
                       cone_sides=sides)


def _face_normal(g: _Reader, point: np.ndarray, box: tuple[float, float, float] | None
                 ) -> np.ndarray:
    """The inward normal of the box face that holds ``point``."""
    if box is None:
        raise g.fail("normal", "is needed: the object has no box whose face would give it")
    half = np.asarray(box, float) / 2
    on = np.flatnonzero(np.abs(np.abs(point) - half) <= FACE_TOL)
    if on.size == 0:
        raise g.fail("point", f"lies on no face of the object's box (half-size "
                              f"{half.tolist()} m): give the contact's normal")
    if on.size > 1:
        raise g.fail("point", f"lies on an edge of the object's box (axes "
                              f"{', '.join('xyz'[k] for k in on)}): give the contact's normal")
    n = np.zeros(3)
    n[on[0]] = -np.sign(point[on[0]])
    return n


def team_contacts(specs: Sequence[Any], rotation: np.ndarray) -> Contacts | None:
    """The arms' contacts along a run with the object's R(t) (S, 3, 3); None: all welds.

    ``specs``: the arms' `ArmSpec` (their ``contact``). A weld is kind ``rigid``
    (μ 0, no bound); the pyramid has the most ``cone_sides`` any contact asks for.
    """
    contacts = [getattr(s, "contact", None) for s in specs]
    if all(c is None for c in contacts):
        return None
    model = ContactModel(
        kind=tuple("rigid" if c is None else c.kind for c in contacts),
        mu=np.array([0.0 if c is None else c.mu for c in contacts]),
        normal_force_max=np.array([math.inf if c is None else c.normal_force_max
                                   for c in contacts]),
        torsion=np.array([0.0 if c is None else c.torsion for c in contacts]),
        cone_sides=max(c.cone_sides for c in contacts if c is not None))
    frames = np.array([np.eye(3) if c is None else contact_frame(c.normal) for c in contacts])
    return Contacts(model, world_frames(np.asarray(rotation, float), frames))


def refuse_contacts(scenario: Any, what: str) -> None:
    """A `ScenarioError` naming the first grasp that can slip, for a program without contacts.

    ``what``: the program, in words (``design --goal min-time``).
    """
    from ..errors import ScenarioError

    for k, a in enumerate(scenario.arms):
        if a.contact is not None:
            raise ScenarioError(scenario.path, f"arms[{k}].grasp.contact",
                                f"arm '{a.name}' holds by a {a.contact.kind} contact: {what} "
                                f"does not take grasps that can slip yet; use contact = "
                                f"\"rigid\" for it")
