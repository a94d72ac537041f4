"""Can the team follow the path at all? Clearance between the arms, the object and themselves.

From the URDFs' collision geometry (Pinocchio's ``buildGeomFromUrdf``, distances by coal,
which ``pin`` installs) and the object as its box, at every sample of the joint states:

- every link of one arm against every link of another;
- every link against the object, except the links that hold it: the arm's ``holding_links``,
  by default those moved by its last moving joint (the hand and what is fixed to it);
- an arm's links against its own, except pairs on one body or on bodies joined by a joint
  (adjacent), and pairs already within `SELF_TOUCH` [m] at the arm's reference posture
  (its ``ik_seed``, else the neutral one), which touch by design as an SRDF would list;

The smallest distance over those pairs is the sample's clearance [m], with the pair that
gives it; 0 (coal's distance of intersecting meshes) is a collision. An arm whose URDF has
no collision geometry is *unchecked*, never clear. Pairs are taken nearest first by a
lower bound (centre distance less both bounding radii) and the search stops when the bound
passes the best distance found, so the result is the exact minimum.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from ..errors import ScenarioError
from ..scene.scenario import Scenario
from ..scene.trajectory import object_motion
from .model import ArmModel

SELF_TOUCH = 1e-3  # [m] an arm's own pairs this close at its reference posture touch by design
OBJECT = "object"


@dataclass(frozen=True)
class Clearance:
    """The team's clearance along the path.

    Attributes:
        t: (S,) [s].
        clearance: (S,) the smallest distance between the checked bodies [m] (0: they
            intersect; +inf where nothing is checked).
        pair: (S,) the two bodies of that distance, ``arm/link – arm/link`` or ``– object``.
        unchecked: arms whose URDF has no collision geometry.
        pairs: number of body pairs checked at every sample.
    """

    t: np.ndarray
    clearance: np.ndarray
    pair: np.ndarray
    unchecked: tuple[str, ...]
    pairs: int

    @classmethod
    def join(cls, parts: list[Clearance]) -> Clearance:
        """Consecutive chunks' clearances as one."""
        if len(parts) == 1:
            return parts[0]
        return cls(np.concatenate([p.t for p in parts]),
                   np.concatenate([p.clearance for p in parts]),
                   np.concatenate([p.pair for p in parts]), parts[0].unchecked, parts[0].pairs)

    @property
    def collided(self) -> np.ndarray:
        """(S,) bool: two checked bodies intersect."""
        return self.clearance <= 0.0

    def summary(self) -> dict[str, object]:
        """Smallest clearance, its time and pair, the collisions (first one) and the unchecked."""
        finite = np.isfinite(self.clearance)
        out: dict[str, object] = {"unchecked": list(self.unchecked), "pairs": self.pairs,
                                  "collisions": int(self.collided.sum())}
        if finite.any():
            k = int(np.argmin(np.where(finite, self.clearance, np.inf)))
            out |= {"min_m": float(self.clearance[k]), "t_at_min": float(self.t[k]),
                    "pair": str(self.pair[k])}
        if self.collided.any():
            k = int(np.argmax(self.collided))
            out["first_collision"] = {"t": float(self.t[k]), "pair": str(self.pair[k])}
        return out


class _Body:
    """One collision geometry: its owner, its placement source and its bounding sphere."""

    def __init__(self, name: str, geometry: coal.CollisionGeometry, arm: int,
                 index: int, joint: int) -> None:
        geometry.computeLocalAABB()
        self.name, self.geometry, self.arm, self.index, self.joint = name, geometry, arm, \
            index, joint
        self.centre = np.asarray(geometry.aabb_center, float)
        self.radius = float(geometry.aabb_radius)


