"""The team's wrench polytope: every object wrench the arms can realise within their limits.

Arrays in, arrays out (no robot model here). Notation of FORMULATIONS.md:

- arm i's set of grasp wrenches, H_i = {h : |τ'_i + J_iᵀ h| ≤ τ_max,i}, mapped to the
  object's CoM by G_i: W_i = G_i H_i = {w : |τ'_i + J_iᵀ G_i⁻¹ w| ≤ τ_max,i};
- the team's set, their Minkowski sum T = W_1 ⊕ … ⊕ W_N = {Σ_i G_i h_i : h_i ∈ H_i};
- the task ray {s h_o^d : s ≥ 0}. P4 is max λ s.t. λ h_o^d ∈ T, so λ* is the scale at
  which the ray leaves T (`Polytope.ray_exit`).

For a square J_i, H_i is the parallelepiped J_i⁻ᵀ(box − τ'_i) and T a zonotope. In
general the vertices of H_i are enumerated from its half-spaces by Qhull
(``scipy.spatial.HalfspaceIntersection``, from the Chebyshev centre); the sum is the
convex hull (``scipy.spatial.ConvexHull``) of all sums of the arms' vertices, taken
one arm at a time with the hull's vertices kept. The facets of T are planes refitted
to the original vertices they touch, one row per facet: in the plane from Qhull's
equations, merged where it split one facet into coplanar triangles; in 5-D and up
from the simplices of Qhull's joggled hull ('QJ'), each naming k original points
(`_exact_facets`). In space the H-representation is returned together with 3-D
sections (`Polytope.section`: forces at zero moment, moments at zero force) for plots.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..errors import AllocatorError, Infeasible
from ..programs.blocks import Balance, Torque
from ..programs.contact import ContactRows
from ..programs.load import P4Data
from ..programs.stacked import stack_one, team_of
from ..sample import Sample
from ..solvers.warm import LPArrays, make_engine
from ..spatial import grasp_matrix
from .hull import (
    FORCE_ROWS,
    MOMENT_ROWS,
    Polytope,
    _interior_point,
    _merged_facets,
    from_halfspaces,
    from_vertices,
    minkowski_sum,
)

HULL_TOL = 1e-9  # a support value this far (relative) above a facet adds a point
# the warm engine of the support LPs: a simplex, so that support points are vertices
# (DAQP's proximal-point LP lands ~1e-6 off them)
SUPPORT_ENGINE = "highs"


def arm_polytope(jacobian: np.ndarray, tau_bias: np.ndarray, tau_max: np.ndarray,
                 grasp_offset: np.ndarray | None = None) -> Polytope:
    """W_i = G_i {h : |τ'_i + J_iᵀ h| ≤ τ_max,i}, the object wrenches arm i can apply.

    Args:
        jacobian: J_i, (d, n_i), task rows; full row rank.
        tau_bias: τ'_i, (n_i,) [N·m].
        tau_max: τ_max,i, (n_i,) [N·m].
        grasp_offset: r_i, (3,) [m], grasp point minus CoM; None: G_i = I (wrenches
            at the grasp point).

    Returns:
        the polytope in object-wrench space (d-D) [N, N·m]. Raises :class:`Infeasible`
        if the arm cannot hold itself (|τ'_i| > τ_max,i leaves no h) or H_i is flat.
    """
    polytope = _arm_set(jacobian, tau_bias, tau_max, grasp_offset, check_only=False)
    assert polytope is not None
    return polytope


def _arm_set(jacobian: np.ndarray, tau_bias: np.ndarray, tau_max: np.ndarray,
             grasp_offset: np.ndarray | None, check_only: bool) -> Polytope | None:
    """`arm_polytope`; with ``check_only``, its errors alone (no vertex enumeration), None."""
    J = np.asarray(jacobian, float)
    d, n = J.shape
    bias, tmax = np.asarray(tau_bias, float), np.asarray(tau_max, float)
    G = np.eye(d) if grasp_offset is None else grasp_matrix(np.asarray(grasp_offset, float), d)
    if n == d:  # parallelepiped: h = J⁻ᵀ (τ − τ') at the 2^n corners τ of the box
        corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
        try:
            h = np.linalg.solve(J.T, (corners * tmax - bias).T).T
        except np.linalg.LinAlgError as e:
            raise Infeasible("J_i is singular: its wrench set is unbounded") from e
        return None if check_only else from_vertices(h @ G.T)
    A = np.vstack([J.T, -J.T]) @ np.linalg.inv(G)
    b = np.concatenate([tmax - bias, tmax + bias])
    if check_only:
        _interior_point(A, b)
        return None
    return from_halfspaces(A, b)




class _SupportLP:
    """max c·u over {(h, u) : Σ_i G_i h_i = o + B u, |τ'_i + J_iᵀ h_i| ≤ τ_max,i, u ≥ lb}.

    One warm LP (`allocator.solvers.warm`) whose rows stay and whose objective changes
    from call to call.
    """

    def __init__(self, lifted: TeamSet, origin: np.ndarray, basis: np.ndarray,
                 lower: float | None = None, backend: str = SUPPORT_ENGINE) -> None:
        d, m = lifted.d, basis.shape[1]
        nh, nj = lifted.rows.shape[1], lifted.rows.shape[0]
        self.nh, self.m = nh, m
        lp = LPArrays(nh + m, d + nj, maximise=True, name="polytope support")
        lp.A[0, :d, :nh], lp.A[0, :d, nh:] = lifted.G, -basis
        lp.A[0, d:, :nh] = lifted.rows
        lp.bl[0, nh + m:nh + m + d] = lp.bu[0, nh + m:nh + m + d] = origin
        lp.equalities(slice(0, d))
        lp.bl[0, nh + m + d:], lp.bu[0, nh + m + d:] = lifted.lower, lifted.upper
        if lower is not None:
            lp.bl[0, nh:nh + m] = lower
        self._lp, self._engine = lp, make_engine(lp, backend)

    def __call__(self, c: np.ndarray) -> tuple[str, float, np.ndarray]:
        """(outcome, max c·u, the maximiser u); NaN where infeasible, +inf where unbounded."""
        self._lp.f[self.nh:] = -np.asarray(c, float)
        outcome = self._engine.solve()
        if outcome == "failed":
            raise Infeasible(f"the support LP failed ({self._engine.status})")
        return outcome, float(self._engine.value), self._engine.x[self.nh:].copy()


@dataclass(frozen=True)
class TeamSet:
    """T = {Σ_i G_i h_i : |τ'_i + J_iᵀ h_i| ≤ τ_max,i} by its lifted H-representation.

    Everything here is LPs over the stacked h = (h_1, …, h_N): the support function, the
    task ray's exit, and exact sections (`section`) without T's vertices or facets.

    Attributes:
        d: task dimension.
        G: (d, N d), [G_1 … G_N].
        rows: (Σ n_i, N d), block-diagonal J_iᵀ.
        lower, upper: (Σ n_i,) −τ_max,i − τ'_i and τ_max,i − τ'_i [N·m].
    """

    d: int
    G: np.ndarray
    rows: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def of(cls, sample: Sample) -> TeamSet:
        """The team set of one sample: the rows of P4's `Balance` and `Torque` blocks on h.

        Read from the program's own blocks (`allocator.programs.load.P4Data`), so the
        polytope and λ* stand on the same rows. Where grasps can slip, the contacts' rows
        (`allocator.programs.contact.ContactRows`: no moment at a point contact, the cone's
        rays or pyramid, the grip bound) are rows of the set too.
        """
        lp = P4Data(team_of(sample))
        lp.fill(stack_one(sample))
        h, n = lp.column("h"), lp.n
        bal = lp.block(Balance)
        blocks = [lp.block(Torque)] + [b for b in lp.blocks if isinstance(b, ContactRows)]
        rows = np.concatenate([np.arange(b.row0, b.row0 + b.rows) for b in blocks])
        return cls(d=sample.d, G=lp.A[0, bal.row0:bal.row0 + bal.rows][:, h].copy(),
                   rows=lp.A[0, rows][:, h].copy(), lower=lp.bl[0, n + rows].copy(),
                   upper=lp.bu[0, n + rows].copy())

    def support(self, directions: np.ndarray) -> np.ndarray:
        """The support max c·w over w ∈ T, per row c of directions (M, d); NaN if T is empty."""
        lp = _SupportLP(self, np.zeros(self.d), np.eye(self.d))
        return np.array([lp(c)[1] for c in np.atleast_2d(directions)])

    def ray_exit(self, direction: np.ndarray) -> float:
        """The largest s ≥ 0 with s·direction ∈ T (one LP); NaN if the ray misses T.

        +inf if T holds the whole ray (it never does when T is bounded).
        """
        u = np.asarray(direction, float)
        return _SupportLP(self, np.zeros(self.d), u[:, None], lower=0.0)(np.ones(1))[1]

    def section(self, origin: np.ndarray, basis: np.ndarray) -> Polytope:
        """The slice {u : o + B u ∈ T}, exactly, from support LPs (no vertices of T).

        The hull of support points grows until the LP in every facet's normal is that
        facet's offset (every facet supports the slice, so the hull is the slice): the
        iterative convex hull of pycapacity, run to LP accuracy. Raises
        :class:`Infeasible` if the slice is empty or flat.
        """
        B = np.asarray(basis, float)
        lp = _SupportLP(self, np.asarray(origin, float), B)
        return hull_from_support(lp, B.shape[1])


def hull_from_support(support, m: int, max_rounds: int = 200) -> Polytope:
    """The polytope whose support LP is ``support(c) -> (outcome, value, argmax)``, in m-D."""
    dirs = np.vstack([np.eye(m), -np.eye(m)])
    rng = np.random.default_rng(0)
    points: list[np.ndarray] = []
    for c in dirs:
        outcome, _, x = support(c)
        if outcome != "optimal":
            raise Infeasible(f"the slice is {'empty' if outcome == 'infeasible' else 'unbounded'}")
        points.append(x)
    for _ in range(4 * m):  # more directions until the points span m dimensions
        P = np.array(points)
        if np.linalg.matrix_rank(P[1:] - P[0], tol=1e-9 * max(1.0, np.abs(P).max())) == m:
            break
        points.append(support(rng.normal(size=m))[2])
    else:
        raise Infeasible(f"the slice is flat: no polytope in {m}-D")
    done: set[bytes] = set()
    for _ in range(max_rounds):
        P = np.array(points)
        size = max(1.0, float(np.abs(P).max()))
        scale = np.abs(P).max(axis=0)
        scale = np.where(scale > 0, scale, 1.0)
        try:  # the round's hull: Qhull's facets, merged (the refit is for the final one)
            hull = ConvexHull(P / scale)
        except QhullError as e:
            raise Infeasible(f"the slice is flat: no polytope in {m}-D") from e
        normals = hull.equations[:, :-1] / scale
        norms = np.linalg.norm(normals, axis=1)
        A, b = _merged_facets(np.hstack([normals, hull.equations[:, -1:]]) / norms[:, None])
        new = []
        for a, offset in zip(A, b, strict=True):
            key = np.round(a / HULL_TOL).astype(np.int64).tobytes()
            if key in done:
                continue
            _, value, x = support(a)
            if value > offset + HULL_TOL * size:
                new.append(x)
            else:
                done.add(key)
        if not new:
            return from_vertices(P[hull.vertices])
        points = list(P[hull.vertices]) + new
    raise Infeasible(f"the slice's hull did not close in {max_rounds} rounds")


@dataclass(frozen=True)
class TeamPolytope:
    """The team's wrench set at one instant, each arm's, and the task ray.

    Attributes:
        arms: W_i per arm, object wrenches about the CoM [N, N·m]; in space without
            ``full`` enumerated on first use (a picture of the sections needs none).
        team: T = ⊕ W_i with its vertices and facets; None where it was not built (in
            space by default: a picture needs only ``sections``).
        task: h_o^d, (d,) [N, N·m], the ray's direction.
        exit_scale: s* = max s with s h_o^d ∈ T; equals P4's λ*. NaN if the ray misses T.
        lifted: T by its lifted H-representation (LPs: support, ray exit, sections).
        sections: in space, ``"forces"`` (the forces at zero moment) and ``"moments"``
            (the moments at zero force), exact, from LPs; empty in the plane. A section
            with no volume (``flat``) is left out.
    """

    team: Polytope | None
    task: np.ndarray
    exit_scale: float
    lifted: TeamSet
    sections: dict[str, Polytope]
    sample: Sample  # the instant's arrays, the arms' sets built from them
    flat: tuple[str, ...] = ()  # sections with no volume (point contacts: moments about
    # the line through two contacts cannot be made), left out of ``sections``

    @cached_property
    def arms(self) -> tuple[Polytope, ...]:
        """W_i per arm (`arm_polytope`), built once."""
        return _arm_polytopes(self.sample, check_only=False)

    @property
    def exit_point(self) -> np.ndarray:
        """s* h_o^d, where the task ray leaves T [N, N·m]."""
        return self.exit_scale * self.task

    def summary(self) -> str:
        """What was built, in words: T's counts, or its sections' where T was not built."""
        if self.team is not None:
            return (f"team polytope with {self.team.vertices.shape[0]} vertices and "
                    f"{self.team.A.shape[0]} facets")
        words = {"forces": "forces at zero moment:", "moments": "moments at zero force:"}
        parts = [f"{words[name]} {p.vertices.shape[0]} vertices, {p.A.shape[0]} facets"
                 for name, p in self.sections.items()]
        parts += [f"{words[name]} flat (the contacts cannot make every moment)"
                  for name in self.flat]
        return f"team polytope in {self.task.size}-D drawn by its sections ({'; '.join(parts)})"


def team_polytope(sample: Sample, full: bool | None = None) -> TeamPolytope:
    """The arms' and the team's wrench polytopes at one sample, with the task ray's exit.

    ``full`` (default: in the plane only) builds T's vertices and facets (the Minkowski
    sum by Qhull: seconds to minutes in 6-D); otherwise the ray's exit is one LP and the
    spatial sections come from support LPs. In 6-D every row of the full T is a facet
    refitted to its vertices (`from_vertices`): its force section equals the LP section.
    Raises :class:`Infeasible` (naming the arm and t) when an arm's set is empty or flat.
    """
    d = sample.d
    full = d == 3 if full is None else full
    lifted = TeamSet.of(sample)
    task = np.asarray(sample.wrench_object, float)
    contacts = sample.contacts is not None and sample.contacts.model.any
    if contacts:
        # a point contact's W_i is flat (no moment): T from the lifted set's support LPs
        eager = False
        team = _from_support(lifted, sample) if full else None
    else:
        eager = full or d != 6  # in space, the sections and the exit are LPs: W_i wait
        arms = _arm_polytopes(sample, check_only=not eager)
        team = minkowski_sum(arms) if full else None
    sections: dict[str, Polytope] = {}
    flat: list[str] = []
    if d == 6:
        for name, rows in (("forces", FORCE_ROWS[6]), ("moments", MOMENT_ROWS[6])):
            try:
                sections[name] = lifted.section(np.zeros(6), np.eye(6)[:, list(rows)])
            except Infeasible as e:
                if contacts and name == "moments" and "flat" in str(e):
                    flat.append(name)  # e.g. two point contacts: no moment about their axis
                    continue
                raise Infeasible(f"the team's {name} section at t = {sample.t:.4f} s: "
                                 f"{e}") from e
    exit_scale = team.ray_exit(task) if team is not None else lifted.ray_exit(task)
    tp = TeamPolytope(team=team, task=task, exit_scale=exit_scale, lifted=lifted,
                      sections=sections, sample=sample, flat=tuple(flat))
    if eager:
        tp.__dict__["arms"] = arms  # the cached property's value, already built
    return tp


def _from_support(lifted: TeamSet, sample: Sample) -> Polytope:
    """T itself from the lifted set's support LPs (`hull_from_support`), naming t if empty."""
    try:
        return hull_from_support(_SupportLP(lifted, np.zeros(lifted.d), np.eye(lifted.d)),
                                 lifted.d)
    except Infeasible as e:
        raise Infeasible(f"the team's wrench set at t = {sample.t:.4f} s: {e} (an arm that "
                         "cannot hold itself, or contacts that leave no wrench)") from e


def _arm_polytopes(sample: Sample, check_only: bool) -> tuple[Polytope, ...]:
    """W_i of every arm, or (``check_only``) only their errors, naming the arm and t.

    Where grasps can slip a point contact's W_i is flat: an `AllocatorError` says so.
    """
    if sample.contacts is not None and sample.contacts.model.any:
        raise AllocatorError("each arm's own wrench set W_i is flat where its grasp is a "
                             "point or soft contact: the team's set T (`TeamPolytope.team`, "
                             "`lifted`, `sections`) is built without it")
    out: list[Polytope] = []
    for i in range(sample.n_arms):
        try:
            p = _arm_set(sample.jacobians[i], sample.tau_bias[i], sample.tau_max[i],
                         sample.grasp_offsets[i], check_only)
        except Infeasible as e:
            raise Infeasible(f"arm {i} at t = {sample.t:.4f} s has no wrench polytope: "
                             f"{e}") from e
        if p is not None:
            out.append(p)
    return tuple(out)

