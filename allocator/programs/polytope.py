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
one arm at a time with the hull's vertices kept. The facets of T are the hull's
equations, merged where Qhull split one facet into coplanar triangles. This is exact
for d = 3 and d = 6; in space the H-representation is returned together with 3-D
sections (`Polytope.section`: forces at zero moment, moments at zero force) for plots.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from ..errors import Infeasible
from ..sample import Sample
from ..spatial import grasp_matrix

MERGE_TOL = 1e-10  # two unit facet normals and offsets this close are one facet
INSIDE_TOL = 1e-9  # A w ≤ b + INSIDE_TOL counts as inside [N, N·m]
REFIT_TOL = 1e-5  # vertices within this of a merged facet (relative) are on it
REFIT_BLOCK = 2_000_000  # entries of one slab of vertex-to-facet gaps (16 MB)


@dataclass(frozen=True)
class Polytope:
    """A bounded, full-dimensional convex polytope in both representations.

    Attributes:
        vertices: (V, k) the extreme points.
        A: (F, k) unit outward facet normals; the polytope is {x : A x ≤ b}.
        b: (F,) facet offsets.
        simplices: (M, k) vertex indices of the boundary triangulation (Qhull's), for
            drawing; indices into ``vertices``.
    """

    vertices: np.ndarray
    A: np.ndarray
    b: np.ndarray
    simplices: np.ndarray

    @property
    def dim(self) -> int:
        """Dimension k of the space."""
        return int(self.vertices.shape[1])

    def contains(self, x: np.ndarray, tol: float = INSIDE_TOL) -> np.ndarray:
        """Whether each point of x, shape (..., k), satisfies A x ≤ b + tol."""
        x = np.asarray(x, float)
        return np.all(x @ self.A.T <= self.b + tol, axis=-1)

    def ray_exit(self, direction: np.ndarray) -> float:
        """The largest s ≥ 0 with s·direction in the polytope.

        s* = min over facets with a_f·u > 0 of b_f / (a_f·u); +inf if no facet faces
        the ray; NaN if no s ≥ 0 is inside (the origin is outside and the ray misses).
        """
        u = np.asarray(direction, float)
        rate = self.A @ u
        with np.errstate(divide="ignore", invalid="ignore"):
            hi = np.where(rate > 0, self.b / rate, np.inf).min()
            lo = np.where(rate < 0, self.b / rate, -np.inf).max()
        lo = max(lo, 0.0)
        if np.any((np.abs(rate) == 0) & (self.b < -INSIDE_TOL)) or hi < lo - INSIDE_TOL:
            return float("nan")
        return float(hi)

    def section(self, origin: np.ndarray, basis: np.ndarray) -> Polytope:
        """The slice {u : origin + B u ∈ P}, B of shape (k, m) with orthonormal columns.

        A coordinate slice (forces at zero moment: origin 0, B the force axes) is the
        special case; raises :class:`Infeasible` if the slice is empty or flat.
        """
        B = np.asarray(basis, float)
        A = self.A @ B
        b = self.b - self.A @ np.asarray(origin, float)
        return from_halfspaces(A, b)

    def projection(self, rows: tuple[int, ...] | list[int]) -> Polytope:
        """The shadow of the polytope on the coordinates ``rows`` (hull of the vertices')."""
        return from_vertices(self.vertices[:, list(rows)])