class TeamGeometry:
    """The team's collision bodies and the pairs to check (module docstring)."""

    _last_rot: np.ndarray | None
    _last_centres: np.ndarray
    _travel: np.ndarray
    _d: np.ndarray
    _ta: np.ndarray
    _tb: np.ndarray
    _ia: np.ndarray
    _ib: np.ndarray
    _r: np.ndarray
    _radius: np.ndarray
    _local: np.ndarray

    def __init__(self, scenario: Scenario, arms: tuple[ArmModel, ...]) -> None:
        self.arms = arms
        self.models: list[pin.GeometryModel | None] = []
        self.datas: list[pin.GeometryData | None] = []
        self.bodies: list[_Body] = []
        self.pairs: list[tuple[_Body, _Body]] = []
        unchecked = []
        for i, arm in enumerate(arms):
            own = _arm_geometry(arm)
            if own is None:
                self.models.append(None)
                self.datas.append(None)
                unchecked.append(arm.name)
                continue
            gm, self_pairs = own
            self.models.append(gm)
            self.datas.append(pin.GeometryData(gm))
            mine = [_Body(f"{arm.name}/{_link(obj.name)}", obj.geometry, i, g,
                          int(obj.parentJoint)) for g, obj in enumerate(gm.geometryObjects)]
            links = {b.name.split("/", 1)[1] for b in mine}
            unknown = [n for n in arm.spec.holding_links if n not in links]
            if unknown:
                raise ScenarioError(scenario.path, f"arms[{i}].holding_links",
                                    f"{', '.join(repr(n) for n in unknown)} "
                                    f"{'is' if len(unknown) == 1 else 'are'} not a link with "
                                    f"collision geometry of arm '{arm.name}' (those are "
                                    f"{', '.join(sorted(links))})")
            self.pairs += [(a, b) for a in self.bodies for b in mine]  # with every other arm
            self.pairs += [(mine[g], mine[h]) for g, h in self_pairs]
            self.bodies += mine
        self.unchecked = tuple(unchecked)
        box = scenario.object.size
        self.object = None if box is None else _Body(OBJECT, coal.Box(*box), -1, -1, -1)
        if self.object is not None:
            self.pairs += [(a, self.object) for a in self.bodies if not self._holds(a)]
        self._index_pairs()

    def _holds(self, body: _Body) -> bool:
        """The body is one of its arm's links that hold the object.

        Its ``holding_links``, else those moved by the arm's last moving joint (the hand).
        """
        arm = self.arms[body.arm]
        named = arm.spec.holding_links
        if named:
            return body.name.split("/", 1)[1] in named
        return body.joint == arm.model.njoints - 1

    @staticmethod
    def _world(arm: ArmModel, gm: pin.GeometryModel, gd: pin.GeometryData,
               q: np.ndarray) -> list[pin.SE3]:
        pin.updateGeometryPlacements(arm.model, arm.data, gm, gd, np.asarray(q, float))
        base = arm.base_to_world()
        return [base * gd.oMg[g] for g in range(gm.ngeoms)]

    def clearance(self, q: list[np.ndarray], object_pose: pin.SE3 | None) -> tuple[float, str]:
        """The smallest distance over the pairs at joint states q (one (n_i,) per arm).

        Consecutive calls are one path: a pair's distance can have shrunk since it was last
        computed by at most the travel of its two bodies since then (each body's centre
        displacement plus its rotation angle times its radius, summed over the calls), so
        each pair's lower bound is the larger of that and the bounding spheres' gap.
        """
        poses: list[pin.SE3] = []
        for arm, gm, gd, qi in zip(self.arms, self.models, self.datas, q, strict=True):
            if gm is not None:
                poses.extend(self._world(arm, gm, gd, qi))
        if self.object is not None:
            poses.append(object_pose if object_pose is not None else pin.SE3.Identity())
        rot = np.array([p.rotation for p in poses])
        centres = np.einsum("bij,bj->bi", rot, self._local) + np.array(
            [p.translation for p in poses])
        if self._last_rot is not None:  # the travel bound since the last call
            cos = (np.einsum("bij,bij->b", rot, self._last_rot) - 1.0) / 2.0
            angle = np.arccos(np.clip(cos, -1.0, 1.0))
            self._travel += np.linalg.norm(centres - self._last_centres, axis=1) + \
                angle * self._radius
        self._last_rot, self._last_centres = rot, centres
        gap = np.sqrt(((centres[self._ia] - centres[self._ib]) ** 2).sum(axis=1)) - self._r
        moved = self._d - (self._travel[self._ia] - self._ta) - (self._travel[self._ib] - self._tb)
        bound = np.maximum(gap, moved)
        best, name = np.inf, ""
        for k in np.argsort(bound):
            if bound[k] >= best:
                break
            ia, ib = self._ia[k], self._ib[k]
            a, b = self._all[ia], self._all[ib]
            d = _distance(a, poses[ia], b, poses[ib])
            self._d[k], self._ta[k], self._tb[k] = d, self._travel[ia], self._travel[ib]
            if d < best:
                best, name = d, f"{a.name} – {b.name}"
        return max(best, 0.0), name

    def _index_pairs(self) -> None:
        """The pairs as indices into the bodies in placement order (arms, then the object)."""
        self._all = self.bodies + ([self.object] if self.object is not None else [])
        at = {id(b): k for k, b in enumerate(self._all)}
        self._ia = np.array([at[id(a)] for a, _ in self.pairs], dtype=np.intp)
        self._ib = np.array([at[id(b)] for _, b in self.pairs], dtype=np.intp)
        self._radius = np.array([b.radius for b in self._all])
        self._local = np.array([b.centre for b in self._all])
        self._r = self._radius[self._ia] + self._radius[self._ib]
        # the path so far: each body's travel, each pair's last distance and the travels then
        self._travel = np.zeros(len(self._all))
        self._last_rot = None
        self._last_centres = np.zeros((len(self._all), 3))
        self._d = np.full(len(self.pairs), -np.inf)
        self._ta = np.zeros(len(self.pairs))
        self._tb = np.zeros(len(self.pairs))


