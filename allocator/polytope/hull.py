"""Convex polytopes from vertices or half-spaces: exact facets, sections, Minkowski sums.

Arrays in, arrays out. The vertices come from Qhull (``scipy.spatial``); the facets are
planes refitted to the original vertices they touch, one row per facet: in the plane
from Qhull's equations, merged where it split one facet into coplanar triangles; in 5-D
and up from the simplices of Qhull's joggled hull ('QJ'), each naming k original points
(`_exact_facets`). A few LPs (the Chebyshev centre, a check that no facet is missed) run
on the warm LP layer (`allocator.solvers.warm`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from ..errors import Infeasible, SolverFailed
from ..progress import progress_bar
from ..solvers.warm import LPArrays, make_engine

MERGE_TOL = 1e-10  # two unit facet normals and offsets this close are one facet
INSIDE_TOL = 1e-9  # A w ≤ b + INSIDE_TOL counts as inside [N, N·m]
REFIT_TOL = 1e-5  # vertices within this of a Qhull facet (scaled coordinates) are on it
FACET_TOL = 1e-9  # ... and within this of a refitted facet
FLAT_TOL = 1e-9  # points whose centred singular values fall this low (relative) are flat
DISTINCT_TOL = 1e-8  # candidate normals this close are refitted once
RANK_TOL = 1e-7  # a singular value of scaled vertices below this is a lost dimension
REFIT_BLOCK = 2_000_000  # entries of one slab of vertex-to-facet gaps (16 MB)
SIMPLEX_BLOCK = 20_000  # Qhull simplices fitted between checks against the facets found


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

    def faces(self) -> list[np.ndarray]:
        """In 3-D, each facet's vertices (m_f, 3) in order around it, one array per row of A.

        For drawing: one polygon per facet instead of Qhull's triangles.
        """
        if self.dim != 3:
            raise ValueError(f"faces: a polytope in 3-D only, not {self.dim}-D")
        on = _incidence(self.A, self.b, self.vertices, REFIT_TOL)
        out = []
        for f, a in enumerate(self.A):
            P = self.vertices[on[:, f]]
            centre = P.mean(axis=0)
            e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(a, e1)  # (e1, e2, a) right-handed: counter-clockwise seen from outside
            out.append(P[np.argsort(np.arctan2((P - centre) @ e2, (P - centre) @ e1))])
        return out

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


def _incidence(A: np.ndarray, b: np.ndarray, vertices: np.ndarray, tol: float) -> np.ndarray:
    """(V, F) bool: vertex v lies on facet f, within tol in coordinates scaled to [−1, 1]."""
    scale = np.abs(vertices).max(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    tols = tol * np.linalg.norm(A * scale, axis=1)  # |b − a·x| / ‖a·s‖ is the scaled gap
    on = np.zeros((vertices.shape[0], A.shape[0]), bool)
    block = max(1, REFIT_BLOCK // max(1, vertices.shape[0]))  # facets per (V, block) slab
    for f in range(0, A.shape[0], block):
        gaps = np.abs(b[f:f + block] - vertices @ A[f:f + block].T)
        on[:, f:f + block] = gaps <= tols[f:f + block]
    return on


def _refined_facets(A: np.ndarray, b: np.ndarray, vertices: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The facets of conv(vertices): each candidate refitted to its vertices, merged, checked.

    Used up to 4-D (5-D and up: `_exact_facets`). Qhull's merged facets may carry
    hyperplanes averaged over the merged simplices, and one facet may come as several
    candidates; the plane through the candidate's own vertices (least squares, by SVD)
    with b_f = max over every vertex of a_f·v is exact to rounding. Candidates are then
    one facet when they touch the same vertices, and a row is kept only if it touches k
    affinely independent vertices (a facet, not a ridge or a sliver). Returns (A, b, on), on the
    (V, F) incidence of the kept rows.
    """
    scale = np.abs(vertices).max(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    V = vertices / scale
    k = vertices.shape[1]
    # the candidates' vertex sets (loose: Qhull's planes are ~1e-6 off), a slab at a time;
    # one set, one candidate (Qhull may give one facet as thousands of simplices in 6-D)
    tols = REFIT_TOL * np.linalg.norm(A * scale, axis=1)
    block = max(1, REFIT_BLOCK // max(1, vertices.shape[0]))
    sets: dict[bytes, np.ndarray] = {}
    for f0 in range(0, A.shape[0], block):
        near = np.abs(b[f0:f0 + block] - vertices @ A[f0:f0 + block].T) <= tols[f0:f0 + block]
        for j in range(near.shape[1]):
            idx = np.flatnonzero(near[:, j])
            if idx.size >= k:
                sets.setdefault(idx.tobytes(), np.concatenate([[f0 + j], idx]))
    rows, offsets_ = [], []
    for entry in sets.values():
        f, loose = entry[0], entry[1:]
        a0 = A[f] * scale  # the facet in scaled coordinates
        a0 /= np.linalg.norm(a0)
        # the plane through the facet's own vertices, the set tightened as the plane sharpens
        # (a vertex ~1e-6 inside Qhull's averaged plane is not on the facet)
        a, mine, exact = a0, loose, False
        for tol in (1e-7, FACET_TOL, None):
            centre = V[mine].mean(axis=0)
            sv, vt = np.linalg.svd(V[mine] - centre, full_matrices=False)[1:]
            if sv.size < k - 1 or sv[k - 2] <= 1e-9 * max(sv[0], 1e-300):
                break  # fewer than k affinely independent points: not a facet
            normal = vt[-1] if vt[-1] @ a >= 0 else -vt[-1]
            if normal @ a0 < 0.999:
                break
            a = normal
            if tol is None:
                exact = np.abs((V[mine] - centre) @ a).max() <= FACET_TOL
                break
            height = V @ a
            mine = np.flatnonzero(height >= height.max() - tol)
        row = (a if exact else a0) / scale  # back to physical coordinates
        row /= np.linalg.norm(row)
        rows.append(row)  # where no exact plane was found, Qhull's, made supporting
        offsets_.append((vertices @ row).max())
    A, b = np.array(rows).reshape(-1, k), np.array(offsets_)
    on = _incidence(A, b, vertices, FACET_TOL)
    # one facet, one row: candidates touching the same vertex set are the same facet
    _, first = np.unique(np.packbits(on, axis=0).T, axis=0, return_index=True)
    first.sort()
    return A[first], b[first], on[:, first]


def _refit(V: np.ndarray, a: np.ndarray, tols: tuple[float, ...]
           ) -> tuple[np.ndarray, np.ndarray] | None:
    """The facet of conv(V) near the supporting plane of unit normal a, or None.

    The vertices within each tolerance of the supporting plane (loose to tight) are fitted
    by SVD; the facet is the final plane, exact to rounding, if its vertices span k − 1
    dimensions and lie on it within FACET_TOL. Returns (unit normal, incidence over V).
    """
    k = V.shape[1]
    for tol in tols:
        height = V @ a
        mine = height >= height.max() - tol
        if mine.sum() < k:
            return None
        P = V[mine]
        centre = P.mean(axis=0)
        sv, vt = np.linalg.svd(P - centre, full_matrices=False)[1:]
        if sv[k - 2] <= RANK_TOL:
            return None  # fewer than k affinely independent vertices: a ridge or less
        normal = vt[-1] if vt[-1] @ a >= 0 else -vt[-1]
        if normal @ a < 0.999:
            return None
        a = normal
    height = V @ a
    on = height >= height.max() - FACET_TOL
    P = V[on]
    centre = P.mean(axis=0)
    if np.abs((P - centre) @ a).max() > FACET_TOL:
        return None
    sv = np.linalg.svd(P - centre, compute_uv=False)
    if sv[k - 2] <= RANK_TOL:
        return None
    return a, on


def _simplex_planes(X: np.ndarray, simplices: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Unit normals of the planes through each simplex's own points (NaN where flat).

    Qhull's hyperplanes are of its joggled or merged copy; the plane through the
    original points of one simplex is exact. Oriented like ``normals``.
    """
    k = X.shape[1]
    out = np.full((simplices.shape[0], k), np.nan)
    step = max(1, REFIT_BLOCK // (k * k))
    for s0 in range(0, simplices.shape[0], step):
        P = X[simplices[s0:s0 + step]]
        sv, vt = np.linalg.svd(P - P.mean(axis=1, keepdims=True))[1:]
        n = vt[:, -1]
        n *= np.where(np.einsum("ij,ij->i", n, normals[s0:s0 + step]) < 0, -1.0, 1.0)[:, None]
        n[sv[:, k - 2] <= RANK_TOL] = np.nan  # affinely dependent: no plane of its own
        out[s0:s0 + step] = n
    return out


def _exact_facets(X: np.ndarray, hull: ConvexHull) -> tuple[np.ndarray, np.ndarray]:
    """The facets of conv(X) in 5-D and up, exactly, from Qhull's (joggled) triangulation.

    Qhull gives the adjacency: each of its simplices names k of the original points.
    Where those are affinely independent, the plane through them is a candidate; where
    they are not (a flat simplex of joggled coplanar points), Qhull's own hyperplane is.
    Each candidate is refitted to the ORIGINAL vertices it touches (`_refit`), kept
    only if it supports every vertex and touches k affinely independent ones, and
    candidates touching the same vertices are one facet. Returns (A, on): unit normals
    in X's coordinates and the (V, F) incidence over ``hull.vertices``.
    """
    V = X[hull.vertices]
    k = X.shape[1]
    index = np.full(X.shape[0], -1)
    index[hull.vertices] = np.arange(V.shape[0])
    rows: list[np.ndarray] = []
    incid: list[np.ndarray] = []
    seen: set[bytes] = set()

    def add(candidates: np.ndarray, tols: tuple[float, ...]) -> None:
        for a in candidates:
            fit = _refit(V, a, tols)
            if fit is None:
                continue
            key = np.packbits(fit[1]).tobytes()
            if key not in seen:
                seen.add(key)
                rows.append(fit[0])
                incid.append(fit[1])

    def distinct(normals_: np.ndarray) -> np.ndarray:
        _, first = np.unique(np.round(normals_ / DISTINCT_TOL), axis=0, return_index=True)
        return normals_[np.sort(first)]

    def unexplained(which: np.ndarray) -> np.ndarray:
        """The simplices of ``which`` whose points lie on no one facet found so far."""
        if not rows or not which.size:
            return which
        bits = np.packbits(np.array(incid).T, axis=1)  # (V, ⌈F/8⌉)
        step = max(1, REFIT_BLOCK // max(1, bits.shape[1] * k))
        keep = np.ones(which.size, bool)
        for s0 in range(0, which.size, step):
            common = np.bitwise_and.reduce(bits[index[hull.simplices[which[s0:s0 + step]]]],
                                           axis=1)
            keep[s0:s0 + step] = ~common.any(axis=1)
        return which[keep]

    # simplices a slab at a time; one whose points all lie on a facet already found gives
    # that facet's plane again (or none, if flat), so only the others are fitted
    flat: list[np.ndarray] = []
    s0, size = 0, 256  # slabs doubling to SIMPLEX_BLOCK: the first few find most facets
    while s0 < hull.simplices.shape[0]:
        which = unexplained(np.arange(s0, min(s0 + size, hull.simplices.shape[0])))
        s0, size = s0 + size, min(2 * size, SIMPLEX_BLOCK)
        normals = _simplex_planes(X, hull.simplices[which], hull.equations[which, :-1])
        lost = np.isnan(normals[:, 0])
        add(distinct(normals[~lost]), (FACET_TOL,))
        flat.append(which[lost])
    left = unexplained(np.concatenate(flat))
    add(distinct(hull.equations[left, :-1]), (REFIT_TOL, 1e-7, FACET_TOL))
    return np.array(rows).reshape(-1, k), np.array(incid).reshape(-1, V.shape[0]).T


def _check_inside_faces(V: np.ndarray, A: np.ndarray, on: np.ndarray,
                        dropped: np.ndarray) -> None:
    """Each point dropped as no vertex is a convex combination of its face's vertices.

    A point whose facets do not span every direction is inside a face, or a facet was
    missed; an LP over the kept vertices of the facets through it tells which.
    """
    for v in np.flatnonzero(dropped):
        face = np.all(on[:, on[v]], axis=1) & ~dropped  # the vertices of its face
        P = V[face]
        k = P.shape[1]
        lp = LPArrays(P.shape[0], k + 1, name="convex combination")  # V[v] = Pᵀ w, Σw = 1
        lp.A[0] = np.vstack([P.T, np.ones(P.shape[0])])
        lp.bl[0, :P.shape[0]] = 0.0  # w ≥ 0
        lp.bl[0, P.shape[0]:] = lp.bu[0, P.shape[0]:] = np.append(V[v], 1.0)
        lp.equalities(slice(0, k + 1))
        if make_engine(lp, "highs").solve() != "optimal":
            raise SolverFailed("qhull", "missing facet", why=f"point {v} of {V.shape[0]} is "
                               f"a vertex but the {A.shape[0]} facets found through it do not "
                               "fix it: a facet of the hull is missing")


def from_vertices(points: np.ndarray) -> Polytope:
    """The convex hull of points (P, k), with its vertices and facets.

    Raises :class:`Infeasible` when the points do not span k dimensions.
    """
    points = np.asarray(points, float)
    k = points.shape[1]
    # Qhull works on coordinates scaled to one size (forces [N] and moments [N·m] differ
    # by 10×–100×); its facets are mapped back: a'·(x/s) ≤ b' is (a'/s)·x ≤ b'.
    scale = np.abs(points).max(axis=0) if points.size else np.ones(points.shape[1])
    scale = np.where(scale > 0, scale, 1.0)
    if k > 4:
        return _from_vertices_exact(points, scale)
    try:
        hull = ConvexHull(points / scale)
    except QhullError as e:
        raise Infeasible(f"the set is flat or empty in {points.shape[1]}-D: no polytope "
                         f"({str(e).splitlines()[0]})") from e
    normals = hull.equations[:, :-1] / scale
    norms = np.linalg.norm(normals, axis=1)
    A, b = _merged_facets(np.hstack([normals, hull.equations[:, -1:]]) / norms[:, None])
    vertices = points[hull.vertices]
    A, b, _ = _refined_facets(A, b, vertices)
    index = np.full(points.shape[0], -1)
    index[hull.vertices] = np.arange(hull.vertices.size)
    return Polytope(vertices=vertices, A=A, b=b, simplices=index[hull.simplices])


def _from_vertices_exact(points: np.ndarray, scale: np.ndarray) -> Polytope:
    """`from_vertices` in 5-D and up: Qhull's joggled hull for adjacency, exact facets.

    Merged facets ('Qx') in 5-D and up carry averaged hyperplanes and may merge
    distinct facets (on two Pandas' 6-D set Qhull stops with a wide-merge error after
    a minute); the joggled hull ('QJ') has only simplices, each naming original points
    (`_exact_facets`). A point kept by the joggle that lies inside a face is dropped.
    """
    k = points.shape[1]
    X = points / scale
    # the joggle would give a flat set a sliver of volume: flatness is checked first
    sv = np.linalg.svd(X - X.mean(axis=0), compute_uv=False) if X.shape[0] > k else np.zeros(1)
    if sv.size < k or sv[-1] <= FLAT_TOL * max(float(sv[0]), 1e-300):
        raise Infeasible(f"the set is flat or empty in {k}-D: no polytope ({X.shape[0]} points "
                         f"span fewer than {k} dimensions)")
    try:
        hull = ConvexHull(X, qhull_options="QJ")
    except QhullError as e:
        raise Infeasible(f"the set is flat or empty in {k}-D: no polytope "
                         f"({str(e).splitlines()[0]})") from e
    An, on = _exact_facets(X, hull)
    V = X[hull.vertices]
    # a vertex is extreme where the facets through it span every direction
    extreme = np.array([on[v].sum() >= k and np.linalg.matrix_rank(An[on[v]], tol=1e-9) == k
                        for v in range(V.shape[0])], bool)
    _check_inside_faces(V, An, on, ~extreme)
    # a vertex is its facets: points on the same facets are one vertex (repeats ≈1e-14 apart)
    _, once = np.unique(np.packbits(on, axis=1), axis=0, return_index=True)
    extreme &= np.isin(np.arange(V.shape[0]), once)
    on = on[extreme]
    _, first = np.unique(np.packbits(on, axis=0).T, axis=0, return_index=True)
    first.sort()  # rows that differed only at a dropped point are one row
    A = An[first] / scale  # back to physical coordinates
    A /= np.linalg.norm(A, axis=1)[:, None]
    vertices = points[hull.vertices[extreme]]
    b = (vertices @ A.T).max(axis=0)
    index = np.full(points.shape[0], -1)
    index[hull.vertices[extreme]] = np.arange(vertices.shape[0])
    simplices = index[hull.simplices]
    return Polytope(vertices=vertices, A=A, b=b,
                    simplices=simplices[np.all(simplices >= 0, axis=1)])


def chebyshev_centre(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """The centre x and radius ρ of the largest ball in {x : A x ≤ b} (one warm-layer LP).

    max ρ s.t. a_f·x + ρ‖a_f‖ ≤ b_f, ρ ≥ 0. Raises :class:`Infeasible` if the set is empty.
    """
    norms = np.linalg.norm(A, axis=1)
    F, k = A.shape
    lp = LPArrays(k + 1, F, maximise=True, name="Chebyshev centre")
    lp.f[-1] = -1.0
    lp.A[0] = np.hstack([A, norms[:, None]])
    lp.bu[0, k + 1:] = b
    lp.bl[0, k] = 0.0
    engine = make_engine(lp, "highs")
    if engine.solve() != "optimal":
        raise Infeasible(f"the set {{x : A x ≤ b}} is empty or unbounded ({engine.outcome})")
    return engine.x[:k].copy(), float(engine.x[-1])


def from_halfspaces(A: np.ndarray, b: np.ndarray) -> Polytope:
    """The bounded polytope {x : A x ≤ b}, its vertices enumerated by Qhull.

    Raises :class:`Infeasible` if it is empty or has no interior.
    """
    A, b, centre = _interior_point(A, b)
    hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), centre)
    return from_vertices(hs.intersections)


def _interior_point(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, b) with unit rows, the redundant near-zero rows dropped, and a strictly inner point.

    Raises :class:`Infeasible` if {x : A x ≤ b} is empty, unbounded or has no interior.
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
    return A, b, centre



def minkowski_sum(polytopes: list[Polytope] | tuple[Polytope, ...]) -> Polytope:
    """P_1 ⊕ … ⊕ P_N, the hull of every sum of vertices, one summand at a time."""
    total = polytopes[0]
    with progress_bar(len(polytopes) - 1, "Minkowski sum", enabled=False) as tick:  # the CLI's
        for p in polytopes[1:]:
            total = from_vertices((total.vertices[:, None, :] + p.vertices[None, :, :]).reshape(
                -1, total.dim))
            tick(1)
    return total




FORCE_ROWS = {3: (0, 1), 6: (0, 1, 2)}  # force coordinates of a d-D wrench
MOMENT_ROWS = {3: (2,), 6: (3, 4, 5)}  # moment coordinates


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