def _merged_facets(equations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique (A, b) from Qhull's equations [a, −b] (unit a), coplanar triangles merged."""
    A, b = equations[:, :-1], -equations[:, -1]
    scale = max(1.0, float(np.abs(b).max(initial=0.0)))
    key = np.round(np.hstack([A, b[:, None] / scale]) / MERGE_TOL) * MERGE_TOL
    _, first = np.unique(key, axis=0, return_index=True)
    first.sort()
    return A[first], b[first]


def _refined_facets(A: np.ndarray, b: np.ndarray, vertices: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Each facet's hyperplane refitted to the vertices on it, and made supporting.

    Qhull's merged facets in 5-D and up carry hyperplanes averaged over the merged
    simplices, off by ~1e-6 relative; the plane through the facet's own vertices (least
    squares, by SVD) with b_f = max over every vertex of a_f·v is exact to rounding.
    """
    A, b = A.copy(), b.copy()
    scale = np.abs(vertices).max(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    V = vertices / scale
    k = vertices.shape[1]
    tols = REFIT_TOL * np.maximum(1.0, np.abs(b)) * np.linalg.norm(A * scale, axis=1)
    block = max(1, REFIT_BLOCK // max(1, vertices.shape[0]))  # facets per (V, block) slab
    for f in range(A.shape[0]):
        if f % block == 0:  # the vertices' gaps to the next block of facets, a slab at a time
            gaps = np.abs(b[f:f + block] - vertices @ A[f:f + block].T)  # (V, block)
        on = gaps[:, f % block] <= tols[f]
        if on.sum() < k:
            continue
        a = A[f] * scale  # the facet in scaled coordinates
        a /= np.linalg.norm(a)
        centre = V[on].mean(axis=0)
        normal = np.linalg.svd(V[on] - centre, full_matrices=False)[2][-1]
        normal = normal if normal @ a >= 0 else -normal
        offsets = (V[on] - centre) @ normal
        if normal @ a < 0.999 or np.abs(offsets).max() > 1e-12:  # not one exact plane
            continue
        row = normal / scale  # back to physical coordinates
        row /= np.linalg.norm(row)
        A[f], b[f] = row, (vertices @ row).max()
    return A, b


def from_vertices(points: np.ndarray) -> Polytope:
    """The convex hull of points (P, k), with its vertices and facets.

    Raises :class:`Infeasible` when the points do not span k dimensions.
    """
    points = np.asarray(points, float)
    # Qhull works on coordinates scaled to one size (forces [N] and moments [N·m] differ
    # by 10×–100×); its facets are mapped back: a'·(x/s) ≤ b' is (a'/s)·x ≤ b'.
    scale = np.abs(points).max(axis=0) if points.size else np.ones(points.shape[1])
    scale = np.where(scale > 0, scale, 1.0)
    try:
        try:
            hull = ConvexHull(points / scale,
                              qhull_options="Qx Q12" if points.shape[1] > 4 else None)
        except QhullError:  # precision trouble in 5-D and up: joggle the input (≈1e-11)
            hull = ConvexHull(points / scale, qhull_options="QJ")
    except QhullError as e:
        raise Infeasible(f"the set is flat or empty in {points.shape[1]}-D: no polytope "
                         f"({str(e).splitlines()[0]})") from e
    normals = hull.equations[:, :-1] / scale
    norms = np.linalg.norm(normals, axis=1)
    A, b = _merged_facets(np.hstack([normals, hull.equations[:, -1:]]) / norms[:, None])
    A, b = _refined_facets(A, b, points[hull.vertices])
    index = np.full(points.shape[0], -1)
    index[hull.vertices] = np.arange(hull.vertices.size)
    return Polytope(vertices=points[hull.vertices], A=A, b=b, simplices=index[hull.simplices])


def chebyshev_centre(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """The centre x and radius ρ of the largest ball in {x : A x ≤ b} (an LP, HiGHS).

    max ρ s.t. a_f·x + ρ‖a_f‖ ≤ b_f, ρ ≥ 0. Raises :class:`Infeasible` if the set is empty.
    """
    norms = np.linalg.norm(A, axis=1)
    k = A.shape[1]
    c = np.zeros(k + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.hstack([A, norms[:, None]]), b_ub=b,
                  bounds=[(None, None)] * k + [(0, None)], method="highs")
    if res.status != 0:
        raise Infeasible(f"the set {{x : A x ≤ b}} is empty or unbounded ({res.message})")
    return res.x[:k], float(res.x[-1])


def from_halfspaces(A: np.ndarray, b: np.ndarray) -> Polytope:
    """The bounded polytope {x : A x ≤ b}, its vertices enumerated by Qhull.

    Raises :class:`Infeasible` if it is empty or has no interior.
    """
    A, b = np.asarray(A, float), np.asarray(b, float)
    norms = np.linalg.norm(A, axis=1)
    # a row almost orthogonal to the space (a section of a facet nearly parallel to it)
    # bounds nothing there unless it is violated at 0: |a| ≪ max |a| with b ≥ 0 is redundant
    keep = norms > 1e-9 * max(float(norms.max(initial=0.0)), 1e-300)
    if np.any(~keep & (b < -INSIDE_TOL)):
        raise Infeasible("the set {x : A x ≤ b} is empty (a row 0 ≤ b with b < 0)")
    A, b = A[keep] / norms[keep, None], b[keep] / norms[keep]
    centre, radius = chebyshev_centre(A, b)
    if radius <= 1e-12 * max(1.0, float(np.abs(b).max())):
        raise Infeasible(f"the set {{x : A x ≤ b}} has no interior (Chebyshev radius "
                         f"{radius:.3g})")
    hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), centre)
    return from_vertices(hs.intersections)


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
        return from_vertices(h @ G.T)
    A = np.vstack([J.T, -J.T]) @ np.linalg.inv(G)
    return from_halfspaces(A, np.concatenate([tmax - bias, tmax + bias]))


def minkowski_sum(polytopes: list[Polytope] | tuple[Polytope, ...]) -> Polytope:
    """P_1 ⊕ … ⊕ P_N, the hull of every sum of vertices, one summand at a time."""
    total = polytopes[0]
    for p in polytopes[1:]:
        total = from_vertices((total.vertices[:, None, :] + p.vertices[None, :, :]).reshape(
            -1, total.dim))
    return total


@dataclass(frozen=True)
class TeamPolytope:
    """The team's wrench set at one instant, each arm's, and the task ray.

    Attributes:
        arms: W_i per arm, object wrenches about the CoM [N, N·m].
        team: T = ⊕ W_i.
        task: h_o^d, (d,) [N, N·m], the ray's direction.
        exit_scale: s* = max s with s h_o^d ∈ T; equals P4's λ*.
    """

    arms: tuple[Polytope, ...]
    team: Polytope
    task: np.ndarray
    exit_scale: float

    @property
    def exit_point(self) -> np.ndarray:
        """s* h_o^d, where the task ray leaves T [N, N·m]."""
        return self.exit_scale * self.task


def team_polytope(sample: Sample) -> TeamPolytope:
    """The arms' and the team's wrench polytopes at one sample, with the task ray's exit.

    Raises :class:`Infeasible` (naming the arm and t) when an arm's set is empty or flat.
    """
    arms = []
    for i in range(sample.n_arms):
        try:
            arms.append(arm_polytope(sample.jacobians[i], sample.tau_bias[i],
                                     sample.tau_max[i], sample.grasp_offsets[i]))
        except Infeasible as e:
            raise Infeasible(f"arm {i} at t = {sample.t:.4f} s has no wrench polytope: "
                             f"{e}") from e
    team = minkowski_sum(arms)
    return TeamPolytope(arms=tuple(arms), team=team, task=np.asarray(sample.wrench_object, float),
                        exit_scale=team.ray_exit(sample.wrench_object))


def coordinate_section(polytope: Polytope, rows: tuple[int, ...],
                       fixed: np.ndarray | None = None) -> Polytope:
    """The slice of ``polytope`` in the coordinates ``rows``, the others held at ``fixed``.

    ``fixed`` is a full-length point whose other coordinates are kept (default 0):
    ``coordinate_section(T, (0, 1, 2))`` is the force set at zero moment in space.
    """
    k = polytope.dim
    origin = np.zeros(k) if fixed is None else np.asarray(fixed, float).copy()
    origin[list(rows)] = 0.0
    return polytope.section(origin, np.eye(k)[:, list(rows)])