def _link(geometry_name: str) -> str:
    """A geometry's link name (Pinocchio names them ``<link>_<k>``)."""
    head, _, tail = geometry_name.rpartition("_")
    return head if tail.isdigit() and head else geometry_name


def _arm_geometry(arm: ArmModel) -> tuple[pin.GeometryModel, list[tuple[int, int]]] | None:
    """The arm's collision geometry and the pairs of its own bodies to check (cached on the arm).

    Left out: pairs on one body or on bodies joined by a joint, and pairs within
    `SELF_TOUCH` at the reference posture (``ik_seed``, else neutral). None: no geometry.
    """
    if "collision" not in arm.cache:
        gm = _collision_model(arm)
        if gm is None or gm.ngeoms == 0:
            arm.cache["collision"] = None
        else:
            gd = pin.GeometryData(gm)
            seed = arm.spec.ik_seed
            q = pin.neutral(arm.model) if seed is None else np.asarray(seed, float)
            rest = TeamGeometry._world(arm, gm, gd, q)
            objs = gm.geometryObjects
            body = [_Body(o.name, o.geometry, 0, g, int(o.parentJoint))
                    for g, o in enumerate(objs)]
            parents = arm.model.parents
            pairs = []
            for g in range(len(body)):
                for h in range(g + 1, len(body)):
                    a, b = body[g], body[h]
                    if a.joint == b.joint or parents[a.joint] == b.joint or \
                            parents[b.joint] == a.joint:
                        continue  # one body, or bodies joined by a joint
                    if _distance(a, rest[g], b, rest[h]) <= SELF_TOUCH:
                        continue  # touching at the reference posture: by design
                    pairs.append((g, h))
            arm.cache["collision"] = (gm, pairs)
    return arm.cache["collision"]  # type: ignore[return-value]


@functools.lru_cache(maxsize=256)
def _declares_collision(urdf: Path, stamp: int) -> bool:
    """Whether the URDF has any ``<collision>`` element (cached per file and mtime)."""
    return "<collision" in urdf.read_text(encoding="utf-8")


def unchecked_team(scenario: Scenario) -> Clearance | None:
    """The clearance of a team none of whose URDFs has collision geometry, without loading it.

    None where some arm has geometry (then `team_clearance` checks it).
    """
    if any(_declares_collision(a.urdf, a.urdf.stat().st_mtime_ns) for a in scenario.arms):
        return None
    return Clearance(np.zeros(0), np.zeros(0), np.zeros(0, dtype=object),
                     tuple(a.name for a in scenario.arms), 0)


def _collision_model(arm: ArmModel) -> pin.GeometryModel | None:
    """The arm's collision geometry on its (reduced) model, or None if the URDF has none."""
    urdf = arm.spec.urdf
    if not _declares_collision(urdf, urdf.stat().st_mtime_ns):
        return None
    dirs = [str(p) for p in arm.spec.urdf.parents]  # package:// resolved above the URDF
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pin.buildGeomFromUrdf(arm.model, str(arm.spec.urdf), pin.COLLISION, dirs)


def _transform(p: pin.SE3) -> coal.Transform3s:
    return coal.Transform3s(p.rotation, p.translation)


_REQUEST = coal.DistanceRequest()  # exact: abs_err = rel_err = 0


def _distance(a: _Body, pa: pin.SE3, b: _Body, pb: pin.SE3) -> float:
    res = coal.DistanceResult()
    return float(coal.distance(a.geometry, _transform(pa), b.geometry, _transform(pb),
                               _REQUEST, res))


def team_clearance(scenario: Scenario, arms: tuple[ArmModel, ...], t: np.ndarray,
                   q: tuple[np.ndarray, ...]) -> Clearance:
    """The clearance at the samples ``t`` [s] with joint states ``q`` (one (S, n_i) per arm)."""
    team = TeamGeometry(scenario, arms)
    t = np.asarray(t, float)
    S = t.size
    out, pair = np.full(S, np.inf), np.full(S, "", dtype=object)
    if not team.pairs:
        return Clearance(t, out, pair, team.unchecked, 0)
    motion = object_motion(scenario.trajectory, times=t) if team.object is not None else None
    for k in range(S):
        pose = None if motion is None else pin.SE3(motion.rotation[k], motion.position[k])
        out[k], pair[k] = team.clearance([qi[k] for qi in q], pose)
    return Clearance(t, out, pair, team.unchecked, len(team.pairs))
